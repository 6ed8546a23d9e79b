// MealScheduler: a due meal is claimed once, planned typed, dosed through the dispatcher, completed; pauses and holds.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <future>
#include <memory>
#include <thread>
#include <variant>

#include "feeder/service/meal_scheduler.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using namespace feeder::service::testing;

class SchedulerTest : public ::testing::Test {
protected:
    SchedulerTest() { dispatcher.set_link(&link); }
    void all_online() {
        Outbox out;
        const auto f = editor.farm();
        for (const char* bus : {"line-a", "line-b"})
            for (int u = 1; u <= 3; ++u) units.on_state(*f, ready_unit(bus, u), out);
    }
    std::vector<store::MealRunRecord> meals(const std::string& pond) {
        store::MealFilter f;
        f.pond = pond;
        return store->list_meal_runs(f, 50).items;
    }
    // Every command so far delivered, each result routed as the core does.
    void deliver_all(Outbox& out) {
        for (const auto& r : link.sent)
            if (auto c = dispatcher.on_result(result_of(r), out); c && c->dose.meal_run)
                scheduler.finish_meal_if_done(*c->dose.meal_run, out);
    }

    FarmDir dir;
    std::unique_ptr<store::Store> store = store::Store::open(dir.db().string());
    FarmClock clock = FarmClock::manual(local("2026-12-14T05:50"));
    FakeLink link;
    FarmEditor editor{*store, clock, dir.config(), false};
    LiveUnits units{*store, clock};
    DoseDispatcher dispatcher{*store, clock, {}};
    MealScheduler scheduler{*store, clock, editor, units, dispatcher, {}};
};

TEST_F(SchedulerTest, NothingRunsBeforeTheStart) {
    all_online();
    Outbox out;
    clock.set_ms(local("2026-12-14T06:00") + 500);
    scheduler.tick(out);
    EXPECT_TRUE(link.sent.empty());
    EXPECT_FALSE(scheduler.started());
}

TEST_F(SchedulerTest, ADueMealIsDosedAsPlannedAndDoneWhenEveryDoseIs) {
    all_online();
    Outbox out;
    scheduler.start(out);
    scheduler.tick(out);
    EXPECT_TRUE(link.sent.empty()) << "nothing is due at 05:50";
    clock.set_ms(local("2026-12-14T06:00") + 500);
    scheduler.tick(out);
    ASSERT_FALSE(link.sent.empty());
    const auto runs = meals("pond-a");
    ASSERT_EQ(runs.size(), 1u);
    EXPECT_EQ(runs[0].status, store::MealStatus::kRunning);
    double sent_g = 0;
    for (const auto& r : link.sent)
        if (r.bus == "line-a") sent_g += r.target_mg / 1000.0;
    EXPECT_NEAR(sent_g, runs[0].planned_g, 0.01) << "the doses are the plan";
    EXPECT_EQ(scheduler.counters().fired, 2u) << "both ponds";
    const auto n = link.sent.size();
    scheduler.tick(out);
    EXPECT_EQ(link.sent.size(), n) << "claimed once";
    deliver_all(out);
    EXPECT_EQ(meals("pond-a")[0].status, store::MealStatus::kDone);
    EXPECT_EQ(meals("pond-b")[0].status, store::MealStatus::kDone);
    int meal_messages = 0;
    for (const auto& m : out.take()) meal_messages += std::holds_alternative<MealMessage>(m);
    EXPECT_GE(meal_messages, 4) << "running and done, per pond";
}

// Issue 16 (a): the tick after 06:00 comes 30 farm minutes late (a starved executor); the farm's policy is
// skip, yet the gateway was running at 06:00, so the meal is dispatched, not marked missed.
TEST_F(SchedulerTest, ALateTickStillDispatchesAMealInsideItsWindow) {
    all_online();
    Outbox out;
    scheduler.start(out);
    scheduler.tick(out);
    clock.set_ms(local("2026-12-14T06:30"));
    scheduler.tick(out);
    ASSERT_FALSE(link.sent.empty()) << "the meal is dispatched late";
    const auto runs = meals("pond-a");
    ASSERT_EQ(runs.size(), 1u);
    EXPECT_EQ(runs[0].status, store::MealStatus::kRunning) << runs[0].reason;
}

TEST_F(SchedulerTest, APausedPondSkipsItsMealAndThePauseIsKept) {
    all_online();
    EXPECT_TRUE(scheduler.set_paused("pond-b", true, "harvest"));
    EXPECT_FALSE(scheduler.set_paused("pond-b", true, "harvest")) << "already so";
    Outbox out;
    scheduler.start(out);
    clock.set_ms(local("2026-12-14T06:00") + 500);
    scheduler.tick(out);
    EXPECT_EQ(meals("pond-b")[0].status, store::MealStatus::kSkipped);
    EXPECT_EQ(meals("pond-a")[0].status, store::MealStatus::kRunning);
    for (const auto& r : link.sent) EXPECT_EQ(r.bus, "line-a");
    MealScheduler again{*store, clock, editor, units, dispatcher, {}};
    EXPECT_TRUE(again.runtime("pond-b").paused);
    EXPECT_EQ(again.runtime("pond-b").paused_reason, "harvest");
    EXPECT_FALSE(again.runtime("pond-a").paused);
}

