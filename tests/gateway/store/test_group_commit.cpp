// Group commit: batches share a commit, a failing write fails only its caller, acknowledged writes survive a kill.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <future>
#include <map>
#include <random>
#include <set>
#include <thread>

#include "../kill_child.hpp"
#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

// Holds the writer in a completion callback until released: whatever is submitted meanwhile goes
// into one batch (the writer takes the whole queue when it is free again).
class WriterHold {
public:
    explicit WriterHold(Store& store) {
        std::promise<void> entered;
        auto in = entered.get_future();
        store.mark_sent_async(0, 0, [this, &entered](const std::exception_ptr&) {
            entered.set_value();
            release_.get_future().wait();
        });
        in.wait();
    }
    void release() { release_.set_value(); }

private:
    std::promise<void> release_;
};

TEST_F(StoreTest, ConcurrentWritersGetEveryIdOnceAndShareCommits) {
    auto store = open();
    constexpr int kThreads = 8, kPerThread = 150;
    std::vector<std::vector<std::uint32_t>> ids(kThreads);
    std::vector<std::thread> threads;
    for (int t = 0; t < kThreads; ++t) {
        threads.emplace_back([&, t] {
            for (int i = 0; i < kPerThread; ++i) {
                NewDose d = dose_template("D" + std::to_string(t));
                d.request_id = "r-" + std::to_string(t) + "-" + std::to_string(i);
                ids[t].push_back(store->create_dose(d).id);
            }
        });
    }
    for (auto& th : threads) th.join();
    std::set<std::uint32_t> all;
    for (const auto& v : ids) all.insert(v.begin(), v.end());
    ASSERT_EQ(all.size(), static_cast<std::size_t>(kThreads * kPerThread));  // exactly once each
    EXPECT_EQ(*all.begin(), 1u);
    EXPECT_EQ(*all.rbegin(), static_cast<std::uint32_t>(kThreads * kPerThread));  // no gap: nothing lost
    const WriterStats s = store->writer_stats();
    EXPECT_EQ(s.jobs, kThreads * kPerThread);
    EXPECT_EQ(s.failed_jobs, 0);
    // Eight callers waiting at once: batches carry several of them, so there are fewer commits than writes.
    EXPECT_LT(s.batches, s.jobs);
    // Each thread's ids grow: a caller's next write is in a later batch than its previous one.
    for (const auto& v : ids) EXPECT_TRUE(std::is_sorted(v.begin(), v.end()));
}

TEST_F(StoreTest, ConcurrentRepeatsOfOneRequestMakeOneDose) {
    auto store = open();
    NewDose d = dose_template();
    d.request_id = "same-key";
    constexpr int kThreads = 8;
    std::vector<CreatedDose> got(kThreads);
    std::vector<std::thread> threads;
    for (int t = 0; t < kThreads; ++t) threads.emplace_back([&, t] { got[t] = store->create_or_get_dose(d); });
    for (auto& th : threads) th.join();
    int created = 0;
    for (const auto& g : got) {
        created += g.created ? 1 : 0;
        EXPECT_EQ(g.dose.id, got[0].dose.id);
    }
    EXPECT_EQ(created, 1);
    EXPECT_EQ(store->list_doses({}, 100).items.size(), 1u);
}

