// The meal scheduler: due meals on the meal calendar, claimed in the store, planned, held, skipped or dosed, completed.
//
// A meal occurrence is claimed in the store (pond, meal, local date unique) before anything is
// dosed. Its plan (planner::PlannedMeal, typed) goes to the dispatcher as dispenser shares; the
// store keeps the plan's JSON as the meal run's record, which a restart reads back to create the
// doses that were not made yet.
//
// Locks: run_mu_ is held across a whole tick, a start-up and a meal's completion, so a dose result
// cannot complete a meal whose doses are still being created, and across exclusive() (a manual dose,
// removing a dispenser); it is the only lock the core holds while calling other components (see
// core.hpp). mu_ guards the ponds' switches and is a leaf.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "feeder/planner/plan.hpp"
#include "feeder/service/dose_dispatcher.hpp"
#include "feeder/service/farm_clock.hpp"
#include "feeder/service/farm_editor.hpp"
#include "feeder/service/live_units.hpp"
#include "feeder/service/stream.hpp"
#include "feeder/service/views.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

class MealScheduler {
public:
    struct Options {
        std::int64_t resend_max_age_ms = 10 * 60'000;  // an older unfinished meal is not resumed
        std::int64_t first_start_lookback_ms = 0;      // farm time looked back on a first start
    };
    struct Counters {
        std::uint64_t fired = 0, held = 0, missed = 0;
    };

    // Loads the ponds' switches kept in the store.
    MealScheduler(store::Store& store, const FarmClock& clock, FarmEditor& editor, LiveUnits& units,
                  DoseDispatcher& dispatcher, Options o);

    // Resumes the meals an earlier run was dosing, then schedules from the mark on.
    void start(Outbox& out);
    // Dispensers the plans leave out while it says so (a commissioning runs); set before start().
    void set_out_of_service(std::function<bool(const std::string& dispenser)> f) { out_of_service_ = std::move(f); }
    // Told each meal the scheduler decided (pond/meal/local date, and "fed", "skipped", "held" or
    // "missed"): the lines then never feed it on their own (issue 20).
    void set_claim_sink(std::function<void(const std::string& meal_key, const std::string& decision)> f) {
        claim_sink_ = std::move(f);
    }
    // Due meals since the last tick, the refill check (every 30 s real), the mark kept.
    void tick(Outbox& out);
    bool started() const { return started_.load(); }
    // Done once every dose of the meal is final (called after each dose result).
    void finish_meal_if_done(std::int64_t meal_run, Outbox& out);
    // Runs f under the run lock, so it does not interleave with a meal's dose creation (a manual dose,
    // removing a dispenser). f may take component locks, not call the scheduler's tick, start or finish.
    template <class F>
    auto exclusive(F&& f) -> decltype(f()) {
        Lock run(run_mu_);
        return f();
    }

    // The day's plan as it would be now (nothing is dosed). Throws std::invalid_argument as the planner.
    planner::Plan preview(const farm::Farm& farm, const std::string& pond, const farm::Date& date) const;

    // ---- the ponds' switches (kept in the store) -----------------------------------------------------
    PondRuntime runtime(const std::string& pond) const;
    // false when it was so already
    bool set_paused(const std::string& pond, bool paused, const std::string& reason);
    // Pauses every pond not paused yet; returns those.
    std::vector<std::string> pause_all(const farm::Farm& farm, const std::string& reason);

    Counters counters() const { return {fired_.load(), held_.load(), missed_.load()}; }

private:
    std::function<bool(const std::string&)> out_of_service_;
    std::function<void(const std::string&, const std::string&)> claim_sink_;
    using Lock = std::unique_lock<std::mutex>;
    planner::PlanInputs plan_inputs(const farm::Farm& farm, const MealCalendar& cal, const std::string& pond,
                                    TimeMs now_ms) const;
    void run_due_meals(const FarmEditor::Snapshot& s, TimeMs now_ms, Outbox& out);
    void run_meal(const FarmEditor::Snapshot& s, const MealDecision& d, TimeMs now_ms, Outbox& out);
    void finish_locked(std::int64_t meal_run, TimeMs now_ms, Outbox& out);  // run_mu_ held
    double make_up_asked(const farm::Farm& farm, const farm::Pond& pond, const MealSlot& slot) const;
    void refill_check(const FarmEditor::Snapshot& s, TimeMs now_ms, Outbox& out);
    void persist_runtime_locked();

    store::Store& store_;
    const FarmClock& clock_;
    FarmEditor& editor_;
    LiveUnits& units_;
    DoseDispatcher& dispatcher_;
    const Options opt_;

    std::mutex run_mu_;  // a tick, the start-up, a meal's completion
    TimeMs last_tick_ms_ = 0;
    TimeMs last_mark_saved_ms_ = 0;
    std::int64_t last_refill_check_steady_ms_ = -1'000'000;
    std::set<std::string> refills_raised_;  // "date/dispenser/meal" already announced
    std::atomic<bool> started_{false};

    mutable std::mutex mu_;  // leaf
    std::map<std::string, PondRuntime> ponds_rt_;

    std::atomic<std::uint64_t> fired_{0}, held_{0}, missed_{0};
};

}  // namespace feeder::service
