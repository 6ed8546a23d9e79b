// Issue 16: dose results by group commit: the core never waits for their fsync, reports them only once committed, once each.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <functional>
#include <future>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <variant>
#include <vector>

#include "../kill_child.hpp"
#include "feeder/service/core.hpp"
#include "feeder/service/dose_dispatcher.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using namespace feeder::service::testing;
using Clock = std::chrono::steady_clock;

// The core's thread as the test drives it: posted functions wait here until the test runs them.
class ManualExecutor {
public:
    void post(std::function<void()> f) {
        {
            std::lock_guard<std::mutex> g(mu_);
            q_.push_back(std::move(f));
        }
        cv_.notify_all();
    }
    // Runs what is queued (and what that queues) until nothing is left; returns how many ran.
    int run() {
        int n = 0;
        for (;;) {
            std::function<void()> f;
            {
                std::lock_guard<std::mutex> g(mu_);
                if (q_.empty()) return n;
                f = std::move(q_.front());
                q_.pop_front();
            }
            f();
            ++n;
        }
    }
    bool wait_for_post(std::chrono::milliseconds timeout) {
        std::unique_lock<std::mutex> lock(mu_);
        return cv_.wait_for(lock, timeout, [&] { return !q_.empty(); });
    }
    std::size_t queued() {
        std::lock_guard<std::mutex> g(mu_);
        return q_.size();
    }

private:
    std::mutex mu_;
    std::condition_variable cv_;
    std::deque<std::function<void()>> q_;
};

constexpr int kBurst = 500;

// kBurst doses as the previous meal of other ponds left them: sent, on line-x, each waiting for its result.
std::vector<store::DoseRecord> sent_doses(store::Store& s, TimeMs at_ms) {
    std::vector<std::future<store::DoseRecord>> made;
    for (int i = 0; i < kBurst; ++i) {
        store::NewDose d;
        d.pond = "pond-x" + std::to_string(i / 20);
        d.zone = d.pond + "-z";
        d.dispenser = "x-" + std::to_string(i);
        d.bus = "line-x" + std::to_string(i / 50);
        d.unit_id = 1 + i % 50;
        d.target_g = 100 + i % 7;
        d.controller = "fuzzy";
        d.requested_by = "scheduler";
        d.created_at_ms = at_ms;
        d.local_day = "2026-12-14";
        auto p = std::make_shared<std::promise<store::DoseRecord>>();
        made.push_back(p->get_future());
        s.create_dose_async(d, [p, &s, at_ms](const store::DoseRecord* r, const std::exception_ptr& e) {
            if (e) return p->set_exception(e);
            s.mark_sent_async(r->id, at_ms + 1);
            p->set_value(*r);
        });
    }
    std::vector<store::DoseRecord> out;
    for (auto& f : made) out.push_back(f.get());
    s.flush();
    return out;
}

bus::DoseResultMsg delivered_result(const store::DoseRecord& d) {
    bus::DoseResultMsg m;
    m.bus = d.bus;
    m.unit = d.unit_id;
    m.dose_id = d.id;
    m.journal_sequence = 1;
    m.target_mg = static_cast<std::int32_t>(d.target_g * 1000);
    m.delivered_mg = m.target_mg + 40;
    m.status = proto::dose_status::kDelivered;
    return m;
}

