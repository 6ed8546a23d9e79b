// GatewayCore without sockets or DDS: meals fire once, doses go out with their ids, restarts, holds, pauses, manual doses.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include "feeder/api/api.hpp"
#include "feeder/api/json_schema.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/service/core.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

namespace fs = std::filesystem;
using api::json;
using testing::FakeLink;
using testing::local;

class CoreTest : public ::testing::Test {
protected:
    std::unique_ptr<GatewayCore> make(const std::string& missed = "skip") {
        if (missed != "skip") {
            json farm = json::parse(std::ifstream(dir / "farm.json"));
            farm["policies"]["missed_meal"] = missed;
            farm["policies"]["catch_up_window_min"] = 90;
            std::ofstream(dir / "farm.json") << farm.dump();
        }
        CoreOptions o;
        o.config_path = dir / "farm.json";
        o.data_dir = dir / "data";
        o.clock = clock;
        auto c = std::make_unique<GatewayCore>(o);
        c->set_link(&link);
        return c;
    }
    // every unit of the farm online, ready, with a full hopper
    static void all_online(GatewayCore& c, std::uint32_t fault_bits = 0) {
        for (const char* bus : {"line-a", "line-b"})
            for (int u = 1; u <= 3; ++u) c.on_unit_state(testing::ready_unit(bus, u, fault_bits));
    }
    static void deliver(GatewayCore& c, const bus::DoseRequest& r,
                        std::uint16_t status = proto::dose_status::kDelivered) {
        c.on_dose_result(testing::result_of(r, status));
    }
    json meals(GatewayCore& c) { return c.list_meals(api::ListQuery{})["items"]; }

    testing::FarmDir farm;
    const fs::path& dir = farm.dir;
    FarmClock clock = FarmClock::manual(local("2026-12-14T05:50"));
    FakeLink link;
    api::Principal op{"operator", api::Role::kOperator};
};

// Issue 16, item 4: GET /dispensers is kept serialised with an ETag: the same bytes as the JSON view, 304 for
// a matching If-None-Match, and a new ETag (and body) once a unit's state changed or the farm was edited.
TEST_F(CoreTest, TheDispenserListHasAnETagThatChangesWithTheState) {
    auto c = make();
    all_online(*c);
    api::Api a(*c);
    auto get = [&](const std::string& if_none_match) {
        api::Headers h{{"Authorization", "Bearer demo-viewer"}};
        if (!if_none_match.empty()) h.emplace("If-None-Match", if_none_match);
        return a.handle(api::Request::make("GET", "/api/v1/dispensers", {}, h));
    };
    const auto first = get("");
    ASSERT_EQ(first.status, 200) << first.payload();
    const std::string etag = first.header("ETag");
    ASSERT_FALSE(etag.empty());
    EXPECT_EQ(json::parse(first.payload()), c->list_dispensers()) << "the kept bytes are the view";
    EXPECT_EQ(first.payload(), c->list_dispensers().dump());

    const auto same = get(etag);
    EXPECT_EQ(same.status, 304);
    EXPECT_TRUE(same.payload().empty());
    EXPECT_EQ(same.header("ETag"), etag);
    EXPECT_EQ(get("\"other\", " + etag).status, 304) << "a list of tags";
    EXPECT_EQ(get("\"other\"").status, 200);

    auto m = testing::ready_unit("line-a", 2);
    m.live.mass_filtered_mg = 12'345;
    c->on_unit_state(m);
    const auto changed = get(etag);
    ASSERT_EQ(changed.status, 200) << "a unit's new state is a new list";
    EXPECT_NE(changed.header("ETag"), etag);
    EXPECT_EQ(changed.payload(), c->list_dispensers().dump());
    EXPECT_NE(changed.payload().find("12.345"), std::string::npos);
    EXPECT_EQ(get(changed.header("ETag")).status, 304);

    c->patch_dispenser("d-a-centre", json{{"enabled", false}}, {"admin", api::Role::kAdmin});
    const auto edited = get(changed.header("ETag"));
    ASSERT_EQ(edited.status, 200) << "an edit of the farm is a new list";
    EXPECT_EQ(edited.payload(), c->list_dispensers().dump());
}

