// Thin RAII layer over the SQLite C API: connection, prepared statement, transaction. No ORM.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "feeder/store/error.hpp"

struct sqlite3;
struct sqlite3_stmt;

namespace feeder::store::sql {

// A raw SQLite failure. The Store catches it at its public boundary and rethrows a StoreError
// whose message names the operation ("doses: mark_sent 5: disk I/O error"), so callers only
// ever see StoreError; it derives from StoreError so nothing is lost if one escapes.
class SqlError : public StoreError {
public:
    SqlError(int sqlite_code, const std::string& message);
    int sqlite_code() const { return sqlite_code_; }

private:
    int sqlite_code_;
};

class Stmt;

// One connection. Not thread-safe by itself: the Store serialises access with its mutex.
class Db {
public:
    Db() = default;
    // flags: SQLITE_OPEN_* (default read-write, create). Throws SqlError.
    static Db open(const std::string& path, int flags = 0);
    Db(Db&& o) noexcept : db_(o.db_) { o.db_ = nullptr; }
    Db& operator=(Db&& o) noexcept;
    Db(const Db&) = delete;
    Db& operator=(const Db&) = delete;
    ~Db();

    sqlite3* handle() const { return db_; }
    explicit operator bool() const { return db_ != nullptr; }
    void close();

    // Runs one or more statements with no parameters and no result (DDL, PRAGMA writes).
    void exec(std::string_view sql);
    Stmt prepare(std::string_view sql);
    // First column of the first row of a parameterless query, as text ("" when no row).
    std::string query_text(std::string_view sql);
    std::int64_t query_int(std::string_view sql);

    std::int64_t last_insert_rowid() const;
    int changes() const;  // rows changed by the last INSERT/UPDATE/DELETE

private:
    explicit Db(sqlite3* db) : db_(db) {}
    sqlite3* db_ = nullptr;
};

// A prepared statement. Parameters are 1-based, columns 0-based (as in SQLite).
class Stmt {
public:
    Stmt(Db& db, std::string_view sql);
    Stmt(Stmt&& o) noexcept : db_(o.db_), st_(o.st_) { o.st_ = nullptr; }
    Stmt(const Stmt&) = delete;
    Stmt& operator=(const Stmt&) = delete;
    Stmt& operator=(Stmt&&) = delete;
    ~Stmt();

    Stmt& bind(int i, std::int64_t v);
    Stmt& bind(int i, int v) { return bind(i, static_cast<std::int64_t>(v)); }
    Stmt& bind(int i, std::uint32_t v) { return bind(i, static_cast<std::int64_t>(v)); }
    Stmt& bind(int i, double v);
    Stmt& bind(int i, bool v) { return bind(i, static_cast<std::int64_t>(v ? 1 : 0)); }
    Stmt& bind(int i, std::string_view v);
    Stmt& bind(int i, const std::string& v) { return bind(i, std::string_view(v)); }
    Stmt& bind(int i, const char* v) { return bind(i, std::string_view(v)); }
    Stmt& bind(int i, std::nullopt_t);
    template <class T>
    Stmt& bind(int i, const std::optional<T>& v) {
        return v ? bind(i, *v) : bind(i, std::nullopt);
    }
    // bind_all(a, b, c) binds parameters 1, 2, 3.
    template <class... A>
    Stmt& bind_all(const A&... a) {
        int i = 0;
        (bind(++i, a), ...);
        return *this;
    }

    bool step();  // true: a row is ready; false: done. Throws SqlError.
    void run();   // step() for a statement that returns no row
    void reset();

    bool is_null(int col) const;
    std::int64_t col_int(int col) const;
    double col_double(int col) const;
    std::string col_text(int col) const;
    std::optional<std::int64_t> col_opt_int(int col) const;
    std::optional<double> col_opt_double(int col) const;
    std::optional<std::string> col_opt_text(int col) const;

private:
    void check_bind(int rc, int i);
    Db* db_;
    sqlite3_stmt* st_ = nullptr;
};

// BEGIN IMMEDIATE on construction (takes the write lock up front, so a write transaction never
// fails half-way on a lock upgrade), ROLLBACK in the destructor unless commit() was called.
class Txn {
public:
    enum class Kind { kDeferred, kImmediate };
    explicit Txn(Db& db, Kind kind = Kind::kImmediate);
    Txn(const Txn&) = delete;
    Txn& operator=(const Txn&) = delete;
    ~Txn();
    void commit();

private:
    Db& db_;
    bool open_ = false;
};

}  // namespace feeder::store::sql
