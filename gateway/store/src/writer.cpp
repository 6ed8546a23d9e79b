// The store's writer: one thread that commits queued writes and trend samples in batches (group commit).
#include <sqlite3.h>

#include <algorithm>
#include <utility>

#include "internal.hpp"

namespace feeder::store {

using namespace detail;

namespace {
// SQLite's memory statistics take a global mutex on every allocation; the store does not read them.
// Only possible before SQLite initialises: later it refuses (SQLITE_MISUSE), which is harmless.
[[maybe_unused]] const int kNoMemStatus = sqlite3_config(SQLITE_CONFIG_MEMSTATUS, 0);
}  // namespace

void Store::submit(Job job) {
    {
        std::lock_guard<std::mutex> lock(q_mu_);
        jobs_.push_back(std::move(job));
        ++jobs_in_;
    }
    q_cv_.notify_one();
}

void Store::flush() {
    std::unique_lock<std::mutex> lock(q_mu_);
    const std::int64_t jobs = jobs_in_, trends = trends_in_;
    idle_cv_.wait(lock, [&] { return jobs_out_ >= jobs && trends_out_ >= trends; });
}

WriterStats Store::writer_stats() const {
    std::lock_guard<std::mutex> lock(const_cast<std::mutex&>(q_mu_));
    return stats_;
}

sql::Stmt& Store::cached(sql::Db& db, const char* sql) {
    auto it = stmts_.find(sql);  // by address (see stmts_)
    if (it == stmts_.end()) it = stmts_.emplace(sql, std::make_unique<sql::Stmt>(db, sql)).first;
    it->second->reset();  // a previous use may have stopped mid-way (a throw, a first row only)
    return *it->second;
}

void Store::writer_loop() {
    std::vector<Job> jobs;
    std::vector<TrendRow> trends;
    for (;;) {
        {
            std::unique_lock<std::mutex> lock(q_mu_);
            q_cv_.wait(lock, [&] { return stop_ || !jobs_.empty() || !trend_q_.empty(); });
            if (jobs_.empty() && trend_q_.empty()) return;  // stop_, and nothing left to commit
            // Everything that queued up during the previous batch's commit goes into this one: the
            // more callers wait, the larger the batch, the fewer fsyncs per write (group commit).
            const std::size_t nj = std::min(jobs_.size(), options_.batch_max_jobs);
            const std::size_t nt = std::min(trend_q_.size(), options_.batch_max_trend_rows);
            if (nj == jobs_.size()) {
                jobs.swap(jobs_);
            } else {
                jobs.assign(std::make_move_iterator(jobs_.begin()),
                            std::make_move_iterator(jobs_.begin() + static_cast<std::ptrdiff_t>(nj)));
                jobs_.erase(jobs_.begin(), jobs_.begin() + static_cast<std::ptrdiff_t>(nj));
            }
            if (nt == trend_q_.size()) {
                trends.swap(trend_q_);
            } else {
                trends.assign(std::make_move_iterator(trend_q_.begin()),
                              std::make_move_iterator(trend_q_.begin() + static_cast<std::ptrdiff_t>(nt)));
                trend_q_.erase(trend_q_.begin(), trend_q_.begin() + static_cast<std::ptrdiff_t>(nt));
            }
        }
        run_batch(jobs, trends);
        {
            std::lock_guard<std::mutex> lock(q_mu_);
            jobs_out_ += static_cast<std::int64_t>(jobs.size());
            trends_out_ += static_cast<std::int64_t>(trends.size());
        }
        idle_cv_.notify_all();
        jobs.clear();
        trends.clear();
    }
}

void Store::run_batch(std::vector<Job>& jobs, std::vector<TrendRow>& trends) {
    std::vector<std::exception_ptr> errors(jobs.size());
    std::int64_t trend_rows = 0;
    std::exception_ptr batch_error;
    {
        std::lock_guard<std::mutex> lock(db_mu_);
        sqlite3* h = db_.handle();
        auto exec = [&](const char* sql) { cached(db_, sql).run(); };
        std::size_t first_in_txn = 0;  // the jobs that a rollback of the whole transaction would take
        try {
            exec("BEGIN IMMEDIATE");
            for (std::size_t i = 0; i < jobs.size(); ++i) {
                // Each write in its own savepoint: a write that fails is undone alone, and only its caller hears.
                const bool savepoint = !jobs[i].one_statement;
                if (savepoint) exec("SAVEPOINT job");
                try {
                    jobs[i].run(db_);
                    if (savepoint) exec("RELEASE job");
                } catch (...) {
                    errors[i] = std::current_exception();
                    if (sqlite3_get_autocommit(h) != 0) {
                        // SQLite rolled the whole transaction back itself (disk full, I/O error): the
                        // writes before this one in the batch are gone too; they fail with its error.
                        for (std::size_t k = first_in_txn; k < i; ++k)
                            if (!errors[k]) errors[k] = errors[i];
                        first_in_txn = i + 1;
                        exec("BEGIN IMMEDIATE");
                    } else if (savepoint) {
                        exec("ROLLBACK TO job");
                        exec("RELEASE job");
                    }
                }
            }
            if (!trends.empty()) {
                exec("SAVEPOINT trends");
                try {
                    insert_trends(db_, trends);
                    compact_slice(db_, trend_clock_ms_, false);
                    exec("RELEASE trends");
                    trend_rows = static_cast<std::int64_t>(trends.size());
                } catch (...) {
                    // Samples are not worth a durable write: they are dropped (and counted), the writes stay.
                    if (sqlite3_get_autocommit(h) != 0) {
                        for (std::size_t k = first_in_txn; k < jobs.size(); ++k)
                            if (!errors[k]) errors[k] = std::current_exception();
                        exec("BEGIN IMMEDIATE");
                    } else {
                        exec("ROLLBACK TO trends");
                        exec("RELEASE trends");
                    }
                }
            }
            for (auto& [sql, st] : stmts_) st->reset();  // no statement keeps a read open past the commit
            // One commit, one WAL fsync (synchronous=FULL) for the whole batch.
            exec("COMMIT");
        } catch (const StoreError& e) {
            batch_error = std::make_exception_ptr(StoreError(
                e.code(), std::string("store: the batch did not commit, nothing of it is stored: ") + e.what()));
        } catch (...) {
            batch_error = std::make_exception_ptr(
                StoreError(ErrorCode::kSql, "store: the batch did not commit, nothing of it is stored"));
        }
        if (batch_error) {
            if (sqlite3_get_autocommit(h) == 0) sqlite3_exec(h, "ROLLBACK", nullptr, nullptr, nullptr);
            trend_rows = 0;
        }
    }
    {
        std::lock_guard<std::mutex> lock(q_mu_);
        if (!batch_error) ++stats_.batches;
        std::int64_t failed = 0;
        for (std::size_t i = 0; i < jobs.size(); ++i) failed += (batch_error || errors[i]) ? 1 : 0;
        stats_.failed_jobs += failed;
        stats_.jobs += static_cast<std::int64_t>(jobs.size()) - failed;
        stats_.trend_rows += trend_rows;
        stats_.trend_dropped += static_cast<std::int64_t>(trends.size()) - trend_rows;
        stats_.max_batch_jobs = std::max(stats_.max_batch_jobs, static_cast<std::int64_t>(jobs.size()));
        stats_.max_batch_trend_rows = std::max(stats_.max_batch_trend_rows, trend_rows);
    }
    // Only now, after the commit, does anyone hear that a write is stored.
    for (std::size_t i = 0; i < jobs.size(); ++i) {
        if (!jobs[i].done) continue;
        try {
            jobs[i].done(batch_error ? batch_error : errors[i]);
        } catch (...) {  // a callback's own failure is not the store's: it must not stop the writer
        }
    }
}

}  // namespace feeder::store
