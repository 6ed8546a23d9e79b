// Every dispenser's live state as the bridges report it: offline and fault alarms, hopper estimate, stream throttling.
//
// Each report updates one unit under the component's lock, writes alarms and the trend row to the
// store, and queues the stream messages an operator should see (a unit_state at once when something
// visible changes, else at most 2 per second per unit). Readers get copies (UnitView).
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <string>

#include "feeder/bus/bridge.hpp"
#include "feeder/farm/farm.hpp"
#include "feeder/planner/allocation.hpp"
#include "feeder/service/farm_clock.hpp"
#include "feeder/service/stream.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

// Faults that stop a unit from dosing (time_unsynced is a notice, not a fault).
std::uint32_t blocking_faults(std::uint32_t fault_bits);
// "loadcell_stuck, motor_stall"
std::string fault_list(std::uint32_t fault_bits);

class LiveUnits {
public:
    LiveUnits(store::Store& store, const FarmClock& clock) : store_(store), clock_(clock) {}

    // The bridges' reports; `farm` maps the bus address to a dispenser (reports of others are dropped).
    void on_identity(const farm::Farm& farm, const bus::UnitIdentityMsg& m, Outbox& out);
    void on_state(const farm::Farm& farm, const bus::UnitStateMsg& m, Outbox& out);
    void on_bus_health(const bus::BusHealthMsg& m);
    void count_report() { ++reports_; }

    // A dose's progress and end as the dispatcher took them. note_result queues the unit's unit_state.
    void note_progress(const std::string& dispenser, std::uint32_t dose_id, double progress_pct);
    void note_result(const farm::Dispenser* d, const std::string& dispenser, std::uint32_t dose_id,
                     const std::string& status, std::optional<double> delivered_g, double target_g, Outbox& out);
    // The operator refilled the hopper to mass_g (until the unit reports its own figure).
    UnitStateMessage refill(const farm::Dispenser& d, double mass_g);
    void forget(const std::string& dispenser);

    UnitView view(const std::string& dispenser) const;
    std::map<std::string, UnitView> views() const;
    // Every change of a unit's view counts one: changes() is the count so far (any thread, no lock), and
    // changed_since(n, out) adds the views changed after count n to `out` and returns the count they are of
    // (n = 0: every unit). What a cache of the views needs to redo only what moved.
    std::uint64_t changes() const { return changes_seen_.load(std::memory_order_acquire); }
    std::uint64_t changed_since(std::uint64_t since, std::map<std::string, UnitView>& out) const;
    // What the planner may count on, for the pond's dispensers.
    planner::Availability availability(const farm::Farm& farm, const std::string& pond) const;
    std::map<std::string, bus::BusHealthMsg> buses() const;
    int online_count() const;
    std::uint64_t reports() const { return reports_.load(); }

private:
    struct LiveUnit {
        UnitView view;
        std::optional<std::int64_t> fault_event, offline_event;  // active alarms of this unit
        std::int64_t streamed_steady_ms = -1'000'000;            // last unit_state stream message (real time)
        std::uint16_t streamed_mode = 0xFFFF, streamed_dose_state = 0xFFFF;
        std::uint32_t streamed_faults = 0xFFFFFFFF;
        bool streamed_online = false;
        std::uint64_t changed = 0;  // changes_ at this unit's last change
    };
    // A unit's view changed (mu_ held).
    void touch(LiveUnit& u) {
        u.changed = ++changes_;
        changes_seen_.store(changes_, std::memory_order_release);
    }
    using Lock = std::unique_lock<std::mutex>;

    store::Store& store_;
    const FarmClock& clock_;
    mutable std::mutex mu_;
    std::map<std::string, LiveUnit> units_;  // by dispenser id
    std::map<std::string, bus::BusHealthMsg> bus_health_;
    std::atomic<std::uint64_t> reports_{0};
    std::uint64_t changes_ = 0;                   // guarded by mu_
    std::atomic<std::uint64_t> changes_seen_{0};  // changes_, for readers without the lock
};

}  // namespace feeder::service