class ResultCommitTest : public ::testing::Test {
protected:
    ResultCommitTest() {
        CoreOptions o;
        o.config_path = farm.config();
        o.data_dir = farm.dir / "data";
        o.clock = clock;
        core = std::make_unique<GatewayCore>(o);
        core->set_link(&link);
        core->set_stream([this](const nlohmann::json& m) {
            std::lock_guard<std::mutex> g(seen_mu);
            seen.push_back(m);
        });
        core->set_executor([this](std::function<void()> f) { exec.post(std::move(f)); });
    }
    ~ResultCommitTest() override { core->set_executor({}); }
    // Stream "dose" messages of a final dose, by id.
    std::map<std::uint32_t, int> final_dose_messages() {
        std::lock_guard<std::mutex> g(seen_mu);
        std::map<std::uint32_t, int> n;
        for (const auto& m : seen) {
            if (m.value("type", "") != "dose") continue;
            const std::string st = m["data"].value("status", "");
            if (st == "delivered" || st == "aborted" || st == "failed" || st == "lost")
                ++n[m["data"]["id"].get<std::uint32_t>()];
        }
        return n;
    }
    // Stream "meal" messages saying done, by meal id.
    std::map<std::int64_t, int> meal_done_messages() {
        std::lock_guard<std::mutex> g(seen_mu);
        std::map<std::int64_t, int> n;
        for (const auto& m : seen)
            if (m.value("type", "") == "meal" && m["data"].value("status", "") == "done")
                ++n[m["data"]["id"].get<std::int64_t>()];
        return n;
    }
    // Every unit ready, the 06:00 meals fired; each of their doses delivered. The results are queued and
    // flushed once: what the core's thread does with them is the caller's to run.
    void early_meals_delivered() {
        for (const char* bus : {"line-a", "line-b"})
            for (int u = 1; u <= 3; ++u) core->on_unit_state(ready_unit(bus, u));
        core->start();
        clock.set_ms(local("2026-12-14T06:00") + 500);
        core->tick();
        exec.run();
        ASSERT_FALSE(link.sent.empty());
        const auto sent = link.sent;
        for (const auto& r : sent) core->on_dose_result(result_of(r));
        core->store().flush();
    }

    FarmDir farm;
    FarmClock clock = FarmClock::manual(local("2026-12-14T05:50"));
    FakeLink link;
    ManualExecutor exec;
    std::mutex seen_mu;
    std::vector<nlohmann::json> seen;
    std::unique_ptr<GatewayCore> core;
};

// A farm-wide meal end: 500 results arrive at once while the disk is slow (the write lock held by another
// connection). The core's thread takes all 500 without waiting for any commit; nothing is reported as stored
// before its batch committed; the next meal's commands go out before the core has even processed the burst's
// effects; then every result is reported once, and a repeat of all 500 changes nothing and reports nothing.
TEST_F(ResultCommitTest, ABurstOfResultsDoesNotHoldTheCoreAndIsReportedOnceCommitted) {
    for (const char* bus : {"line-a", "line-b"})
        for (int u = 1; u <= 3; ++u) core->on_unit_state(ready_unit(bus, u));
    core->start();
    core->tick();
    exec.run();
    ASSERT_TRUE(link.sent.empty()) << "nothing is due at 05:50";
    const auto burst = sent_doses(core->store(), local("2026-12-14T05:00"));
    std::set<std::uint32_t> burst_ids;
    for (const auto& d : burst) burst_ids.insert(d.id);

    auto lock = std::make_unique<WriteLockHolder>((farm.dir / "data" / "gateway.db").string());
    // On a thread of its own only so that a core that does wait (the old way: 500 fsyncs in a row) fails the test
    // instead of hanging it; the core's calls are never concurrent here.
    auto taken = std::async(std::launch::async, [&] {
        const auto t0 = Clock::now();
        for (const auto& d : burst) core->on_dose_result(delivered_result(d));
        return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    });
    const bool in_time = taken.wait_for(std::chrono::seconds(3)) == std::future_status::ready;
    if (!in_time) lock->release();  // let a waiting core go on, so the test ends
    ASSERT_TRUE(in_time) << "the core waited for the results' commit with the writer held";
    const double burst_ms = taken.get();
    RecordProperty("burst_500_results_ms", std::to_string(burst_ms));
    EXPECT_LT(burst_ms, 2000.0) << "500 results took " << burst_ms << " ms of the core's thread";

    // Held: nothing of the burst is stored yet, so nothing is reported as such.
    EXPECT_TRUE(final_dose_messages().empty());
    EXPECT_EQ(exec.run(), 0) << "no result handed over before its commit";
    EXPECT_EQ(core->store().get_dose(burst.front().id)->status, store::DoseStatus::kSent);
    EXPECT_EQ(core->store().get_dose(burst.back().id)->status, store::DoseStatus::kSent);

    // The disk is back. The core's next call is the tick of the 06:00 meals: it runs at once (its doses are created
    // in the batch after the burst's, one commit later), and its commands go out before the core has processed the
    // burst's effects, which wait on the core's queue behind it.
    lock->release();
    clock.set_ms(local("2026-12-14T06:00") + 500);
    const auto t0 = Clock::now();
    core->tick();
    const double tick_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    RecordProperty("tick_after_burst_ms", std::to_string(tick_ms));
    EXPECT_LT(tick_ms, 3000.0);
    std::size_t meal_commands = 0;
    for (const auto& r : link.sent) meal_commands += burst_ids.count(r.dose_id) == 0 ? 1 : 0;
    EXPECT_GT(meal_commands, 0u) << "the 06:00 meals went out";
    EXPECT_TRUE(final_dose_messages().empty()) << "the burst's effects are still queued on the core's thread";
    for (const auto& d : burst) EXPECT_EQ(core->store().get_dose(d.id)->status, store::DoseStatus::kDelivered);

    // The core's thread gets to the burst: one hand-over (or a few) for 500 results, each reported once.
    core->store().flush();
    const int handovers = exec.run();
    EXPECT_GE(handovers, 1);
    EXPECT_LE(handovers, 20) << "one wake per committed batch, not one per result";
    auto finals = final_dose_messages();
    for (const auto id : burst_ids) EXPECT_EQ(finals[id], 1) << "dose " << id;

    // Every bridge repeats its result: stored once already, nothing changes and nothing is reported again.
    for (const auto& d : burst) core->on_dose_result(delivered_result(d));
    core->store().flush();
    exec.run();
    finals = final_dose_messages();
    for (const auto id : burst_ids) EXPECT_EQ(finals[id], 1) << "dose " << id << " reported twice";
    for (const auto& d : burst) {
        const auto rec = core->store().get_dose(d.id);
        ASSERT_TRUE(rec);
        EXPECT_EQ(rec->status, store::DoseStatus::kDelivered);
        EXPECT_NEAR(*rec->delivered_g, d.target_g + 0.04, 1e-9);
    }
}

