// Store: opening (pragmas, migrations), helpers shared by the tables, users, kv and audit.
#include <fcntl.h>
#include <sqlite3.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <utility>

#include "feeder/store/migrations.hpp"
#include "internal.hpp"

namespace feeder::store {

using namespace detail;

// ---- enum names (the values stored in the TEXT columns) ----------------------------------------

const char* to_string(DoseStatus s) {
    switch (s) {
        case DoseStatus::kPending: return "pending";
        case DoseStatus::kSent: return "sent";
        case DoseStatus::kRunning: return "running";
        case DoseStatus::kDelivered: return "delivered";
        case DoseStatus::kAborted: return "aborted";
        case DoseStatus::kFailed: return "failed";
        case DoseStatus::kLost: return "lost";
    }
    return "?";
}

std::optional<DoseStatus> dose_status_from_string(const std::string& s) {
    for (auto v : {DoseStatus::kPending, DoseStatus::kSent, DoseStatus::kRunning, DoseStatus::kDelivered,
                   DoseStatus::kAborted, DoseStatus::kFailed, DoseStatus::kLost}) {
        if (s == to_string(v)) return v;
    }
    return std::nullopt;
}

const char* to_string(CompleteOutcome o) {
    switch (o) {
        case CompleteOutcome::kApplied: return "applied";
        case CompleteOutcome::kSameResult: return "same_result";
        case CompleteOutcome::kConflict: return "conflict";
    }
    return "?";
}

const char* to_string(MealStatus s) {
    switch (s) {
        case MealStatus::kPending: return "pending";
        case MealStatus::kRunning: return "running";
        case MealStatus::kDone: return "done";
        case MealStatus::kHeld: return "held";
        case MealStatus::kSkipped: return "skipped";
        case MealStatus::kMissed: return "missed";
        case MealStatus::kShort: return "short";
        case MealStatus::kStopped: return "stopped";
    }
    return "?";
}

std::optional<MealStatus> meal_status_from_string(const std::string& s) {
    for (auto v : {MealStatus::kPending, MealStatus::kRunning, MealStatus::kDone, MealStatus::kHeld,
                   MealStatus::kSkipped, MealStatus::kMissed, MealStatus::kShort, MealStatus::kStopped}) {
        if (s == to_string(v)) return v;
    }
    return std::nullopt;
}

const char* to_string(Severity s) {
    switch (s) {
        case Severity::kInfo: return "info";
        case Severity::kWarning: return "warning";
        case Severity::kAlarm: return "alarm";
    }
    return "?";
}

std::optional<Severity> severity_from_string(const std::string& s) {
    for (auto v : {Severity::kInfo, Severity::kWarning, Severity::kAlarm}) {
        if (s == to_string(v)) return v;
    }
    return std::nullopt;
}

// ---- detail ------------------------------------------------------------------------------------

namespace detail {

bool is_day(const std::string& s) {
    if (s.size() != 10 || s[4] != '-' || s[7] != '-') return false;
    for (std::size_t i : {0, 1, 2, 3, 5, 6, 8, 9}) {
        if (s[i] < '0' || s[i] > '9') return false;
    }
    return true;
}

void check_day(const std::string& s, const char* what, const char* field) {
    if (!is_day(s)) invalid(std::string(what) + ": " + field + " '" + s + "' is not YYYY-MM-DD");
}

void check_finite(double v, const char* what, const char* field) {
    if (!std::isfinite(v)) invalid(std::string(what) + ": " + field + " is not a finite number");
}

void check_nonempty(const std::string& s, const char* what, const char* field) {
    if (s.empty()) invalid(std::string(what) + ": " + field + " is empty");
}

void check_limit(std::size_t limit, const char* what) {
    if (limit == 0 || limit > kMaxPageLimit) {
        invalid(std::string(what) + ": limit " + std::to_string(limit) + " is outside 1.." +
                std::to_string(kMaxPageLimit));
    }
}

std::string make_cursor(const char* tag, std::int64_t key) { return std::string(tag) + "." + std::to_string(key); }

std::optional<std::int64_t> parse_cursor(const std::string& cursor, const char* tag, const char* what) {
    if (cursor.empty()) return std::nullopt;
    const std::string prefix = std::string(tag) + ".";
    bool ok = cursor.size() > prefix.size() && cursor.size() <= prefix.size() + 19 &&
              cursor.compare(0, prefix.size(), prefix) == 0;
    std::int64_t v = 0;
    for (std::size_t i = prefix.size(); ok && i < cursor.size(); ++i) {
        if (cursor[i] < '0' || cursor[i] > '9')
            ok = false;
        else
            v = v * 10 + (cursor[i] - '0');
    }
    if (!ok) invalid(std::string(what) + ": cursor '" + cursor + "' is not one of this list");
    return v;
}

std::string make_text_cursor(const char* tag, const std::string& key) {
    static const char* hex = "0123456789abcdef";
    std::string out = std::string(tag) + ".";
    for (unsigned char c : key) {
        out += hex[c >> 4];
        out += hex[c & 15];
    }
    return out;
}

std::optional<std::string> parse_text_cursor(const std::string& cursor, const char* tag, const char* what) {
    if (cursor.empty()) return std::nullopt;
    const std::string prefix = std::string(tag) + ".";
    auto nibble = [](char c) -> int {
        if (c >= '0' && c <= '9') return c - '0';
        if (c >= 'a' && c <= 'f') return c - 'a' + 10;
        return -1;
    };
    bool ok = cursor.size() > prefix.size() && (cursor.size() - prefix.size()) % 2 == 0 &&
              cursor.compare(0, prefix.size(), prefix) == 0;
    std::string key;
    for (std::size_t i = prefix.size(); ok && i + 1 < cursor.size(); i += 2) {
        int hi = nibble(cursor[i]), lo = nibble(cursor[i + 1]);
        if (hi < 0 || lo < 0)
            ok = false;
        else
            key += static_cast<char>(hi * 16 + lo);
    }
    if (!ok) invalid(std::string(what) + ": cursor '" + cursor + "' is not one of this list");
    return key;
}

std::string Where::sql() const {
    std::string s;
    for (std::size_t i = 0; i < clauses_.size(); ++i) s += (i == 0 ? " WHERE " : " AND ") + clauses_[i];
    return s;
}

int Where::bind(sql::Stmt& st, int first) const {
    for (const Value& v : values_) {
        std::visit([&](const auto& x) { st.bind(first, x); }, v);
        ++first;
    }
    return first;
}

}  // namespace detail

// ---- open ----------------------------------------------------------------------------------------

namespace {

// Rule (issue 17): the database holds the users' token hashes and the whole history, so it is the owner's only
// (0600) whoever starts the gateway, with any umask (000 outside systemd included). The file is made here before
// SQLite opens it, because SQLite creates it 0644 and gives -wal and -shm the mode of the database file; one
// that an older build left readable by others is tightened, with its -wal and -shm.
void make_private(const std::string& path) {
    const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOCTTY, 0600);
    if (fd < 0) return;  // SQLite's open reports why, in its words
    struct stat st {};
    if (::fstat(fd, &st) == 0 && S_ISREG(st.st_mode) && (st.st_mode & 077) != 0) {
        (void)::fchmod(fd, st.st_mode & 0700);
        for (const char* suffix : {"-wal", "-shm"}) (void)::chmod((path + suffix).c_str(), st.st_mode & 0700);
    }
    ::close(fd);
}

}  // namespace

