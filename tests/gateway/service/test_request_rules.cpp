// The request rules the core once checked by hand are openapi.json's only: the schema refuses each, every example agrees.
#include <gtest/gtest.h>

#include <functional>
#include <memory>
#include <string>

#include "feeder/api/json_schema.hpp"
#include "feeder/service/core.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using api::json;
using namespace feeder::service::testing;

// The pointers of the errors of `body` against components.schemas.<name>, "" when it is valid.
std::string errors(const std::string& name, const json& body) {
    const json& schema = openapi().at(json::json_pointer("/components/schemas/" + name));
    std::string out;
    for (const auto& e : api::validate_schema(openapi(), schema, body)) out += (out.empty() ? "" : " ") + e.pointer;
    return out;
}

TEST(RequestRules, CommissioningMassesHaveOneRule) {
    EXPECT_EQ(errors("CommissioningJobRequest", {{"dispenser", "d"}, {"masses_g", {0, 100, 250, 500}}}), "");
    EXPECT_EQ(errors("CommissioningJobRequest", {{"dispenser", "d"}}), "");  // every other field has a default
    EXPECT_EQ(errors("CommissioningJobRequest", {{"dispenser", "d"}, {"masses_g", {-1, 50}}}), "/masses_g/0");
    EXPECT_EQ(errors("CommissioningJobRequest", {{"dispenser", "d"}, {"masses_g", {2001, 0}}}), "/masses_g/0");
    EXPECT_EQ(errors("CommissioningJobRequest", {{"dispenser", "d"}, {"masses_g", {100}}}), "/masses_g");
    json thirteen = json::array();
    for (int i = 1; i <= 13; ++i) thirteen.push_back(i * 10);
    EXPECT_EQ(errors("CommissioningJobRequest", {{"dispenser", "d"}, {"masses_g", thirteen}}), "/masses_g");
    EXPECT_EQ(errors("CommissioningJobRequest", {{"dispenser", "d"}, {"pipeline", "fast"}}), "/pipeline");
    EXPECT_EQ(errors("CommissioningJobRequest", {{"dispenser", "d"}, {"hold_s", 5}}), "/hold_s");
}

TEST(RequestRules, ObservationRangesAndZonesFollowTheKind) {
    EXPECT_EQ(errors("ObservationRequest", {{"pond", "p"}, {"kind", "do_mg_l"}, {"value", 5}}), "");
    EXPECT_EQ(errors("ObservationRequest", {{"pond", "p"}, {"kind", "do_mg_l"}, {"value", 31}}), "/value");
    EXPECT_EQ(errors("ObservationRequest", {{"pond", "p"}, {"kind", "temperature_c"}, {"value", 46}}), "/value");
    EXPECT_EQ(errors("ObservationRequest", {{"pond", "p"}, {"kind", "temperature_c"}, {"value", 30}}), "");
    EXPECT_EQ(errors("ObservationRequest", {{"pond", "p"}, {"kind", "tray_leftover_pct"}, {"value", 10}}), "/zone");
    EXPECT_EQ(
        errors("ObservationRequest", {{"pond", "p"}, {"zone", nullptr}, {"kind", "tray_leftover_pct"}, {"value", 10}}),
        "/zone");
    const auto tray = [](double value_pct) {
        return json{{"pond", "p"}, {"zone", "z"}, {"kind", "tray_leftover_pct"}, {"value", value_pct}};
    };
    EXPECT_EQ(errors("ObservationRequest", tray(10)), "");
    EXPECT_EQ(errors("ObservationRequest", tray(101)), "/value");
    EXPECT_EQ(errors("ObservationRequest", {{"pond", "p"}, {"zone", "z"}, {"kind", "activity_index"}, {"value", 1.5}}),
              "/value");
    EXPECT_EQ(errors("ObservationRequest", {{"pond", "p"}, {"zone", "z"}, {"kind", "shrimp_count"}, {"value", -1}}),
              "/value");
}

