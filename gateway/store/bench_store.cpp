// bench_store: the store at farm scale (issue 16): dose records and trend rows committed per second with
// synchronous=FULL, group commit beside the per-call-transaction baseline, fsyncs per batch, and one
// dispenser's day out of a year of 64 units. One JSON object on stdout.
//
// Usage: bench_store [dir] [seconds_per_phase]. dir must be on the disk the gateway uses (a tmpfs makes
// fsync free); default: the system temp dir. Every file is made in a fresh directory under dir and removed.
//
// What a "dose record" is here: one dose's whole life in the store: create_dose (durable before its
// command would go out), mark_sent, mark_running, one update_progress and complete_dose (durable) = five
// writes, two of them waited for. The baseline makes each of them one call that waits for its own commit
// (one transaction and one fsync per write, as the store did before group commit); the group-commit run
// keeps 1,000 doses in flight (1,000 units), each step submitted when the step before it committed.
#include <sqlite3.h>
#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "feeder/store/migrations.hpp"
#include "feeder/store/store.hpp"

namespace fs = std::filesystem;
using namespace feeder::store;
using Clock = std::chrono::steady_clock;

namespace {

// ---- a VFS that counts the syncs SQLite asks of the file system (each one an fsync/fdatasync) ---------

std::atomic<long> g_syncs{0};
sqlite3_vfs* g_real = nullptr;

struct CountFile {
    sqlite3_file base;
    sqlite3_file* real;  // right after this struct, in the same allocation
};
sqlite3_file* real_of(sqlite3_file* f) { return reinterpret_cast<CountFile*>(f)->real; }

int c_close(sqlite3_file* f) { return real_of(f)->pMethods->xClose(real_of(f)); }
int c_read(sqlite3_file* f, void* b, int n, sqlite3_int64 o) {
    return real_of(f)->pMethods->xRead(real_of(f), b, n, o);
}
int c_write(sqlite3_file* f, const void* b, int n, sqlite3_int64 o) {
    return real_of(f)->pMethods->xWrite(real_of(f), b, n, o);
}
int c_truncate(sqlite3_file* f, sqlite3_int64 s) { return real_of(f)->pMethods->xTruncate(real_of(f), s); }
int c_sync(sqlite3_file* f, int flags) {
    ++g_syncs;
    return real_of(f)->pMethods->xSync(real_of(f), flags);
}
int c_size(sqlite3_file* f, sqlite3_int64* s) { return real_of(f)->pMethods->xFileSize(real_of(f), s); }
int c_lock(sqlite3_file* f, int l) { return real_of(f)->pMethods->xLock(real_of(f), l); }
int c_unlock(sqlite3_file* f, int l) { return real_of(f)->pMethods->xUnlock(real_of(f), l); }
int c_check(sqlite3_file* f, int* r) { return real_of(f)->pMethods->xCheckReservedLock(real_of(f), r); }
int c_fctl(sqlite3_file* f, int op, void* a) { return real_of(f)->pMethods->xFileControl(real_of(f), op, a); }
int c_sector(sqlite3_file* f) { return real_of(f)->pMethods->xSectorSize(real_of(f)); }
int c_dev(sqlite3_file* f) { return real_of(f)->pMethods->xDeviceCharacteristics(real_of(f)); }
int c_shmmap(sqlite3_file* f, int i, int sz, int ext, void volatile** p) {
    return real_of(f)->pMethods->xShmMap(real_of(f), i, sz, ext, p);
}
int c_shmlock(sqlite3_file* f, int o, int n, int fl) { return real_of(f)->pMethods->xShmLock(real_of(f), o, n, fl); }
void c_shmbarrier(sqlite3_file* f) { real_of(f)->pMethods->xShmBarrier(real_of(f)); }
int c_shmunmap(sqlite3_file* f, int d) { return real_of(f)->pMethods->xShmUnmap(real_of(f), d); }
int c_fetch(sqlite3_file* f, sqlite3_int64 o, int n, void** p) {
    return real_of(f)->pMethods->xFetch(real_of(f), o, n, p);
}
int c_unfetch(sqlite3_file* f, sqlite3_int64 o, void* p) { return real_of(f)->pMethods->xUnfetch(real_of(f), o, p); }

const sqlite3_io_methods kCountMethods = {3,         c_close,      c_read,     c_write, c_truncate, c_sync, c_size,
                                          c_lock,    c_unlock,     c_check,    c_fctl,  c_sector,   c_dev,  c_shmmap,
                                          c_shmlock, c_shmbarrier, c_shmunmap, c_fetch, c_unfetch};

int c_open(sqlite3_vfs*, sqlite3_filename name, sqlite3_file* f, int flags, int* out) {
    auto* cf = reinterpret_cast<CountFile*>(f);
    cf->real = reinterpret_cast<sqlite3_file*>(cf + 1);
    cf->base.pMethods = nullptr;
    const int rc = g_real->xOpen(g_real, name, cf->real, flags, out);
    if (cf->real->pMethods) cf->base.pMethods = &kCountMethods;
    return rc;
}

sqlite3_vfs g_count_vfs;

void install_counting_vfs() {
    g_real = sqlite3_vfs_find(nullptr);
    g_count_vfs = *g_real;
    g_count_vfs.zName = "feeder-count";
    g_count_vfs.szOsFile = static_cast<int>(sizeof(CountFile)) + g_real->szOsFile;
    g_count_vfs.xOpen = c_open;
    g_count_vfs.pAppData = nullptr;
    sqlite3_vfs_register(&g_count_vfs, 1);  // the default from here on: the Store opens through it
}

// ---- helpers ---------------------------------------------------------------------------------------

// A write that failed in the benchmark is a bug: say it and stop (a callback must not throw into the writer).
void die_on(const std::exception_ptr& e) {
    if (!e) return;
    try {
        std::rethrow_exception(e);
    } catch (const std::exception& x) {
        std::fprintf(stderr, "bench_store: %s\n", x.what());
    }
    std::_Exit(1);
}

double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

NewDose dose_for(int unit, std::int64_t n) {
    NewDose d;
    d.pond = "P" + std::to_string(unit / 10);
    d.zone = d.pond + "-Z1";
    d.dispenser = "D" + std::to_string(unit);
    d.bus = "rs485-" + std::to_string(unit / 50);
    d.unit_id = 1 + unit % 50;
    d.target_g = 250;
    d.controller = "fuzzy";
    d.requested_by = "scheduler";
    d.created_at_ms = 1'800'000'000'000 + n;
    d.local_day = "2027-01-15";
    return d;
}

DoseResult delivered(std::int64_t n) {
    return {DoseStatus::kDelivered, 251.0, "", 1'800'000'000'000 + n + 60'000, {}, {}};
}

struct DoseFigures {
    long records = 0;
    double seconds = 0;
    WriterStats stats;
    long syncs = 0;
};

// The baseline: every write its own call, waiting for its own commit (one transaction, one fsync each).
DoseFigures dose_baseline(const fs::path& file, double seconds) {
    auto store = Store::open(file.string());
    DoseFigures f;
    const long s0 = g_syncs;
    const auto t0 = Clock::now();
    for (std::int64_t n = 0; since(t0) < seconds; ++n) {
        const auto id = store->create_dose(dose_for(static_cast<int>(n % 1000), n)).id;
        store->mark_sent(id, 1);
        store->mark_running(id, 2);
        store->update_progress(id, 100);
        store->complete_dose(id, delivered(n));
        ++f.records;
    }
    f.seconds = since(t0);
    f.syncs = g_syncs - s0;
    f.stats = store->writer_stats();
    return f;
}

// Group commit: `in_flight` doses at once, each step submitted from the callback of the step before.
DoseFigures dose_group(const fs::path& file, double seconds, int in_flight) {
    auto store = Store::open(file.string());
    std::atomic<long> done{0};
    std::atomic<std::int64_t> next{0};
    std::atomic<bool> stop{false};
    std::atomic<int> running{0};
    std::mutex mu;
    std::condition_variable cv;
    std::function<void()> start_one;
    start_one = [&] {
        if (stop) {
            if (--running == 0) cv.notify_all();
            return;
        }
        const std::int64_t n = next++;
        store->create_dose_async(
            dose_for(static_cast<int>(n % 1000), n), [&, n](const DoseRecord* d, const std::exception_ptr& e) {
                die_on(e);
                const auto id = d->id;
                store->mark_sent_async(id, 1);
                store->mark_running_async(id, 2);
                store->update_progress_async(id, 100);
                store->complete_dose_async(id, delivered(n), [&](const Completion*, const std::exception_ptr& e2) {
                    die_on(e2);
                    ++done;
                    start_one();
                });
            });
    };
    DoseFigures f;
    const long s0 = g_syncs;
    const auto t0 = Clock::now();
    running = in_flight;
    for (int i = 0; i < in_flight; ++i) start_one();
    std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
    const long done_at_stop = done;
    f.seconds = since(t0);
    stop = true;
    {
        std::unique_lock<std::mutex> lock(mu);
        cv.wait(lock, [&] { return running == 0; });
    }
    store->flush();
    f.records = done_at_stop;
    f.syncs = g_syncs - s0;
    f.stats = store->writer_stats();
    return f;
}

// Synchronous callers sharing fsyncs: `threads` dispatchers, each dose create (waits) ... complete (waits).
DoseFigures dose_threads(const fs::path& file, double seconds, int threads) {
    auto store = Store::open(file.string());
    std::atomic<long> done{0};
    std::atomic<bool> stop{false};
    const long s0 = g_syncs;
    const auto t0 = Clock::now();
    std::vector<std::thread> ts;
    for (int t = 0; t < threads; ++t) {
        ts.emplace_back([&, t] {
            for (std::int64_t n = t; !stop; n += threads) {
                const auto id = store->create_dose(dose_for(static_cast<int>(n % 1000), n)).id;
                store->mark_sent_async(id, 1);
                store->mark_running_async(id, 2);
                store->update_progress_async(id, 100);
                store->complete_dose(id, delivered(n));
                ++done;
            }
        });
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
    DoseFigures f;
    f.records = done;
    f.seconds = since(t0);
    stop = true;
    for (auto& th : ts) th.join();
    f.syncs = g_syncs - s0;
    f.stats = store->writer_stats();
    return f;
}

struct TrendFigures {
    long rows = 0;
    double seconds = 0;
    WriterStats stats;
    long syncs = 0;
};

// 1,000 units at 5 Hz: rows stamped as they would be (200 ms apart per unit), pushed as fast as they are
// taken; the time runs until the last is committed. raw keep 60 s, so the roll-up into minutes runs
// throughout (every 10 s of the samples' clock), as it does on a farm.
TrendFigures trend_group(const fs::path& file, long rows) {
    StoreOptions o;
    o.trend_raw_keep_ms = 60'000;
    o.trend_queue_max = 200'000;
    auto store = Store::open(file.string(), o);
    TrendFigures f;
    std::vector<std::string> names;
    for (int u = 0; u < 1000; ++u) names.push_back("D" + std::to_string(u));
    const long s0 = g_syncs;
    const auto t0 = Clock::now();
    for (long i = 0; i < rows; ++i) {
        const int u = static_cast<int>(i % 1000);
        const long round = i / 1000;  // every unit once a round, a round every 200 ms (5 Hz)
        StateSample s{names[static_cast<std::size_t>(u)], 1'800'000'000'000 + round * 200 + u % 200,
                      5000.0 - static_cast<double>(round), static_cast<double>(i % 7), true};
        while (!store->record_state(s)) std::this_thread::sleep_for(std::chrono::milliseconds(1));  // queue full
    }
    store->flush();
    f.seconds = since(t0);
    f.rows = rows;
    f.syncs = g_syncs - s0;
    f.stats = store->writer_stats();
    return f;
}

// The baseline for samples: one transaction per row (maybe_record_state with no thinning).
TrendFigures trend_baseline(const fs::path& file, double seconds) {
    StoreOptions o;
    o.state_sample_period_ms = 0;
    auto store = Store::open(file.string(), o);
    TrendFigures f;
    const auto t0 = Clock::now();
    for (long i = 0; since(t0) < seconds; ++i) {
        store->maybe_record_state("D" + std::to_string(i % 1000), 1'800'000'000'000 + (i / 1000) * 200, 5000.0, 1.0,
                                  true);
        ++f.rows;
    }
    f.seconds = since(t0);
    return f;
}

// ---- a year of 64 units, then one dispenser's day -----------------------------------------------------

constexpr std::int64_t kYearStart = 1'767'225'600'000;  // 2026-01-01T00:00:00Z
constexpr int kUnits = 64, kDays = 365, kDosesPerDay = 8;

std::string day_name(int d) {
    // days since 2026-01-01 to YYYY-MM-DD (2026 is not a leap year)
    static const int len[] = {31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
    int m = 0;
    while (d >= len[m]) d -= len[m++];
    char buf[32];
    std::snprintf(buf, sizeof buf, "2026-%02d-%02d", m + 1, d + 1);
    return buf;
}

struct YearFigures {
    double build_s = 0;
    long dose_rows = 0, hour_rows = 0, minute_rows = 0, raw_rows = 0;
    double file_mb = 0;
    std::vector<double> day_ms, old_day_ms, recent_day_ms;
    double day_delivered_ms = 0, feed_month_ms = 0;
};

// The history is written straight into the store's tables (one transaction): what a year of the tiers'
// roll-ups leaves, made in seconds. The queries then go through the Store as the API's do.
YearFigures year(const fs::path& file) {
    YearFigures y;
    const auto t0 = Clock::now();
    { auto s = Store::open(file.string()); }  // the schema
    {
        sqlite3* db = nullptr;
        sqlite3_open(file.string().c_str(), &db);
        sqlite3_exec(db, "PRAGMA synchronous = OFF; BEGIN", nullptr, nullptr, nullptr);
        sqlite3_stmt* ins = nullptr;
        sqlite3_prepare_v2(db,
                           "INSERT INTO doses (pond, zone, dispenser, bus, unit_id, target_g, delivered_g, error_g, "
                           "controller, status, requested_by, created_at, sent_at, started_at, finished_at, local_day) "
                           "VALUES (?,?,?,'rs485-0',?,250,?,?,'fuzzy','delivered','scheduler',?,?,?,?,?)",
                           -1, &ins, nullptr);
        for (int d = 0; d < kDays; ++d) {
            const std::string day = day_name(d);
            for (int k = 0; k < kDosesPerDay; ++k) {
                for (int u = 0; u < kUnits; ++u) {
                    const std::int64_t at = kYearStart + d * 86'400'000LL + (6 + k * 2) * 3'600'000LL + u * 1000;
                    const std::string pond = "P" + std::to_string(u / 8), disp = "D" + std::to_string(u);
                    const std::string zone = pond + "-Z1";
                    sqlite3_bind_text(ins, 1, pond.c_str(), -1, SQLITE_TRANSIENT);
                    sqlite3_bind_text(ins, 2, zone.c_str(), -1, SQLITE_TRANSIENT);
                    sqlite3_bind_text(ins, 3, disp.c_str(), -1, SQLITE_TRANSIENT);
                    sqlite3_bind_int(ins, 4, 1 + u % 8);
                    sqlite3_bind_double(ins, 5, 249.5);
                    sqlite3_bind_double(ins, 6, -0.5);
                    sqlite3_bind_int64(ins, 7, at);
                    sqlite3_bind_int64(ins, 8, at + 100);
                    sqlite3_bind_int64(ins, 9, at + 200);
                    sqlite3_bind_int64(ins, 10, at + 60'000);
                    sqlite3_bind_text(ins, 11, day.c_str(), -1, SQLITE_TRANSIENT);
                    sqlite3_step(ins);
                    sqlite3_reset(ins);
                    ++y.dose_rows;
                }
            }
        }
        sqlite3_finalize(ins);
        for (int u = 0; u < kUnits; ++u) {
            const std::string q = "INSERT INTO trend_series (id, dispenser) VALUES (" + std::to_string(u + 1) + ", 'D" +
                                  std::to_string(u) + "')";
            sqlite3_exec(db, q.c_str(), nullptr, nullptr, nullptr);
        }
        const std::int64_t end = kYearStart + kDays * 86'400'000LL;
        auto aggs = [&](const char* table, std::int64_t from, std::int64_t to, std::int64_t span, long& count) {
            sqlite3_stmt* st = nullptr;
            const std::string sql = std::string("INSERT INTO ") + table +
                                    " (series, bucket, n, online_n, mass_n, mass_sum, mass_min, mass_max, hopper_at, "
                                    "hopper_last, hopper_min, hopper_max) VALUES (?,?,?,?,?,?,0,250,?,?,?,?)";
            sqlite3_prepare_v2(db, sql.c_str(), -1, &st, nullptr);
            const std::int64_t n = span / 200;  // 5 Hz
            for (int u = 0; u < kUnits; ++u) {
                for (std::int64_t b = from; b < to; b += span) {
                    sqlite3_bind_int(st, 1, u + 1);
                    sqlite3_bind_int64(st, 2, b);
                    sqlite3_bind_int64(st, 3, n);
                    sqlite3_bind_int64(st, 4, n);
                    sqlite3_bind_int64(st, 5, n);
                    sqlite3_bind_double(st, 6, 12.5 * static_cast<double>(n));
                    sqlite3_bind_int64(st, 7, b + span - 200);
                    sqlite3_bind_double(st, 8, 4000.0);
                    sqlite3_bind_double(st, 9, 3990.0);
                    sqlite3_bind_double(st, 10, 4010.0);
                    sqlite3_step(st);
                    sqlite3_reset(st);
                    ++count;
                }
            }
            sqlite3_finalize(st);
        };
        // The tiers as the rules leave them at the end of the year: hours up to 7 days ago, minutes for
        // the 7 days before the last hour, raw samples for the last hour.
        aggs("trend_hour", kYearStart, end - 7 * 86'400'000LL, 3'600'000, y.hour_rows);
        aggs("trend_minute", end - 7 * 86'400'000LL, end - 3'600'000, 60'000, y.minute_rows);
        sqlite3_stmt* raw = nullptr;
        sqlite3_prepare_v2(db, "INSERT INTO trend_raw (series, at, mass_g, hopper_g, online) VALUES (?,?,?,?,1)", -1,
                           &raw, nullptr);
        for (int u = 0; u < kUnits; ++u) {
            for (std::int64_t at = end - 3'600'000; at < end; at += 200) {
                sqlite3_bind_int(raw, 1, u + 1);
                sqlite3_bind_int64(raw, 2, at);
                sqlite3_bind_double(raw, 3, 12.5);
                sqlite3_bind_double(raw, 4, 4000.0);
                sqlite3_step(raw);
                sqlite3_reset(raw);
                ++y.raw_rows;
            }
        }
        sqlite3_finalize(raw);
        // The raw tier's minute summary, as the store's writer keeps it beside the raw rows it inserts.
        sqlite3_exec(db, kTrendRawMinuteRebuild, nullptr, nullptr, nullptr);
        sqlite3_exec(db, "COMMIT; PRAGMA wal_checkpoint(TRUNCATE)", nullptr, nullptr, nullptr);
        sqlite3_close(db);
    }
    y.build_s = since(t0);
    y.file_mb = static_cast<double>(fs::file_size(file)) / 1e6;

    auto store = Store::open(file.string());
    std::mt19937 rng(1);
    auto one_day = [&](int unit, int d) {
        const auto q0 = Clock::now();
        DoseFilter f;
        f.dispenser = "D" + std::to_string(unit);
        f.from_day = f.to_day = day_name(d);
        const auto doses = store->list_doses(f, 100);
        const std::int64_t from = kYearStart + d * 86'400'000LL;
        const auto trend =
            store->list_trend("D" + std::to_string(unit), from, from + 86'400'000LL, TrendResolution::kMinute);
        const double ms = since(q0) * 1000;
        if (doses.items.size() != kDosesPerDay || trend.empty()) {
            std::fprintf(stderr, "bench_store: day %d of D%d: %zu doses, %zu trend points\n", d, unit,
                         doses.items.size(), trend.size());
            std::exit(1);
        }
        return ms;
    };
    for (int i = 0; i < 300; ++i) {
        const int unit = std::uniform_int_distribution<int>(0, kUnits - 1)(rng);
        const int d = std::uniform_int_distribution<int>(0, kDays - 1)(rng);
        const double ms = one_day(unit, d);
        y.day_ms.push_back(ms);
        (d < kDays - 8 ? y.old_day_ms : y.recent_day_ms).push_back(ms);
    }
    for (int i = 0; i < 50; ++i) {  // the last week's days: minutes (1,440 points) and the raw hour
        const double ms = one_day(std::uniform_int_distribution<int>(0, kUnits - 1)(rng), kDays - 1 - i % 7);
        y.day_ms.push_back(ms);
        y.recent_day_ms.push_back(ms);
    }
    auto q0 = Clock::now();
    for (int i = 0; i < 20; ++i) store->day_delivered("P" + std::to_string(i % 8), day_name(100 + i));
    y.day_delivered_ms = since(q0) * 1000 / 20;
    q0 = Clock::now();
    store->feed_report({day_name(200), day_name(230), FeedGroup::kPond, std::nullopt});
    y.feed_month_ms = since(q0) * 1000;
    return y;
}

double quantile(std::vector<double> v, double q) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[static_cast<std::size_t>(std::lround(q * static_cast<double>(v.size() - 1)))];
}

std::string dose_json(const DoseFigures& f) {
    char buf[512];
    const double batches = static_cast<double>(std::max<std::int64_t>(1, f.stats.batches));
    std::snprintf(buf, sizeof buf,
                  "{\"records\": %ld, \"seconds\": %.3f, \"records_per_s\": %.1f, \"writes_per_s\": %.1f, "
                  "\"batches\": %lld, \"writes_per_batch\": %.1f, \"max_batch_writes\": %lld, \"syncs\": %ld, "
                  "\"fsyncs_per_batch\": %.3f}",
                  f.records, f.seconds, static_cast<double>(f.records) / f.seconds,
                  static_cast<double>(f.stats.jobs) / f.seconds, static_cast<long long>(f.stats.batches),
                  static_cast<double>(f.stats.jobs) / batches, static_cast<long long>(f.stats.max_batch_jobs), f.syncs,
                  static_cast<double>(f.syncs) / batches);
    return buf;
}

}  // namespace

int main(int argc, char** argv) {
    try {
        install_counting_vfs();
        const fs::path base = argc > 1 ? fs::path(argv[1]) : fs::temp_directory_path();
        const double secs = argc > 2 ? std::atof(argv[2]) : 5.0;
        std::string tmpl = (base / "bench_store-XXXXXX").string();
        if (!mkdtemp(tmpl.data())) throw std::runtime_error("cannot make a directory in " + base.string());
        const fs::path dir = tmpl;
        struct Cleanup {
            fs::path d;
            ~Cleanup() {
                std::error_code ec;
                fs::remove_all(d, ec);
            }
        } cleanup{dir};

        // A third argument picks phases (profiling): "dose", "trend", "year"; the figures of the others are 0.
        const std::string only = argc > 3 ? argv[3] : "dose,trend,year";
        auto want = [&](const char* phase) { return only.find(phase) != std::string::npos; };
        DoseFigures base_d, group_d, threads_d;
        TrendFigures base_t, group_t;
        YearFigures y;
        if (want("dose")) {
            base_d = dose_baseline(dir / "dose-baseline.sqlite", secs);
            group_d = dose_group(dir / "dose-group.sqlite", secs, 1000);
            threads_d = dose_threads(dir / "dose-threads.sqlite", secs, 16);
        }
        if (want("trend")) {
            base_t = trend_baseline(dir / "trend-baseline.sqlite", secs / 2);
            group_t = trend_group(dir / "trend-group.sqlite", 1'500'000);
        }
        if (want("year")) y = year(dir / "year.sqlite");

        const double trend_batches = static_cast<double>(std::max<std::int64_t>(1, group_t.stats.batches));
        std::printf("{\"bench\": \"store_scale\", \"journal\": \"wal\", \"synchronous\": \"FULL\", \"dir\": \"%s\",\n",
                    base.string().c_str());
        std::printf(" \"store_dose_rows_s\": %.1f,\n \"store_trend_rows_s\": %.1f,\n \"store_day_query_ms\": %.3f,\n",
                    static_cast<double>(group_d.records) / group_d.seconds,
                    static_cast<double>(group_t.rows) / group_t.seconds, quantile(y.day_ms, 0.99));
        std::printf(
            " \"dose_record\": \"create_dose + mark_sent + mark_running + update_progress + complete_dose (5 writes; "
            "create and complete waited for)\",\n");
        std::printf(" \"doses_baseline_per_call_txn\": %s,\n", dose_json(base_d).c_str());
        std::printf(" \"doses_group_1000_in_flight\": %s,\n", dose_json(group_d).c_str());
        std::printf(" \"doses_group_16_sync_threads\": %s,\n", dose_json(threads_d).c_str());
        std::printf(" \"trend_baseline_per_row_txn\": {\"rows\": %ld, \"seconds\": %.3f, \"rows_per_s\": %.1f},\n",
                    base_t.rows, base_t.seconds, static_cast<double>(base_t.rows) / base_t.seconds);
        std::printf(
            " \"trend_group\": {\"rows\": %ld, \"units\": 1000, \"rate_hz\": 5, \"seconds\": %.3f, \"rows_per_s\": "
            "%.1f, \"batches\": %lld, \"rows_per_batch\": %.1f, \"max_batch_rows\": %lld, \"committed\": %lld, "
            "\"queue_full_retries\": %lld, "
            "\"syncs\": %ld, \"fsyncs_per_batch\": %.3f, \"raw_keep_s\": 60},\n",
            group_t.rows, group_t.seconds, static_cast<double>(group_t.rows) / group_t.seconds,
            static_cast<long long>(group_t.stats.batches),
            static_cast<double>(group_t.stats.trend_rows) / trend_batches,
            static_cast<long long>(group_t.stats.max_batch_trend_rows),
            static_cast<long long>(group_t.stats.trend_rows), static_cast<long long>(group_t.stats.trend_dropped),
            group_t.syncs, static_cast<double>(group_t.syncs) / trend_batches);
        std::printf(
            " \"year\": {\"units\": %d, \"days\": %d, \"dose_rows\": %ld, \"trend_hour_rows\": %ld, "
            "\"trend_minute_rows\": %ld, \"trend_raw_rows\": %ld, \"file_mb\": %.1f, \"build_s\": %.2f,\n"
            "  \"day_queries\": %zu, \"day_query_ms_p50\": %.3f, \"day_query_ms_p99\": %.3f, \"day_query_ms_max\": "
            "%.3f, \"old_day_ms_p50\": %.3f, \"recent_day_ms_p50\": %.3f, \"recent_day_ms_max\": %.3f,\n"
            "  \"day_delivered_ms\": %.3f, \"feed_report_31_days_ms\": %.3f}}\n",
            kUnits, kDays, y.dose_rows, y.hour_rows, y.minute_rows, y.raw_rows, y.file_mb, y.build_s, y.day_ms.size(),
            quantile(y.day_ms, 0.5), quantile(y.day_ms, 0.99), quantile(y.day_ms, 1.0), quantile(y.old_day_ms, 0.5),
            quantile(y.recent_day_ms, 0.5), quantile(y.recent_day_ms, 1.0), y.day_delivered_ms, y.feed_month_ms);
        return 0;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "bench_store: %s\n", e.what());
        return 1;
    }
}
