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
    std::int64_t steady_now_ms = 1'000'000;  // the dispatcher's real time, driven by the test
    DoseDispatcher dispatcher{*store, clock, [this] {
                                  DoseDispatcher::Options o;
                                  o.steady_clock_ms = [this] { return steady_now_ms; };
                                  return o;
                              }()};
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
    store->flush();  // the running mark is queued for the store's next batch, not waited for (issue 16)
    EXPECT_EQ(store->get_dose(rec.id)->status, store::DoseStatus::kRunning);
    const auto done = dispatcher.on_result(result_of(link.sent[0]), out);
    ASSERT_TRUE(done);
    EXPECT_EQ(done->status, store::DoseStatus::kDelivered);
    EXPECT_NEAR(*done->delivered_g, 20.04, 1e-9);
    EXPECT_FALSE(dispatcher.on_result(result_of(link.sent[0]), out)) << "a repeated result changes nothing";
    EXPECT_FALSE(dispatcher.on_progress(progress_of(link.sent[0]))) << "no progress after the end";
    EXPECT_EQ(dispatcher.counters().final, 1u);
}

// Issue 13 item 5, the lost rule: a sent dose that no bridge acknowledged within the command's
// lifespan plus a grace (70 s of real time) ends lost, with its reason; one a bridge holds does not.
TEST_F(DispatcherTest, ADoseNoBridgeTookEndsLostAndOneABridgeHoldsDoesNot) {
    Outbox out;
    const auto untaken = dispatcher.create_and_send(dose_of("d-a-inlet", 1, 20), out);
    const auto held = dispatcher.create_and_send(dose_of("d-a-centre", 2, 20), out);
    ASSERT_EQ(link.sent.size(), 2u);
    out.take();
    steady_now_ms += 30'000;
    EXPECT_FALSE(dispatcher.on_progress(held_of(link.sent[1]))) << "held is heard, not streamed";
    EXPECT_EQ(store->get_dose(held.id)->status, store::DoseStatus::kSent) << "held is not running";
    steady_now_ms += 39'000;  // 69 s after the send: not yet
    EXPECT_TRUE(dispatcher.watch(out).empty());
    steady_now_ms += 2'000;  // 71 s
    const auto ended = dispatcher.watch(out);
    ASSERT_EQ(ended.size(), 1u);
    EXPECT_EQ(ended[0].dose.id, untaken.id);
    EXPECT_EQ(ended[0].status, store::DoseStatus::kLost);
    const auto lost = *store->get_dose(untaken.id);
    EXPECT_EQ(lost.status, store::DoseStatus::kLost);
    EXPECT_FALSE(lost.delivered_g) << "nothing claimed as fed";
    EXPECT_EQ(lost.fault, "not_taken");
    EXPECT_NE(lost.reason.find("no bridge took the command"), std::string::npos) << lost.reason;
    EXPECT_NE(lost.reason.find("feeder-bridge@line-a"), std::string::npos) << lost.reason;
    EXPECT_EQ(count_events(out, "dose_lost"), 1);
    EXPECT_EQ(store->get_dose(held.id)->status, store::DoseStatus::kSent) << "a held dose waits for its unit";
    steady_now_ms += 600'000;
    EXPECT_TRUE(dispatcher.watch(out).empty()) << "lost once";

    // A bridge that ran it after all (it had taken the command and crashed before saying so): its
    // journal entry replaces lost, and an event keeps that it was first recorded lost.
    const auto late = dispatcher.on_result(result_of(link.sent[0]), out);
    ASSERT_TRUE(late);
    EXPECT_EQ(late->status, store::DoseStatus::kDelivered);
    EXPECT_EQ(store->get_dose(untaken.id)->status, store::DoseStatus::kDelivered);
    store::EventFilter ef;
    int found = 0;
    for (const auto& e : store->list_events(ef, 100).items) found += e.kind == "dose_found_after_lost";
    EXPECT_EQ(found, 1);
}

// Issue 13 item 5: a bridge's own end of a dose reaches the record with its outcome and reason.
TEST_F(DispatcherTest, ABridgesRefusalAndAnUnknownOutcomeKeepTheirReasons) {
    Outbox out;
    dispatcher.create_and_send(dose_of("d-a-inlet", 1, 20), out);
    dispatcher.create_and_send(dose_of("d-a-centre", 2, 20), out);
    dispatcher.create_and_send(dose_of("d-b-inlet", 3, 20), out);
    ASSERT_EQ(link.sent.size(), 3u);
    auto bridge_end = [&](const bus::DoseRequest& r, std::uint8_t outcome, const std::string& reason,
                          std::uint16_t fault) {
        return dispatcher.on_result(bridge_end_of(r, outcome, reason, fault), out);
    };
    const auto rejected = bridge_end(link.sent[0], bus::dose_outcome::kRejected, "unit 1 is not served", 0);
    ASSERT_TRUE(rejected);
    EXPECT_EQ(rejected->status, store::DoseStatus::kFailed);
    EXPECT_EQ(rejected->dose.fault, "rejected");
    EXPECT_EQ(rejected->dose.reason, "unit 1 is not served");
    EXPECT_DOUBLE_EQ(*rejected->delivered_g, 0.0);
    const auto cancelled = bridge_end(link.sent[1], bus::dose_outcome::kCancelled, "stop_all before it was sent",
                                      proto::fault_code::kStopped);
    ASSERT_TRUE(cancelled);
    EXPECT_EQ(cancelled->dose.fault, "stopped");
    EXPECT_EQ(cancelled->dose.reason, "stop_all before it was sent");
    const auto unknown = bridge_end(link.sent[2], bus::dose_outcome::kUnknown, "journal rolled over", 0);
    ASSERT_TRUE(unknown);
    EXPECT_EQ(unknown->status, store::DoseStatus::kLost);
    EXPECT_FALSE(unknown->delivered_g);
    EXPECT_EQ(unknown->dose.reason, "journal rolled over");
    // the alarm carries the reason to the operator
    int with_reason = 0;
    for (const auto& m : out.take())
        if (const auto* e = std::get_if<EventMessage>(&m))
            with_reason += e->event.text.find("unit 1 is not served") != std::string::npos;
    EXPECT_EQ(with_reason, 1);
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
