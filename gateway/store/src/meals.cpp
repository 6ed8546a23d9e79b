// Meal runs: the scheduler's exactly-once claim on (pond, meal, local_date), status, linked doses.
#include <algorithm>

#include "internal.hpp"

namespace feeder::store {

using namespace detail;

namespace {

const char* const kMealColumns =
    "m.id, m.pond, m.meal, m.local_date, m.local_time, m.scheduled_at, m.planned_g, m.plan_json, m.status, "
    "m.reason, m.created_at, m.updated_at, m.started_at, m.finished_at, "
    "(SELECT total(delivered_g) FROM doses WHERE meal_run = m.id), "
    "(SELECT group_concat(id) FROM doses WHERE meal_run = m.id)";

MealRunRecord read_meal(const sql::Stmt& st) {
    MealRunRecord m;
    m.id = st.col_int(0);
    m.pond = st.col_text(1);
    m.meal = st.col_text(2);
    m.local_date = st.col_text(3);
    m.local_time = st.col_text(4);
    m.scheduled_at_ms = st.col_int(5);
    m.planned_g = st.col_double(6);
    m.plan_json = st.col_text(7);
    const std::string status = st.col_text(8);
    auto s = meal_status_from_string(status);
    if (!s)
        throw StoreError(ErrorCode::kCorrupt,
                         "meals: meal run " + std::to_string(m.id) + " has status '" + status + "'");
    m.status = *s;
    m.reason = st.col_text(9);
    m.created_at_ms = st.col_int(10);
    m.updated_at_ms = st.col_int(11);
    m.started_at_ms = st.col_opt_int(12);
    m.finished_at_ms = st.col_opt_int(13);
    m.delivered_g = st.col_double(14);
    const std::string ids = st.col_text(15);  // "3,4,7" (group_concat does not promise an order)
    std::size_t pos = 0;
    while (pos < ids.size()) {
        std::size_t comma = ids.find(',', pos);
        if (comma == std::string::npos) comma = ids.size();
        m.dose_ids.push_back(static_cast<std::uint32_t>(std::stoull(ids.substr(pos, comma - pos))));
        pos = comma + 1;
    }
    std::sort(m.dose_ids.begin(), m.dose_ids.end());
    if (is_final(m.status) || m.status == MealStatus::kHeld) m.short_g = std::max(0.0, m.planned_g - m.delivered_g);
    return m;
}

}  // namespace

MealClaim Store::claim_meal_run(const NewMealRun& m) {
    const char* w = "meals";
    check_nonempty(m.pond, w, "pond");
    check_nonempty(m.meal, w, "meal");
    check_day(m.local_date, w, "local_date");
    check_finite(m.planned_g, w, "planned_g");
    if (m.planned_g < 0) invalid("meals: planned_g is negative");
    const std::string what = "meals: claim " + m.pond + "/" + m.meal + "/" + m.local_date;
    return write(what, [&](sql::Db& db) {
        sql::Stmt v(db, "SELECT json_valid(?)");
        v.bind(1, m.plan_json);
        if (!v.step() || v.col_int(0) != 1) invalid(what + ": plan_json is not valid JSON");
        // The UNIQUE constraint decides, not a read-then-write: a second claim (another thread,
        // or the scheduler again after a restart) finds the row and does not insert.
        db.prepare(
              "INSERT INTO meal_runs (pond, meal, local_date, local_time, scheduled_at, planned_g, plan_json, "
              "status, created_at, updated_at) VALUES (?,?,?,?,?,?,?,'pending',?8,?8) "
              "ON CONFLICT (pond, meal, local_date) DO NOTHING")
            .bind_all(m.pond, m.meal, m.local_date, m.local_time, m.scheduled_at_ms, m.planned_g, m.plan_json, m.now_ms)
            .run();
        MealClaim claim;
        if (db.changes() == 1) {
            claim = {db.last_insert_rowid(), true, MealStatus::kPending};
        } else {
            sql::Stmt q(db, "SELECT id, status FROM meal_runs WHERE pond = ? AND meal = ? AND local_date = ?");
            q.bind_all(m.pond, m.meal, m.local_date);
            if (!q.step()) throw StoreError(ErrorCode::kSql, what + ": conflict without a row");
            claim = {q.col_int(0), false, meal_status_from_string(q.col_text(1)).value_or(MealStatus::kPending)};
        }
        return claim;
    });
}

bool Store::set_meal_status_locked(sql::Db& db, std::int64_t id, MealStatus status, const std::string& reason,
                                   TimeMs now_ms) {
    const std::string what = "meals: set status of meal run " + std::to_string(id);
    sql::Stmt q(db, "SELECT status, reason FROM meal_runs WHERE id = ?");
    q.bind(1, id);
    if (!q.step()) not_found("meals: no meal run " + std::to_string(id));
    const auto current = meal_status_from_string(q.col_text(0)).value_or(MealStatus::kPending);
    if (current == status) {
        if (q.col_text(1) != reason) {
            db.prepare("UPDATE meal_runs SET reason = ?, updated_at = ? WHERE id = ?")
                .bind_all(reason, now_ms, id)
                .run();
        }
        return false;
    }
    if (is_final(current)) {
        conflict(what + ": it is " + to_string(current) + " and cannot become " + to_string(status));
    }
    const bool final = is_final(status);
    db.prepare(
          "UPDATE meal_runs SET status = ?1, reason = ?2, updated_at = ?3, "
          "started_at = CASE WHEN ?1 = 'running' THEN coalesce(started_at, ?3) ELSE started_at END, "
          "finished_at = CASE WHEN ?4 THEN ?3 ELSE finished_at END WHERE id = ?5")
        .bind_all(std::string(to_string(status)), reason, now_ms, final, id)
        .run();
    return true;
}

bool Store::set_meal_status(std::int64_t id, MealStatus status, const std::string& reason, TimeMs now_ms) {
    const std::string what = "meals: set status of meal run " + std::to_string(id);
    return write(what, [&](sql::Db& db) { return set_meal_status_locked(db, id, status, reason, now_ms); });
}

// A meal's outcome (issue 16): queued on the writer with the doses' results, reported after its batch commits.
void Store::set_meal_status_async(std::int64_t id, MealStatus status, const std::string& reason, TimeMs now_ms,
                                  MealDone done) {
    struct Out {
        bool changed = false;
        MealRunRecord run;
    };
    auto out = std::make_shared<Out>();
    submit({[this, id, status, reason, now_ms, out](sql::Db& db) {
                named_by([id] { return "meals: set status of meal run " + std::to_string(id); },
                         [&] {
                             out->changed = set_meal_status_locked(db, id, status, reason, now_ms);
                             sql::Stmt st(db,
                                          std::string("SELECT ") + kMealColumns + " FROM meal_runs m WHERE m.id = ?");
                             st.bind(1, id);
                             if (st.step()) out->run = read_meal(st);
                             return 0;
                         });
            },
            [out, done = std::move(done)](const std::exception_ptr& e) {
                if (done) done(e ? nullptr : &out->run, out->changed, e);
            },
            false});  // a read, then one UPDATE or none: a failure changes nothing, but keep it in its savepoint
}

std::optional<MealRunRecord> Store::get_meal_run(std::int64_t id) const {
    return read("meals: get " + std::to_string(id), [&](sql::Db& db) -> std::optional<MealRunRecord> {
        sql::Stmt st(db, std::string("SELECT ") + kMealColumns + " FROM meal_runs m WHERE m.id = ?");
        st.bind(1, id);
        if (!st.step()) return std::nullopt;
        return read_meal(st);
    });
}

std::optional<MealRunRecord> Store::find_meal_run(const std::string& pond, const std::string& meal,
                                                  const std::string& local_date) const {
    return read("meals: find", [&](sql::Db& db) -> std::optional<MealRunRecord> {
        sql::Stmt st(db, std::string("SELECT ") + kMealColumns +
                             " FROM meal_runs m WHERE m.pond = ? AND m.meal = ? AND m.local_date = ?");
        st.bind_all(pond, meal, local_date);
        if (!st.step()) return std::nullopt;
        return read_meal(st);
    });
}

Page<MealRunRecord> Store::list_meal_runs(const MealFilter& f, std::size_t limit, const std::string& cursor) const {
    check_limit(limit, "meals");
    if (f.local_date) check_day(*f.local_date, "meals", "local_date");
    auto before = parse_cursor(cursor, "m", "meals");
    Where w;
    w.add("m.pond = ?", f.pond);
    w.add("m.local_date = ?", f.local_date);
    if (f.status) w.add("m.status = ?", std::string(to_string(*f.status)));
    w.add("NOT (m.status = 'pending' AND m.scheduled_at > ?)", f.due_by_ms);
    w.add("m.id < ?", before);
    return read("meals: list", [&](sql::Db& db) {
        sql::Stmt st(
            db, std::string("SELECT ") + kMealColumns + " FROM meal_runs m" + w.sql() + " ORDER BY m.id DESC LIMIT ?");
        st.bind(w.bind(st), static_cast<std::int64_t>(limit + 1));
        Page<MealRunRecord> page;
        while (st.step()) {
            if (page.items.size() == limit) {
                page.next_cursor = make_cursor("m", page.items.back().id);
                break;
            }
            page.items.push_back(read_meal(st));
        }
        return page;
    });
}

}  // namespace feeder::store
