// Observations, samplings, events (with idempotent ack) and the downsampled dispenser state history.
#include <cstdlib>
#include <memory>

#include "internal.hpp"

namespace feeder::store {

using namespace detail;

// ---- observations --------------------------------------------------------------------------------

namespace {
const char* const kObservationColumns = "id, pond, zone, kind, value, at, source, by_user";
ObservationRecord read_observation(const sql::Stmt& st) {
    return {st.col_int(0),    st.col_text(1), st.col_opt_text(2), st.col_text(3),
            st.col_double(4), st.col_int(5),  st.col_text(6),     st.col_text(7)};
}
}  // namespace

ObservationRecord Store::add_observation(const NewObservation& o) {
    check_nonempty(o.pond, "observations", "pond");
    check_nonempty(o.kind, "observations", "kind");
    check_finite(o.value, "observations", "value");
    return write("observations: add", [&](sql::Db& db) {
        db.prepare("INSERT INTO observations (pond, zone, kind, value, at, source, by_user) VALUES (?,?,?,?,?,?,?)")
            .bind_all(o.pond, o.zone, o.kind, o.value, o.at_ms, o.source, o.by)
            .run();
        ObservationRecord r{db.last_insert_rowid(), o.pond, o.zone, o.kind, o.value, o.at_ms, o.source, o.by};
        return r;
    });
}

Page<ObservationRecord> Store::list_observations(const ObservationFilter& f, std::size_t limit,
                                                 const std::string& cursor) const {
    check_limit(limit, "observations");
    auto before = parse_cursor(cursor, "o", "observations");
    Where w;
    w.add("pond = ?", f.pond);
    w.add("zone = ?", f.zone);
    w.add("kind = ?", f.kind);
    w.add("at >= ?", f.from_ms);
    w.add("at < ?", f.to_ms);
    w.add("id < ?", before);
    return read("observations: list", [&](sql::Db& db) {
        sql::Stmt st(db, std::string("SELECT ") + kObservationColumns + " FROM observations" + w.sql() +
                             " ORDER BY id DESC LIMIT ?");
        st.bind(w.bind(st), static_cast<std::int64_t>(limit + 1));
        Page<ObservationRecord> page;
        while (st.step()) {
            if (page.items.size() == limit) {
                page.next_cursor = make_cursor("o", page.items.back().id);
                break;
            }
            page.items.push_back(read_observation(st));
        }
        return page;
    });
}

// ---- samplings -----------------------------------------------------------------------------------

SamplingRecord Store::add_sampling(const NewSampling& s) {
    check_nonempty(s.pond, "samplings", "pond");
    check_finite(s.abw_g, "samplings", "abw_g");
    if (s.count <= 0) invalid("samplings: count " + std::to_string(s.count) + " is not positive");
    if (s.abw_g <= 0) invalid("samplings: abw_g is not positive");
    check_day(s.local_day, "samplings", "local_day");
    return write("samplings: add", [&](sql::Db& db) {
        db.prepare("INSERT INTO samplings (pond, at, count, abw_g, by_user, local_day) VALUES (?,?,?,?,?,?)")
            .bind_all(s.pond, s.at_ms, s.count, s.abw_g, s.by, s.local_day)
            .run();
        SamplingRecord r{db.last_insert_rowid(), s.pond, s.at_ms, s.count, s.abw_g, s.by, s.local_day};
        return r;
    });
}

Page<SamplingRecord> Store::list_samplings(const std::optional<std::string>& pond, std::size_t limit,
                                           const std::string& cursor) const {
    check_limit(limit, "samplings");
    auto before = parse_cursor(cursor, "p", "samplings");
    Where w;
    w.add("pond = ?", pond);
    w.add("id < ?", before);
    return read("samplings: list", [&](sql::Db& db) {
        sql::Stmt st(db, "SELECT id, pond, at, count, abw_g, by_user, local_day FROM samplings" + w.sql() +
                             " ORDER BY id DESC LIMIT ?");
        st.bind(w.bind(st), static_cast<std::int64_t>(limit + 1));
        Page<SamplingRecord> page;
        while (st.step()) {
            if (page.items.size() == limit) {
                page.next_cursor = make_cursor("p", page.items.back().id);
                break;
            }
            page.items.push_back({st.col_int(0), st.col_text(1), st.col_int(2), st.col_int(3), st.col_double(4),
                                  st.col_text(5), st.col_text(6)});
        }
        return page;
    });
}

// ---- events --------------------------------------------------------------------------------------

namespace {
const char* const kEventColumns =
    "id, at, severity, kind, text, pond, dispenser, dose, active, acked_by, acked_at, cleared_at";
EventRecord read_event(const sql::Stmt& st) {
    EventRecord e;
    e.id = st.col_int(0);
    e.at_ms = st.col_int(1);
    e.severity = severity_from_string(st.col_text(2)).value_or(Severity::kInfo);
    e.kind = st.col_text(3);
    e.text = st.col_text(4);
    e.pond = st.col_opt_text(5);
    e.dispenser = st.col_opt_text(6);
    if (auto d = st.col_opt_int(7)) e.dose = static_cast<std::uint32_t>(*d);
    e.active = st.col_int(8) != 0;
    e.acked_by = st.col_opt_text(9);
    e.acked_at_ms = st.col_opt_int(10);
    e.cleared_at_ms = st.col_opt_int(11);
    return e;
}

EventRecord load_event(sql::Db& db, std::int64_t id) {
    sql::Stmt st(db, std::string("SELECT ") + kEventColumns + " FROM events WHERE id = ?");
    st.bind(1, id);
    if (!st.step()) not_found("events: no event " + std::to_string(id));
    return read_event(st);
}
}  // namespace

EventRecord Store::add_event_locked(sql::Db& db, const NewEvent& e) {
    const bool active = e.active.value_or(e.severity != Severity::kInfo);
    db.prepare(
          "INSERT INTO events (at, severity, kind, text, pond, dispenser, dose, active) "
          "VALUES (?,?,?,?,?,?,?,?)")
        .bind_all(e.at_ms, std::string(to_string(e.severity)), e.kind, e.text, e.pond, e.dispenser, e.dose, active)
        .run();
    return load_event(db, db.last_insert_rowid());
}

EventRecord Store::add_event(const NewEvent& e) {
    check_nonempty(e.kind, "events", "kind");
    return write("events: add", [&](sql::Db& db) { return add_event_locked(db, e); });
}

// The dispatcher's alarms of a batch of results (issue 16): queued with them, not waited for.
void Store::add_event_async(const NewEvent& e, EventDone done) {
    check_nonempty(e.kind, "events", "kind");
    auto rec = std::make_shared<EventRecord>();
    submit({[this, e, rec](sql::Db& db) {
                *rec = named_by([] { return std::string("events: add"); }, [&] { return add_event_locked(db, e); });
            },
            [rec, done = std::move(done)](const std::exception_ptr& error) {
                if (done) done(error ? nullptr : rec.get(), error);
            },
            true});  // one INSERT (the read of the row back changes nothing)
}

std::optional<EventRecord> Store::get_event(std::int64_t id) const {
    return read("events: get " + std::to_string(id), [&](sql::Db& db) -> std::optional<EventRecord> {
        sql::Stmt st(db, std::string("SELECT ") + kEventColumns + " FROM events WHERE id = ?");
        st.bind(1, id);
        if (!st.step()) return std::nullopt;
        return read_event(st);
    });
}

AckResult Store::ack_event(std::int64_t id, const std::string& user, TimeMs now_ms) {
    check_nonempty(user, "events", "user");
    return write("events: ack " + std::to_string(id), [&](sql::Db& db) {
        db.prepare("UPDATE events SET acked_by = ?, acked_at = ?, active = 0 WHERE id = ? AND acked_at IS NULL")
            .bind_all(user, now_ms, id)
            .run();
        const bool changed = db.changes() > 0;
        EventRecord e = load_event(db, id);  // throws for an unknown id (and rolls back)
        return AckResult{e, changed};
    });
}

bool Store::clear_event(std::int64_t id, TimeMs now_ms) {
    return write("events: clear " + std::to_string(id), [&](sql::Db& db) {
        db.prepare("UPDATE events SET cleared_at = ?, active = 0 WHERE id = ? AND cleared_at IS NULL")
            .bind_all(now_ms, id)
            .run();
        const bool changed = db.changes() > 0;
        load_event(db, id);
        return changed;
    });
}

Page<EventRecord> Store::list_events(const EventFilter& f, std::size_t limit, const std::string& cursor) const {
    check_limit(limit, "events");
    auto before = parse_cursor(cursor, "e", "events");
    Where w;
    w.add("pond = ?", f.pond);
    w.add("dispenser = ?", f.dispenser);
    w.add("kind = ?", f.kind);
    if (f.severity) w.add("severity = ?", std::string(to_string(*f.severity)));
    if (f.active) w.add("active = ?", std::int64_t{*f.active ? 1 : 0});
    w.add("at >= ?", f.from_ms);
    w.add("at < ?", f.to_ms);
    w.add("id < ?", before);
    return read("events: list", [&](sql::Db& db) {
        sql::Stmt st(db,
                     std::string("SELECT ") + kEventColumns + " FROM events" + w.sql() + " ORDER BY id DESC LIMIT ?");
        st.bind(w.bind(st), static_cast<std::int64_t>(limit + 1));
        Page<EventRecord> page;
        while (st.step()) {
            if (page.items.size() == limit) {
                page.next_cursor = make_cursor("e", page.items.back().id);
                break;
            }
            page.items.push_back(read_event(st));
        }
        return page;
    });
}

// ---- dispenser state history ---------------------------------------------------------------------

bool Store::maybe_record_state(const std::string& dispenser, TimeMs at_ms, std::optional<double> hopper_g,
                               std::optional<double> mass_g, bool online) {
    check_nonempty(dispenser, "state", "dispenser");
    const TimeMs period = options_.state_sample_period_ms;
    {
        // Called at poll rate for every dispenser: the usual "too soon" answer comes from memory,
        // without a trip through the writer.
        std::lock_guard<std::mutex> lock(state_mu_);
        auto it = last_state_ms_.find(dispenser);
        if (it != last_state_ms_.end() && std::llabs(at_ms - it->second) < period) return false;
    }
    return write("state: record " + quoted(dispenser), [&](sql::Db& db) {
        // The window check against the table covers what memory does not (a restart, a clock
        // that stepped back past older rows).
        sql::Stmt q(db, "SELECT max(at) FROM state_samples WHERE dispenser = ? AND at > ? AND at < ?");
        q.bind_all(dispenser, at_ms - period, at_ms + period);
        if (q.step() && !q.is_null(0)) {
            std::lock_guard<std::mutex> lock(state_mu_);
            last_state_ms_[dispenser] = q.col_int(0);  // remember the kept row, not this sample
            return false;
        }
        db.prepare("INSERT OR IGNORE INTO state_samples (dispenser, at, hopper_g, mass_g, online) VALUES (?,?,?,?,?)")
            .bind_all(dispenser, at_ms, hopper_g, mass_g, online)
            .run();
        const bool written = db.changes() > 0;
        std::lock_guard<std::mutex> lock(state_mu_);
        last_state_ms_[dispenser] = at_ms;
        return written;
    });
}

std::size_t Store::prune_state_samples(TimeMs older_than_ms) {
    return write("state: prune", [&](sql::Db& db) {
        db.prepare("DELETE FROM state_samples WHERE at < ?").bind(1, older_than_ms).run();
        const auto n = static_cast<std::size_t>(db.changes());
        std::lock_guard<std::mutex> lock(state_mu_);
        last_state_ms_.clear();  // the table is the truth again
        return n;
    });
}

Page<StateSample> Store::list_state_samples(const std::string& dispenser, std::size_t limit,
                                            const std::string& cursor) const {
    check_limit(limit, "state");
    auto before = parse_cursor(cursor, "s", "state");
    Where w;
    w.add("dispenser = ?", Where::Value(dispenser));
    w.add("at < ?", before);
    return read("state: list", [&](sql::Db& db) {
        sql::Stmt st(db, "SELECT dispenser, at, hopper_g, mass_g, online FROM state_samples" + w.sql() +
                             " ORDER BY at DESC LIMIT ?");
        st.bind(w.bind(st), static_cast<std::int64_t>(limit + 1));
        Page<StateSample> page;
        while (st.step()) {
            if (page.items.size() == limit) {
                page.next_cursor = make_cursor("s", page.items.back().at_ms);
                break;
            }
            page.items.push_back(
                {st.col_text(0), st.col_int(1), st.col_opt_double(2), st.col_opt_double(3), st.col_int(4) != 0});
        }
        return page;
    });
}

}  // namespace feeder::store
