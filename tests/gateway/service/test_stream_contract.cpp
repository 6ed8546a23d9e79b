// Every stream message the core emits, through a meal, its doses and the operator's actions, is a StreamMessage.
#include <gtest/gtest.h>

#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "feeder/api/json_schema.hpp"
#include "feeder/service/core.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using api::json;
using namespace feeder::service::testing;

// "" when `m` is a StreamMessage, else every error (pointer: detail).
std::string stream_errors(const json& m) {
    const json& schema = openapi().at("/components/schemas/StreamMessage"_json_pointer);
    std::string out;
    for (const auto& e : api::validate_schema(openapi(), schema, m)) out += e.pointer + ": " + e.detail + "; ";
    return out;
}

class StreamContract : public ::testing::Test {
protected:
    StreamContract() {
        core = core_on(farm, clock, link);
        core->set_stream([this](const json& m) { seen.push_back(m); });
    }
    void all_online() {
        for (const char* bus : {"line-a", "line-b"})
            for (int u = 1; u <= 3; ++u) core->on_unit_state(ready_unit(bus, u));
    }
    // Checks every message so far against the schema; returns how many there were of each type.
    std::map<std::string, int> check_all() {
        std::map<std::string, int> types;
        for (const auto& m : seen) {
            EXPECT_EQ(stream_errors(m), "") << m.dump();
            ++types[m.value("type", "?")];
        }
        return types;
    }

    FarmDir farm;
    FarmClock clock = FarmClock::manual(local("2026-12-14T05:50"));
    FakeLink link;
    std::unique_ptr<GatewayCore> core;
    std::vector<json> seen;
    api::Principal op{"operator", api::Role::kOperator};
};

TEST(StreamSchema, TheDocumentDefinesEveryMessageOnceWithOneNamePerValue) {
    const json& s = openapi().at("/components/schemas/StreamMessage"_json_pointer);
    ASSERT_TRUE(s.contains("oneOf"));
    std::set<std::string> types;
    for (const auto& form : s["oneOf"]) EXPECT_TRUE(types.insert(form["properties"]["type"]["const"]).second);
    EXPECT_EQ(types, (std::set<std::string>{"unit_state", "dose_progress", "dose", "event", "meal", "pond", "zone"}));
    // the names the dose_progress message once carried twice are gone
    const json& p = openapi().at("/components/schemas/DoseProgress"_json_pointer);
    EXPECT_FALSE(p.value("additionalProperties", true));
    for (const char* gone : {"dose", "mass_g", "state"}) EXPECT_FALSE(p["properties"].contains(gone)) << gone;
    for (const char* kept : {"dose_id", "delivered_g", "dose_state"}) EXPECT_TRUE(p["properties"].contains(kept));
    // and a message with a duplicate is refused
    const json dup = {{"type", "dose_progress"},
                      {"data",
                       {{"dose_id", 7},
                        {"dose", 7},
                        {"dispenser", "d"},
                        {"pond", "p"},
                        {"zone", "z"},
                        {"target_g", 10},
                        {"delivered_g", 5},
                        {"progress_pct", 50},
                        {"dose_state", "fill"},
                        {"elapsed_s", 4.2},
                        {"at", "2026-12-14T00:00:00Z"}}}};
    EXPECT_NE(stream_errors(dup), "");
}

TEST_F(StreamContract, AMealItsDosesAndTheOperatorsActionsEmitOnlyDocumentedMessages) {
    all_online();
    core->start();
    clock.set_ms(local("2026-12-14T06:00") + 500);
    core->tick();
    ASSERT_GE(link.sent.size(), 2u);
    // progress of every dose, then one fails and the rest are delivered
    for (const auto& r : link.sent) core->on_dose_progress(progress_of(r));
    core->on_dose_result(result_of(link.sent.front(), proto::dose_status::kAborted));
    for (std::size_t i = 1; i < link.sent.size(); ++i) core->on_dose_result(result_of(link.sent[i]));
    // the operator: a zone override and its clearing, an observation, a pause, a refill, an ack, stop-all
    core->set_zone_override("a-centre", {{"weight", 0.5}}, op);
    core->clear_zone_override("a-centre", op);
    core->post_observation({{"pond", "pond-a"}, {"kind", "do_mg_l"}, {"value", 5.5}}, op);
    core->set_pond_paused("pond-b", true, "harvest", op);
    core->refill_dispenser("d-a-inlet", {{"mass_g", 500}}, op);
    const auto events = core->list_events(api::ListQuery{})["items"];
    ASSERT_FALSE(events.empty());
    core->ack_event(events.front()["id"].get<std::int64_t>(), op);
    core->stop_all({{"reason", "storm"}}, op);
    // a unit drops off the line and comes back
    auto gone = ready_unit("line-a", 1);
    gone.online = false;
    core->on_unit_state(gone);
    core->on_unit_state(ready_unit("line-a", 1));

    const auto types = check_all();
    for (const char* t : {"unit_state", "dose_progress", "dose", "event", "meal", "pond", "zone"})
        EXPECT_GT(types.count(t) ? types.at(t) : 0, 0) << "no " << t << " message was emitted";
    // the snapshot a new client gets is made of the same messages
    for (const auto& m : core->stream_snapshot()) EXPECT_EQ(stream_errors(m), "") << m.dump();
}

TEST_F(StreamContract, DoseProgressCarriesEachValueOnceUnderItsDocumentedName) {
    all_online();
    core->start();
    clock.set_ms(local("2026-12-14T06:00") + 500);
    core->tick();
    ASSERT_FALSE(link.sent.empty());
    seen.clear();
    const auto& r = link.sent.front();
    core->on_dose_progress(progress_of(r));
    ASSERT_EQ(seen.size(), 1u);
    const json& d = seen[0]["data"];
    EXPECT_EQ(seen[0]["type"], "dose_progress");
    EXPECT_EQ(d["dose_id"], r.dose_id);
    const auto half_mg = r.target_mg / 2;  // the fixture reports half the target, in whole mg
    EXPECT_NEAR(d["delivered_g"].get<double>(), static_cast<double>(half_mg) / 1000.0, 1e-9);
    EXPECT_EQ(d["dose_state"], "fill");
    EXPECT_NEAR(d["elapsed_s"].get<double>(), 4.2, 1e-9);
    for (const char* gone : {"dose", "mass_g", "state"}) EXPECT_FALSE(d.contains(gone)) << gone;
    EXPECT_EQ(stream_errors(seen[0]), "");
}

}  // namespace
}  // namespace feeder::service
