// The raw tier's minute summary (migration 10): minute and hour views of raw time read as the samples folded by hand.
#include <cmath>
#include <map>
#include <random>

#include "feeder/store/migrations.hpp"
#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

constexpr TimeMs kMinMs = 60'000;
constexpr TimeMs kBase = kT0 / 3'600'000 * 3'600'000;  // an hour boundary

struct Folded {
    std::int64_t n = 0, online_n = 0;
    double mass_sum = 0, mass_min = 1e300, mass_max = -1e300;
    TimeMs hopper_at = -1;
    double hopper_last = 0;
};

// The raw samples of [from, to) folded into buckets of span_ms, as list_trend must give them.
std::map<TimeMs, Folded> fold(const std::vector<TrendPoint>& raw, TimeMs span_ms) {
    std::map<TimeMs, Folded> out;
    for (const auto& p : raw) {
        Folded& f = out[p.at_ms / span_ms * span_ms];
        ++f.n;
        f.online_n += p.online_share > 0.5 ? 1 : 0;
        f.mass_sum += *p.mass_g;
        f.mass_min = std::min(f.mass_min, *p.mass_g);
        f.mass_max = std::max(f.mass_max, *p.mass_g);
        if (p.hopper_g && p.at_ms >= f.hopper_at) {
            f.hopper_at = p.at_ms;
            f.hopper_last = *p.hopper_g;
        }
    }
    return out;
}

void expect_same(const std::vector<TrendPoint>& got, const std::map<TimeMs, Folded>& want, TimeMs span_ms) {
    ASSERT_EQ(got.size(), want.size());
    auto w = want.begin();
    for (const auto& p : got) {
        SCOPED_TRACE("bucket at " + std::to_string(p.at_ms));
        EXPECT_EQ(p.at_ms, w->first);
        EXPECT_EQ(p.span_ms, span_ms);
        EXPECT_EQ(p.samples, w->second.n);
        EXPECT_NEAR(*p.mass_g, w->second.mass_sum / static_cast<double>(w->second.n), 1e-9);
        EXPECT_NEAR(*p.mass_min_g, w->second.mass_min, 1e-9);
        EXPECT_NEAR(*p.mass_max_g, w->second.mass_max, 1e-9);
        EXPECT_NEAR(p.online_share, static_cast<double>(w->second.online_n) / static_cast<double>(w->second.n), 1e-9);
        ASSERT_TRUE(p.hopper_g);
        EXPECT_NEAR(*p.hopper_g, w->second.hopper_last, 1e-9);
        ++w;
    }
}

// Samples at irregular times (some without a hopper reading, some repeated, some late, out of order, across
// batches): every minute and hour view, aligned or not, equals the raw samples folded here.
TEST_F(StoreTest, RawTierMinuteViewsEqualTheSamplesFolded) {
    auto store = open();
    std::mt19937 rng(7);
    std::uniform_int_distribution<int> jitter(0, 900);
    for (TimeMs t = kBase; t < kBase + 40 * kMinMs; t += 1000) {
        const TimeMs at = t + jitter(rng);
        const double mass = static_cast<double>(at % 977) / 10.0;
        const std::optional<double> hopper =
            (at / 1000) % 5 == 0 ? std::nullopt : std::optional<double>(5000.0 - static_cast<double>(at % 1000));
        ASSERT_TRUE(store->record_state({"D1", at, hopper, mass, (at / 1000) % 3 != 0}));
        if ((at / 1000) % 17 == 0) ASSERT_TRUE(store->record_state({"D1", at, 1.0, 999.0, true}));  // repeated: ignored
        if ((at / 1000) % 200 == 0) store->flush();                                                 // another batch
    }
    // late, for minute 3, after minute 39's samples
    ASSERT_TRUE(store->record_state({"D1", kBase + 3 * kMinMs + 999, 4321.0, 0.5, true}));
    store->flush();

    const std::pair<TimeMs, TimeMs> ranges[] = {
        {kBase, kBase + 40 * kMinMs},                             // aligned
        {kBase + 12'345, kBase + 17 * kMinMs + 4'321},            // both ends in a minute
        {kBase + 5 * kMinMs + 100, kBase + 5 * kMinMs + 40'000},  // within one minute
        {kBase + 59 * 1000, kBase + 2 * kMinMs},                  // one partial, one whole
    };
    for (const auto& [from, to] : ranges) {
        SCOPED_TRACE("range " + std::to_string(from - kBase) + " .. " + std::to_string(to - kBase));
        const auto raw = store->list_trend("D1", from, to, TrendResolution::kRaw);
        ASSERT_FALSE(raw.empty());
        expect_same(store->list_trend("D1", from, to, TrendResolution::kMinute), fold(raw, kMinMs), kMinMs);
        expect_same(store->list_trend("D1", from, to, TrendResolution::kHour), fold(raw, 3'600'000), 3'600'000);
    }

    // Rolled into minutes up to 20 minutes in: the summary of those minutes goes with their samples (every sample
    // still counted once), the rest still reads as its samples.
    store->compact_trends(kBase + 20 * kMinMs + 3'600'000);
    std::int64_t total = 0;
    for (const auto& p : store->list_trend("D1", kBase, kBase + 40 * kMinMs, TrendResolution::kMinute))
        total += p.samples;
    const auto left = store->list_trend("D1", kBase + 20 * kMinMs, kBase + 40 * kMinMs, TrendResolution::kRaw);
    std::int64_t rolled = 0;
    for (const auto& p : store->list_trend("D1", kBase, kBase + 20 * kMinMs, TrendResolution::kRaw)) {
        EXPECT_EQ(p.span_ms, kMinMs) << "no raw sample left before the roll-up's mark";
        rolled += p.samples;
    }
    EXPECT_EQ(total, rolled + static_cast<std::int64_t>(left.size()));
    expect_same(store->list_trend("D1", kBase + 20 * kMinMs, kBase + 40 * kMinMs, TrendResolution::kMinute),
                fold(left, kMinMs), kMinMs);
}

// An existing database's raw rows get their summary when migration 10 runs.
TEST_F(StoreTest, MigrationTenSummarisesTheRawRowsThere) {
    {
        sql::Db db = sql::Db::open(tmp.file());
        migrate(db, 9);
        db.exec("INSERT INTO trend_series (id, dispenser) VALUES (1, 'D1')");
        for (int i = 0; i < 300; ++i) {
            db.exec("INSERT INTO trend_raw (series, at, mass_g, hopper_g, online) VALUES (1, " +
                    std::to_string(kBase + i * 1000) + ", " + std::to_string(i % 10) + ", " +
                    (i % 7 == 0 ? std::string("NULL") : std::to_string(3000 - i)) + ", 1)");
        }
    }
    auto store = open();
    const auto raw = store->list_trend("D1", kBase, kBase + 5 * kMinMs, TrendResolution::kRaw);
    ASSERT_EQ(raw.size(), 300u);
    expect_same(store->list_trend("D1", kBase, kBase + 5 * kMinMs, TrendResolution::kMinute), fold(raw, kMinMs),
                kMinMs);
}

}  // namespace
}  // namespace feeder::store::test
