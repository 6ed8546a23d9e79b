// feeder-loadgen: load for the gateway, like wrk for its DDS side and its live stream (a test tool, not a bridge).
#include <signal.h>

#include <cstdio>
#include <exception>
#include <iostream>

#include <CLI/CLI.hpp>

#include "feeder/loadgen/run.hpp"

namespace {

feeder::loadgen::Signals g_signals;
void on_stop(int) { g_signals.stop = true; }
void on_report(int) { g_signals.report = true; }

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{
        "feeder-loadgen: stands in for N bridges of M units on the DDS data space (units), or K dashboards on the "
        "gateway's WebSocket stream (ws), and reports in JSON what it saw. A test tool like wrk: feeder-bridge "
        "and feeder-sitl stay the truth for correctness."};
    app.require_subcommand(1);

    feeder::loadgen::UnitsOptions u;
    auto* units = app.add_subcommand(
        "units",
        "N stand-in bridges of M units: UnitIdentity once, UnitState at --state-hz (the wall-clock ms of the send, "
        "modulo 1e6, in mass_filtered_mg, i.e. the stream's state.mass_g), BusHealth once a second; every "
        "DoseCommandMsg for their buses run once per dose id (DoseProgress while it runs, one DoseResult), a repeated "
        "id counted and answered as feeder-bridge does, StopAll honoured. The report (JSON) goes to stdout at the "
        "end and to --report at the end and on SIGUSR1; SIGINT/SIGTERM end the run.");
    units->add_option("--domain", u.domain, "DDS domain id (the gateway's --domain)");
    units->add_option("--bridges", u.bridges, "stand-in bridges, one bus each (default 20)")->check(CLI::Range(1, 99));
    units->add_option("--units", u.units, "units per bridge, addresses 1..M (default 50)")->check(CLI::Range(1, 247));
    units->add_option("--bus-prefix", u.bus_prefix, "bus names are this plus 01, 02, ... (default line-)");
    units->add_option("--state-hz", u.state_hz, "UnitState per unit per second (default 5)")
        ->check(CLI::Range(0.1, 50.0));
    units->add_option("--hopper-g", u.hopper_g, "each unit's hopper at the start (default 900)")
        ->check(CLI::Range(0.0, 100000.0));
    units->add_option("--flow-g-s", u.model.flow_g_s, "a dose runs target / flow plus --settle-ms (default 4 g/s)")
        ->check(CLI::Range(0.01, 1000.0));
    units->add_option("--settle-ms", u.model.settle_ms, "fixed part of a dose's duration (default 3000)")
        ->check(CLI::Range(0, 600000));
    units->add_option("--error-pct", u.model.error_pct, "delivered within +/- this of the target (default 1)")
        ->check(CLI::Range(0.0, 50.0));
    units->add_option("--duration-s", u.duration_s, "stop after this long (default: at SIGINT/SIGTERM)")
        ->check(CLI::Range(0.0, 86400.0));
    units->add_option("--report", u.report, "write the report (JSON) here too");

    feeder::loadgen::WsOptions w;
    auto* ws = app.add_subcommand(
        "ws",
        "K WebSocket clients of the gateway's /api/v1/stream: every unit_state read is timed against the send stamp "
        "the units subcommand put in it (same host, same clock), so the lag is sample-to-client; counts messages, "
        "failed connects and dropped connections (with the gateway's close reason). Report (JSON) on stdout and in "
        "--report.");
    ws->add_option("--host", w.host, "gateway address (default 127.0.0.1)");
    ws->add_option("--port", w.port, "gateway HTTP port")->required();
    ws->add_option("--token", w.token, "bearer token (default demo-viewer)");
    ws->add_option("--clients", w.clients, "clients (default 1)")->check(CLI::Range(1, 5000));
    ws->add_option("--duration-s", w.duration_s, "how long, from the first connect (default 10)")
        ->check(CLI::Range(0.1, 86400.0));
    ws->add_option("--snapshot", w.snapshot_messages,
                   "messages at the start of each stream that are the snapshot (ponds + dispensers): not timed")
        ->check(CLI::Range(0, 1000000));
    ws->add_option("--connect-per-s", w.connect_per_s, "clients connected per second at the start (default 200)")
        ->check(CLI::Range(1.0, 100000.0));
    ws->add_flag("--reconnect", w.reconnect, "a dropped client connects again after 1 s, as a dashboard would");
    ws->add_option("--threads", w.threads, "I/O threads (default 1)")->check(CLI::Range(1, 16));
    ws->add_option("--report", w.report, "write the report (JSON) here too");

    CLI11_PARSE(app, argc, argv);
    signal(SIGINT, on_stop);
    signal(SIGTERM, on_stop);
    signal(SIGUSR1, on_report);
    try {
        const nlohmann::json r =
            units->parsed() ? feeder::loadgen::run_units(u, g_signals) : feeder::loadgen::run_ws(w, g_signals);
        std::cout << r.dump(2) << std::endl;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "feeder-loadgen: %s\n", e.what());
        return 1;
    }
    return 0;
}
