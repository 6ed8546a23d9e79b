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
// core.hpp). mu_ guards the line holds and orders the writers of the ponds' switches, a leaf; the switches
// themselves are read without a lock (an immutable copy swapped whole), so a pause never waits for a tick.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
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

// The default hand-over horizon (issue 20), in farm minutes: every pond's next meal is at the lines
// from two hours before its time, so a gateway that dies in those two hours (its most likely
// failure to matter: the meal it was about to feed) still has the meal fed. Not longer, because a
// handed-over plan is fixed: tray checks, done 1.5-2.5 h after a meal, must still shape the next
// one (the example farm's meals are 4.5-8 h apart), and a dispenser refilled or repaired after the
// hand-over is not in the plan. A farm that wants a whole day fed without its gateway sets
// --handover-ahead-min 720 and gives that up (docs/when-something-is-gone.md).
inline constexpr int kDefaultHandoverAheadMin = 120;

class MealScheduler {
public:
    struct Options {
        std::int64_t resend_max_age_ms = 10 * 60'000;  // an older unfinished meal is not resumed
        std::int64_t first_start_lookback_ms = 0;      // farm time looked back on a first start
        // Issue 20: meals due within this much farm time are planned now and handed to the lines
        // (0: none). Such a meal's plan is fixed when it is handed over; holds are still checked
        // at its time, and travel to the lines as FeedingHold.
        std::int64_t handover_ahead_ms = kDefaultHandoverAheadMin * 60'000;
        std::int64_t line_grace_ms = 15 * 60'000;   // the gateway claims a handed-over meal by its time + this
        std::int64_t line_window_ms = 60 * 60'000;  // after its time + this, the line starts none of its doses
        double meal_cap = 1.10;                     // most a unit feeds on its own in a meal, x its plan
        double day_cap = 1.10;                      // the same for the day
        // A meal left to the line that no bridge reports on is ended no sooner than this after the
        // start (real time): the bridges' kept results reach a (re)started gateway within seconds.
        std::int64_t line_report_wait_real_ms = 60'000;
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
    // The planned doses of a meal handed over ahead, for the line of their bus.
    void set_plan_sink(std::function<void(const std::string& bus, const bus::PlannedDoseIn&)> f) {
        plan_sink_ = std::move(f);
    }
    // A planned dose published by this run whose meal is over (ended, held, skipped): unregistered.
    void set_plan_over_sink(std::function<void(const std::string& bus, int unit, std::uint32_t dose_id)> f) {
        plan_over_sink_ = std::move(f);
    }
    // Before the dispatcher's reconcile at start-up: the doses of handed-over meals the gateway
    // has not released (not yet due, or left to the line) are held back, never re-sent.
    void hold_handed_over();
    // Each pond's hold for the lines other than a pause (the DO gate, a tray rule), "" none.
    std::map<std::string, std::string> line_holds() const;
    // Due meals since the last tick, the refill check (every 30 s real), the mark kept.
    void tick(Outbox& out);
    bool started() const { return started_.load(); }
    // Done once every dose of the meal is final (called after each dose result).
    void finish_meal_if_done(std::int64_t meal_run, Outbox& out);
    // Issue 16: with a deliverer (the core's thread: it runs a function with an outbox, then emits it), a meal's
    // outcome is queued on the store's group commit with the doses' results, and its meal message (and its
    // meal_short / meal_stopped event) reported through the deliverer after its batch committed: the core's
    // thread never waits for that fsync. Without one (tests, tools) it is written and waited for at once.
    using Deliver = std::function<void(std::function<void(Outbox&)>)>;
    void set_deliver(Deliver deliver);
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
    // false when it was so already (a pause with a new until_ms moves the end of a pause). until_ms: farm
    // time the pause ends by itself (resume_due); none: until an operator resumes it.
    bool set_paused(const std::string& pond, bool paused, const std::string& reason,
                    std::optional<TimeMs> until_ms = std::nullopt);
    // The ponds whose timed pause has ended at now_ms, resumed now; each with the pause it had.
    std::vector<std::pair<std::string, PondRuntime>> resume_due(TimeMs now_ms);
    // Pauses every pond not paused yet (and ends any timed pause: nothing resumes by itself); returns those.
    std::vector<std::string> pause_all(const farm::Farm& farm, const std::string& reason);

