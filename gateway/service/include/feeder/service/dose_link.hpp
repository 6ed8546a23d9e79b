// The gateway's side of the bridges: commands out (doses, stop-all) and the bridges' reports in.
//
// Inbound reports use the bridge's own message types (feeder::bus::*Msg, generated from the register schema with feeder.idl),
// delivered to a bus::BridgeSink, so the core reads the same structs whether they came over DDS
// or from a Bridge in the same process (tests).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "feeder/bus/bridge.hpp"
#include "feeder/bus/line_plan.hpp"
#include "feeder/bus/register_port.hpp"

namespace feeder::service {

class DoseLink {
public:
    virtual ~DoseLink() = default;
    // Publishes one dose command. Re-sending the same request (same id) is safe: the bridge and
    // the unit execute an id once. Throws std::runtime_error when it could not be published.
    virtual void send(const bus::DoseRequest& r) = 0;
    // Emergency stop of one bus ("" = every bus).
    virtual void stop_all(const std::string& bus, const std::string& reason) = 0;
    // Bridges currently matched (readers of our commands), for /healthz.
    virtual int bridges_matched() const = 0;
    // The register tunnel to the units through their bridges (commissioning), on the same
    // participant; null when this link has none. Owned by the link, valid while it lives.
    virtual bus::RegisterPort* registers() { return nullptr; }
    // Issue 20, what the lines need to feed on their own when the gateway is gone (a link without
    // it, e.g. a test's, ignores them): the gateway's presence with its farm clock, each pond's
    // hold, and the word that the gateway itself decided a meal ("fed", "skipped", ...).
    virtual void heartbeat(std::int64_t /*farm_ms*/, double /*scale*/) {}
    virtual void feeding_hold(const std::string& /*pond*/, bool /*held*/, const std::string& /*reason*/) {}
    virtual void meal_claim(const std::string& /*meal_key*/, const std::string& /*decision*/) {}
    // One dose of a meal handed over ahead to the line of `bus`.
    virtual void planned_dose(const std::string& /*bus*/, const bus::PlannedDoseIn& /*d*/) {}
    // Its meal is over: the instance is unregistered, so the writer's transient-local history does
    // not keep every dose of the year for late joiners (a bridge has what it needs in its own plan).
    virtual void planned_dose_over(const std::string& /*bus*/, int /*unit*/, std::uint32_t /*dose_id*/) {}
};

// Runs f on the core's executor (the I/O context): DDS threads never touch core state directly.
using Post = std::function<void(std::function<void()>)>;

// DDS implementation on Cyclone (feeder_dds). Reports are taken on DDS threads and posted.
std::unique_ptr<DoseLink> make_dds_link(int domain, bus::BridgeSink& sink, Post post);

}  // namespace feeder::service
