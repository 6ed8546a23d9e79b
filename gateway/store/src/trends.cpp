// Trends: every state sample (trend_raw), rolled up into per-minute and per-hour aggregates, old hours dropped.
#include <algorithm>
#include <cmath>
#include <map>

#include "internal.hpp"

namespace feeder::store {

using namespace detail;

namespace {

constexpr TimeMs kMinuteMs = 60'000;
constexpr TimeMs kHourMs = 3'600'000;
constexpr TimeMs kDayMs = 86'400'000;
// The automatic roll-up of a tier runs once this much of it is due, and takes everything due: every 10 s
// of the samples' clock for raw rows (50,000 rows at 1,000 units x 5 Hz, a few tens of ms of one batch),
// every hour for minutes, every day for hours. A backlog (the first start on old rows) goes in one batch.
constexpr TimeMs kRawSliceMs = 10'000;
constexpr TimeMs kMinuteSliceMs = kHourMs;
constexpr TimeMs kHourSliceMs = kDayMs;
constexpr TimeMs kMaxRawRangeMs = 6 * kHourMs;
constexpr TimeMs kMaxMinuteRangeMs = 31 * kDayMs;

TimeMs floor_to(TimeMs t, TimeMs span) { return t >= 0 ? t / span * span : -((-t + span - 1) / span) * span; }

// An aggregate of samples; merging two gives the aggregate of both (so slices and late samples add up).
struct Agg {
    std::int64_t n = 0, online_n = 0, mass_n = 0;
    double mass_sum = 0;
    std::optional<double> mass_min, mass_max;
    std::optional<TimeMs> hopper_at;
    std::optional<double> hopper_last, hopper_min, hopper_max;