Store::Store(std::string path, sql::Db db, sql::Db read_db, const StoreOptions& options)
    : path_(std::move(path)), options_(options), db_(std::move(db)), read_db_(std::move(read_db)) {
    writer_ = std::thread([this] { writer_loop(); });
}

Store::~Store() {
    {
        std::lock_guard<std::mutex> lock(q_mu_);
        stop_ = true;  // the writer commits what is queued, then ends
    }
    q_cv_.notify_all();
    writer_.join();
    stmts_.clear();  // before the connection closes
}

std::unique_ptr<Store> Store::open(const std::string& path, const StoreOptions& options) {
    const std::string what = "store: open '" + path + "'";
    try {
        if (path != ":memory:" && !path.empty() && path.rfind("file:", 0) != 0) make_private(path);
        sql::Db db = sql::Db::open(path);
        sqlite3_busy_timeout(db.handle(), options.busy_timeout_ms);
        // Reading the header first: a file that is not a database fails here, before any write.
        const int version = static_cast<int>(db.query_int("PRAGMA user_version"));
        const int app_id = static_cast<int>(db.query_int("PRAGMA application_id"));
        if (app_id != 0 && app_id != kApplicationId) {
            throw StoreError(ErrorCode::kSchema,
                             what + ": not a feeder store (application_id " + std::to_string(app_id) + ")");
        }
        if (version > latest_schema_version()) {
            throw StoreError(ErrorCode::kSchema, what + ": database schema version " + std::to_string(version) +
                                                     " is newer than this build knows (" +
                                                     std::to_string(latest_schema_version()) +
                                                     "); run a newer gateway or restore a matching backup");
        }
        if (path != ":memory:" && !path.empty()) {
            const std::string mode = db.query_text("PRAGMA journal_mode = WAL");
            if (mode != "wal") {
                throw StoreError(ErrorCode::kIo,
                                 what + ": cannot use WAL journal here (got '" + mode + "'; a network file system?)");
            }
        }
        // FULL in WAL mode fsyncs the log on every commit: a committed dose is on disk.
        db.exec(options.synchronous == StoreOptions::Sync::kFull ? "PRAGMA synchronous = FULL"
                                                                 : "PRAGMA synchronous = NORMAL");
        db.exec("PRAGMA foreign_keys = ON");
        // The writer's batches touch thousands of index pages: a 64 MiB cache keeps them in memory between
        // batches, and checkpoints every 8,192 pages (32 MiB of WAL) instead of 1,000 keep the copy into the
        // database file (and its fsyncs) from running after almost every batch.
        db.exec("PRAGMA cache_size = -65536");
        db.exec("PRAGMA wal_autocheckpoint = 8192");
        migrate(db);
        // A new database starts its dose ids above first_dose_id: the bridges and the units remember
        // the ids they ran, so a gateway reinstalled with an empty database must not issue 1, 2, ...
        // again (they would be refused as conflicts and never dose).
        if (options.first_dose_id > 1 && db.query_int("SELECT count(*) FROM doses") == 0 &&
            db.query_int("SELECT count(*) FROM sqlite_sequence WHERE name = 'doses'") == 0) {
            db.exec("INSERT INTO sqlite_sequence(name, seq) VALUES('doses', " +
                    std::to_string(options.first_dose_id - 1) + ")");
        }
        if (app_id == 0) db.exec("PRAGMA application_id = " + std::to_string(kApplicationId));
        // Reads get their own connection: in WAL mode they read the last committed batch and never
        // wait for the writer's transaction (an in-memory database cannot be shared: reads use db).
        sql::Db read_db;
        if (path != ":memory:" && !path.empty()) {
            read_db = sql::Db::open(path);
            sqlite3_busy_timeout(read_db.handle(), options.busy_timeout_ms);
            read_db.exec("PRAGMA query_only = 1");
            read_db.exec("PRAGMA cache_size = -32768");
        }
        return std::unique_ptr<Store>(new Store(path, std::move(db), std::move(read_db), options));
    } catch (const sql::SqlError& e) {
        throw StoreError(e.code(), what + ": " + e.what());
    } catch (const StoreError& e) {
        if (std::string(e.what()).rfind("store:", 0) == 0) throw;
        throw StoreError(e.code(), what + ": " + e.what());
    }
}