TEST_F(StoreTest, OneFailingWriteInABatchFailsOnlyItsCaller) {
    auto store = open();
    WriterHold hold(*store);
    std::promise<std::uint32_t> first, second;
    std::promise<ErrorCode> unknown, conflicting, bad_meal;
    NewDose a = dose_template("D1");
    a.request_id = "k1";
    store->create_dose_async(a, [&](const DoseRecord* d, const std::exception_ptr& e) {
        first.set_value(e ? 0 : d->id);  // 0: failed, which the test refuses below
    });
    auto code_of = [](std::promise<ErrorCode>& p) {
        return [&p](const std::exception_ptr& e) {
            try {
                if (e) std::rethrow_exception(e);
                p.set_value(ErrorCode::kSql);  // "no error" would be wrong here
            } catch (const StoreError& err) {
                p.set_value(err.code());
            }
        };
    };
    store->mark_sent_async(424242, kT0, code_of(unknown));
    NewDose again = dose_template("D2");
    again.request_id = "k1";  // the key of the dose just before it, in the same uncommitted batch
    store->create_dose_async(again,
                             [&, f = code_of(conflicting)](const DoseRecord*, const std::exception_ptr& e) { f(e); });
    NewDose orphan = dose_template("D3");
    orphan.meal_run = 777;  // no such meal run
    store->create_dose_async(orphan,
                             [&, f = code_of(bad_meal)](const DoseRecord*, const std::exception_ptr& e) { f(e); });
    NewDose b = dose_template("D4");
    store->create_dose_async(
        b, [&](const DoseRecord* d, const std::exception_ptr& e) { second.set_value(e ? 0 : d->id); });
    const WriterStats before = store->writer_stats();
    hold.release();
    store->flush();
    EXPECT_EQ(unknown.get_future().get(), ErrorCode::kNotFound);
    EXPECT_EQ(conflicting.get_future().get(), ErrorCode::kConflict);
    EXPECT_EQ(bad_meal.get_future().get(), ErrorCode::kNotFound);
    const std::uint32_t id1 = first.get_future().get(), id2 = second.get_future().get();
    ASSERT_NE(id1, 0u);
    ASSERT_NE(id2, 0u);
    // The five writes were one batch: one commit for all of them, three failures among them.
    const WriterStats after = store->writer_stats();
    EXPECT_EQ(after.batches - before.batches, 1);
    EXPECT_EQ(after.failed_jobs - before.failed_jobs, 3);
    auto doses = store->list_doses({}, 100).items;
    ASSERT_EQ(doses.size(), 2u);  // the two good ones, whole; nothing of the failed ones
    EXPECT_EQ(store->get_dose(id1)->dispenser, "D1");
    EXPECT_EQ(store->get_dose(id2)->dispenser, "D4");
    EXPECT_EQ(store->find_request("scheduler", "k1")->id, id1);
}

TEST_F(StoreTest, SyncWriteIsCommittedWhenItReturns) {
    auto store = open();
    const auto id = store->create_dose(dose_template()).id;
    // Another connection (as another process would see the file) finds the row at once.
    sql::Db other = sql::Db::open(tmp.file());
    EXPECT_EQ(other.query_int("SELECT count(*) FROM doses WHERE id = " + std::to_string(id)), 1);
    store->complete_dose(id, {DoseStatus::kDelivered, 251.0, "", kT0 + 5, {}, {}});
    EXPECT_EQ(other.query_text("SELECT status FROM doses WHERE id = " + std::to_string(id)), "delivered");
}

TEST_F(StoreTest, AsyncLifecycleEndsAsTheSyncOne) {
    auto store = open();
    std::promise<Completion> done;
    store->create_dose_async(dose_template(), [&](const DoseRecord* d, const std::exception_ptr& e) {
        ASSERT_FALSE(e);
        const std::uint32_t id = d->id;
        // Submitted from the writer's callback: into the next batch, in this order.
        store->mark_sent_async(id, kT0 + 1);
        store->mark_running_async(id, kT0 + 2);
        store->update_progress_async(id, 100.0);
        store->complete_dose_async(id, {DoseStatus::kDelivered, 250.5, "", kT0 + 3, {}, {}},
                                   [&](const Completion* c, const std::exception_ptr& e2) {
                                       ASSERT_FALSE(e2);
                                       done.set_value(*c);
                                   });
    });
    const Completion c = done.get_future().get();
    EXPECT_EQ(c.outcome, CompleteOutcome::kApplied);
    const DoseRecord d = *store->get_dose(c.dose.id);
    EXPECT_EQ(d.status, DoseStatus::kDelivered);
    EXPECT_EQ(d.sent_at_ms, kT0 + 1);
    EXPECT_EQ(d.started_at_ms, kT0 + 2);
    EXPECT_DOUBLE_EQ(*d.error_g, 0.5);
    // What the completion reported is what the row holds.
    EXPECT_EQ(c.dose.started_at_ms, d.started_at_ms);
    EXPECT_DOUBLE_EQ(*c.dose.error_g, *d.error_g);
    EXPECT_EQ(c.dose.finished_at_ms, d.finished_at_ms);
}

// ---- trends ------------------------------------------------------------------------------------