TEST(RequestRules, TheOtherBodiesCarryTheCoresFormerLimits) {
    EXPECT_EQ(errors("DoseRequest", {{"dispenser", "d"}, {"target_g", 0.5}}), "/target_g");
    EXPECT_EQ(errors("DoseRequest", {{"dispenser", "d"}, {"target_g", -5}}), "/target_g") << "one complaint per field";
    EXPECT_EQ(errors("DoseRequest", {{"dispenser", "d"}, {"target_g", 1}}), "");
    EXPECT_EQ(errors("DoseRequest", {{"dispenser", "d"}, {"target_g", 10}, {"controller", "pid"}}), "/controller");
    EXPECT_EQ(errors("DoseRequest", {{"dispenser", "d"}, {"target_g", 10}, {"controller", "str"}}), "");
    EXPECT_EQ(errors("SamplingRequest", {{"count", 600}, {"abw_g", 201}}), "/abw_g");
    EXPECT_EQ(errors("SamplingRequest", {{"count", 600.5}, {"abw_g", 12}}), "/count");
    EXPECT_EQ(errors("SamplingRequest", {{"count", 600}, {"abw_g", 12}}), "");
    EXPECT_EQ(errors("ZoneOverrideRequest", {{"weight", 1.5}}), "/weight");
    EXPECT_EQ(errors("ZoneOverrideRequest", {{"weight", 0.4}}), "");
    EXPECT_EQ(errors("UserCreate", {{"name", "Bob"}, {"role", "viewer"}}), "/name");
    EXPECT_EQ(errors("UserCreate", {{"name", "bob.2"}, {"role", "viewer"}}), "");
    EXPECT_EQ(errors("CommissioningAction", {{"action", "start"}}), "/action");
    EXPECT_EQ(errors("CommissioningAction", {{"action", "rollback"}}), "");
    EXPECT_EQ(errors("RefillRequest", {{"mass_g", 0}}), "/mass_g");
}

// Every example in the document is valid against the schema it illustrates.
TEST(RequestRules, EveryExampleAgreesWithItsSchema) {
    int checked = 0;
    std::function<void(const json&, const std::string&)> walk = [&](const json& node, const std::string& at) {
        if (node.is_object()) {
            if (auto ex = node.find("examples"); ex != node.end() && ex->is_array() && !node.contains("$ref")) {
                for (const auto& e : *ex) {
                    for (const auto& err : api::validate_schema(openapi(), node, e))
                        ADD_FAILURE() << at << ": example " << e.dump() << ": " << err.pointer << " " << err.detail;
                    ++checked;
                }
            }
            for (auto it = node.begin(); it != node.end(); ++it) walk(*it, at + "/" + it.key());
        } else if (node.is_array()) {
            for (std::size_t i = 0; i < node.size(); ++i) walk(node[i], at + "/" + std::to_string(i));
        }
    };
    walk(openapi()["components"]["schemas"], "#/components/schemas");
    EXPECT_GT(checked, 0);
}

// The core trusts a body the schema passed, and keeps the checks a schema cannot make.
TEST(RequestRules, TheCoreKeepsOnlyTheSemanticChecks) {
    FarmDir farm;
    CoreOptions o;
    o.config_path = farm.config();
    o.data_dir = farm.dir / "data";
    o.clock = FarmClock::manual(local("2026-12-14T05:50"));
    GatewayCore core(o);
    const api::Principal op{"operator", api::Role::kOperator};
    try {
        core.create_commissioning_job({{"dispenser", "nope"}, {"masses_g", {0, 50}}}, op);
        ADD_FAILURE() << "an unknown dispenser is refused";
    } catch (const api::ApiError& e) {
        EXPECT_EQ(e.status(), 400);
    }
    try {
        core.refill_dispenser("d-a-inlet", {{"mass_g", 1500}}, op);  // over its 1000 g hopper
        ADD_FAILURE() << "more than the hopper holds is refused";
    } catch (const api::ApiError& e) {
        EXPECT_EQ(e.status(), 400);
    }
    try {
        core.post_observation({{"pond", "pond-a"}, {"zone", "b-inlet"}, {"kind", "tray_leftover_pct"}, {"value", 5}},
                              op);
        ADD_FAILURE() << "a zone of another pond is refused";
    } catch (const api::ApiError& e) {
        EXPECT_EQ(e.status(), 400);
    }
}

}  // namespace
}  // namespace feeder::service
