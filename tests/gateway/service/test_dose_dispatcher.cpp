// DoseDispatcher: a dose is in the store before it goes out, is only ever re-sent with its id, and ends once.
#include <gtest/gtest.h>

#include <variant>

#include "feeder/farm/config.hpp"
#include "feeder/service/dose_dispatcher.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using namespace feeder::service::testing;

class DispatcherTest : public ::testing::Test {
protected:
    DispatcherTest() { dispatcher.set_link(&link); }
    static store::NewDose dose_of(const std::string& dispenser, int unit, double target_g) {
        store::NewDose d;
        d.pond = "pond-a";
        d.zone = "a-inlet";
        d.dispenser = dispenser;
        d.bus = "line-a";
        d.unit_id = unit;
        d.target_g = target_g;
        d.controller = "fuzzy";
        d.requested_by = "test";
        d.created_at_ms = local("2026-12-14T06:00");
        d.local_day = "2026-12-14";
        return d;
    }
    static int count_events(Outbox& out, const std::string& kind) {
        int n = 0;
        for (const auto& m : out.take())
            if (const auto* e = std::get_if<EventMessage>(&m)) n += e->event.kind == kind;
        return n;
    }

    FarmDir dir;
    std::unique_ptr<store::Store> store = store::Store::open(dir.db().string());
    FarmClock clock = FarmClock::manual(local("2026-12-14T06:00"));
    FakeLink link;
    DoseDispatcher dispatcher{*store, clock, {}};
};