// Issue 16, item 4: a pause or resume answers while the scheduler is busy (its run lock held, as across a tick,
// reading the switches all along), and a pause waiting for its commit (the disk held by another connection) holds
// none of the scheduler's reads up: the switches are an immutable copy read without a lock.
TEST_F(SchedulerTest, APauseAnswersWhileTheSchedulerIsBusyAndNeverHoldsItUp) {
    using namespace std::chrono_literals;
    all_online();
    Outbox out;
    scheduler.start(out);
    std::promise<void> entered, release;
    std::atomic<bool> saw_pause{false};
    auto busy = std::async(std::launch::async, [&] {
        scheduler.exclusive([&] {
            entered.set_value();
            const auto done = release.get_future();
            while (done.wait_for(1ms) == std::future_status::timeout)
                if (scheduler.runtime("pond-b").paused) saw_pause = true;
        });
    });
    entered.get_future().wait();
    auto pause = std::async(std::launch::async, [&] { return scheduler.set_paused("pond-b", true, "harvest"); });
    const bool answered = pause.wait_for(2s) == std::future_status::ready;
    const auto t0 = std::chrono::steady_clock::now();
    while (!saw_pause && std::chrono::steady_clock::now() - t0 < 2s) std::this_thread::sleep_for(1ms);
    release.set_value();
    busy.get();
    ASSERT_TRUE(answered) << "the pause waited for the busy scheduler";
    EXPECT_TRUE(pause.get());
    EXPECT_TRUE(saw_pause) << "the busy scheduler sees the pause at once";

    auto lock = std::make_unique<WriteLockHolder>(dir.db().string());
    auto pausing = std::async(std::launch::async, [&] { return scheduler.set_paused("pond-a", true, "storm"); });
    auto reads = std::async(std::launch::async, [&] {
        std::this_thread::sleep_for(200ms);  // the pause is in its commit by now
        const bool paused = scheduler.runtime("pond-a").paused;
        scheduler.resume_due(clock.now_ms());  // what every tick asks first
        return paused;
    });
    const bool read_in_time = reads.wait_for(2s) == std::future_status::ready;
    EXPECT_NE(pausing.wait_for(0ms), std::future_status::ready) << "the pause is durable only after its commit";
    lock->release();
    ASSERT_TRUE(read_in_time) << "the scheduler's reads waited for a pause's commit";
    EXPECT_TRUE(reads.get());
    EXPECT_TRUE(pausing.get());
    MealScheduler again{*store, clock, editor, units, dispatcher, {}};
    EXPECT_TRUE(again.runtime("pond-a").paused) << "stored";
    EXPECT_EQ(again.runtime("pond-a").paused_reason, "storm");
    EXPECT_TRUE(again.runtime("pond-b").paused);
}

TEST_F(SchedulerTest, StopAllPausesEveryPondOnce) {
    const auto paused = scheduler.pause_all(*editor.farm(), "stop-all: storm");
    EXPECT_EQ(paused, (std::vector<std::string>{"pond-a", "pond-b"}));
    EXPECT_TRUE(scheduler.pause_all(*editor.farm(), "again").empty());
}

TEST_F(SchedulerTest, LowOxygenHoldsTheMeal) {
    all_online();
    store::NewObservation o;
    o.pond = "pond-a";
    o.kind = "do_mg_l";
    o.value = 2.5;
    o.at_ms = clock.now_ms();
    o.source = "test";
    o.by = "test";
    store->add_observation(o);
    Outbox out;
    scheduler.start(out);
    clock.set_ms(local("2026-12-14T06:00") + 500);
    scheduler.tick(out);
    EXPECT_EQ(meals("pond-a")[0].status, store::MealStatus::kHeld);
    EXPECT_EQ(scheduler.counters().held, 1u);
    for (const auto& r : link.sent) EXPECT_EQ(r.bus, "line-b");
}

TEST_F(SchedulerTest, APreviewDosesNothing) {
    all_online();
    const auto plan = scheduler.preview(*editor.farm(), "pond-a", *farm::parse_date("2026-12-14"));
    EXPECT_EQ(plan.pond, "pond-a");
    EXPECT_FALSE(plan.meals.empty());
    EXPECT_TRUE(link.sent.empty());
    EXPECT_TRUE(meals("pond-a").empty());
}

}  // namespace
}  // namespace feeder::service
