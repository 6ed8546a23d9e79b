// The meals the gateway handed to this line ahead (issue 20): kept in the state folder, fed by the line when the gateway is gone.
#pragma once
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "feeder/bus/bridge.hpp"

namespace feeder::bus {

struct PlannedDoseIn {  // one PlannedDose sample, as plain data
    int unit = 0;
    uint32_t dose_id = 0;
    int32_t target_mg = 0;
    uint16_t controller = 1, flags = 0;
    std::string pond, meal_key, local_date;
    int64_t start_ms = 0, grace_ms = 0, window_end_ms = 0;  // farm time
    int meal_doses = 0;
    double meal_cap = 1.1, day_cap = 1.1;
};

// What the line does with the doses of a meal it took: start them (the bridge runs each id once),
// or end those it will not start, with the reason.
class LineActions {
public:
    virtual ~LineActions() = default;
    virtual SubmitResult start(const DoseRequest& r) = 0;
    virtual void end_unstarted(const DoseRequest& r, const std::string& reason) = 0;
    // The delivered mass of a dose that is final on this bridge (whoever started it), none before.
    virtual std::optional<int32_t> delivered_mg(int unit, uint32_t dose_id) const = 0;
};

struct LinePlanOptions {
    // The gateway is absent when no heartbeat came for longer than the meal's grace in real time,
    // and never sooner than this (a few lost best-effort beats are not an absence).
    int64_t min_absent_ms = 3000;
};

// Thread-safe (one mutex): the DDS readers feed it, a ticker thread asks it what to do.
// Every change is written to `file` (write, fsync, rename) before it counts, so a bridge restarted
// while the gateway is down still feeds from its stored plan and never decides a meal twice.
class LinePlan {
public:
    LinePlan(std::filesystem::path file, std::string bus, LinePlanOptions o = {});

    void on_planned(const PlannedDoseIn& d);
    void on_claim(const std::string& meal_key, const std::string& decision);
    void on_hold(const std::string& pond, bool held, const std::string& reason);
    // A heartbeat: the gateway is present now, and its farm clock reads farm_ms at system_ms.
    void on_heartbeat(int64_t farm_ms, double scale, int64_t steady_ms, int64_t system_ms);

    // Takes the meals that are the line's now, and moves them on: each unit's doses of a meal
    // one after the other (the next once the last is final), each within the caps.
    void tick(int64_t steady_ms, int64_t system_ms, LineActions& act);

    // The farm time now by the last heartbeat's clock (none before the first heartbeat ever).
    std::optional<int64_t> farm_now(int64_t system_ms) const;
    bool gateway_absent(int64_t steady_ms, int64_t grace_ms) const;

    struct MealView {
        std::string key, state;  // state: planned, claimed, line, ended
        std::string why;
        int doses = 0;
    };
    std::vector<MealView> meals() const;
    // Every (unit, dose id) of the meals it holds: a restarted bridge reports their results again,
    // since its DoseResult samples went with the earlier process and a returning gateway needs them.
    std::vector<std::pair<int, uint32_t>> doses() const;

private:
    struct Dose {
        PlannedDoseIn in;
        bool started = false, ended = false;
    };
    struct Meal {
        std::string key, pond, local_date;
        int64_t start_ms = 0, grace_ms = 0, window_end_ms = 0;
        int meal_doses = 0;
        double meal_cap = 1.1, day_cap = 1.1;
        std::string claim;   // the gateway's decision, "" none
        bool line = false;   // the line took it
        bool ended = false;  // nothing more to do
        std::string why;
        std::map<uint32_t, Dose> doses;
    };
    void save_locked() const;
    void load();
    void step_meal_locked(Meal& m, int64_t farm_ms, LineActions& act);
    DoseRequest request_of(const Dose& d) const;

    std::filesystem::path file_;
    std::string bus_;
    LinePlanOptions opt_;
    mutable std::mutex mu_;
    std::map<std::string, Meal> meals_;
    std::map<std::string, std::pair<bool, std::string>> holds_;
    std::map<std::string, std::string> early_claims_;  // claims of meals not (yet) handed over
    // the farm clock of the last heartbeat
    bool have_clock_ = false;
    int64_t clock_farm_ms_ = 0, clock_system_ms_ = 0;
    double clock_scale_ = 1.0;
    int64_t last_beat_steady_ms_ = -1;  // -1: none since this process started
    int64_t start_steady_ms_ = -1;
    int64_t clock_saved_system_ms_ = 0;
};

}  // namespace feeder::bus
