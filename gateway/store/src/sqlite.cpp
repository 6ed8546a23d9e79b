// RAII wrapper over the SQLite C API; every non-OK return code becomes an SqlError with SQLite's message.
#include "feeder/store/sqlite.hpp"

#include <sqlite3.h>

namespace feeder::store {

const char* to_string(ErrorCode c) {
    switch (c) {
        case ErrorCode::kInvalid: return "invalid";
        case ErrorCode::kNotFound: return "not_found";
        case ErrorCode::kConflict: return "conflict";
        case ErrorCode::kBusy: return "busy";
        case ErrorCode::kSchema: return "schema";
        case ErrorCode::kCorrupt: return "corrupt";
        case ErrorCode::kIo: return "io";
        case ErrorCode::kSql: return "sql";
    }
    return "?";
}

namespace sql {
namespace {

ErrorCode code_of(int rc) {
    switch (rc & 0xff) {  // primary result code
        case SQLITE_CONSTRAINT: return ErrorCode::kConflict;
        case SQLITE_BUSY:
        case SQLITE_LOCKED: return ErrorCode::kBusy;
        case SQLITE_CORRUPT:
        case SQLITE_NOTADB: return ErrorCode::kCorrupt;
        case SQLITE_IOERR:
        case SQLITE_FULL:
        case SQLITE_CANTOPEN:
        case SQLITE_READONLY:
        case SQLITE_PERM: return ErrorCode::kIo;
        default: return ErrorCode::kSql;
    }
}

std::string message_of(sqlite3* db, int rc) {
    // sqlite3_errmsg can describe a different, later call; only use it when it matches rc.
    if (db && sqlite3_extended_errcode(db) == rc) return sqlite3_errmsg(db);
    return sqlite3_errstr(rc);
}

[[noreturn]] void fail(sqlite3* db, int rc, std::string_view sql = {}) {
    std::string msg = message_of(db, rc);
    if (!sql.empty()) {
        // the statement's opening words are enough to find it in the source
        std::string_view head = sql.substr(0, 60);
        msg += " [in: " + std::string(head) + (sql.size() > 60 ? "...]" : "]");
    }
    throw SqlError(rc, msg);
}

}  // namespace

SqlError::SqlError(int sqlite_code, const std::string& message)
    : StoreError(code_of(sqlite_code), message), sqlite_code_(sqlite_code) {}

Db Db::open(const std::string& path, int flags) {
    if (flags == 0) flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE;
    // The Store's mutex serialises every use of the connection, so SQLite's own is not needed.
    flags |= SQLITE_OPEN_NOMUTEX;
    sqlite3* db = nullptr;
    int rc = sqlite3_open_v2(path.c_str(), &db, flags, nullptr);
    if (rc != SQLITE_OK) {
        std::string msg = db ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
        sqlite3_close_v2(db);
        throw SqlError(rc, "cannot open '" + path + "': " + msg);
    }
    sqlite3_extended_result_codes(db, 1);
    return Db(db);
}

Db& Db::operator=(Db&& o) noexcept {
    if (this != &o) {
        close();
        db_ = o.db_;
        o.db_ = nullptr;
    }
    return *this;
}

Db::~Db() { close(); }

void Db::close() {
    if (db_) {
        // close_v2: statements still alive (there should be none) do not keep the file open forever
        sqlite3_close_v2(db_);
        db_ = nullptr;
    }
}

void Db::exec(std::string_view sql) {
    std::string s(sql);
    char* err = nullptr;
    int rc = sqlite3_exec(db_, s.c_str(), nullptr, nullptr, &err);
    if (rc != SQLITE_OK) {
        std::string msg = err ? err : sqlite3_errstr(rc);
        sqlite3_free(err);
        std::string_view head = sql.substr(0, 60);
        throw SqlError(rc, msg + " [in: " + std::string(head) + (sql.size() > 60 ? "...]" : "]"));
    }
}

Stmt Db::prepare(std::string_view sql) { return Stmt(*this, sql); }

std::string Db::query_text(std::string_view sql) {
    Stmt st(*this, sql);
    return st.step() ? st.col_text(0) : std::string();
}

std::int64_t Db::query_int(std::string_view sql) {
    Stmt st(*this, sql);
    return st.step() ? st.col_int(0) : 0;
}

std::int64_t Db::last_insert_rowid() const { return sqlite3_last_insert_rowid(db_); }
int Db::changes() const { return sqlite3_changes(db_); }

Stmt::Stmt(Db& db, std::string_view sql) : db_(&db) {
    int rc = sqlite3_prepare_v2(db.handle(), sql.data(), static_cast<int>(sql.size()), &st_, nullptr);
    if (rc != SQLITE_OK) fail(db.handle(), rc, sql);
}

Stmt::~Stmt() {
    if (st_) sqlite3_finalize(st_);
}

void Stmt::check_bind(int rc, int i) {
    if (rc != SQLITE_OK) {
        throw SqlError(rc, "bind of parameter " + std::to_string(i) + ": " + message_of(db_->handle(), rc) +
                               " [in: " + std::string(sqlite3_sql(st_)).substr(0, 60) + "]");
    }
}

Stmt& Stmt::bind(int i, std::int64_t v) {
    check_bind(sqlite3_bind_int64(st_, i, v), i);
    return *this;
}
Stmt& Stmt::bind(int i, double v) {
    check_bind(sqlite3_bind_double(st_, i, v), i);
    return *this;
}
Stmt& Stmt::bind(int i, std::string_view v) {
    check_bind(sqlite3_bind_text64(st_, i, v.data(), v.size(), SQLITE_TRANSIENT, SQLITE_UTF8), i);
    return *this;
}
Stmt& Stmt::bind(int i, std::nullopt_t) {
    check_bind(sqlite3_bind_null(st_, i), i);
    return *this;
}

bool Stmt::step() {
    int rc = sqlite3_step(st_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    fail(db_->handle(), rc, sqlite3_sql(st_));
}

void Stmt::run() {
    while (step()) {}
}

void Stmt::reset() {
    sqlite3_reset(st_);
    sqlite3_clear_bindings(st_);
}

bool Stmt::is_null(int col) const { return sqlite3_column_type(st_, col) == SQLITE_NULL; }
std::int64_t Stmt::col_int(int col) const { return sqlite3_column_int64(st_, col); }
double Stmt::col_double(int col) const { return sqlite3_column_double(st_, col); }
std::string Stmt::col_text(int col) const {
    const unsigned char* p = sqlite3_column_text(st_, col);
    if (!p) return {};
    return std::string(reinterpret_cast<const char*>(p), static_cast<std::size_t>(sqlite3_column_bytes(st_, col)));
}
std::optional<std::int64_t> Stmt::col_opt_int(int col) const {
    if (is_null(col)) return std::nullopt;
    return col_int(col);
}
std::optional<double> Stmt::col_opt_double(int col) const {
    if (is_null(col)) return std::nullopt;
    return col_double(col);
}
std::optional<std::string> Stmt::col_opt_text(int col) const {
    if (is_null(col)) return std::nullopt;
    return col_text(col);
}

Txn::Txn(Db& db, Kind kind) : db_(db) {
    db_.exec(kind == Kind::kImmediate ? "BEGIN IMMEDIATE" : "BEGIN DEFERRED");
    open_ = true;
}

Txn::~Txn() {
    if (open_) {
        // Best effort: if ROLLBACK itself fails SQLite has already rolled back (or the
        // connection is gone); a destructor must not throw.
        sqlite3_exec(db_.handle(), "ROLLBACK", nullptr, nullptr, nullptr);
    }
}

void Txn::commit() {
    db_.exec("COMMIT");
    open_ = false;
}

}  // namespace sql
}  // namespace feeder::store
