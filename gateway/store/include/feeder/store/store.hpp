// The gateway's history store: one SQLite file (WAL, synchronous=FULL) behind a mutex.
//
// Every public call is thread-safe (one connection, one mutex), every write is one transaction,
// and every failure throws StoreError with a message saying what failed. Calls that depend on
// the time take it as a parameter: the store has no clock of its own.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include "feeder/store/error.hpp"
#include "feeder/store/sqlite.hpp"
#include "feeder/store/types.hpp"

namespace feeder::store {

struct StoreOptions {
    // FULL: a commit is on the disk before the call returns (the WAL is fsync'd every commit), so
    // a dose id handed to a dispenser survives a power cut. NORMAL is only for the benchmark.
    enum class Sync { kFull, kNormal };
    Sync synchronous = Sync::kFull;
    int busy_timeout_ms = 5000;              // another process (sqlite3 CLI, backup) holding the lock
    TimeMs state_sample_period_ms = 60'000;  // maybe_record_state: at most one row per dispenser per period
    // The first dose id of a new, empty database (ids only grow from there). The gateway passes the
    // seconds since 2025-01-01 at creation: a reinstalled gateway never reissues an id a unit has run
    // unless the old one averaged more than a dose per second. 1 = start at 1 (tests).
    std::int64_t first_dose_id = 1;
    // Audit rows older than this are deleted (Store::prune_audit, run by append_audit at most once per
    // audit_prune_period_ms of the rows' clock): 400 days keeps a year and its season's turn for a review.
    int audit_retention_days = 400;
    TimeMs audit_prune_period_ms = 3'600'000;
};

class Store {
public:
    // Opens (creating if needed) and migrates the database to the latest schema. Throws
    // StoreError: kSchema for a database from a newer build or a foreign SQLite file.
    static std::unique_ptr<Store> open(const std::string& path, const StoreOptions& options = {});
    ~Store();
    Store(const Store&) = delete;
    Store& operator=(const Store&) = delete;

    const std::string& path() const { return path_; }
    int schema_version() const;
    std::string integrity_check() const;  // "ok", or SQLite's list of problems (one per line)

    // ---- doses -------------------------------------------------------------------------------
    // Writes the dose as pending and returns it with its id; the caller sends the command only
    // after this returned (the row is durable by then). A request_id already used throws
    // kConflict ("doses: request_id 'abc' already used by dose 17").
    DoseRecord create_dose(const NewDose& d);
    // The idempotent form for manual doses: a request_id already used for the same dispenser,
    // target and controller returns that dose with created=false; for other parameters, kConflict.
    CreatedDose create_or_get_dose(const NewDose& d);
    // pending -> sent. false (no change) when it is already sent, running or final: repeated or
    // late reports are normal. kNotFound for an unknown id (as for every per-dose call).
    bool mark_sent(std::uint32_t id, TimeMs at_ms);
    // The bridge started it from its held plan (the gateway was away); false when already so.
    bool set_started_by_line(std::uint32_t id);
    // pending|sent -> running (a progress report may overtake our own mark_sent).
    bool mark_running(std::uint32_t id, TimeMs at_ms);
    // Mass delivered so far; false for a final dose (a late progress report), which keeps its result.
    bool update_progress(std::uint32_t id, double delivered_g);
    // Makes the dose final. Same result again: kSameResult, nothing written. Another result for
    // a final dose: kConflict, the first result stays and a warning event dose_result_conflict is
    // written (at result.finished_at_ms). "Same" = status, delivered_g (within 1 mg) and fault.
    Completion complete_dose(std::uint32_t id, const DoseResult& result);
    std::optional<DoseRecord> get_dose(std::uint32_t id) const;
    // The dose `requested_by` made with this idempotency key. Keys are scoped per user (issue 17): the same
    // request_id from two users is two doses, so one user's key never hands out another's dose.
    std::optional<DoseRecord> find_request(const std::string& requested_by, const std::string& request_id) const;
    // Any user's dose with this key (the oldest). Only DoseDispatcher::prior_request still calls it, which the
    // core no longer uses (it calls find_request): to go when the dispatcher moves to find_request.
    std::optional<DoseRecord> find_by_request_id(const std::string& request_id) const;
    // pending, sent and running doses, oldest first: what a restarted gateway must reconcile.
    std::vector<DoseRecord> unfinished_doses() const;
    // Newest first (id desc), keyset paged: rows inserted while paging never shift a page.
    Page<DoseRecord> list_doses(const DoseFilter& f, std::size_t limit, const std::string& cursor = {}) const;

    // ---- meal runs ---------------------------------------------------------------------------
    // The scheduler's exactly-once guard on (pond, meal, local_date): the first claim inserts a
    // pending run; every later one (after a restart too) returns that row with inserted=false.
    MealClaim claim_meal_run(const NewMealRun& m);
    // Sets status and reason; started_at is set on the first running, finished_at on a final
    // status. false when it already has this status (the reason is updated). From a final
    // status to another: kConflict (an ended meal never runs again).
    bool set_meal_status(std::int64_t id, MealStatus status, const std::string& reason, TimeMs now_ms);
    std::optional<MealRunRecord> get_meal_run(std::int64_t id) const;
    std::optional<MealRunRecord> find_meal_run(const std::string& pond, const std::string& meal,
                                               const std::string& local_date) const;
    Page<MealRunRecord> list_meal_runs(const MealFilter& f, std::size_t limit, const std::string& cursor = {}) const;

