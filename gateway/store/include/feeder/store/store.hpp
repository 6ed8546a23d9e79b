// The gateway's history store: one SQLite file (WAL, synchronous=FULL), written by group commit.
//
// Writes go to a queue that one writer thread drains in batches: one transaction and one WAL fsync
// per batch (synchronous=FULL), each write in its own savepoint, so a write that fails rolls back
// alone and its error goes to its own caller, never to the others of its batch. A synchronous write
// (create_dose, complete_dose, claim_meal_run, append_audit, ...) returns only after its batch
// committed: callers that arrive together share one fsync (classic group commit). The *_async
// forms and record_state return at once; their callback runs after the commit, on the writer thread.
// Reads use a second connection (WAL: readers never wait for the writer, and see only committed
// batches), behind their own mutex. Every failure throws StoreError saying what failed. Calls that
// depend on the time take it as a parameter: the store has no clock of its own.
//
// Trends (issue 16): every state sample of every unit, in three tiers, so 1,000 units at 5 Hz fit:
//  - trend_raw: every sample, kept trend_raw_keep_ms (1 h): a meal's doses seen sample by sample
//    while an operator still asks about them (18 M rows at 1,000 units x 5 Hz, about 0.7 GB);
//  - trend_minute: per-minute aggregates (samples, mass mean/min/max, hopper last/min/max, online
//    share), kept trend_minute_keep_days (7): a week of meals compared minute by minute, about 10 M
//    rows at 1,000 units;
//  - trend_hour: per-hour aggregates, kept trend_hour_keep_days (400, as the audit: a year and its
//    season's turn), about 9 M rows at 1,000 units; older hours are dropped.
// The writer rolls raw rows into minutes, minutes into hours and drops old hours as the samples'
// own clock (the newest `at` seen) passes the limits, a bounded slice per batch so a roll-up never
// holds a durable write back for long. Aggregates merge (sums, counts, min, max, the latest value):
// a late sample is added to its bucket, and every sample is counted in exactly one tier.
#pragma once

#include <condition_variable>
#include <exception>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <unordered_map>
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
    // Trend tiers (see the top of this file for the reasons of each figure).
    TimeMs trend_raw_keep_ms = 3'600'000;
    int trend_minute_keep_days = 7;
    int trend_hour_keep_days = 400;
    // record_state's queue: beyond this many rows waiting for the writer a sample is dropped and
    // counted (WriterStats::trend_dropped) rather than letting a stalled disk grow the gateway's memory.
    std::size_t trend_queue_max = 500'000;
    // At most this many trend rows and jobs per batch, so one batch's fsync never waits behind
    // seconds of work (the rest goes into the next batch).
    std::size_t batch_max_trend_rows = 50'000;
    std::size_t batch_max_jobs = 20'000;
};

// The writer's counters, for the benchmark and /metrics. One batch = one transaction = one commit.
struct WriterStats {
    std::int64_t batches = 0;         // committed batches (each one WAL fsync with synchronous=FULL)
    std::int64_t jobs = 0;            // writes committed (each in its own savepoint)
    std::int64_t failed_jobs = 0;     // writes that failed alone (their caller got the error)
    std::int64_t trend_rows = 0;      // trend samples committed
    std::int64_t trend_dropped = 0;   // samples refused because the queue was full
    std::int64_t max_batch_jobs = 0;  // the largest batch seen (jobs + trend rows)
    std::int64_t max_batch_trend_rows = 0;
};

// One point of a trend series: a raw sample (span_ms 0) or an aggregate of the bucket
// [at_ms, at_ms + span_ms). Means and shares are over the samples that had the value.
struct TrendPoint {
    TimeMs at_ms = 0;
    TimeMs span_ms = 0;
    std::int64_t samples = 0;
    std::optional<double> mass_g, mass_min_g, mass_max_g;        // mean, min, max
    std::optional<double> hopper_g, hopper_min_g, hopper_max_g;  // last, min, max
    double online_share = 0;                                     // 0..1
};

