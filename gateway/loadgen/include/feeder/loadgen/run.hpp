// feeder-loadgen's two jobs: N stand-in bridges of M units on DDS, and K WebSocket clients of the live stream.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "feeder/loadgen/loadgen.hpp"

namespace feeder::loadgen {

// Set by the signal handlers of main: stop (SIGINT, SIGTERM) and write the report now (SIGUSR1).
struct Signals {
    std::atomic<bool> stop{false};
    std::atomic<bool> report{false};
};

struct UnitsOptions {
    int domain = -1;                   // DDS domain (-1: Cyclone's default)
    int bridges = 20;                  // stand-in bridges, each with its own bus name
    int units = 50;                    // units per bridge: Modbus addresses 1..units
    std::string bus_prefix = "line-";  // bus names: prefix + 01, 02, ...
    double state_hz = 5.0;             // UnitState per unit per second, spread over each round as a line polls
    double hopper_g = 900.0;           // each unit's hopper at the start; it loses what the unit delivers
    DoseModel model;                   // how long a dose takes and what it delivers
    double duration_s = 0;             // 0: until a signal
    std::string report;                // also write the report here (on SIGUSR1 and at the end)
};

// Runs until `sig.stop` (or duration_s); returns the report (also printed on stdout by main).
nlohmann::json run_units(const UnitsOptions& o, Signals& sig);

struct WsOptions {
    std::string host = "127.0.0.1";
    std::uint16_t port = 0;
    std::string token = "demo-viewer";
    int clients = 1;
    double duration_s = 10;
    int snapshot_messages = 0;   // the stream's first messages (the snapshot: ponds + dispensers) carry old samples
    double connect_per_s = 200;  // clients connected per second at the start
    int threads = 1;
    bool reconnect = false;  // a dropped client connects again after 1 s (as the dashboard does)
    std::string report;
};

nlohmann::json run_ws(const WsOptions& o, Signals& sig);

// Writes `j` to `path` whole (a temporary file, then rename), so a reader never sees half a report.
void write_report(const std::string& path, const nlohmann::json& j);

}  // namespace feeder::loadgen