int Store::schema_version() const {
    return read("store: schema_version",
                [&](sql::Db& db) { return static_cast<int>(db.query_int("PRAGMA user_version")); });
}

std::string Store::integrity_check() const {
    return read("store: integrity_check", [&](sql::Db& db) {
        sql::Stmt st(db, "PRAGMA integrity_check");
        std::string out;
        while (st.step()) {
            if (!out.empty()) out += '\n';
            out += st.col_text(0);
        }
        return out;
    });
}

// ---- audit ---------------------------------------------------------------------------------------

std::int64_t Store::append_audit(const NewAudit& a) {
    return write("audit: append", [&](sql::Db& db) {
        std::int64_t id = 0;
        if (a.coalesce_window_ms > 0 && !a.address.empty()) {
            sql::Stmt q(db,
                        "SELECT id FROM audit WHERE address = ? AND user_name = ? AND at > ? AND at <= ? "
                        "ORDER BY id DESC LIMIT 1");
            q.bind_all(a.address, a.user, a.at_ms - a.coalesce_window_ms, a.at_ms);
            if (q.step()) id = q.col_int(0);
        }
        if (id != 0) {
            db.prepare("UPDATE audit SET repeats = repeats + 1, last_at = max(coalesce(last_at, at), ?) WHERE id = ?")
                .bind_all(a.at_ms, id)
                .run();
        } else {
            db.prepare(
                  "INSERT INTO audit (at, user_name, role, method, path, status, summary, address) "
                  "VALUES (?,?,?,?,?,?,?,?)")
                .bind_all(a.at_ms, a.user, a.role, a.method, a.path, a.status, a.summary, a.address)
                .run();
            id = db.last_insert_rowid();
        }
        // Pruned here, by the writes that grow the table, so no timer is needed to keep it bounded.
        if (!last_audit_prune_ms_ || a.at_ms - *last_audit_prune_ms_ >= options_.audit_prune_period_ms ||
            a.at_ms < *last_audit_prune_ms_) {
            prune_audit_locked(db, a.at_ms);
            last_audit_prune_ms_ = a.at_ms;
        }
        return id;
    });
}