enum class TrendResolution { kRaw, kMinute, kHour };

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
    // The same, queued (issue 16): `done` gets the run as committed and whether its status changed, after its batch
    // committed (or the write's own StoreError: kConflict from a final status, kNotFound).
    using MealDone = std::function<void(const MealRunRecord* run, bool changed, std::exception_ptr error)>;
    void set_meal_status_async(std::int64_t id, MealStatus status, const std::string& reason, TimeMs now_ms,
                               MealDone done);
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

    // ---- webhooks (issue 14) -----------------------------------------------------------------
    // kConflict when the id exists.
    void add_webhook(const WebhookEndpoint& e);
    // Replaces every field but id, source and created_at; kNotFound when there is none.
    void update_webhook(const WebhookEndpoint& e);
    // The endpoint and its queued deliveries (its attempts stay in the history); false when there was none.
    bool remove_webhook(const std::string& id);
    std::optional<WebhookEndpoint> get_webhook(const std::string& id) const;
    std::vector<WebhookEndpoint> list_webhooks() const;  // by id
    // Queues a delivery (attempts 0, due at next_at_ms). A repeat of (endpoint, delivery_id) is
    // ignored (false). When the endpoint then has more than `cap` queued, its oldest are dropped,
    // each recorded as a delivery with outcome "dropped", so nothing leaves without a trace.
    bool enqueue_webhook(const WebhookJob& j, std::size_t cap, TimeMs now_ms);
    // Queued deliveries due at or before now_ms, soonest first, at most `limit`.
    std::vector<WebhookJob> due_webhooks(TimeMs now_ms, std::size_t limit) const;
    std::optional<TimeMs> next_webhook_due() const;  // the soonest next_at queued
    std::size_t queued_webhooks() const;
    std::size_t queued_webhooks_of(const std::string& endpoint) const;
    // Records one attempt of job `job_id` and, in the same transaction, either reschedules the job
    // (retry_at_ms: attempts + 1) or removes it (delivered, gave up).
    void record_webhook_attempt(std::int64_t job_id, const WebhookDelivery& d, std::optional<TimeMs> retry_at_ms);
    // Newest first.
    Page<WebhookDelivery> list_webhook_deliveries(const std::string& endpoint, std::size_t limit,
                                                  const std::string& cursor = {}) const;

    // ---- firmware images and roll-outs (issue 18) --------------------------------------------
    // An image is kept once under its id: a second put of the same id changes nothing (false).
    bool put_firmware_image(const FirmwareImageRow& row);
    std::optional<FirmwareImageRow> get_firmware_image(const std::string& id) const;
    std::vector<FirmwareImageRow> list_firmware_images() const;  // newest first, without the bytes
    // A roll-out's whole state as JSON; create returns its id (the document's "id" is the caller's).
    std::int64_t create_rollout(const std::string& state_json, TimeMs now_ms);
    void put_rollout(std::int64_t id, const std::string& state_json, bool active, TimeMs now_ms);
    std::optional<std::string> get_rollout(std::int64_t id) const;
    std::vector<std::string> list_rollouts(bool active_only) const;  // newest first

    // ---- kv (farm model, planner state) ------------------------------------------------------
    void put_kv(const std::string& key, const std::string& value_json, TimeMs now_ms);  // kInvalid if not JSON
    std::optional<KvEntry> get_kv(const std::string& key) const;
    bool erase_kv(const std::string& key);

    // ---- dispenser state history -------------------------------------------------------------
    // Records the sample unless this dispenser has one less than state_sample_period_ms away
    // (either side: a clock stepped back does not stop the history). true when written.
    // The older, thinned history (state_samples), kept for the files and tools that read it; the gateway
    // records every sample with record_state now.
    bool maybe_record_state(const std::string& dispenser, TimeMs at_ms, std::optional<double> hopper_g,
                            std::optional<double> mass_g, bool online);
    std::size_t prune_state_samples(TimeMs older_than_ms);  // deletes at < older_than_ms; returns rows
    Page<StateSample> list_state_samples(const std::string& dispenser, std::size_t limit,
                                         const std::string& cursor = {}) const;  // newest first

    // ---- trends (every sample; tiers and retention at the top of this file) --------------------
    // Queues the sample for the next batch and returns at once (durable when that batch commits; flush()
    // waits for it). kInvalid for an empty dispenser or a non-finite mass; false when the queue is full
    // and the sample was dropped (counted in WriterStats::trend_dropped). A repeated (dispenser, at_ms)
    // keeps the first sample.
    bool record_state(const StateSample& s);
    // The series of one dispenser over [from_ms, to_ms), ascending: buckets of `resolution` where the
    // store still holds that detail or finer, coarser buckets where only those are left (each sample
    // counted once). kRaw at most 6 h per call, kMinute at most 31 days.
    std::vector<TrendPoint> list_trend(const std::string& dispenser, TimeMs from_ms, TimeMs to_ms,
                                       TrendResolution resolution) const;
    // Rolls up and drops everything the tiers' limits put behind now_ms, in one batch (the writer does
    // the same on its own, a slice at a time, by the samples' clock). Returns the rows it moved or dropped.
    std::size_t compact_trends(TimeMs now_ms);

    // ---- the writer ---------------------------------------------------------------------------
    // Callbacks of the *_async writes: run on the writer thread after the batch committed (error
    // nullptr; the pointer valid during the call) or with the write's own StoreError. Keep them short:
    // they may submit further writes (those go into the next batch), never wait for one.
    using DoseDone = std::function<void(const DoseRecord* dose, std::exception_ptr error)>;
    using CompletionDone = std::function<void(const Completion* completion, std::exception_ptr error)>;
    using Done = std::function<void(std::exception_ptr error)>;
    void create_dose_async(const NewDose& d, DoseDone done);
    void mark_sent_async(std::uint32_t id, TimeMs at_ms, Done done = {});
    void mark_running_async(std::uint32_t id, TimeMs at_ms, Done done = {});
    void update_progress_async(std::uint32_t id, double delivered_g, Done done = {});
    void complete_dose_async(std::uint32_t id, const DoseResult& result, CompletionDone done);
    void set_started_by_line_async(std::uint32_t id, Done done = {});
    using EventDone = std::function<void(const EventRecord* event, std::exception_ptr error)>;
    void add_event_async(const NewEvent& e, EventDone done);
    // Returns when every write and sample submitted before the call has committed.
    void flush();
    WriterStats writer_stats() const;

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
    // The *_local columns are in `zone` (the farm's; UTC when not given), the UTC ones as stored.
    void export_doses_csv(const DoseFilter& f, const std::function<void(std::string_view)>& sink,
                          const time::Zone& zone = time::Zone()) const;
    std::string export_doses_csv(const DoseFilter& f, const time::Zone& zone = time::Zone()) const;