constexpr TimeMs kMin = 60'000, kHour = 3'600'000, kDay = 86'400'000;
constexpr TimeMs kStart = kT0 / kHour * kHour;  // an hour boundary, so buckets are easy to count

// How many points of a list are raw samples (span 0), not aggregates.
std::size_t raw_points(const std::vector<TrendPoint>& v) {
    return static_cast<std::size_t>(
        std::count_if(v.begin(), v.end(), [](const TrendPoint& p) { return p.span_ms == 0; }));
}

// One sample a second for `seconds`; mass = the minute's index, hopper falls by 1 g a sample.
void record_seconds(Store& store, const std::string& dispenser, TimeMs from, int seconds) {
    for (int s = 0; s < seconds; ++s) {
        const TimeMs at = from + s * 1000LL;
        const TimeMs minute_index = (at - kStart) / kMin;
        const auto minute = static_cast<double>(minute_index);
        ASSERT_TRUE(store.record_state({dispenser, at, 10'000.0 - s, minute + (s % 2 == 0 ? 0.5 : -0.5), s % 4 != 0}));
    }
}

TEST_F(StoreTest, TrendRollsRawIntoMinutesThenHoursThenDropsThem) {
    auto store = open();
    record_seconds(*store, "D1", kStart, 3 * 3600);
    store->flush();
    // Every sample counted once, whichever tier (the writer rolls up on its own too).
    std::int64_t counted = 0;
    for (const auto& p : store->list_trend("D1", kStart, kStart + 3 * kHour, TrendResolution::kMinute))
        counted += p.samples;
    EXPECT_EQ(counted, 3 * 3600);
    store->compact_trends(kStart + 3 * kHour);
    // A raw view of rolled-up time gets the minutes, never a sample twice.
    auto rolled = store->list_trend("D1", kStart, kStart + 2 * kHour, TrendResolution::kRaw);
    EXPECT_EQ(raw_points(rolled), 0u);
    EXPECT_EQ(rolled.size(), 120u);
    EXPECT_EQ(store->list_trend("D1", kStart + 2 * kHour, kStart + 3 * kHour, TrendResolution::kRaw).size(), 3600u);
    // Minutes made on the fly from raw samples read as the stored ones do (the hopper: the minute's last reading).
    auto fresh = store->list_trend("D1", kStart + 2 * kHour, kStart + 2 * kHour + kMin, TrendResolution::kMinute);
    ASSERT_EQ(fresh.size(), 1u);
    EXPECT_EQ(fresh[0].samples, 60);
    EXPECT_NEAR(*fresh[0].hopper_g, 10'000.0 - (2 * 3600 + 59), 1e-9);
    EXPECT_NEAR(*fresh[0].hopper_min_g, 10'000.0 - (2 * 3600 + 59), 1e-9);
    EXPECT_NEAR(*fresh[0].mass_g, 120.0, 1e-9);
    EXPECT_NEAR(fresh[0].online_share, 0.75, 1e-9);
    auto minutes = store->list_trend("D1", kStart, kStart + 2 * kHour, TrendResolution::kMinute);
    ASSERT_EQ(minutes.size(), 120u);
    for (std::size_t i = 0; i < minutes.size(); ++i) {
        const TrendPoint& p = minutes[i];
        EXPECT_EQ(p.at_ms, kStart + static_cast<TimeMs>(i) * kMin);
        EXPECT_EQ(p.span_ms, kMin);
        EXPECT_EQ(p.samples, 60);
        EXPECT_NEAR(*p.mass_g, static_cast<double>(i), 1e-9);
        EXPECT_NEAR(*p.mass_min_g, static_cast<double>(i) - 0.5, 1e-9);
        EXPECT_NEAR(*p.mass_max_g, static_cast<double>(i) + 0.5, 1e-9);
        EXPECT_NEAR(*p.hopper_g, 10'000.0 - (static_cast<double>(i) * 60 + 59), 1e-9);  // the minute's last
        EXPECT_NEAR(p.online_share, 0.75, 1e-9);
    }
    // A sample arriving late, for a minute already rolled up, is added to it (counted once).
    ASSERT_TRUE(store->record_state({"D1", kStart + 10 * kMin + 500, 1.0, 100.0, true}));
    store->flush();
    auto m10 = store->list_trend("D1", kStart + 10 * kMin, kStart + 11 * kMin, TrendResolution::kMinute);
    ASSERT_EQ(m10.size(), 1u);
    EXPECT_EQ(m10[0].samples, 61);
    store->compact_trends(kStart + 3 * kHour);
    m10 = store->list_trend("D1", kStart + 10 * kMin, kStart + 11 * kMin, TrendResolution::kMinute);
    ASSERT_EQ(m10.size(), 1u);
    EXPECT_EQ(m10[0].samples, 61);
    EXPECT_NEAR(*m10[0].mass_max_g, 100.0, 1e-9);

    // 8 days on: minutes older than 7 days become hours.
    store->compact_trends(kStart + 8 * kDay);
    EXPECT_EQ(raw_points(store->list_trend("D1", kStart, kStart + 3 * kHour, TrendResolution::kRaw)), 0u);
    auto hours = store->list_trend("D1", kStart, kStart + 3 * kHour, TrendResolution::kMinute);
    ASSERT_EQ(hours.size(), 3u);  // only hours are left: the minute view gets them at their span
    std::int64_t total = 0;
    for (std::size_t i = 0; i < hours.size(); ++i) {
        EXPECT_EQ(hours[i].at_ms, kStart + static_cast<TimeMs>(i) * kHour);
        EXPECT_EQ(hours[i].span_ms, kHour);
        total += hours[i].samples;
    }
    EXPECT_EQ(total, 3 * 3600 + 1);  // every sample, the late one included, once
    EXPECT_EQ(hours[0].samples, 3601);
    EXPECT_NEAR(*hours[2].hopper_g, 10'000.0 - (3 * 3600 - 1), 1e-9);

    // 401 days on: dropped.
    store->compact_trends(kStart + 401 * kDay);
    EXPECT_TRUE(store->list_trend("D1", kStart, kStart + 3 * kHour, TrendResolution::kHour).empty());
}

TEST_F(StoreTest, TrendRollUpRunsOnTheSamplesClock) {
    auto store = open();
    record_seconds(*store, "D1", kStart, 2 * 3600);
    record_seconds(*store, "D2", kStart, 60);              // late: behind the samples' clock already
    record_seconds(*store, "D1", kStart + 2 * kHour, 30);  // the clock moves on: a roll-up after D2's rows
    store->flush();
    // However the writer cut the batches, what lies well behind the raw limit was rolled up on its own,
    // for every dispenser.
    EXPECT_EQ(raw_points(store->list_trend("D1", kStart, kStart + 50 * kMin, TrendResolution::kRaw)), 0u);
    EXPECT_EQ(raw_points(store->list_trend("D2", kStart, kStart + kMin, TrendResolution::kRaw)), 0u);
    auto m = store->list_trend("D2", kStart, kStart + kMin, TrendResolution::kMinute);
    ASSERT_EQ(m.size(), 1u);
    EXPECT_EQ(m[0].samples, 60);
    std::int64_t total = 0;
    for (const auto& p : store->list_trend("D1", kStart, kStart + 2 * kHour, TrendResolution::kMinute))
        total += p.samples;
    EXPECT_EQ(total, 2 * 3600);
    EXPECT_EQ(store->list_trend("D1", kStart + 2 * kHour, kStart + 3 * kHour, TrendResolution::kRaw).size(), 30u);
}

TEST_F(StoreTest, TrendRefusesBadInputSayingWhatToFix) {
    auto store = open();
    EXPECT_EQ(expect_store_error([&] { store->record_state({"", kT0, {}, {}, true}); }).code(), ErrorCode::kInvalid);
    auto e = expect_store_error([&] { store->record_state({"D1", kT0, {}, std::nan(""), true}); });
    EXPECT_NE(std::string(e.what()).find("mass_g"), std::string::npos);
    e = expect_store_error([&] { store->list_trend("D1", kT0, kT0 + kDay, TrendResolution::kRaw); });
    EXPECT_NE(std::string(e.what()).find("minute or hour"), std::string::npos);
    EXPECT_EQ(expect_store_error([&] { store->list_trend("D1", kT0, kT0, TrendResolution::kHour); }).code(),
              ErrorCode::kInvalid);
    EXPECT_TRUE(store->list_trend("nobody", kT0, kT0 + kHour, TrendResolution::kRaw).empty());
}

TEST_F(StoreTest, TrendQueueFullDropsAndCounts) {
    StoreOptions o;
    o.trend_queue_max = 10;
    auto store = open(o);
    WriterHold hold(*store);  // nothing drains while we fill the queue
    int accepted = 0;
    for (int i = 0; i < 15; ++i) accepted += store->record_state({"D1", kT0 + i, {}, 1.0, true}) ? 1 : 0;
    hold.release();
    store->flush();
    EXPECT_EQ(accepted, 10);
    EXPECT_EQ(store->writer_stats().trend_dropped, 5);
    EXPECT_EQ(store->list_trend("D1", kT0, kT0 + kMin, TrendResolution::kRaw).size(), 10u);
}

// ---- a kill in the middle of group-committed writes ----------------------------------------------

struct Ack {
    std::int32_t kind;  // 0 dose created, 1 dose delivered, 2 samples flushed up to `value`
    std::int32_t thread;
    std::int64_t value;
};

[[noreturn]] void group_child(const std::string& path, int fd, int round) {
    try {
        auto store = Store::open(path);
        auto ack = [&](Ack a) {
            if (write(fd, &a, sizeof a) != static_cast<ssize_t>(sizeof a)) _exit(4);  // atomic: < PIPE_BUF
        };
        std::vector<std::thread> threads;
        for (int t = 0; t < 4; ++t) {
            threads.emplace_back([&, t] {
                for (std::int64_t n = 0;; ++n) {
                    NewDose d = dose_template("D" + std::to_string(t));
                    d.request_id = "g-" + std::to_string(round) + "-" + std::to_string(t) + "-" + std::to_string(n);
                    const auto id = store->create_dose(d).id;
                    ack({0, t, id});
                    store->mark_sent_async(id, kT0 + 1);
                    store->mark_running_async(id, kT0 + 2);
                    store->complete_dose(id, {DoseStatus::kDelivered, 250.0, "", kT0 + 3, {}, {}});
                    ack({1, t, id});
                }
            });
        }
        // The samples: fire-and-forget, acknowledged only as far as a flush() saw them committed.
        const std::string unit = "U" + std::to_string(round);
        for (std::int64_t s = 1;; ++s) {
            store->record_state({unit, kT0 + s, 5.0, 1.0, true});
            if (s % 500 == 0) {
                store->flush();
                ack({2, round, s});
            }
        }
    } catch (...) {
        _exit(3);
    }
}

TEST_F(StoreTest, SigkilledGroupCommitKeepsEveryAcknowledgedRecord) {
    std::random_device rd;
    const unsigned seed = rd();
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::mt19937 rng(seed);
    std::set<std::int64_t> created, delivered;
    std::map<int, std::int64_t> samples;  // round -> samples acknowledged
    for (int round = 0; round < 3; ++round) {
        SCOPED_TRACE("round " + std::to_string(round));
        // killed at a random point after its first acknowledgement
        ASSERT_TRUE(feeder::test::kill_child_after<Ack>(
            1, std::chrono::microseconds(std::uniform_int_distribution<int>(50'000, 300'000)(rng)),
            [&](int fd) { group_child(tmp.file(), fd, round); },
            [&](const Ack& x) {
                if (x.kind == 0) created.insert(x.value);
                if (x.kind == 1) delivered.insert(x.value);
                if (x.kind == 2) samples[x.thread] = std::max(samples[x.thread], x.value);
            }));

        auto store = open();
        ASSERT_EQ(store->integrity_check(), "ok");
        for (std::int64_t id : created) {
            auto d = store->get_dose(static_cast<std::uint32_t>(id));
            ASSERT_TRUE(d) << "acknowledged dose " << id << " missing";
            if (delivered.count(id)) {
                EXPECT_EQ(d->status, DoseStatus::kDelivered) << "dose " << id;
            }
        }
        const std::int64_t acked = samples[round];
        if (acked > 0) {
            auto rows = store->list_trend("U" + std::to_string(round), kT0 + 1, kT0 + acked + 1, TrendResolution::kRaw);
            EXPECT_EQ(static_cast<std::int64_t>(rows.size()), acked) << "acknowledged samples missing";
        }
    }
    EXPECT_FALSE(created.empty());
    EXPECT_FALSE(delivered.empty());
}

}  // namespace
}  // namespace feeder::store::test