// The meal's own results through the same path: the meal ends once, after its last dose's commit.
TEST_F(ResultCommitTest, AMealEndsOnceItsResultsAreCommitted) {
    ASSERT_NO_FATAL_FAILURE(early_meals_delivered());
    exec.run();
    core->store().flush();
    exec.run();  // the meals' own writes
    const auto meals = core->list_meals(api::ListQuery{})["items"];
    ASSERT_FALSE(meals.empty());
    for (const auto& m : meals) EXPECT_EQ(m["status"], "done") << m.dump();
    const auto meal_done = meal_done_messages();
    EXPECT_EQ(meal_done.size(), meals.size());
    for (const auto& [id, n] : meal_done) EXPECT_EQ(n, 1) << "meal " << id << " reported done twice";
}

// Issue 16, item 4: a meal's outcome is queued on the store's group commit like its results. With the disk held,
// the core's thread takes the meals' ends without waiting; nothing says a meal is done before its commit; after it,
// each meal is done and reported once.
TEST_F(ResultCommitTest, AMealsOutcomeDoesNotHoldTheCoreAndIsReportedOnceCommitted) {
    // the results are committed; their hand-over waits on the core's thread
    ASSERT_NO_FATAL_FAILURE(early_meals_delivered());

    auto lock = std::make_unique<WriteLockHolder>((farm.dir / "data" / "gateway.db").string());
    auto ran = std::async(std::launch::async, [&] { return exec.run(); });
    const bool in_time = ran.wait_for(std::chrono::seconds(3)) == std::future_status::ready;
    if (!in_time) lock->release();
    ASSERT_TRUE(in_time) << "the core's thread waited for a meal outcome's commit with the writer held";
    EXPECT_GE(ran.get(), 1);
    EXPECT_TRUE(meal_done_messages().empty()) << "no meal reported done before its outcome committed";
    auto meals = core->list_meals(api::ListQuery{})["items"];
    ASSERT_FALSE(meals.empty());
    for (const auto& m : meals) EXPECT_EQ(m["status"], "running") << m.dump();

    lock->release();
    for (int i = 0; i < 3; ++i) {  // the outcomes' batch, then what it queued
        core->store().flush();
        exec.run();
    }
    meals = core->list_meals(api::ListQuery{})["items"];
    for (const auto& m : meals) EXPECT_EQ(m["status"], "done") << m.dump();
    const auto done = meal_done_messages();
    EXPECT_EQ(done.size(), meals.size());
    for (const auto& [id, n] : done) EXPECT_EQ(n, 1) << "meal " << id << " reported done twice";
}