private:
    // A write waiting for the writer: run() in the batch's transaction (its own savepoint), done()
    // after the commit with nullptr, or with run()'s error, or the batch's when the commit failed.
    struct Job {
        std::function<void(sql::Db&)> run;
        std::function<void(std::exception_ptr)> done;
        // run() changes the database in at most one statement: SQLite undoes a failed statement by itself,
        // so the job needs no savepoint of its own (two statements fewer per write on the hot path).
        bool one_statement = false;
    };
    struct TrendRow {
        std::string dispenser;
        TimeMs at_ms;
        std::optional<double> hopper_g, mass_g;
        bool online;
    };

    Store(std::string path, sql::Db db, sql::Db read_db, const StoreOptions& options);
    // Runs fn(db) on the read connection under its mutex; an SqlError becomes a StoreError named by `what`.
    template <class F>
    auto read(const std::string& what, F&& fn) const -> decltype(fn(std::declval<sql::Db&>()));
    // Runs fn(db) as one write of the next batch and returns its result once the batch committed.
    // one_statement: see Job.
    template <class F>
    auto write(const std::string& what, F&& fn, bool one_statement = false) -> decltype(fn(std::declval<sql::Db&>()));
    void submit(Job job);
    void writer_loop();
    void run_batch(std::vector<Job>& jobs, std::vector<TrendRow>& trends);
    void insert_trends(sql::Db& db, const std::vector<TrendRow>& rows);
    std::size_t compact_slice(sql::Db& db, TimeMs now_ms, bool all);    // writer thread
    std::int64_t series_id(sql::Db& db, const std::string& dispenser);  // writer thread; creates
    sql::Stmt& cached(sql::Db& db, const char* sql);                    // writer thread; reset on return

    static DoseRecord load_dose(sql::Db& db, std::uint32_t id, const char* what);  // kNotFound
    Completion complete_locked(sql::Db& db, std::uint32_t id, const DoseResult& r);
    CreatedDose create_locked(sql::Db& db, const NewDose& d, bool idempotent);
    bool mark_sent_locked(sql::Db& db, std::uint32_t id, TimeMs at_ms);
    bool set_meal_status_locked(sql::Db& db, std::int64_t id, MealStatus status, const std::string& reason,
                                TimeMs now_ms);
    bool mark_running_locked(sql::Db& db, std::uint32_t id, TimeMs at_ms);
    bool update_progress_locked(sql::Db& db, std::uint32_t id, double delivered_g);
    bool set_started_by_line_locked(sql::Db& db, std::uint32_t id);
    EventRecord add_event_locked(sql::Db& db, const NewEvent& e);

    std::string path_;
    StoreOptions options_;
    sql::Db db_;               // the writer's connection: only the writer thread uses it once open() returned
    mutable sql::Db read_db_;  // reads; empty for an in-memory database (reads then share db_, under db_mu_)
    mutable std::mutex read_mu_;
    mutable std::mutex db_mu_;  // held by the writer over a batch; by reads when there is no read_db_

    std::mutex q_mu_;  // the queue, its counters and stop_
    std::condition_variable q_cv_;
    std::condition_variable idle_cv_;  // flush() waits on it
    std::vector<Job> jobs_;
    std::vector<TrendRow> trend_q_;
    // flush()'s watermarks: each queue is drained in order, so "finished >= what was submitted then" means done.
    std::int64_t jobs_in_ = 0, jobs_out_ = 0, trends_in_ = 0, trends_out_ = 0;
    bool stop_ = false;
    WriterStats stats_;
    std::thread writer_;

    // Writer thread only.
    // Prepared statements by the address of their text: every caller passes a literal or a static string, so the
    // lookup hashes a pointer instead of making a std::string of up to 300 characters and hashing it (several a
    // write, at tens of thousands of writes a second).
    std::unordered_map<const char*, std::unique_ptr<sql::Stmt>> stmts_;
    std::uint32_t last_dose_id_ = 0;  // the newest id the writer inserted (0: not known yet): see create_locked
    std::unordered_map<std::string, std::int64_t> series_;
    TimeMs trend_clock_ms_ = 0;  // the newest sample's at: the clock of the automatic roll-up

    std::mutex state_mu_;
    std::map<std::string, TimeMs> last_state_ms_;  // maybe_record_state's memory, loaded lazily
    std::optional<TimeMs> last_audit_prune_ms_;    // append_audit's (writer thread), so it prunes once a period
    std::size_t prune_audit_locked(sql::Db& db, TimeMs now_ms);
};

extern const char* const kDoseCsvColumns[];  // the CSV header, in order (nullptr-terminated)

}  // namespace feeder::store