std::size_t Store::prune_audit(TimeMs now_ms) {
    return write("audit: prune", [&](sql::Db& db) {
        const std::size_t n = prune_audit_locked(db, now_ms);
        return n;
    });
}

std::size_t Store::prune_audit_locked(sql::Db& db, TimeMs now_ms) {
    const TimeMs cutoff = now_ms - static_cast<TimeMs>(options_.audit_retention_days) * 86'400'000;
    // The watermark only moves forward: a clock stepped back does not reopen rows to deletion it had closed.
    db.prepare(
          "INSERT INTO kv (key, value, updated_at) VALUES ('audit.pruned_before', ?, ?) ON CONFLICT (key) DO UPDATE "
          "SET value = max(CAST(value AS INTEGER), CAST(excluded.value AS INTEGER)), updated_at = excluded.updated_at")
        .bind_all(cutoff, now_ms)
        .run();
    db.prepare("DELETE FROM audit WHERE at < ?").bind(1, cutoff).run();
    return static_cast<std::size_t>(db.changes());
}

Page<AuditRecord> Store::list_audit(const AuditFilter& f, std::size_t limit, const std::string& cursor) const {
    check_limit(limit, "audit");
    auto after = parse_cursor(cursor, "a", "audit");
    Where w;
    w.add("user_name = ?", f.user);
    w.add("at >= ?", f.from_ms);
    w.add("at < ?", f.to_ms);
    w.add("id < ?", after);
    return read("audit: list", [&](sql::Db& db) {
        sql::Stmt st(
            db, "SELECT id, at, user_name, role, method, path, status, summary, address, repeats, last_at FROM audit" +
                    w.sql() + " ORDER BY id DESC LIMIT ?");
        st.bind(w.bind(st), static_cast<std::int64_t>(limit + 1));
        Page<AuditRecord> page;
        while (st.step()) {
            if (page.items.size() == limit) {
                page.next_cursor = make_cursor("a", page.items.back().id);
                break;
            }
            page.items.push_back({st.col_int(0), st.col_int(1), st.col_text(2), st.col_text(3), st.col_text(4),
                                  st.col_text(5), static_cast<int>(st.col_int(6)), st.col_text(7), st.col_text(8),
                                  st.col_int(9), st.col_opt_int(10)});
        }
        return page;
    });
}

// ---- users ---------------------------------------------------------------------------------------

namespace {
const char* const kUserColumns = "name, role, token_hash, created_at, revoked_at";
UserRecord read_user(const sql::Stmt& st) {
    return {st.col_text(0), st.col_text(1), st.col_text(2), st.col_int(3), st.col_opt_int(4)};
}
}  // namespace

UserRecord Store::add_user(const std::string& name, const std::string& role, const std::string& token_hash,
                           TimeMs now_ms) {
    check_nonempty(name, "users", "name");
    check_nonempty(role, "users", "role");
    check_nonempty(token_hash, "users", "token_hash");
    return write("users: add " + quoted(name), [&](sql::Db& db) {
        sql::Stmt q(db, "SELECT revoked_at FROM users WHERE name = ?");
        q.bind(1, name);
        if (q.step() && q.is_null(0)) conflict("users: " + quoted(name) + " already exists");
        sql::Stmt t(db, "SELECT name FROM users WHERE token_hash = ? AND revoked_at IS NULL");
        t.bind(1, token_hash);
        if (t.step()) conflict("users: token hash already in use by " + quoted(t.col_text(0)));
        // A revoked name may come back: its row is replaced, the old token stays dead.
        db.prepare(
              "INSERT INTO users (name, role, token_hash, created_at, revoked_at) VALUES (?,?,?,?,NULL) "
              "ON CONFLICT (name) DO UPDATE SET role = excluded.role, token_hash = excluded.token_hash, "
              "created_at = excluded.created_at, revoked_at = NULL")
            .bind_all(name, role, token_hash, now_ms)
            .run();
        return UserRecord{name, role, token_hash, now_ms, std::nullopt};
    });
}