TEST_F(CoreTest, AMealFiresOnceAndEachDoseGoesOutWithItsOwnId) {
    auto c = make();
    all_online(*c);
    c->start();
    c->tick();
    EXPECT_TRUE(link.sent.empty()) << "nothing is due at 05:50";
    clock.set_ms(local("2026-12-14T06:00") + 500);
    c->tick();
    ASSERT_FALSE(link.sent.empty());
    std::set<std::uint32_t> ids;
    double sent_g = 0;
    for (const auto& r : link.sent) {
        EXPECT_TRUE(ids.insert(r.dose_id).second) << "dose id used twice";
        EXPECT_GT(r.target_mg, 0);
        EXPECT_EQ(r.flags & 1, 1) << "auto_release";
        sent_g += r.target_mg / 1000.0;
    }
    double planned_g = 0;
    for (const auto& m : meals(*c)) {
        EXPECT_EQ(m["status"], "running");
        planned_g += m["planned_g"].get<double>();
    }
    EXPECT_NEAR(sent_g, planned_g, 0.01) << "the doses are the plan";
    // a second tick in the same minute, and a second one after a restart, send nothing new
    const auto n = link.sent.size();
    c->tick();
    EXPECT_EQ(link.sent.size(), n);
    for (const auto& r : link.sent) deliver(*c, r);
    for (const auto& m : meals(*c)) EXPECT_EQ(m["status"], "done") << m.dump();
    c.reset();
    link.sent.clear();
    c = make();
    all_online(*c);
    c->start();
    clock.set_ms(local("2026-12-14T06:02"));
    c->tick();
    EXPECT_TRUE(link.sent.empty()) << "the 06:00 meal ran already";
}

// ---- issue 20: the meals handed to the lines ahead (on by default) ---------------------------------

