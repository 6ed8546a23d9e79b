// Doses: written pending before the command goes out, then sent/running/final; ids never reused.
#include <sqlite3.h>

#include <cmath>
#include <cstdint>
#include <memory>

#include "internal.hpp"

namespace feeder::store {

using namespace detail;

namespace detail {

const char* const kDoseColumns =
    "id, pond, zone, dispenser, bus, unit_id, meal_run, target_g, delivered_g, error_g, controller, status, "
    "fault, requested_by, request_id, created_at, sent_at, started_at, finished_at, local_day, reason, started_by";

DoseRecord read_dose(const sql::Stmt& st) {
    DoseRecord d;
    d.id = static_cast<std::uint32_t>(st.col_int(0));
    d.pond = st.col_text(1);
    d.zone = st.col_text(2);
    d.dispenser = st.col_text(3);
    d.bus = st.col_text(4);
    d.unit_id = static_cast<int>(st.col_int(5));
    d.meal_run = st.col_opt_int(6);
    d.target_g = st.col_double(7);
    d.delivered_g = st.col_opt_double(8);
    d.error_g = st.col_opt_double(9);
    d.controller = st.col_text(10);
    const std::string status = st.col_text(11);
    auto s = dose_status_from_string(status);
    // the CHECK constraint admits only known names; anything else is a damaged file
    if (!s)
        throw StoreError(ErrorCode::kCorrupt, "doses: dose " + std::to_string(d.id) + " has status '" + status + "'");
    d.status = *s;
    d.fault = st.col_text(12);
    d.requested_by = st.col_text(13);
    d.request_id = st.col_opt_text(14);
    d.created_at_ms = st.col_int(15);
    d.sent_at_ms = st.col_opt_int(16);
    d.started_at_ms = st.col_opt_int(17);
    d.finished_at_ms = st.col_opt_int(18);
    d.local_day = st.col_text(19);
    d.reason = st.col_text(20);
    d.started_by = st.col_text(21);
    return d;
}

void add_dose_filter(Where& w, const DoseFilter& f) {
    if (f.from_day) check_day(*f.from_day, "doses", "from_day");
    if (f.to_day) check_day(*f.to_day, "doses", "to_day");
    w.add("pond = ?", f.pond);
    w.add("zone = ?", f.zone);
    // One dispenser's one day: the day index (a farm's day, a few thousand rows at most) leads, not the
    // dispenser's (its whole history); "+" keeps SQLite's planner off doses_dispenser for this filter.
    const bool one_day = f.dispenser && f.from_day && f.to_day && *f.from_day == *f.to_day;
    w.add(one_day ? "+dispenser = ?" : "dispenser = ?", f.dispenser);
    if (f.status) w.add("status = ?", std::string(to_string(*f.status)));
    w.add("created_at >= ?", f.from_ms);
    w.add("created_at < ?", f.to_ms);
    w.add("local_day >= ?", f.from_day);
    w.add("local_day <= ?", f.to_day);
    w.add("meal_run = ?", f.meal_run);
    w.add(
        "(meal_run IS NULL OR meal_run NOT IN (SELECT id FROM meal_runs WHERE status = 'pending' AND "
        "scheduled_at > ?))",
        f.meal_due_by_ms);
}

}  // namespace detail

namespace {

constexpr double kSameMassTolerance_g = 1e-3;  // a repeated report of a result is "the same" within 1 mg

void validate(const NewDose& d) {
    const char* w = "doses";
    check_nonempty(d.pond, w, "pond");
    check_nonempty(d.dispenser, w, "dispenser");
    check_nonempty(d.controller, w, "controller");
    check_nonempty(d.requested_by, w, "requested_by");
    if (d.unit_id < 1 || d.unit_id > 247) invalid("doses: unit_id " + std::to_string(d.unit_id) + " is outside 1..247");
    check_finite(d.target_g, w, "target_g");
    if (d.target_g <= 0) invalid("doses: target_g " + std::to_string(d.target_g) + " is not positive");
    check_day(d.local_day, w, "local_day");
    if (d.request_id && d.request_id->empty()) invalid("doses: request_id is empty (omit it instead)");
}

std::string describe(const DoseRecord& d) {
    std::string s = to_string(d.status);
    if (d.delivered_g) s += " " + std::to_string(*d.delivered_g) + " g";
    if (!d.fault.empty()) s += " (fault '" + d.fault + "')";
    return s;
}

std::string describe(const DoseResult& r) {
    std::string s = to_string(r.status);
    if (r.delivered_g) s += " " + std::to_string(*r.delivered_g) + " g";
    if (!r.fault.empty()) s += " (fault '" + r.fault + "')";
    return s;
}

bool same_result(const DoseRecord& d, const DoseResult& r) {
    if (d.status != r.status || d.fault != r.fault) return false;
    if (d.delivered_g.has_value() != r.delivered_g.has_value()) return false;
    return !d.delivered_g || std::fabs(*d.delivered_g - *r.delivered_g) <= kSameMassTolerance_g;
}

}  // namespace

DoseRecord Store::load_dose(sql::Db& db, std::uint32_t id, const char* what) {
    sql::Stmt st(db, std::string("SELECT ") + kDoseColumns + " FROM doses WHERE id = ?");
    st.bind(1, id);
    if (!st.step()) not_found(std::string(what) + ": no dose " + std::to_string(id));
    return read_dose(st);
}

namespace {
const std::string kLoadDoseSql = std::string("SELECT ") + kDoseColumns + " FROM doses WHERE id = ?";
// "=" chains, not IN lists, for the reason of migration 10. No RETURNING here: SQLite keeps a RETURNING statement's rows in an ephemeral table, a temporary B-tree with a
// page cache of its own opened and closed by every execution. Profiled (perf, bench_store's group commit), that
// open/close (BtreeBeginTrans, PagerClose, and glibc giving the freed cache back to the kernel, madvise and TLB
// flushes) was about 40% of the writer's time for a dose record; the UPDATE and a read of the row by id cost little.
const char* const kApplyResultSql =
    "UPDATE doses SET status = ?1, delivered_g = ?2, error_g = ?2 - target_g, fault = ?3, finished_at = ?4, "
    "started_at = coalesce(started_at, ?5), reason = ?6 WHERE id = ?7 AND (status = 'pending' OR status = 'sent' OR "
    "status = 'running')";
const std::string kFindRequestSql =
    std::string("SELECT ") + kDoseColumns + " FROM doses WHERE requested_by = ? AND request_id = ?";
}  // namespace

// The writer's statements are prepared once (cached): at thousands of writes a second, preparing
// each one again would cost more than running it.
CreatedDose Store::create_locked(sql::Db& db, const NewDose& d, bool idempotent) {
    if (d.request_id) {
        // Per user: another user's dose with the same key is no repeat of this request.
        sql::Stmt& q = cached(db, kFindRequestSql.c_str());
        q.bind_all(d.requested_by, *d.request_id);
        if (q.step()) {
            DoseRecord old = read_dose(q);
            std::string msg =
                "doses: request_id " + quoted(*d.request_id) + " already used by dose " + std::to_string(old.id);
            if (!idempotent) conflict(msg);
            if (old.dispenser != d.dispenser || old.controller != d.controller ||
                std::fabs(old.target_g - d.target_g) > kSameMassTolerance_g) {
                conflict(msg + " with other parameters (dispenser " + quoted(old.dispenser) + ", " +
                         std::to_string(old.target_g) + " g, controller " + quoted(old.controller) + ")");
            }
            return {old, false};  // nothing was written
        }
    }
    if (d.meal_run) {
        sql::Stmt& q = cached(db, "SELECT 1 FROM meal_runs WHERE id = ?");
        q.bind(1, *d.meal_run);
        if (!q.step()) not_found("doses: meal run " + std::to_string(*d.meal_run) + " does not exist");
    }
    // The CHECK on id is the backstop; this gives the reason in words. Asked of sqlite_sequence only until the
    // writer knows the newest id and when that is the last one: not a query more for every dose.
    constexpr std::uint32_t kLastId = 4294967295U;
    if (last_dose_id_ == 0 || last_dose_id_ == kLastId) {
        sql::Stmt& seq = cached(db, "SELECT seq FROM sqlite_sequence WHERE name = 'doses'");
        if (seq.step() && seq.col_int(0) >= static_cast<std::int64_t>(kLastId))
            conflict("doses: the uint32 dose id space is used up");
    }
    cached(db,
           "INSERT INTO doses (pond, zone, dispenser, bus, unit_id, meal_run, target_g, controller, status, "
           "requested_by, request_id, created_at, local_day) VALUES (?,?,?,?,?,?,?,?,'pending',?,?,?,?)")
        .bind_all(d.pond, d.zone, d.dispenser, d.bus, d.unit_id, d.meal_run, d.target_g, d.controller, d.requested_by,
                  d.request_id, d.created_at_ms, d.local_day)
        .run();
    // The row as the INSERT wrote it (its defaults), without reading it back.
    DoseRecord rec;
    rec.id = static_cast<std::uint32_t>(db.last_insert_rowid());
    last_dose_id_ = rec.id;
    rec.pond = d.pond;
    rec.zone = d.zone;
    rec.dispenser = d.dispenser;
    rec.bus = d.bus;
    rec.unit_id = d.unit_id;
    rec.meal_run = d.meal_run;
    rec.target_g = d.target_g;
    rec.controller = d.controller;
    rec.status = DoseStatus::kPending;
    rec.requested_by = d.requested_by;
    rec.request_id = d.request_id;
    rec.created_at_ms = d.created_at_ms;
    rec.local_day = d.local_day;
    // The caller hears of the id only after the batch's commit (synchronous=FULL: the WAL fsync'd),
    // so a power cut cannot make the store forget an id a dispenser was given (and hand it out again).
    return {rec, true};
}

DoseRecord Store::create_dose(const NewDose& d) {
    validate(d);
    return write(
        "doses: create", [&](sql::Db& db) { return create_locked(db, d, false).dose; }, true);
}

CreatedDose Store::create_or_get_dose(const NewDose& d) {
    validate(d);
    return write(
        "doses: create", [&](sql::Db& db) { return create_locked(db, d, true); }, true);
}

bool Store::mark_sent_locked(sql::Db& db, std::uint32_t id, TimeMs at_ms) {
    cached(db, "UPDATE doses SET status = 'sent', sent_at = ? WHERE id = ? AND status = 'pending'")
        .bind_all(at_ms, id)
        .run();
    if (db.changes() == 0) {
        sql::Stmt& q = cached(db, "SELECT 1 FROM doses WHERE id = ?");
        q.bind(1, id);
        if (!q.step()) not_found("doses: mark_sent: no dose " + std::to_string(id));
        return false;
    }
    return true;
}

bool Store::mark_running_locked(sql::Db& db, std::uint32_t id, TimeMs at_ms) {
    // A running dose was sent, even if our own mark_sent has not landed yet.
    cached(db,
           "UPDATE doses SET status = 'running', sent_at = coalesce(sent_at, ?1), "
           "started_at = coalesce(started_at, ?1) WHERE id = ?2 AND status IN ('pending', 'sent')")
        .bind_all(at_ms, id)
        .run();
    if (db.changes() == 0) {
        sql::Stmt& q = cached(db, "SELECT 1 FROM doses WHERE id = ?");
        q.bind(1, id);
        if (!q.step()) not_found("doses: mark_running: no dose " + std::to_string(id));
        return false;
    }
    return true;
}

bool Store::update_progress_locked(sql::Db& db, std::uint32_t id, double delivered_g) {
    cached(db,
           "UPDATE doses SET delivered_g = ?1, error_g = ?1 - target_g "
           "WHERE id = ?2 AND (status = 'pending' OR status = 'sent' OR status = 'running')")
        .bind_all(delivered_g, id)
        .run();
    if (db.changes() == 0) {
        sql::Stmt& q = cached(db, "SELECT 1 FROM doses WHERE id = ?");
        q.bind(1, id);
        if (!q.step()) not_found("doses: update_progress: no dose " + std::to_string(id));
        return false;  // final: a late report never overwrites the result
    }
    return true;
}

bool Store::mark_sent(std::uint32_t id, TimeMs at_ms) {
    return write(
        "doses: mark_sent " + std::to_string(id), [&](sql::Db& db) { return mark_sent_locked(db, id, at_ms); }, true);
}

bool Store::set_started_by_line_locked(sql::Db& db, std::uint32_t id) {
    cached(db, "UPDATE doses SET started_by = 'line' WHERE id = ? AND started_by <> 'line'").bind_all(id).run();
    if (db.changes() == 0) {
        sql::Stmt& q = cached(db, "SELECT 1 FROM doses WHERE id = ?");
        q.bind(1, id);
        if (!q.step()) not_found("doses: set_started_by_line: no dose " + std::to_string(id));
        return false;  // already the line's
    }
    return true;
}

bool Store::set_started_by_line(std::uint32_t id) {
    return write(
        "doses: set_started_by_line " + std::to_string(id),
        [&](sql::Db& db) { return set_started_by_line_locked(db, id); }, true);
}

void Store::set_started_by_line_async(std::uint32_t id, Done done) {
    submit({[this, id](sql::Db& db) {
                named_by([id] { return "doses: set_started_by_line " + std::to_string(id); },
                         [&] { return set_started_by_line_locked(db, id); });
            },
            std::move(done), true});  // one UPDATE
}

bool Store::mark_running(std::uint32_t id, TimeMs at_ms) {
    return write(
        "doses: mark_running " + std::to_string(id), [&](sql::Db& db) { return mark_running_locked(db, id, at_ms); },
        true);
}

bool Store::update_progress(std::uint32_t id, double delivered_g) {
    check_finite(delivered_g, "doses", "delivered_g");
    return write(
        "doses: update_progress " + std::to_string(id),
        [&](sql::Db& db) { return update_progress_locked(db, id, delivered_g); }, true);
}

Completion Store::complete_locked(sql::Db& db, std::uint32_t id, const DoseResult& r) {
    // The usual case first, in one statement: a dose not final yet takes the result.
    sql::Stmt& apply = cached(db, kApplyResultSql);
    apply.bind_all(to_string(r.status), r.delivered_g, r.fault, r.finished_at_ms, r.started_at_ms, r.reason, id);
    apply.run();
    if (db.changes() == 1) {
        sql::Stmt& after = cached(db, kLoadDoseSql.c_str());  // the row as the UPDATE left it
        after.bind(1, id);
        if (!after.step()) not_found("doses: complete: no dose " + std::to_string(id));
        DoseRecord d = read_dose(after);
        after.reset();
        return {CompleteOutcome::kApplied, d};
    }
    sql::Stmt& q = cached(db, kLoadDoseSql.c_str());
    q.bind(1, id);
    if (!q.step()) not_found("doses: complete: no dose " + std::to_string(id));
    DoseRecord d = read_dose(q);
    q.reset();
    const bool found_after_lost = d.status == DoseStatus::kLost && r.status != DoseStatus::kLost;
    if (is_final(d.status) && !found_after_lost) {
        if (same_result(d, r)) return {CompleteOutcome::kSameResult, d};
        // Refused, and kept where an operator will see it: two different outcomes for one dose
        // mean a bug or a unit that reused an id, and feed may be unaccounted for.
        const std::string text =
            "dose " + std::to_string(id) + ": second result " + describe(r) + " refused; kept " + describe(d);
        db.prepare(
              "INSERT INTO events (at, severity, kind, pond, dispenser, dose, text, active) "
              "VALUES (?, 'warning', 'dose_result_conflict', ?, ?, ?, ?, 1)")
            .bind_all(r.finished_at_ms, d.pond, d.dispenser, id, text)
            .run();
        return {CompleteOutcome::kConflict, d};
    }
    // Two statements from here (the event, the UPDATE): their own savepoint, so that one failing undoes both. The
    // job itself runs without one (one_statement), as the usual case above and the refusal are one statement each.
    struct Savepoint {
        sql::Db& db;
        bool open = true;
        explicit Savepoint(sql::Db& d) : db(d) { db.exec("SAVEPOINT complete_dose"); }
        void release() {
            db.exec("RELEASE complete_dose");
            open = false;
        }
        ~Savepoint() {
            if (open)
                sqlite3_exec(db.handle(), "ROLLBACK TO complete_dose; RELEASE complete_dose", nullptr, nullptr,
                             nullptr);
        }
        Savepoint(const Savepoint&) = delete;
        Savepoint& operator=(const Savepoint&) = delete;
    } savepoint(db);
    if (found_after_lost) {
        // "lost" said the outcome could not be known; now it is: the record takes it, and the
        // journal of events keeps that it was first recorded lost (the feed report changes).
        const std::string text = "dose " + std::to_string(id) + ": recorded lost (" + d.reason + "), then reported " +
                                 describe(r) + ": the report is kept";
        db.prepare(
              "INSERT INTO events (at, severity, kind, pond, dispenser, dose, text, active) "
              "VALUES (?, 'warning', 'dose_found_after_lost', ?, ?, ?, ?, 0)")
            .bind_all(r.finished_at_ms, d.pond, d.dispenser, id, text)
            .run();
    }
    cached(db,
           "UPDATE doses SET status = ?1, delivered_g = ?2, error_g = ?2 - target_g, fault = ?3, "
           "finished_at = ?4, started_at = coalesce(started_at, ?5), reason = ?6 WHERE id = ?7")
        .bind_all(std::string(to_string(r.status)), r.delivered_g, r.fault, r.finished_at_ms, r.started_at_ms, r.reason,
                  id)
        .run();
    savepoint.release();
    // The row as the UPDATE left it, without reading it back.
    DoseRecord after = d;
    after.status = r.status;
    after.delivered_g = r.delivered_g;
    after.error_g = r.delivered_g ? std::optional<double>(*r.delivered_g - d.target_g) : std::nullopt;
    after.fault = r.fault;
    after.finished_at_ms = r.finished_at_ms;
    if (!after.started_at_ms) after.started_at_ms = r.started_at_ms;
    after.reason = r.reason;
    return {CompleteOutcome::kApplied, after};
}

namespace {
void check_result(std::uint32_t id, const DoseResult& r) {
    const std::string what = "doses: complete " + std::to_string(id);
    if (!is_final(r.status)) invalid(what + ": status '" + to_string(r.status) + "' is not final");
    if (r.delivered_g) check_finite(*r.delivered_g, "doses", "delivered_g");
    if (r.status == DoseStatus::kDelivered && !r.delivered_g) invalid(what + ": delivered without delivered_g");
}
}  // namespace

Completion Store::complete_dose(std::uint32_t id, const DoseResult& r) {
    check_result(id, r);
    return write(
        "doses: complete " + std::to_string(id), [&](sql::Db& db) { return complete_locked(db, id, r); },
        true);  // its own savepoint where it needs one (complete_locked)
}

// ---- the asynchronous forms: the same checks at the call, the same writes in the batch ----------

void Store::create_dose_async(const NewDose& d, DoseDone done) {
    validate(d);
    auto rec = std::make_shared<DoseRecord>();
    submit({[this, d, rec](sql::Db& db) {
                *rec = named_by([] { return std::string("doses: create"); },
                                [&] { return create_locked(db, d, false).dose; });
            },
            [rec, done = std::move(done)](const std::exception_ptr& e) {
                if (done) done(e ? nullptr : rec.get(), e);
            },
            true});  // one INSERT
}

void Store::complete_dose_async(std::uint32_t id, const DoseResult& r, CompletionDone done) {
    check_result(id, r);
    auto out = std::make_shared<Completion>();
    submit({[this, id, r, out](sql::Db& db) {
                *out = named_by([id] { return "doses: complete " + std::to_string(id); },
                                [&] { return complete_locked(db, id, r); });
            },
            [out, done = std::move(done)](const std::exception_ptr& e) {
                if (done) done(e ? nullptr : out.get(), e);
            },
            true});  // its own savepoint where it needs one (complete_locked)
}

void Store::mark_sent_async(std::uint32_t id, TimeMs at_ms, Done done) {
    submit({[this, id, at_ms](sql::Db& db) {
                named_by([id] { return "doses: mark_sent " + std::to_string(id); },
                         [&] { return mark_sent_locked(db, id, at_ms); });
            },
            std::move(done), true});  // one UPDATE
}

void Store::mark_running_async(std::uint32_t id, TimeMs at_ms, Done done) {
    submit({[this, id, at_ms](sql::Db& db) {
                named_by([id] { return "doses: mark_running " + std::to_string(id); },
                         [&] { return mark_running_locked(db, id, at_ms); });
            },
            std::move(done), true});  // one UPDATE
}

void Store::update_progress_async(std::uint32_t id, double delivered_g, Done done) {
    check_finite(delivered_g, "doses", "delivered_g");
    submit({[this, id, delivered_g](sql::Db& db) {
                named_by([id] { return "doses: update_progress " + std::to_string(id); },
                         [&] { return update_progress_locked(db, id, delivered_g); });
            },
            std::move(done), true});  // one UPDATE
}

std::optional<DoseRecord> Store::get_dose(std::uint32_t id) const {
    return read("doses: get " + std::to_string(id), [&](sql::Db& db) -> std::optional<DoseRecord> {
        sql::Stmt st(db, std::string("SELECT ") + kDoseColumns + " FROM doses WHERE id = ?");
        st.bind(1, id);
        if (!st.step()) return std::nullopt;
        return read_dose(st);
    });
}

std::optional<DoseRecord> Store::find_request(const std::string& requested_by, const std::string& request_id) const {
    return read("doses: find request_id " + quoted(request_id) + " of " + quoted(requested_by),
                [&](sql::Db& db) -> std::optional<DoseRecord> {
                    sql::Stmt st(db, std::string("SELECT ") + kDoseColumns +
                                         " FROM doses WHERE requested_by = ? AND request_id = ?");
                    st.bind_all(requested_by, request_id);
                    if (!st.step()) return std::nullopt;
                    return read_dose(st);
                });
}

std::optional<DoseRecord> Store::find_by_request_id(const std::string& request_id) const {
    return read("doses: find request_id " + quoted(request_id), [&](sql::Db& db) -> std::optional<DoseRecord> {
        sql::Stmt st(db, std::string("SELECT ") + kDoseColumns + " FROM doses WHERE request_id = ? ORDER BY id");
        st.bind(1, request_id);
        if (!st.step()) return std::nullopt;
        return read_dose(st);
    });
}

// The WHERE is doses_unfinished's, word for word (migration 10), so the planner reads that index, not the table.
std::vector<DoseRecord> Store::unfinished_doses() const {
    return read("doses: unfinished", [&](sql::Db& db) {
        sql::Stmt st(db,
                     std::string("SELECT ") + kDoseColumns +
                         " FROM doses WHERE status = 'pending' OR status = 'sent' OR status = 'running' ORDER BY id");
        std::vector<DoseRecord> out;
        while (st.step()) out.push_back(read_dose(st));
        return out;
    });
}

Page<DoseRecord> Store::list_doses(const DoseFilter& f, std::size_t limit, const std::string& cursor) const {
    check_limit(limit, "doses");
    auto before = parse_cursor(cursor, "d", "doses");
    Where w;
    add_dose_filter(w, f);
    w.add("id < ?", before);
    return read("doses: list", [&](sql::Db& db) {
        sql::Stmt st(db, std::string("SELECT ") + kDoseColumns + " FROM doses" + w.sql() + " ORDER BY id DESC LIMIT ?");
        st.bind(w.bind(st), static_cast<std::int64_t>(limit + 1));
        Page<DoseRecord> page;
        while (st.step()) {
            if (page.items.size() == limit) {  // one more row exists: there is a next page
                page.next_cursor = make_cursor("d", page.items.back().id);
                break;
            }
            page.items.push_back(read_dose(st));
        }
        return page;
    });
}

}  // namespace feeder::store