    // ---- observations, samplings -------------------------------------------------------------
    ObservationRecord add_observation(const NewObservation& o);
    Page<ObservationRecord> list_observations(const ObservationFilter& f, std::size_t limit,
                                              const std::string& cursor = {}) const;
    SamplingRecord add_sampling(const NewSampling& s);
    Page<SamplingRecord> list_samplings(const std::optional<std::string>& pond, std::size_t limit,
                                        const std::string& cursor = {}) const;

    // ---- events, audit -----------------------------------------------------------------------
    EventRecord add_event(const NewEvent& e);
    std::optional<EventRecord> get_event(std::int64_t id) const;
    // Idempotent: a second ack changes nothing and keeps the first acker. Makes it inactive.
    AckResult ack_event(std::int64_t id, const std::string& user, TimeMs now_ms);
    // The condition went away: inactive, cleared_at set. false when it was already cleared.
    bool clear_event(std::int64_t id, TimeMs now_ms);
    Page<EventRecord> list_events(const EventFilter& f, std::size_t limit, const std::string& cursor = {}) const;
    // Append-only: triggers refuse any UPDATE but a repeat count growing (a.coalesce_window_ms) and any DELETE
    // but prune_audit's. Returns the row's id (the earlier row's when coalesced).
    std::int64_t append_audit(const NewAudit& a);
    // Deletes the audit rows older than now_ms - audit_retention_days (recording that watermark in kv
    // 'audit.pruned_before', which the delete trigger checks); returns how many.
    std::size_t prune_audit(TimeMs now_ms);
    Page<AuditRecord> list_audit(const AuditFilter& f, std::size_t limit, const std::string& cursor = {}) const;

    // ---- users -------------------------------------------------------------------------------
    // A new user, or a revoked one again with a new role and token; an active name: kConflict.
    UserRecord add_user(const std::string& name, const std::string& role, const std::string& token_hash, TimeMs now_ms);
    std::optional<UserRecord> get_user(const std::string& name) const;
    std::optional<UserRecord> user_by_token_hash(const std::string& token_hash) const;  // active only
    // Idempotent (false when already revoked). Revoking the last active "admin": kConflict.
    bool revoke_user(const std::string& name, TimeMs now_ms);
    Page<UserRecord> list_users(std::size_t limit, const std::string& cursor = {}, bool include_revoked = false) const;

    // ---- kv (farm model, planner state) ------------------------------------------------------
    void put_kv(const std::string& key, const std::string& value_json, TimeMs now_ms);  // kInvalid if not JSON
    std::optional<KvEntry> get_kv(const std::string& key) const;
    bool erase_kv(const std::string& key);

    // ---- dispenser state history -------------------------------------------------------------
    // Records the sample unless this dispenser has one less than state_sample_period_ms away
    // (either side: a clock stepped back does not stop the history). true when written.
    bool maybe_record_state(const std::string& dispenser, TimeMs at_ms, std::optional<double> hopper_g,
                            std::optional<double> mass_g, bool online);
    std::size_t prune_state_samples(TimeMs older_than_ms);  // deletes at < older_than_ms; returns rows
    Page<StateSample> list_state_samples(const std::string& dispenser, std::size_t limit,
                                         const std::string& cursor = {}) const;  // newest first

    // ---- reports -----------------------------------------------------------------------------
    // Per day and pond (or zone), ascending; at most 366 days.
    std::vector<FeedRow> feed_report(const FeedQuery& q) const;
    // Everything pond was fed on local_day, meal and manual doses alike (the Today page's total).
    DayDelivered day_delivered(const std::string& pond, const std::string& local_day) const;
    // Per pond and consecutive pair of samplings, ascending by time.
    std::vector<FcrRow> fcr_report(const std::optional<std::string>& pond) const;
    // RFC 4180 CSV of the filtered doses, oldest first: header row, CRLF line ends, the columns of
    // kDoseCsvColumns, times RFC 3339 UTC, null as an empty field. Written to `sink` a page at a
    // time so a long export never holds the connection for long.
    void export_doses_csv(const DoseFilter& f, const std::function<void(std::string_view)>& sink) const;
    std::string export_doses_csv(const DoseFilter& f) const;

private:
    Store(std::string path, sql::Db db, const StoreOptions& options);
    // Runs fn under the mutex; an SqlError becomes a StoreError named by `what`.
    template <class F>
    auto locked(const std::string& what, F&& fn) const -> decltype(fn());
    DoseRecord load_dose(std::uint32_t id, const char* what) const;  // mutex held; kNotFound
    Completion complete_locked(std::uint32_t id, const DoseResult& r);
    CreatedDose create_locked(const NewDose& d, bool idempotent);

    std::string path_;
    StoreOptions options_;
    mutable std::mutex mu_;
    mutable sql::Db db_;
    std::map<std::string, TimeMs> last_state_ms_;  // maybe_record_state's memory, loaded lazily
    std::optional<TimeMs> last_audit_prune_ms_;    // append_audit's, so it prunes once a period
    std::size_t prune_audit_locked(TimeMs now_ms);
};

extern const char* const kDoseCsvColumns[];  // the CSV header, in order (nullptr-terminated)

}  // namespace feeder::store