std::optional<UserRecord> Store::get_user(const std::string& name) const {
    return read("users: get " + quoted(name), [&](sql::Db& db) -> std::optional<UserRecord> {
        sql::Stmt st(db, std::string("SELECT ") + kUserColumns + " FROM users WHERE name = ?");
        st.bind(1, name);
        if (!st.step()) return std::nullopt;
        return read_user(st);
    });
}

std::optional<UserRecord> Store::user_by_token_hash(const std::string& token_hash) const {
    return read("users: by token", [&](sql::Db& db) -> std::optional<UserRecord> {
        sql::Stmt st(db,
                     std::string("SELECT ") + kUserColumns + " FROM users WHERE token_hash = ? AND revoked_at IS NULL");
        st.bind(1, token_hash);
        if (!st.step()) return std::nullopt;
        return read_user(st);
    });
}

bool Store::revoke_user(const std::string& name, TimeMs now_ms) {
    return write("users: revoke " + quoted(name), [&](sql::Db& db) {
        sql::Stmt q(db, "SELECT role, revoked_at FROM users WHERE name = ?");
        q.bind(1, name);
        if (!q.step()) not_found("users: no user " + quoted(name));
        if (!q.is_null(1)) return false;
        // Checked in the same transaction as the revoke, so two admins revoking each other at
        // the same moment cannot leave the farm with none.
        if (q.col_text(0) == "admin" &&
            db.query_int("SELECT count(*) FROM users WHERE role = 'admin' AND revoked_at IS NULL") <= 1) {
            conflict("users: " + quoted(name) + " is the last admin");
        }
        db.prepare("UPDATE users SET revoked_at = ? WHERE name = ?").bind_all(now_ms, name).run();
        return true;
    });
}

Page<UserRecord> Store::list_users(std::size_t limit, const std::string& cursor, bool include_revoked) const {
    check_limit(limit, "users");
    auto after = parse_text_cursor(cursor, "u", "users");
    Where w;
    if (!include_revoked) w.add_raw("revoked_at IS NULL");
    w.add("name > ?", after);
    return read("users: list", [&](sql::Db& db) {
        sql::Stmt st(db, std::string("SELECT ") + kUserColumns + " FROM users" + w.sql() + " ORDER BY name LIMIT ?");
        st.bind(w.bind(st), static_cast<std::int64_t>(limit + 1));
        Page<UserRecord> page;
        while (st.step()) {
            if (page.items.size() == limit) {
                page.next_cursor = make_text_cursor("u", page.items.back().name);
                break;
            }
            page.items.push_back(read_user(st));
        }
        return page;
    });
}

// ---- kv ------------------------------------------------------------------------------------------

void Store::put_kv(const std::string& key, const std::string& value_json, TimeMs now_ms) {
    check_nonempty(key, "kv", "key");
    write("kv: put " + quoted(key), [&](sql::Db& db) {
        sql::Stmt v(db, "SELECT json_valid(?)");
        v.bind(1, value_json);
        if (!v.step() || v.col_int(0) != 1) invalid("kv: value for " + quoted(key) + " is not valid JSON");
        db.prepare(
              "INSERT INTO kv (key, value, updated_at) VALUES (?,?,?) "
              "ON CONFLICT (key) DO UPDATE SET value = excluded.value, updated_at = excluded.updated_at")
            .bind_all(key, value_json, now_ms)
            .run();
    });
}

std::optional<KvEntry> Store::get_kv(const std::string& key) const {
    return read("kv: get " + quoted(key), [&](sql::Db& db) -> std::optional<KvEntry> {
        sql::Stmt st(db, "SELECT key, value, updated_at FROM kv WHERE key = ?");
        st.bind(1, key);
        if (!st.step()) return std::nullopt;
        return KvEntry{st.col_text(0), st.col_text(1), st.col_int(2)};
    });
}

bool Store::erase_kv(const std::string& key) {
    return write("kv: erase " + quoted(key), [&](sql::Db& db) {
        db.prepare("DELETE FROM kv WHERE key = ?").bind(1, key).run();
        bool changed = db.changes() > 0;
        return changed;
    });
}

}  // namespace feeder::store