    Counters counters() const { return {fired_.load(), held_.load(), missed_.load()}; }

private:
    std::function<bool(const std::string&)> out_of_service_;
    std::function<void(const std::string&, const std::string&)> claim_sink_;
    std::function<void(const std::string&, const bus::PlannedDoseIn&)> plan_sink_;
    std::function<void(const std::string&, int, std::uint32_t)> plan_over_sink_;
    void unpublish_over();
    void end_unreported_line_meals(TimeMs now_ms, Outbox& out);
    void hand_over(const FarmEditor::Snapshot& s, TimeMs now_ms, Outbox& out);
    void publish_handed_over(TimeMs now_ms);
    void run_handed_meal(const FarmEditor::Snapshot& s, const MealDecision& d, const store::MealRunRecord& run,
                         const std::string& hold_reason, TimeMs now_ms, Outbox& out);
    void tell_lines(const std::string& meal_key, const char* decision) const;
    std::int64_t last_handover_steady_ms_ = -1'000'000;
    std::int64_t started_steady_ms_ = -1;
    std::set<std::int64_t> published_;                // handed-over meal runs published by this run
    std::int64_t line_watch_steady_ms_ = -1'000'000;  // last look for meals the line never reported on
    std::map<std::string, std::string> line_holds_;   // under mu_
    using Lock = std::unique_lock<std::mutex>;
    planner::PlanInputs plan_inputs(const farm::Farm& farm, const MealCalendar& cal, const std::string& pond,
                                    TimeMs now_ms) const;
    void run_due_meals(const FarmEditor::Snapshot& s, TimeMs now_ms, Outbox& out);
    void run_meal(const FarmEditor::Snapshot& s, const MealDecision& d, TimeMs now_ms, Outbox& out);
    // run_mu_ held; queued: the outcome through the store's queue when a deliverer is set (the results' path)
    void finish_locked(std::int64_t meal_run, TimeMs now_ms, Outbox& out, bool queued = false);
    void queue_outcome(const store::MealRunRecord& m, store::MealStatus status, const std::string& why,
                       TimeMs now_ms);  // run_mu_ held, deliver_ set
    double make_up_asked(const farm::Farm& farm, const farm::Pond& pond, const MealSlot& slot) const;
    // The meal of the pond that comes before slot's on the same day (nullptr for the day's first).
    static const farm::Meal* previous_meal(const farm::Pond& pond, const std::string& meal_id);
    // Whether that earlier meal has no outcome yet (not run, pending or running): its shortfall, which
    // the make-up rule may add to this meal, is not known.
    bool previous_meal_open(const farm::Farm& farm, const MealSlot& slot) const;
    void refill_check(const FarmEditor::Snapshot& s, TimeMs now_ms, Outbox& out);
    using PondRuntimes = std::map<std::string, PondRuntime>;
    // Copies the switches, applies `change` (returns whether it changed them), publishes and stores the copy.
    template <class F>
    bool change_runtimes(F&& change);
    void persist_runtime();

    store::Store& store_;
    const FarmClock& clock_;
    FarmEditor& editor_;
    LiveUnits& units_;
    DoseDispatcher& dispatcher_;
    const Options opt_;

    std::mutex run_mu_;  // a tick, the start-up, a meal's completion
    Deliver deliver_;    // set before the core runs (set_executor), read under run_mu_
    // Meal runs whose outcome is queued and not yet committed: not judged again meanwhile (a leaf lock).
    std::mutex finishing_mu_;
    std::set<std::int64_t> finishing_;
    TimeMs last_tick_ms_ = 0;
    TimeMs running_since_ms_ =
        std::numeric_limits<TimeMs>::max();  // farm time of start(): meals after it fell while up
    TimeMs last_mark_saved_ms_ = 0;
    std::int64_t last_refill_check_steady_ms_ = -1'000'000;
    std::set<std::string> refills_raised_;  // "date/dispenser/meal" already announced
    std::atomic<bool> started_{false};

    mutable std::mutex mu_;  // leaf: line_holds_, and the writers of the switches (never held for I/O)
    // The ponds' switches (pause, its reason and end): an immutable copy swapped whole (std::atomic_load and
    // atomic_store), so the tick reads them without a lock and a pause or resume never waits behind the
    // scheduler; persist_mu_ orders their writes to the store.
    std::shared_ptr<const PondRuntimes> ponds_rt_;
    std::mutex persist_mu_;

    std::atomic<std::uint64_t> fired_{0}, held_{0}, missed_{0};
};

}  // namespace feeder::service
