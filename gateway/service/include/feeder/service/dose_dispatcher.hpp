// The dose dispatcher: doses kept in the store, then sent over the DoseLink; re-sent with their ids; watchdog; results.
//
// Exactly-once: each dose is written `pending` before its command goes out, and a command is only
// ever re-sent with the same id (the bridge and the unit run an id once). A restart re-sends what
// was not final (reconcile), so nothing is lost and nothing doses twice.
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

#include "feeder/bus/bridge.hpp"
#include "feeder/farm/farm.hpp"
#include "feeder/planner/allocation.hpp"
#include "feeder/service/dose_link.hpp"
#include "feeder/service/farm_clock.hpp"
#include "feeder/service/stream.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

class DoseDispatcher {
public:
    struct Options {
        std::int64_t answer_timeout_ms = 60'000;       // a sent dose with no word this long raises an alarm (real time)
        std::int64_t resend_max_age_ms = 10 * 60'000;  // older unfinished doses are waited for, not re-sent
        // The lost rule: a sent dose that no bridge has acknowledged (a progress, even the
        // "held" one of status none, or a result) this long after its last send ends `lost`. The
        // command lives 60 s on the data space (kDoseCommandLifespan): after that no bridge can
        // take it any more, and every bridge that holds a dose says so each second. 10 s covers a
        // bridge's acknowledgement period and a slow start. Real time, like the command's life.
        std::int64_t lost_after_ms = 70'000;
        std::function<std::int64_t()> steady_clock_ms;  // real time in ms (tests drive it); default steady_ms
    };
    struct Counters {
        std::uint64_t sent = 0, resent = 0, final = 0;
    };
    // A dose that reached its final status just now, for the unit's state and the meal.
    struct Completed {
        store::DoseRecord dose;
        store::DoseStatus status = store::DoseStatus::kDelivered;
        std::optional<double> delivered_g;
    };

    DoseDispatcher(store::Store& store, const FarmClock& clock, Options o);

    void set_link(DoseLink* link);
    bool has_link() const;
    int bridges_matched() const;

    // Start-up: the doses an earlier run left unfinished are asked for again, with their ids.
    void reconcile();
    // Creates (durably) and sends one dose; a failed send leaves it pending for the watchdog.
    store::DoseRecord create_and_send(const store::NewDose& d, Outbox& out);
    // A meal's planned doses that do not exist yet (all the first time; the rest after a crash
    // between two creations), each created and sent.
    void send_meal_doses(std::int64_t meal_run, const std::vector<planner::DispenserShare>& shares,
                         const farm::Farm& farm, const std::string& pond, const std::string& local_day, TimeMs now_ms,
                         Outbox& out);
    // Issue 20, a meal handed over to the lines ahead: its doses created now (pending, with their
    // ids) and held back, neither sent nor re-sent, until release() (the gateway feeds it itself)
    // or their results come from the line. hold_back() marks an existing meal's doses so (start-up).
    std::vector<store::DoseRecord> create_held_doses(std::int64_t meal_run,
                                                     const std::vector<planner::DispenserShare>& shares,
                                                     const farm::Farm& farm, const std::string& pond,
                                                     const std::string& local_day, TimeMs now_ms, Outbox& out);
    void hold_back(std::int64_t meal_run);
    // The command of a dose as it goes to its bridge (auto_release, the controller's code).
    static bus::DoseRequest request_of(const store::DoseRecord& d);
    // Sends the held-back doses of the meal (same ids) and lets the watchdog look after them.
    void release(std::int64_t meal_run);
    // Ends the held-back doses of a meal the gateway decided not to feed: failed, fault not_fed.
    std::vector<Completed> withdraw(std::int64_t meal_run, const std::string& reason, Outbox& out);
    // Ends every dose of a meal left to the line that is not final yet: lost, fault no_line_report
    // (the line may have fed it: nothing tells; a bridge's later result replaces it).
    std::vector<Completed> end_unreported(std::int64_t meal_run, const std::string& reason, Outbox& out);
    // A manual dose: the dose of the same request_id if any (409 when its parameters differ) ...
    std::optional<store::DoseRecord> prior_request(const std::string& request_id, const store::NewDose& d) const;
    // ... else created, unless the dispenser is busy with another dose (409), in one step.
    store::DoseRecord create_manual(const store::NewDose& d, Outbox& out);
    // Emergency stop of every bus; false (and why) when it could not be sent.
    bool stop_all(const std::string& reason, std::string& error);