// The hand-over waits 3 s (real) after the start for the units' reports, then plans on its next tick.
void wait_for_hand_over() { std::this_thread::sleep_for(std::chrono::milliseconds(3'100)); }

// The next meals are handed over two hours ahead (the default): they exist, pending, with their
// doses, but the lists a user reads show them only with upcoming=true; fed by the gateway at their
// time; once over, every planned dose it published is unregistered.
TEST_F(CoreTest, MealsHandedOverAheadAreListedWhenDueAndUnregisteredWhenOver) {
    auto c = make();
    all_online(*c);
    c->start();
    wait_for_hand_over();
    c->tick();  // 05:50: the 06:00 meals are within 120 min
    std::set<std::uint32_t> planned;
    {
        std::lock_guard<std::mutex> g(link.mu);
        planned.insert(link.planned.begin(), link.planned.end());
    }
    ASSERT_FALSE(planned.empty()) << "the next meals are handed to the lines by default";
    EXPECT_TRUE(link.sent.empty()) << "held back until their time";
    EXPECT_TRUE(meals(*c).empty()) << "not due yet: not in the default list";
    api::ListQuery up;
    up.upcoming = true;
    const json ahead = c->list_meals(up)["items"];
    ASSERT_EQ(ahead.size(), 2u) << ahead.dump();
    for (const auto& m : ahead) EXPECT_EQ(m["status"], "pending");
    EXPECT_TRUE(c->list_doses(api::ListQuery{})["items"].empty()) << "their doses neither";
    EXPECT_EQ(c->list_doses(up)["items"].size(), planned.size());
    api::ListQuery pending;
    pending.status = "pending";
    EXPECT_TRUE(c->list_doses(pending)["items"].empty()) << "status=pending does not bring them back";
    EXPECT_TRUE(c->export_doses_csv(api::ListQuery{}).find('\n') == c->export_doses_csv(api::ListQuery{}).rfind('\n'))
        << "the CSV has its header only";

    clock.set_ms(local("2026-12-14T06:00") + 500);
    c->tick();
    ASSERT_EQ(link.sent.size(), planned.size()) << "fed by the gateway at their time, with the planned ids";
    for (const auto& r : link.sent) EXPECT_TRUE(planned.count(r.dose_id)) << r.dose_id;
    EXPECT_EQ(meals(*c).size(), 2u) << "due: listed";
    for (const auto& r : link.sent) deliver(*c, r);
    for (const auto& m : meals(*c)) EXPECT_EQ(m["status"], "done") << m.dump();
    {
        std::lock_guard<std::mutex> g(link.mu);
        EXPECT_TRUE(link.planned_over.empty()) << "not before the next hand-over tick";
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2'100));  // the hand-over's 2 s cadence
    c->tick();
    std::lock_guard<std::mutex> g(link.mu);
    EXPECT_EQ(std::set<std::uint32_t>(link.planned_over.begin(), link.planned_over.end()), planned)
        << "every planned dose of the meals over is unregistered";
    EXPECT_EQ(link.planned_over.size(), planned.size()) << "once each";
}

// A meal left to the line that no bridge ever reports on (the gateway down through its window, and
// its bridges too): on the gateway's return it does not stay running; past its window + 30 min its
// doses end lost (no_line_report) and the meal short, saying why.
TEST_F(CoreTest, AMealLeftToTheLineThatNoBridgeReportsOnEndsShortWithItsReason) {
    auto c = make();
    all_online(*c);
    c->start();
    wait_for_hand_over();
    c->tick();  // 05:50: the 06:00 meals handed over
    api::ListQuery up;
    up.upcoming = true;
    ASSERT_EQ(c->list_meals(up)["items"].size(), 2u);
    c.reset();  // the gateway is gone through the meals' window (06:00 + 60 min)
    clock.set_ms(local("2026-12-14T07:40"));
    CoreOptions o;
    o.config_path = dir / "farm.json";
    o.data_dir = dir / "data";
    o.clock = clock;
    o.line_report_wait_real_ms = 0;  // the bridges' results would have come by now: none will
    c = std::make_unique<GatewayCore>(o);
    c->set_link(&link);
    all_online(*c);
    c->start();
    c->tick();
    EXPECT_TRUE(link.sent.empty()) << "a meal left to the line is never sent by the gateway";
    const json ms = meals(*c);
    ASSERT_EQ(ms.size(), 2u) << ms.dump();
    for (const auto& m : ms) {
        EXPECT_EQ(m["status"], "short") << m.dump();
        const std::string why = m["reason"];
        EXPECT_NE(why.find("left to the line: no bridge reported on"), std::string::npos) << why;
        api::ListQuery q;
        q.meal = std::to_string(m["id"].get<std::int64_t>());
        const json doses = c->list_doses(q);  // kept: a range-for over a temporary's member dangles
        for (const auto& d : doses["items"]) {
            EXPECT_EQ(d["status"], "lost") << d.dump();
            EXPECT_EQ(d["fault"], "no_line_report") << d.dump();
        }
    }
}

TEST_F(CoreTest, ARestartSendsUnfinishedDosesAgainWithTheSameIds) {
    auto c = make();
    all_online(*c);
    c->start();
    clock.set_ms(local("2026-12-14T06:00") + 500);
    c->tick();
    ASSERT_GE(link.sent.size(), 2u);
    deliver(*c, link.sent.front());  // one finished before the "crash"
    std::set<std::uint32_t> open;
    for (std::size_t i = 1; i < link.sent.size(); ++i) open.insert(link.sent[i].dose_id);
    c.reset();
    link.sent.clear();
    c = make();
    c->start();
    std::set<std::uint32_t> again;
    for (const auto& r : link.sent) again.insert(r.dose_id);
    EXPECT_EQ(again, open) << "exactly the unfinished ones, with their ids";
}

TEST_F(CoreTest, DowntimeMissesAMealUnderSkipAndCatchesUpWithinTheWindow) {
    {
        auto c = make();
        c->start();
        clock.set_ms(local("2026-12-14T05:55"));
        c->tick();  // the scheduler's mark is now 05:55
    }
    clock.set_ms(local("2026-12-14T06:40"));  // down over 06:00
    auto c = make();
    all_online(*c);
    c->start();
    c->tick();
    EXPECT_TRUE(link.sent.empty());
    for (const auto& m : meals(*c)) {
        EXPECT_EQ(m["status"], "missed");
        EXPECT_NE(m["reason"].get<std::string>().find("policy skip"), std::string::npos) << m.dump();
    }
}

TEST_F(CoreTest, CatchUpPolicyFeedsAMealMissedWithinTheWindow) {
    {
        auto c = make("catch_up");
        c->start();
        clock.set_ms(local("2026-12-14T05:55"));
        c->tick();
    }
    clock.set_ms(local("2026-12-14T06:40"));
    auto c = make("catch_up");
    all_online(*c);
    c->start();
    c->tick();
    EXPECT_FALSE(link.sent.empty());
    for (const auto& m : meals(*c)) {
        EXPECT_EQ(m["status"], "running");
        EXPECT_NE(m["reason"].get<std::string>().find("late"), std::string::npos) << m.dump();
    }
}

TEST_F(CoreTest, LowOxygenHoldsTheMealAndSaysWhy) {
    auto c = make();
    all_online(*c);
    c->start();
    c->post_observation({{"pond", "pond-a"}, {"kind", "do_mg_l"}, {"value", 2.5}}, op);
    clock.set_ms(local("2026-12-14T06:00") + 500);
    c->tick();
    for (const auto& m : meals(*c)) {
        if (m["pond"] == "pond-a") {
            EXPECT_EQ(m["status"], "held");
            EXPECT_NE(m["reason"].get<std::string>().find("DO 2.5"), std::string::npos) << m.dump();
        } else {
            EXPECT_EQ(m["status"], "running");
        }
    }
    for (const auto& r : link.sent) EXPECT_EQ(r.bus, "line-b") << "nothing dosed in the held pond";
    const auto events = c->list_events(api::ListQuery{})["items"];
    bool said = false;
    for (const auto& e : events) said = said || e["kind"] == "meal_held";
    EXPECT_TRUE(said);
}

TEST_F(CoreTest, APausedPondSkipsItsMealAndResumesLater) {
    auto c = make();
    all_online(*c);
    c->start();
    c->set_pond_paused("pond-b", true, "net repair", op);
    clock.set_ms(local("2026-12-14T06:00") + 500);
    c->tick();
    for (const auto& r : link.sent) EXPECT_EQ(r.bus, "line-a");
    for (const auto& m : meals(*c))
        if (m["pond"] == "pond-b") {
            EXPECT_EQ(m["status"], "skipped") << m.dump();
        }
    EXPECT_THROW(c->create_manual_dose({{"dispenser", "d-b-inlet"}, {"target_g", 10}}, op), api::ApiError);
    c->set_pond_paused("pond-b", false, "", op);
    const auto r = c->create_manual_dose({{"dispenser", "d-b-inlet"}, {"target_g", 10}}, op);
    EXPECT_TRUE(r["created"].get<bool>());
}

TEST_F(CoreTest, AFaultedOrOfflineDispenserGetsNothingAndRaisesAnAlarm) {
    auto c = make();
    all_online(*c);
    bus::UnitStateMsg m;
    m.bus = "line-a";
    m.unit = 2;  // d-a-centre
    m.online = true;
    m.live.mode = proto::unit_mode::kReady;
    m.live.hopper_mg = 900'000;
    m.live.fault_bits = static_cast<uint16_t>(proto::fault_bits::kLoadcellStuck);
    c->on_unit_state(m);
    c->start();
    clock.set_ms(local("2026-12-14T06:00") + 500);
    c->tick();
    for (const auto& r : link.sent) EXPECT_FALSE(r.bus == "line-a" && r.unit == 2) << "the faulted unit dosed";
    bool alarm = false;
    const json events = c->list_events(api::ListQuery{})["items"];  // named: a temporary's member would dangle
    for (const auto& e : events)
        alarm = alarm || (e["kind"] == "unit_fault" && e["dispenser"] == "d-a-centre" && e["severity"] == "alarm");
    EXPECT_TRUE(alarm) << events.dump();
    // its share went to the pond's other units: the meal is still served in full
    double a_g = 0;
    for (const auto& r : link.sent)
        if (r.bus == "line-a") a_g += r.target_mg / 1000.0;
    for (const auto& meal : meals(*c))
        if (meal["pond"] == "pond-a") {
            EXPECT_NEAR(a_g, meal["planned_g"].get<double>(), 0.01);
        }
}

TEST_F(CoreTest, ManualDosesAreValidatedAndIdempotentByRequestId) {
    auto c = make();
    all_online(*c);
    c->start();
    try {
        c->create_manual_dose({{"dispenser", "nope"}, {"target_g", 10}}, op);
        FAIL();
    } catch (const api::ApiError& e) {
        EXPECT_EQ(e.status(), 400);
        EXPECT_EQ(e.field(), "/dispenser");
    }
    try {
        c->create_manual_dose({{"dispenser", "d-a-inlet"}, {"target_g", 5000}}, op);
        FAIL();
    } catch (const api::ApiError& e) {
        EXPECT_EQ(e.field(), "/target_g");
        EXPECT_NE(std::string(e.what()).find("max_dose_g"), std::string::npos);
    }
    EXPECT_TRUE(link.sent.empty()) << "nothing sent for refused requests";
    const json body = {{"dispenser", "d-a-inlet"}, {"target_g", 12.5}, {"request_id", "r-1"}};
    const auto first = c->create_manual_dose(body, op);
    const auto again = c->create_manual_dose(body, op);
    EXPECT_TRUE(first["created"].get<bool>());
    EXPECT_FALSE(again["created"].get<bool>());
    EXPECT_EQ(first["dose"]["id"], again["dose"]["id"]);
    EXPECT_EQ(link.sent.size(), 1u);
    EXPECT_EQ(link.sent[0].target_mg, 12'500);
    // the same key with another target is refused, and a busy unit too
    json other = body;
    other["target_g"] = 20;
    EXPECT_THROW(c->create_manual_dose(other, op), api::ApiError);
    EXPECT_THROW(c->create_manual_dose({{"dispenser", "d-a-inlet"}, {"target_g", 5}}, op), api::ApiError);
    // an aborted dose is recorded with its fault and raises an alarm
    deliver(*c, link.sent[0], proto::dose_status::kAborted);
    const auto d = c->get_dose(link.sent[0].dose_id);
    EXPECT_EQ(d["status"], "aborted");
    EXPECT_EQ(d["fault"], "motor_stall");
    EXPECT_NEAR(d["delivered_g"].get<double>(), 6.25, 1e-6);
}

TEST_F(CoreTest, StopAllReachesTheBridgesAndPausesEveryPond) {
    auto c = make();
    c->start();
    const auto r = c->stop_all({{"reason", "storm"}}, op);
    EXPECT_TRUE(r["sent"].get<bool>());
    ASSERT_EQ(link.stops.size(), 1u);
    EXPECT_EQ(link.stops[0], "") << "every bus";
    for (const auto& p : c->list_ponds()) EXPECT_TRUE(p["paused"].get<bool>());
    // kept across a restart: an outage does not resume feeding by itself
    c.reset();
    c = make();
    for (const auto& p : c->list_ponds()) EXPECT_TRUE(p["paused"].get<bool>());
}

// "" when `j` is the openapi.json schema `name`, else every error.
std::string schema_errors(const std::string& name, const json& j) {
    const json& schema = testing::openapi().at(json::json_pointer("/components/schemas/" + name));
    std::string out;
    for (const auto& e : api::validate_schema(testing::openapi(), schema, j)) out += e.pointer + ": " + e.detail + "; ";
    return out;
}

// The bridge's end of a dose a stop-all caught: cancelled before it started, fault stopped, nothing delivered.
bus::DoseResultMsg stopped_result(const bus::DoseRequest& r) {
    return testing::bridge_end_of(r, bus::dose_outcome::kCancelled, "stop_all before it was sent",
                                  proto::fault_code::kStopped);
}

// Issue 14, finding 1: a meal stopped by stop-all read "Done" with 0.0 g of 162.1 g. Rule: it is stopped, its
// reason names the stop-all, and short_g is what it did not deliver; the other pond's meal, whose doses a motor
// stall cut, is short (service/meal_outcome.hpp's rule).
TEST_F(CoreTest, AStopAllMidMealEndsItStoppedWithItsGramsShort) {
    auto c = make();
    all_online(*c);
    c->start();
    clock.set_ms(local("2026-12-14T06:00") + 500);
    c->tick();
    ASSERT_FALSE(link.sent.empty());
    c->stop_all({{"reason", "storm"}}, op);
    double b_delivered_g = 0;
    for (const auto& r : link.sent) {
        if (r.bus == "line-a") {
            c->on_dose_result(stopped_result(r));
        } else {
            deliver(*c, r, proto::dose_status::kAborted);             // half of it, motor stall
            b_delivered_g += std::floor(r.target_mg / 2.0) / 1000.0;  // the fixture delivers target_mg / 2 (integer)
        }
    }
    for (const auto& m : meals(*c)) {
        EXPECT_EQ(schema_errors("MealRun", m), "") << m.dump();
        const double planned = m["planned_g"].get<double>();
        if (m["pond"] == "pond-a") {
            EXPECT_EQ(m["status"], "stopped") << m.dump();
            EXPECT_NEAR(m["short_g"].get<double>(), planned, 1e-6);
            EXPECT_NE(m["reason"].get<std::string>().find("stop-all: storm (operator)"), std::string::npos) << m.dump();
        } else {
            EXPECT_EQ(m["status"], "short") << m.dump();
            EXPECT_NEAR(m["short_g"].get<double>(), planned - b_delivered_g, 0.01);
            EXPECT_NE(m["reason"].get<std::string>().find("motor_stall"), std::string::npos) << m.dump();
        }
    }
    api::ListQuery q;
    q.status = "stopped";
    const auto stopped = c->list_meals(q)["items"];
    EXPECT_EQ(stopped.size(), 1u) << "the status filter knows the new outcomes";
}

// Issue 14, finding 6: the pond's day total left out manual doses (381 g stayed 381 g after a 25.1 g manual dose).
// Rule: the plan's `delivered` counts every dose of the pond's day, meal or manual.
TEST_F(CoreTest, TheDaysDeliveredTotalCountsManualDoses) {
    auto c = make();
    all_online(*c);
    c->start();
    clock.set_ms(local("2026-12-14T06:00") + 500);
    c->tick();
    for (const auto& r : link.sent) deliver(*c, r);
    double meal_a_g = 0;
    for (const auto& m : meals(*c))
        if (m["pond"] == "pond-a") meal_a_g = m["delivered_g"].get<double>();
    ASSERT_GT(meal_a_g, 0);
    json plan = c->get_plan("pond-a", "2026-12-14");
    EXPECT_NEAR(plan["delivered"]["total_g"].get<double>(), meal_a_g, 1e-6);
    const auto n = link.sent.size();
    c->create_manual_dose({{"dispenser", "d-a-inlet"}, {"target_g", 25.1}}, op);
    ASSERT_EQ(link.sent.size(), n + 1);
    deliver(*c, link.sent.back());  // 25.14 g
    plan = c->get_plan("pond-a", "2026-12-14");
    EXPECT_EQ(schema_errors("Plan", plan), "") << plan["delivered"].dump();
    EXPECT_NEAR(plan["delivered"]["total_g"].get<double>(), meal_a_g + 25.14, 1e-6);
    EXPECT_NEAR(plan["delivered"]["manual_g"].get<double>(), 25.14, 1e-6);
    EXPECT_NEAR(plan["delivered"]["meals_g"].get<double>(), meal_a_g, 1e-6);
    EXPECT_EQ(plan["delivered"]["manual_doses"], 1);
    EXPECT_NEAR(c->get_plan("pond-b", "2026-12-14")["delivered"]["manual_g"].get<double>(), 0.0, 1e-9)
        << "another pond's dose is not this one's";
    EXPECT_NEAR(c->get_plan("pond-a", "2026-12-15")["delivered"]["total_g"].get<double>(), 0.0, 1e-9);
}

// Issue 14, finding 3 / issue 20 item 5: the dashboard's stale-data banner says what the lines do without the
// gateway, from the farm it last read. Rule: GET /farm states the handover (0 = off: no meal is fed without it).
TEST_F(CoreTest, TheFarmSaysWhatTheLinesDoWithoutTheGateway) {
    auto dflt = make();
    json f = dflt->get_farm();
    EXPECT_EQ(schema_errors("Farm", f), "") << f["line_handover"].dump();
    EXPECT_EQ(f["line_handover"]["ahead_min"], kDefaultHandoverAheadMin) << "handover is on by default (issue 20)";
    EXPECT_EQ(f["line_handover"]["grace_min"], 15);
    dflt.reset();
    CoreOptions o;
    o.config_path = dir / "farm.json";
    o.data_dir = dir / "data-on";
    o.clock = clock;
    o.handover_ahead_ms = 45 * 60'000;
    o.line_grace_ms = 10 * 60'000;
    o.line_window_ms = 50 * 60'000;
    GatewayCore on(o);
    f = on.get_farm();
    EXPECT_EQ(schema_errors("Farm", f), "");
    EXPECT_EQ(f["line_handover"], json({{"ahead_min", 45}, {"grace_min", 10}, {"window_min", 50}}));
}

// Issue 14, the make-up rule (policies.make_up): the grams a short meal did not deliver go into the pond's next
// meal of the day, capped at make_up_max_pct of that meal and by the day's ration; under "window" only when the
// next meal begins within make_up_window_min; under "none" (the default) the plan only says so.
class MakeUpTest : public CoreTest {
protected:
    // The early meal (06:00) ends short (every dose half delivered, motor stall); returns each pond's short_g.
    std::map<std::string, double> short_early_meal(GatewayCore& c) {
        all_online(c);
        c.start();
        clock.set_ms(local("2026-12-14T06:00") + 500);
        c.tick();
        for (const auto& r : link.sent) deliver(c, r, proto::dose_status::kAborted);
        std::map<std::string, double> short_g;
        for (const auto& m : meals(c)) {
            EXPECT_EQ(m["status"], "short") << m.dump();
            short_g[m["pond"]] = m["short_g"].get<double>();
        }
        all_online(c);  // the units ready again
        return short_g;
    }
    // The midday meal's plan now (a preview knows no outcome: no make-up), then its run at 11:30.
    std::pair<double, json> midday(GatewayCore& c, const std::string& pond) {
        double base_g = 0;
        const json plan = c.get_plan(pond, "2026-12-14");
        for (const auto& m : plan["meals"])
            if (m["meal"] == "midday") base_g = m["total_g"].get<double>();
        EXPECT_GT(base_g, 0) << plan.dump();
        clock.set_ms(local("2026-12-14T11:30") + 500);
        c.tick();
        for (const auto& m : meals(c))
            if (m["pond"] == pond && m["meal"] == "midday") return {base_g, m};
        ADD_FAILURE() << "no midday run";
        return {base_g, json()};
    }
    void policy(const json& p) {
        json farm = json::parse(std::ifstream(dir / "farm.json"));
        for (auto it = p.begin(); it != p.end(); ++it) farm["policies"][it.key()] = it.value();
        std::ofstream(dir / "farm.json") << farm.dump();
    }
};

TEST_F(MakeUpTest, NextMealAddsTheShortfallCapped) {
    policy({{"make_up", "next_meal"}});
    auto c = make();
    const auto short_g = short_early_meal(*c);
    ASSERT_GT(short_g.at("pond-a"), 0);
    const auto [base_g, run] = midday(*c, "pond-a");
    ASSERT_GT(base_g, 0);
    const double expect_g = std::floor(std::min(short_g.at("pond-a"), 0.5 * base_g) * 10.0 + 1e-9) / 10.0;
    EXPECT_NEAR(run["planned_g"].get<double>(), base_g + expect_g, 0.05) << run.dump();
    EXPECT_NE(run["reason"].get<std::string>().find("make-up"), std::string::npos) << run.dump();
    EXPECT_EQ(schema_errors("MealRun", run), "");
}

TEST_F(MakeUpTest, PolicyNoneCarriesNothingAndSaysSo) {
    auto c = make();  // make_up none: the default
    short_early_meal(*c);
    const auto [base_g, run] = midday(*c, "pond-a");
    EXPECT_NEAR(run["planned_g"].get<double>(), base_g, 0.05) << run.dump();
    EXPECT_NE(run["reason"].get<std::string>().find("not made up (policy none)"), std::string::npos) << run.dump();
}

TEST_F(MakeUpTest, AWindowShorterThanTheGapCarriesNothing) {
    policy({{"make_up", "window"}, {"make_up_window_min", 60}});  // 06:00 -> 11:30 is 330 min
    auto c = make();
    short_early_meal(*c);
    const auto [base_g, run] = midday(*c, "pond-a");
    EXPECT_NEAR(run["planned_g"].get<double>(), base_g, 0.05) << run.dump();
}

// Issue 14, found by the browser test: a plan handed to the lines ahead is fixed, and the hand-over planned it
// without the make-up rule, so a meal handed over after its pond's earlier meal ended short carried no make-up.
// It now does (a meal handed over before that outcome cannot: the lines may have to feed it without the gateway),
// and says so when it runs.
TEST_F(MakeUpTest, AMealHandedOverAfterTheEarlierOutcomeCarriesItsMakeUp) {
    policy({{"make_up", "next_meal"}});
    auto c = make();  // the default hand-over: 120 min ahead
    const auto short_g = short_early_meal(*c);
    ASSERT_GT(short_g.at("pond-a"), 0);
    double base_g = 0;
    const json plan = c->get_plan("pond-a", "2026-12-14");
    for (const auto& m : plan["meals"])
        if (m["meal"] == "midday") base_g = m["total_g"].get<double>();
    ASSERT_GT(base_g, 0) << plan.dump();
    const double expect_g = std::floor(std::min(short_g.at("pond-a"), 0.5 * base_g) * 10.0 + 1e-9) / 10.0;

    clock.set_ms(local("2026-12-14T09:31"));  // the 11:30 meals are within 120 min now
    wait_for_hand_over();
    c->tick();
    api::ListQuery up;
    up.upcoming = true;
    json handed;
    const json items = c->list_meals(up)["items"];  // kept: a loop over a temporary's member would dangle
    for (const auto& m : items)
        if (m["pond"] == "pond-a" && m["meal"] == "midday") handed = m;
    ASSERT_FALSE(handed.is_null()) << items.dump();
    EXPECT_NEAR(handed["planned_g"].get<double>(), base_g + expect_g, 0.05) << handed.dump();

    clock.set_ms(local("2026-12-14T11:30") + 500);
    c->tick();
    json run;
    for (const auto& m : meals(*c))
        if (m["pond"] == "pond-a" && m["meal"] == "midday") run = m;
    ASSERT_FALSE(run.is_null());
    EXPECT_NE(run["reason"].get<std::string>().find("handed over ahead"), std::string::npos) << run.dump();
    EXPECT_NE(run["reason"].get<std::string>().find("make-up"), std::string::npos) << run.dump();
    EXPECT_NEAR(run["planned_g"].get<double>(), base_g + expect_g, 0.05) << run.dump();
}

// Issue 17, risk: request_id was one namespace for all users, so one user's id returned another's dose. Rule: the
// key is the caller's own: another user's equal key makes a new dose; the same user gets the first one back.
TEST_F(CoreTest, RequestIdIsTheCallersOwn) {
    auto c = make();
    c->start();
    all_online(*c);
    const api::Principal other{"integration", api::Role::kIntegration};
    const json body = {{"dispenser", "d-a-inlet"}, {"target_g", 12.5}, {"request_id", "shared-key"}};
    const json mine = c->create_manual_dose(body, op);
    ASSERT_TRUE(mine["created"].get<bool>());
    deliver(*c, link.sent.at(0));  // the dispenser is free again
    json theirs_body = body;
    theirs_body["target_g"] = 30;  // other parameters: not a conflict, a request of its own
    const json theirs = c->create_manual_dose(theirs_body, other);
    EXPECT_TRUE(theirs["created"].get<bool>()) << theirs.dump();
    EXPECT_NE(theirs["dose"]["id"], mine["dose"]["id"]);
    EXPECT_EQ(theirs["dose"]["requested_by"], "integration");
    EXPECT_EQ(link.sent.size(), 2u);
    const json again = c->create_manual_dose(body, op);
    EXPECT_FALSE(again["created"].get<bool>());
    EXPECT_EQ(again["dose"]["id"], mine["dose"]["id"]);
    EXPECT_EQ(c->create_manual_dose(theirs_body, other)["dose"]["id"], theirs["dose"]["id"]);
    EXPECT_EQ(link.sent.size(), 2u) << "repeats send nothing";
}

// Issue 17, risk: refused anonymous writes were audited at ~20 rows/s per address with no retention. Rule: an
// anonymous attempt (refused: writes need a token) is counted into the row its address began less than a minute
// ago, through the whole chain (Api passes the address, the core asks the store to coalesce); a named user's
// writes stay one row each.
TEST_F(CoreTest, AnonymousWritesAreAuditedOneRowAMinutePerAddress) {
    auto c = make();
    api::ApiOptions ao;
    ao.rate_per_s = 0;  // the limiter would stop the flood before the audit: here the audit itself is tested
    api::Api a(*c, ao);
    const TimeMs t0 = clock.now_ms();
    auto attempt = [&](const std::string& addr, const std::string& path) {
        const api::Request r =
            api::Request::make("POST", path, R"({"reason":"x"})", {{"Content-Type", "application/json"}}, addr);
        EXPECT_EQ(a.handle(r).status, 401);
    };
    for (int i = 0; i < 1200; ++i) {  // 20 a second for a minute and a half, two paths
        clock.set_ms(t0 + i * 50 * 3 / 2);
        attempt("10.0.0.9", i % 2 == 0 ? "/api/v1/stop-all" : "/api/v1/doses");
        if (i % 20 == 0) attempt("10.0.0.10", "/api/v1/stop-all");
    }
    for (int i = 0; i < 3; ++i) c->audit(op, "POST", "/api/v1/stop-all", 200, "{}", "10.0.0.9");
    api::ListQuery q;
    q.limit = 100;
    const json items = c->list_audit(q)["items"];
    std::map<std::string, std::vector<json>> by;
    for (const json& e : items) by[e["user"].get<std::string>() + "@" + e["address"].get<std::string>()].push_back(e);
    ASSERT_EQ(by["(anonymous)@10.0.0.9"].size(), 2u) << items.dump();
    ASSERT_EQ(by["(anonymous)@10.0.0.10"].size(), 2u) << items.dump();
    EXPECT_EQ(by["operator@10.0.0.9"].size(), 3u);
    EXPECT_EQ(by["(anonymous)@10.0.0.9"][0]["repeats"].get<int>() + by["(anonymous)@10.0.0.9"][1]["repeats"].get<int>(),
              1200);
    EXPECT_EQ(by["(anonymous)@10.0.0.9"][1]["repeats"], 800);  // the first minute: 800 attempts, 75 ms apart
    EXPECT_EQ(by["(anonymous)@10.0.0.9"][1]["status"], 401);
    EXPECT_TRUE(by["(anonymous)@10.0.0.9"][1]["last_at"].is_string());
    EXPECT_EQ(by["operator@10.0.0.9"][0]["repeats"], 1);
}

}  // namespace
}  // namespace feeder::service

namespace feeder::service {
namespace {

TEST_F(CoreTest, ARefillIsRequestedBeforeTheMealAHopperCannotServe) {
    auto c = make();
    all_online(*c);
    bus::UnitStateMsg m;
    m.bus = "line-a";
    m.unit = 1;  // d-a-inlet, nearly empty
    m.online = true;
    m.live.mode = proto::unit_mode::kReady;
    m.live.hopper_mg = 25'000;
    c->on_unit_state(m);
    c->start();
    c->tick();  // 05:50, before the first meal
    const json events = c->list_events(api::ListQuery{})["items"];
    int refills = 0;
    for (const auto& e : events)
        if (e["kind"] == "refill_needed") {
            ++refills;
            EXPECT_EQ(e["dispenser"], "d-a-inlet") << e.dump();
        }
    EXPECT_EQ(refills, 1) << events.dump();
    EXPECT_TRUE(link.sent.empty()) << "nothing dosed yet";
    c->tick();  // announced once
    int again = 0;
    const json later = c->list_events(api::ListQuery{})["items"];
    for (const auto& e : later) again += e["kind"] == "refill_needed";
    EXPECT_EQ(again, 1);
}

}  // namespace
}  // namespace feeder::service