    void merge(const Agg& o) {
        n += o.n;
        online_n += o.online_n;
        mass_n += o.mass_n;
        mass_sum += o.mass_sum;
        auto lo = [](std::optional<double>& a, const std::optional<double>& b) {
            if (b && (!a || *b < *a)) a = b;
        };
        auto hi = [](std::optional<double>& a, const std::optional<double>& b) {
            if (b && (!a || *b > *a)) a = b;
        };
        lo(mass_min, o.mass_min);
        hi(mass_max, o.mass_max);
        lo(hopper_min, o.hopper_min);
        hi(hopper_max, o.hopper_max);
        if (o.hopper_at && (!hopper_at || *o.hopper_at >= *hopper_at)) {
            hopper_at = o.hopper_at;
            hopper_last = o.hopper_last;
        }
    }
    static Agg of_sample(TimeMs at, std::optional<double> mass, std::optional<double> hopper, bool online) {
        Agg a;
        a.n = 1;
        a.online_n = online ? 1 : 0;
        if (mass) {
            a.mass_n = 1;
            a.mass_sum = *mass;
            a.mass_min = a.mass_max = mass;
        }
        if (hopper) {
            a.hopper_at = at;
            a.hopper_last = a.hopper_min = a.hopper_max = hopper;
        }
        return a;
    }
};

const char* const kAggColumns =
    "bucket, n, online_n, mass_n, mass_sum, mass_min, mass_max, hopper_at, hopper_last, hopper_min, hopper_max";

Agg read_agg(const sql::Stmt& st) {  // the columns of kAggColumns, from column 1 on
    Agg a;
    a.n = st.col_int(1);
    a.online_n = st.col_int(2);
    a.mass_n = st.col_int(3);
    a.mass_sum = st.col_double(4);
    a.mass_min = st.col_opt_double(5);
    a.mass_max = st.col_opt_double(6);
    a.hopper_at = st.col_opt_int(7);
    a.hopper_last = st.col_opt_double(8);
    a.hopper_min = st.col_opt_double(9);
    a.hopper_max = st.col_opt_double(10);
    return a;
}

// The merging upsert of one aggregate row (SET expressions see the row's old values).
std::string upsert_sql(const char* table) {
    return std::string("INSERT INTO ") + table + " (series, " + kAggColumns +
           ") VALUES (?,?,?,?,?,?,?,?,?,?,?,?) ON CONFLICT (series, bucket) DO UPDATE SET "
           "n = n + excluded.n, online_n = online_n + excluded.online_n, mass_n = mass_n + excluded.mass_n, "
           "mass_sum = mass_sum + excluded.mass_sum, "
           "mass_min = min(coalesce(mass_min, excluded.mass_min), coalesce(excluded.mass_min, mass_min)), "
           "mass_max = max(coalesce(mass_max, excluded.mass_max), coalesce(excluded.mass_max, mass_max)), "
           "hopper_min = min(coalesce(hopper_min, excluded.hopper_min), coalesce(excluded.hopper_min, hopper_min)), "
           "hopper_max = max(coalesce(hopper_max, excluded.hopper_max), coalesce(excluded.hopper_max, hopper_max)), "
           "hopper_last = CASE WHEN excluded.hopper_at IS NOT NULL AND (hopper_at IS NULL OR excluded.hopper_at >= "
           "hopper_at) THEN excluded.hopper_last ELSE hopper_last END, "
           "hopper_at = max(coalesce(hopper_at, excluded.hopper_at), coalesce(excluded.hopper_at, hopper_at))";
}

const std::string kUpsertMinute = upsert_sql("trend_minute");
const std::string kUpsertRawMinute = upsert_sql("trend_raw_minute");
const std::string kUpsertHour = upsert_sql("trend_hour");
const std::string kMinuteRows =
    std::string("SELECT ") + kAggColumns + " FROM trend_minute WHERE series = ? AND bucket < ?";

void bind_agg(sql::Stmt& st, std::int64_t series, TimeMs bucket, const Agg& a) {
    st.bind_all(series, bucket, a.n, a.online_n, a.mass_n, a.mass_sum, a.mass_min, a.mass_max, a.hopper_at,
                a.hopper_last, a.hopper_min, a.hopper_max);
}

TrendPoint to_point(TimeMs at, TimeMs span, const Agg& a) {
    TrendPoint p;
    p.at_ms = at;
    p.span_ms = span;
    p.samples = a.n;
    if (a.mass_n > 0) p.mass_g = a.mass_sum / static_cast<double>(a.mass_n);
    p.mass_min_g = a.mass_min;
    p.mass_max_g = a.mass_max;
    p.hopper_g = a.hopper_last;
    p.hopper_min_g = a.hopper_min;
    p.hopper_max_g = a.hopper_max;
    p.online_share = a.n > 0 ? static_cast<double>(a.online_n) / static_cast<double>(a.n) : 0.0;
    return p;
}

}  // namespace

bool Store::record_state(const StateSample& s) {
    check_nonempty(s.dispenser, "trends", "dispenser");
    if (s.mass_g) check_finite(*s.mass_g, "trends", "mass_g");
    if (s.hopper_g) check_finite(*s.hopper_g, "trends", "hopper_g");
    {
        std::lock_guard<std::mutex> lock(q_mu_);
        if (trend_q_.size() >= options_.trend_queue_max) {
            ++stats_.trend_dropped;
            return false;
        }
        trend_q_.push_back({s.dispenser, s.at_ms, s.hopper_g, s.mass_g, s.online});
        ++trends_in_;
    }
    q_cv_.notify_one();
    return true;
}

std::int64_t Store::series_id(sql::Db& db, const std::string& dispenser) {
    auto it = series_.find(dispenser);
    if (it != series_.end()) return it->second;
    cached(db, "INSERT INTO trend_series (dispenser) VALUES (?) ON CONFLICT (dispenser) DO NOTHING")
        .bind(1, dispenser)
        .run();
    sql::Stmt& q = cached(db, "SELECT id FROM trend_series WHERE dispenser = ?");
    q.bind(1, dispenser);
    if (!q.step()) throw StoreError(ErrorCode::kSql, "trends: series of " + quoted(dispenser) + " not made");
    const std::int64_t id = q.col_int(0);
    series_.emplace(dispenser, id);
    return id;
}

void Store::insert_trends(sql::Db& db, const std::vector<TrendRow>& rows) {
    // A repeated (dispenser, at) keeps the first sample: a re-delivered report is not a second sample.
    sql::Stmt& ins =
        cached(db, "INSERT OR IGNORE INTO trend_raw (series, at, mass_g, hopper_g, online) VALUES (?,?,?,?,?)");
    // The raw tier's minute summary (trend_raw_minute, migration 10), added up here and written once per minute
    // touched: about two rows per unit for a batch of 10 s of samples, against the batch's 50 per unit.
    std::map<std::pair<std::int64_t, TimeMs>, Agg> minutes;
    for (const TrendRow& r : rows) {
        const std::int64_t series = series_id(db, r.dispenser);
        ins.reset();
        ins.bind_all(series, r.at_ms, r.mass_g, r.hopper_g, r.online).run();
        if (db.changes() == 1)  // a repeated sample was ignored, and is not counted
            minutes[{series, floor_to(r.at_ms, kMinuteMs)}].merge(
                Agg::of_sample(r.at_ms, r.mass_g, r.hopper_g, r.online));
        trend_clock_ms_ = std::max(trend_clock_ms_, r.at_ms);
    }
    sql::Stmt& up = cached(db, kUpsertRawMinute.c_str());
    for (const auto& [key, a] : minutes) {
        up.reset();
        bind_agg(up, key.first, key.second, a);
        up.run();
    }
}

// One step of the roll-up for every series, by now_ms: raw rows older than the raw limit into minutes,
// minutes older than the minute limit into hours, hours older than the hour limit dropped. all=false
// (the writer's own pass, every batch) moves a tier only once a whole slice of it is due; all=true
// (compact_trends) whatever is due. Returns the rows moved or dropped.
std::size_t Store::compact_slice(sql::Db& db, TimeMs now_ms, bool all) {
    if (now_ms <= 0) return 0;
    struct Tier {
        const char* mark;
        TimeMs due;  // everything before this is due
        TimeMs slice;
    };
    const Tier tiers[] = {
        {"raw", floor_to(now_ms - options_.trend_raw_keep_ms, kMinuteMs), kRawSliceMs},
        {"minute", floor_to(now_ms - static_cast<TimeMs>(options_.trend_minute_keep_days) * kDayMs, kHourMs),
         kMinuteSliceMs},
        {"hour", floor_to(now_ms - static_cast<TimeMs>(options_.trend_hour_keep_days) * kDayMs, kHourMs), kHourSliceMs},
    };
    std::size_t moved = 0;
    for (int t = 0; t < 3; ++t) {
        const Tier& tier = tiers[t];
        sql::Stmt& mq = cached(db, "SELECT before_ms FROM trend_marks WHERE tier = ?");
        mq.bind(1, tier.mark);
        // No mark yet: one slice behind what is due, so the first pass takes what is already there.
        const TimeMs mark = mq.step() ? mq.col_int(0) : tier.due - tier.slice;
        mq.reset();
        if (tier.due <= mark || (!all && tier.due - mark < tier.slice)) continue;
        const TimeMs upto = tier.due;
        if (series_.empty()) {
            sql::Stmt& all_series = cached(db, "SELECT dispenser, id FROM trend_series");
            while (all_series.step()) series_.emplace(all_series.col_text(0), all_series.col_int(1));
        }
        for (const auto& [name, series] : series_) {
            // Every row before `upto`, not only those after the mark: a late sample is rolled up too.
            if (t == 0) {
                std::map<TimeMs, Agg> minutes;
                sql::Stmt& q =
                    cached(db, "SELECT at, mass_g, hopper_g, online FROM trend_raw WHERE series = ? AND at < ?");
                q.bind_all(series, upto);
                while (q.step()) {
                    const TimeMs at = q.col_int(0);
                    minutes[floor_to(at, kMinuteMs)].merge(
                        Agg::of_sample(at, q.col_opt_double(1), q.col_opt_double(2), q.col_int(3) != 0));
                    ++moved;
                }
                q.reset();
                if (minutes.empty()) continue;
                sql::Stmt& up = cached(db, kUpsertMinute.c_str());
                for (const auto& [bucket, a] : minutes) {
                    up.reset();
                    bind_agg(up, series, bucket, a);
                    up.run();
                }
                cached(db, "DELETE FROM trend_raw WHERE series = ? AND at < ?").bind_all(series, upto).run();
                // upto is a minute's start: the summary's minutes before it are exactly the raw rows just moved
                cached(db, "DELETE FROM trend_raw_minute WHERE series = ? AND bucket < ?").bind_all(series, upto).run();
            } else if (t == 1) {
                std::map<TimeMs, Agg> hours;
                sql::Stmt& q = cached(db, kMinuteRows.c_str());
                q.bind_all(series, upto);
                while (q.step()) {
                    hours[floor_to(q.col_int(0), kHourMs)].merge(read_agg(q));
                    ++moved;
                }
                q.reset();
                if (hours.empty()) continue;
                sql::Stmt& up = cached(db, kUpsertHour.c_str());
                for (const auto& [bucket, a] : hours) {
                    up.reset();
                    bind_agg(up, series, bucket, a);
                    up.run();
                }
                cached(db, "DELETE FROM trend_minute WHERE series = ? AND bucket < ?").bind_all(series, upto).run();
            } else {
                cached(db, "DELETE FROM trend_hour WHERE series = ? AND bucket < ?").bind_all(series, upto).run();
                moved += static_cast<std::size_t>(db.changes());
            }
        }
        cached(db,
               "INSERT INTO trend_marks (tier, before_ms) VALUES (?, ?) ON CONFLICT (tier) DO UPDATE SET before_ms = "
               "max(before_ms, excluded.before_ms)")
            .bind_all(tier.mark, upto)
            .run();
    }
    return moved;
}

std::size_t Store::compact_trends(TimeMs now_ms) {
    // Samples already queued go first, so they are rolled up with the rest.
    flush();
    return write("trends: compact", [&](sql::Db& db) { return compact_slice(db, now_ms, true); });
}

std::vector<TrendPoint> Store::list_trend(const std::string& dispenser, TimeMs from_ms, TimeMs to_ms,
                                          TrendResolution resolution) const {
    check_nonempty(dispenser, "trends", "dispenser");
    if (to_ms <= from_ms) {
        invalid("trends: to_ms " + std::to_string(to_ms) + " is not after from_ms " + std::to_string(from_ms));
    }
    const TimeMs res = resolution == TrendResolution::kRaw      ? 0
                       : resolution == TrendResolution::kMinute ? kMinuteMs
                                                                : kHourMs;
    if (res == 0 && to_ms - from_ms > kMaxRawRangeMs) {
        invalid("trends: at most 6 h of raw samples per call (ask for minute or hour resolution)");
    }
    if (res == kMinuteMs && to_ms - from_ms > kMaxMinuteRangeMs) {
        invalid("trends: at most 31 days of minutes per call (ask for hour resolution)");
    }
    return read("trends: list " + quoted(dispenser), [&](sql::Db& db) {
        std::vector<TrendPoint> out;
        sql::Stmt sq(db, "SELECT id FROM trend_series WHERE dispenser = ?");
        sq.bind(1, dispenser);
        if (!sq.step()) return out;
        const std::int64_t series = sq.col_int(0);
        // One read transaction: the three tiers from the same snapshot (a roll-up moves rows between them).
        sql::Txn txn(db, sql::Txn::Kind::kDeferred);
        // (span, bucket) -> aggregate: each tier's rows fold into buckets of max(resolution, its own span).
        std::map<std::pair<TimeMs, TimeMs>, Agg> buckets;
        if (res == 0) {
            sql::Stmt q(db,
                        "SELECT at, mass_g, hopper_g, online FROM trend_raw WHERE series = ? AND at >= ? AND at < ? "
                        "ORDER BY at");
            q.bind_all(series, from_ms, to_ms);
            while (q.step()) {
                const TimeMs at = q.col_int(0);
                out.push_back(
                    to_point(at, 0, Agg::of_sample(at, q.col_opt_double(1), q.col_opt_double(2), q.col_int(3) != 0)));
            }
        } else {
            // The raw tier at minute resolution or coarser: its whole minutes from the summary (trend_raw_minute, 60
            // rows for the last hour), the partial minutes at the range's two ends from the samples themselves.
            // Before, every raw sample of the range was read (18,000 rows for the last hour at 5 Hz): the slowest
            // query of bench_store's year (p99 24 to 50 ms under load). Measured before that, the same samples
            // grouped in SQL ("USE TEMP B-TREE FOR GROUP BY" in EXPLAIN QUERY PLAN) were slower again than folding
            // them here in time order (6 to 12 ms of CPU against 4.5 ms).
            const TimeMs lo = std::min(to_ms, floor_to(from_ms + kMinuteMs - 1, kMinuteMs));  // first whole minute
            const TimeMs hi = std::max(lo, floor_to(to_ms, kMinuteMs));                       // end of the last one
            sql::Stmt q(db,
                        "SELECT at, mass_g, hopper_g, online FROM trend_raw WHERE series = ? AND at >= ? AND at < ? "
                        "ORDER BY at");
            auto fold_samples = [&](TimeMs a, TimeMs b) {
                if (a >= b) return;
                q.reset();
                q.bind_all(series, a, b);
                Agg* cur = nullptr;  // the bucket being filled: looked up once per bucket, not once per row
                TimeMs cur_bucket = 0;
                while (q.step()) {
                    const TimeMs at = q.col_int(0);
                    const TimeMs bucket = floor_to(at, res);
                    if (cur == nullptr || bucket != cur_bucket) {
                        cur = &buckets[{bucket, res}];
                        cur_bucket = bucket;
                    }
                    cur->merge(Agg::of_sample(at, q.col_opt_double(1), q.col_opt_double(2), q.col_int(3) != 0));
                }
            };
            fold_samples(from_ms, lo);
            if (lo < hi) {
                sql::Stmt sm(db, std::string("SELECT ") + kAggColumns +
                                     " FROM trend_raw_minute WHERE series = ? AND bucket >= ? AND bucket < ?");
                sm.bind_all(series, lo, hi);
                while (sm.step()) buckets[{floor_to(sm.col_int(0), res), res}].merge(read_agg(sm));
            }
            fold_samples(hi, to_ms);
        }
        for (const auto& [table, span] : {std::pair{"trend_minute", kMinuteMs}, std::pair{"trend_hour", kHourMs}}) {
            const TimeMs eff = std::max(res, span);
            // Buckets that overlap the range: those that start up to one span before it as well.
            sql::Stmt q(db, std::string("SELECT ") + kAggColumns + " FROM " + table +
                                " WHERE series = ? AND bucket > ? AND bucket < ? ORDER BY bucket");
            q.bind_all(series, from_ms - span, to_ms);
            while (q.step()) buckets[{floor_to(q.col_int(0), eff), eff}].merge(read_agg(q));
        }
        txn.commit();
        for (const auto& [key, a] : buckets) out.push_back(to_point(key.first, key.second, a));
        std::stable_sort(out.begin(), out.end(), [](const TrendPoint& a, const TrendPoint& b) {
            return a.at_ms != b.at_ms ? a.at_ms < b.at_ms : a.span_ms > b.span_ms;
        });
        return out;
    });
}

}  // namespace feeder::store