    // The watchdog (each tick): pending doses sent again, an alarm for a dose no bridge answers,
    // and the doses that end lost by the rule above (returned, for the unit's state and the meal).
    std::vector<Completed> watch(Outbox& out);
    // The bridges' reports of our doses; others' are ignored.
    std::optional<DoseProgressMessage> on_progress(const bus::DoseProgressMsg& m);
    // A bridge's result. With a wake (the gateway), it is queued for the store's next batch and the call returns at
    // once (nullopt): the core's thread never waits for an fsync for a result (issue 16: 500 results at a meal's end
    // were 1,000 fsyncs in a row there, and the next meals went out late). The dose is reported as ended (its
    // Completed, its stream message, its meal) only once its batch committed, by take_results. Without a wake
    // (tests, tools) the call waits for the commit and returns the Completed itself.
    std::optional<Completed> on_result(const bus::DoseResultMsg& m, Outbox& out);
    // wake() is called on the store's writer thread when committed results wait for take_results(); it should
    // post take_results onto the core's thread (and not run it there: the writer must not wait for itself).
    // Empty (the default): on_result waits. Set it before results arrive, clear it before the core's thread ends.
    void set_wake(std::function<void()> wake);
    // The results committed since the last call, in commit order, each once (a repeated result that changed
    // nothing is not one): their alarms raised, their watch ended. The alarms of this call's results are queued
    // as well and come out (EventMessage) with a later call once committed.
    std::vector<Completed> take_results(Outbox& out);

    Counters counters() const { return {sent_.load(), resent_.load(), final_.load()}; }

private:
    struct DoseWatch {
        std::int64_t sent_steady_ms = 0;  // real time of the (last) send
        bool warned = false;
        bool heard = false;  // progress or result seen
        bool running_marked = false;
        std::int64_t progress_saved_steady_ms = -1'000'000;  // progress is written at most every 2 s
    };
    using Lock = std::unique_lock<std::mutex>;
    store::DoseRecord create_and_send_locked(const store::NewDose& d, Outbox& out);
    // Results the gateway decides (lost, withdrawn), a meal's worth at once: all queued, then waited for together
    // (one batch, one fsync), then each reported as committed (ended_locked).
    std::vector<Completed> complete_all_locked(const std::vector<std::pair<store::DoseRecord, store::DoseResult>>& ends,
                                               Outbox& out);
    // A committed completion: the watch over, and when it changed the dose, its alarm and its Completed.
    std::optional<Completed> ended_locked(const store::Completion& c, const store::DoseResult& r, Outbox& out,
                                          bool alarm_async);
    // Ends each dose of a meal run that result_for gives a result for (withdraw, end_unreported).
    std::vector<Completed> end_meal_doses_locked(
        std::int64_t meal_run, Outbox& out,
        const std::function<std::optional<store::DoseResult>(const store::DoseRecord&)>& result_for);
    std::int64_t now_steady() const { return opt_.steady_clock_ms(); }
    void send_locked(const store::DoseRecord& d);

    store::Store& store_;
    const FarmClock& clock_;
    const Options opt_;
    mutable std::mutex mu_;
    DoseLink* link_ = nullptr;
    std::map<std::uint32_t, DoseWatch> watch_;
    std::set<std::int64_t> held_meals_;  // meal runs whose pending doses are not sent

    // Handed over by the store's writer thread (after the commit) to take_results on the core's thread.
    struct Committed {
        store::Completion completion;
        store::DoseResult result;
    };
    std::mutex done_mu_;  // a leaf: guards the four below; never held while calling out
    std::function<void()> wake_;
    std::vector<Committed> committed_;
    std::vector<store::EventRecord> committed_events_;   // alarms of earlier results, committed
    bool wake_pending_ = false;                          // a wake was sent and take_results has not run since
    void committed(Committed c, store::EventRecord* e);  // writer thread: queue one, wake the core once
    std::atomic<std::uint64_t> sent_{0}, resent_{0}, final_{0};
};

}  // namespace feeder::service