// What the child reports: a dose it was told is stored (its result's Completed, handed over after the commit).
struct Ack {
    std::uint32_t id;
    std::int32_t delivered_mg;
};

// The gateway's result path in a child: doses created and sent, results queued, and each result acknowledged on
// the pipe as soon as take_results hands it over, on a thread of its own as the core's would be.
[[noreturn]] void result_child(const std::string& db, int fd, int round) {
    try {
        auto s = store::Store::open(db);
        FarmClock clock = FarmClock::manual(local("2026-12-14T06:00"));
        FakeLink link;
        DoseDispatcher dispatcher(*s, clock, {});
        dispatcher.set_link(&link);
        ManualExecutor exec;
        dispatcher.set_wake([&] { exec.post([] {}); });
        std::thread core([&] {
            for (;;) {
                exec.wait_for_post(std::chrono::milliseconds(50));
                exec.run();
                Outbox out;
                for (const auto& c : dispatcher.take_results(out)) {
                    Ack a{c.dose.id, static_cast<std::int32_t>(std::lround(*c.delivered_g * 1000))};
                    if (write(fd, &a, sizeof a) != static_cast<ssize_t>(sizeof a)) _exit(4);
                }
            }
        });
        Outbox out;
        for (std::int64_t n = 0;; ++n) {
            std::vector<store::DoseRecord> wave;
            for (int k = 0; k < 50; ++k) {
                store::NewDose d;
                d.pond = "pond-a";
                d.zone = "a-inlet";
                d.dispenser = "k-" + std::to_string(k);
                d.bus = "line-k";
                d.unit_id = 1 + k;
                d.target_g = 10 + static_cast<double>((n * 50 + k + round) % 90);
                d.controller = "fuzzy";
                d.requested_by = "scheduler";
                d.created_at_ms = local("2026-12-14T06:00");
                d.local_day = "2026-12-14";
                wave.push_back(dispatcher.create_and_send(d, out));
            }
            out.take();
            for (const auto& d : wave) dispatcher.on_result(delivered_result(d), out);
        }
    } catch (...) {
        _exit(3);
    }
}

// kill -9 right after acknowledgements: every result the child was told is stored is there, with its mass, after
// the store is reopened; and no dose was acknowledged twice.
TEST(ResultCommitCrash, AnAcknowledgedResultSurvivesKill9) {
    FarmDir dir;
    const std::string db = dir.db().string();
    std::map<std::uint32_t, std::int32_t> acked;
    for (int round = 0; round < 3; ++round) {
        SCOPED_TRACE("round " + std::to_string(round));
        // Killed right after an acknowledgement: its batch was the last thing the child's writer committed.
        ASSERT_TRUE(feeder::test::kill_child_after<Ack>(
            60 + 40 * static_cast<std::size_t>(round), std::chrono::microseconds(0),
            [&](int fd) { result_child(db, fd, round); },
            [&](const Ack& x) {
                EXPECT_TRUE(acked.emplace(x.id, x.delivered_mg).second) << "dose " << x.id << " acknowledged twice";
            }));

        auto s = store::Store::open(db);
        ASSERT_EQ(s->integrity_check(), "ok");
        for (const auto& [id, mg] : acked) {
            const auto d = s->get_dose(id);
            ASSERT_TRUE(d) << "acknowledged dose " << id << " missing";
            ASSERT_EQ(d->status, store::DoseStatus::kDelivered) << "acknowledged dose " << id;
            EXPECT_NEAR(*d->delivered_g * 1000, mg, 0.5) << "dose " << id;
        }
    }
}

}  // namespace
}  // namespace feeder::service
