// Private helpers of the store's sources: the locking wrapper, cursors, WHERE builder, validation.
#pragma once

#include <cmath>
#include <future>
#include <optional>
#include <string>
#include <type_traits>
#include <variant>
#include <vector>

#include "feeder/store/store.hpp"

namespace feeder::store {

namespace detail {
// An SqlError becomes a StoreError named by `what`: SQLite's message alone ("database or disk is full") says too
// little. Anything else (bad_alloc) is still a StoreError.
template <class F>
auto named(const std::string& what, F&& fn) -> decltype(fn()) {
    try {
        return fn();
    } catch (const sql::SqlError& e) {
        throw StoreError(e.code(), what + ": " + e.what());
    } catch (const StoreError&) {
        throw;  // already says what failed
    } catch (const std::exception& e) {
        throw StoreError(ErrorCode::kSql, what + ": " + e.what());
    }
}
// The same, with the name made only when something failed (the writer's hot path builds no strings for it).
template <class W, class F>
auto named_by(W&& what, F&& fn) -> decltype(fn()) {
    try {
        return fn();
    } catch (const sql::SqlError& e) {
        throw StoreError(e.code(), what() + ": " + e.what());
    } catch (const StoreError&) {
        throw;
    } catch (const std::exception& e) {
        throw StoreError(ErrorCode::kSql, what() + ": " + e.what());
    }
}
}  // namespace detail

template <class F>
auto Store::read(const std::string& what, F&& fn) const -> decltype(fn(std::declval<sql::Db&>())) {
    if (read_db_) {
        std::lock_guard<std::mutex> lock(read_mu_);
        return detail::named(what, [&] { return fn(read_db_); });
    }
    std::lock_guard<std::mutex> lock(db_mu_);  // in-memory: one connection, shared with the writer
    return detail::named(what, [&] { return fn(const_cast<sql::Db&>(db_)); });
}

template <class F>
auto Store::write(const std::string& what, F&& fn, bool one_statement) -> decltype(fn(std::declval<sql::Db&>())) {
    using R = decltype(fn(std::declval<sql::Db&>()));
    // The caller waits below, so the job may refer to its frame.
    std::promise<void> committed;
    std::future<void> f = committed.get_future();
    std::optional<std::conditional_t<std::is_void_v<R>, bool, R>> result;
    Job job;
    job.run = [&](sql::Db& db) {
        detail::named(what, [&] {
            if constexpr (std::is_void_v<R>) {
                fn(db);
                result.emplace(true);
            } else {
                result.emplace(fn(db));
            }
        });
    };
    job.done = [&](const std::exception_ptr& e) {
        if (e)
            committed.set_exception(e);
        else
            committed.set_value();
    };
    job.one_statement = one_statement;
    submit(std::move(job));
    f.get();  // rethrows this write's own error
    if constexpr (!std::is_void_v<R>) return std::move(*result);
}

namespace detail {

[[noreturn]] inline void invalid(const std::string& msg) { throw StoreError(ErrorCode::kInvalid, msg); }
[[noreturn]] inline void not_found(const std::string& msg) { throw StoreError(ErrorCode::kNotFound, msg); }
[[noreturn]] inline void conflict(const std::string& msg) { throw StoreError(ErrorCode::kConflict, msg); }

inline std::string quoted(const std::string& s) { return "'" + s + "'"; }

// "YYYY-MM-DD" with digits in place (the calendar itself is the caller's business)
bool is_day(const std::string& s);
void check_day(const std::string& s, const char* what, const char* field);
void check_finite(double v, const char* what, const char* field);
void check_nonempty(const std::string& s, const char* what, const char* field);
void check_limit(std::size_t limit, const char* what);

// Keyset cursors: "<tag>.<last key>". Opaque to clients; the tag catches a cursor of another list.
std::string make_cursor(const char* tag, std::int64_t key);
std::optional<std::int64_t> parse_cursor(const std::string& cursor, const char* tag, const char* what);
std::string make_text_cursor(const char* tag, const std::string& key);  // hex of the key
std::optional<std::string> parse_text_cursor(const std::string& cursor, const char* tag, const char* what);

// Collects "col = ?" clauses and their values for the dynamic list queries (values bind in the
// order they were added; raw clauses carry no parameter).
class Where {
public:
    using Value = std::variant<std::int64_t, double, std::string>;
    template <class T>
    void add(const std::string& clause, const std::optional<T>& v) {
        if (v) add(clause, Value(*v));
    }
    void add(const std::string& clause, Value v) {
        clauses_.push_back(clause);
        values_.push_back(std::move(v));
    }
    void add_raw(const std::string& clause) { clauses_.push_back(clause); }  // no parameter
    std::string sql() const;                                                 // "" or " WHERE a AND b"
    int bind(sql::Stmt& st, int first = 1) const;                            // returns the next parameter index

private:
    std::vector<std::string> clauses_;
    std::vector<Value> values_;
};

// Dose rows: the column list every dose query selects, and its reader.
extern const char* const kDoseColumns;
DoseRecord read_dose(const sql::Stmt& st);
void add_dose_filter(Where& w, const DoseFilter& f);

}  // namespace detail
}  // namespace feeder::store