TEST_F(DispatcherTest, ADoseIsKeptThenSentWithItsId) {
    Outbox out;
    const auto rec = dispatcher.create_and_send(dose_of("d-a-inlet", 1, 42.5), out);
    ASSERT_EQ(link.sent.size(), 1u);
    EXPECT_EQ(link.sent[0].dose_id, rec.id);
    EXPECT_EQ(link.sent[0].target_mg, 42'500);
    EXPECT_EQ(link.sent[0].flags & 1, 1) << "auto_release";
    EXPECT_EQ(rec.status, store::DoseStatus::kSent);
    EXPECT_EQ(dispatcher.counters().sent, 1u);
    const auto msgs = out.take();
    ASSERT_EQ(msgs.size(), 1u);
    EXPECT_TRUE(std::holds_alternative<DoseMessage>(msgs[0]));
}

TEST_F(DispatcherTest, ADoseTheLinkRefusedStaysPendingAndTheWatchdogSendsIt) {
    Outbox out;
    link.fail = true;
    const auto rec = dispatcher.create_and_send(dose_of("d-a-inlet", 1, 10), out);
    EXPECT_EQ(rec.status, store::DoseStatus::kPending);
    EXPECT_EQ(count_events(out, "dose_send_failed"), 1);
    link.fail = false;
    dispatcher.watch(out);
    ASSERT_EQ(link.sent.size(), 1u);
    EXPECT_EQ(link.sent[0].dose_id, rec.id) << "the same id";
    EXPECT_EQ(store->get_dose(rec.id)->status, store::DoseStatus::kSent);
}

TEST_F(DispatcherTest, ProgressAndResultOfOurDosesOnly) {
    Outbox out;
    const auto rec = dispatcher.create_and_send(dose_of("d-a-inlet", 1, 20), out);
    auto p = progress_of(link.sent[0]);
    p.unit = 2;  // another unit with the same number
    EXPECT_FALSE(dispatcher.on_progress(p));
    const auto msg = dispatcher.on_progress(progress_of(link.sent[0]));
    ASSERT_TRUE(msg);
    EXPECT_EQ(msg->dose_id, rec.id);
    EXPECT_EQ(msg->dispenser, "d-a-inlet");
    EXPECT_DOUBLE_EQ(msg->delivered_g, 10.0);
    EXPECT_EQ(msg->dose_state, "fill");
    EXPECT_EQ(store->get_dose(rec.id)->status, store::DoseStatus::kRunning);
    const auto done = dispatcher.on_result(result_of(link.sent[0]), out);
    ASSERT_TRUE(done);
    EXPECT_EQ(done->status, store::DoseStatus::kDelivered);
    EXPECT_NEAR(*done->delivered_g, 20.04, 1e-9);
    EXPECT_FALSE(dispatcher.on_result(result_of(link.sent[0]), out)) << "a repeated result changes nothing";
    EXPECT_FALSE(dispatcher.on_progress(progress_of(link.sent[0]))) << "no progress after the end";
    EXPECT_EQ(dispatcher.counters().final, 1u);
}

TEST_F(DispatcherTest, AFailedDoseRaisesAnAlarm) {
    Outbox out;
    dispatcher.create_and_send(dose_of("d-a-inlet", 1, 20), out);
    out.take();
    const auto done = dispatcher.on_result(result_of(link.sent[0], proto::dose_status::kAborted), out);
    ASSERT_TRUE(done);
    EXPECT_EQ(done->status, store::DoseStatus::kAborted);
    EXPECT_EQ(count_events(out, "dose_aborted"), 1);
}

TEST_F(DispatcherTest, AManualDoseWaitsForTheDispensersCurrentOne) {
    Outbox out;
    dispatcher.create_manual(dose_of("d-a-inlet", 1, 20), out);
    try {
        dispatcher.create_manual(dose_of("d-a-inlet", 1, 20), out);
        ADD_FAILURE() << "busy";
    } catch (const api::ApiError& e) {
        EXPECT_EQ(e.status(), 409);
    }
    dispatcher.create_manual(dose_of("d-a-centre", 2, 20), out);  // another dispenser is free
    EXPECT_EQ(link.sent.size(), 2u);
}

TEST_F(DispatcherTest, ARequestIdNamesOneDose) {
    Outbox out;
    auto d = dose_of("d-a-inlet", 1, 20);
    d.request_id = "req-1";
    const auto rec = dispatcher.create_manual(d, out);
    const auto prior = dispatcher.prior_request("req-1", d);
    ASSERT_TRUE(prior);
    EXPECT_EQ(prior->id, rec.id);
    auto other = d;
    other.target_g = 30;
    EXPECT_THROW(dispatcher.prior_request("req-1", other), api::ApiError);
    EXPECT_FALSE(dispatcher.prior_request("req-2", d));
}

TEST_F(DispatcherTest, AMealsSharesAreCreatedOnceEvenWhenAskedAgain) {
    auto r = farm::load_farm_file(dir.config());
    ASSERT_TRUE(r.ok());
    store::NewMealRun nm;
    nm.pond = "pond-a";
    nm.meal = "early";
    nm.local_date = "2026-12-14";
    nm.local_time = "06:00";
    nm.scheduled_at_ms = clock.now_ms();
    nm.now_ms = clock.now_ms();
    const auto claim = store->claim_meal_run(nm);
    std::vector<planner::DispenserShare> shares(2);
    shares[0] = {"d-a-inlet", "a-inlet", 30, {20, 10}};
    shares[1] = {"d-a-centre", "a-centre", 15, {15}};
    Outbox out;
    dispatcher.send_meal_doses(claim.id, shares, *r.farm, "pond-a", "2026-12-14", clock.now_ms(), out);
    EXPECT_EQ(link.sent.size(), 3u);
    dispatcher.send_meal_doses(claim.id, shares, *r.farm, "pond-a", "2026-12-14", clock.now_ms(), out);
    EXPECT_EQ(link.sent.size(), 3u) << "a resumed meal makes only the doses that do not exist";
}

TEST_F(DispatcherTest, ARestartAsksAgainForTheUnfinishedWithTheSameIds) {
    Outbox out;
    const auto a = dispatcher.create_and_send(dose_of("d-a-inlet", 1, 20), out);
    const auto b = dispatcher.create_and_send(dose_of("d-a-centre", 2, 20), out);
    dispatcher.on_result(result_of(link.sent[0]), out);
    FakeLink after;
    DoseDispatcher restarted{*store, clock, {}};
    restarted.set_link(&after);
    restarted.reconcile();
    ASSERT_EQ(after.sent.size(), 1u);
    EXPECT_EQ(after.sent[0].dose_id, b.id);
    EXPECT_NE(after.sent[0].dose_id, a.id);
    EXPECT_EQ(restarted.counters().resent, 1u);
}

TEST_F(DispatcherTest, StopAllWithoutALinkSaysSo) {
    std::string error;
    EXPECT_TRUE(dispatcher.stop_all("storm", error));
    EXPECT_EQ(link.stops.size(), 1u);
    DoseDispatcher unlinked{*store, clock, {}};
    EXPECT_FALSE(unlinked.stop_all("storm", error));
    EXPECT_FALSE(unlinked.has_link());
}

}  // namespace
}  // namespace feeder::service
