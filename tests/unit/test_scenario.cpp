// Scenario loader: the shipped files load, and every kind of bad file is rejected naming its field.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "feeder/sim/scenario.hpp"

using namespace feeder::sim;
using nlohmann::json;

namespace {
std::string read(const std::string& name) {
    std::ifstream in(std::string(FEEDER_SCENARIO_DIR) + "/" + name);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

// Applies `edit` to paper-lab and returns the loader's message ("" when accepted).
std::string error_after(const std::function<void(json&)>& edit, const std::string& base = "paper-lab.json") {
    json j = json::parse(read(base));
    edit(j);
    try {
        parse_scenario(j.dump());
    } catch (const ScenarioError& e) {
        return e.what();
    }
    return "";
}
}  // namespace

TEST(Scenario, ShippedFilesLoad) {
    for (const char* f : {"paper-lab.json", "random-sea.json", "still.json"}) {
        const Scenario s = load_scenario(std::string(FEEDER_SCENARIO_DIR) + "/" + f);
        EXPECT_FALSE(s.name.empty());
        EXPECT_EQ(s.substeps(), 100);
    }
    const Scenario rs = load_scenario(std::string(FEEDER_SCENARIO_DIR) + "/random-sea.json");
    EXPECT_EQ(rs.platform.motion, Motion::kRandomSea);
    EXPECT_DOUBLE_EQ(rs.platform.heave.rms, 0.008);
    EXPECT_DOUBLE_EQ(rs.feeder.clump_mass_max_g, 0.8);
}

TEST(Scenario, RejectsMissingField) {
    EXPECT_NE(error_after([](json& j) { j["feeder"].erase("max_flow_g_s"); }).find("feeder.max_flow_g_s: required"),
              std::string::npos);
    EXPECT_NE(error_after([](json& j) { j.erase("scale"); }).find("scale: required"), std::string::npos);
    EXPECT_NE(error_after([](json& j) { j["imu"].erase("lever_arm_m"); }).find("imu.lever_arm_m"), std::string::npos);
}

TEST(Scenario, RejectsUnknownField) {
    EXPECT_NE(error_after([](json& j) { j["feeder"]["max_flow"] = 4; }).find("feeder.max_flow: unknown field"),
              std::string::npos);
    EXPECT_NE(error_after([](json& j) { j["extra"] = 1; }).find("extra: unknown field"), std::string::npos);
    // a field of another motion kind is unknown here
    EXPECT_NE(error_after([](json& j) { j["platform"]["gamma"] = 3.3; }).find("platform.gamma: unknown field"),
              std::string::npos);
}

TEST(Scenario, RejectsBadTypesAndRanges) {
    EXPECT_NE(error_after([](json& j) { j["feeder"]["max_flow_g_s"] = "4"; }).find("must be a number"),
              std::string::npos);
    EXPECT_NE(error_after([](json& j) { j["feeder"]["max_flow_g_s"] = -1; }).find("feeder.max_flow_g_s: must be > 0"),
              std::string::npos);
    EXPECT_NE(
        error_after([](json& j) { j["feeder"]["encoder_cpr"] = 2.5; }).find("feeder.encoder_cpr: must be an integer"),
        std::string::npos);
    EXPECT_NE(error_after([](json& j) {
                  j["feeder"]["residue_g"] = {0.3, 0.1};
              }).find("feeder.residue_g"),
              std::string::npos);
    EXPECT_NE(error_after([](json& j) { j["schema"] = "feeder-scenario/2"; }).find("schema"), std::string::npos);
    EXPECT_NE(error_after([](json& j) { j["platform"]["motion"] = "tornado"; }).find("platform.motion"),
              std::string::npos);
    EXPECT_NE(
        error_after([](json& j) { j["physics_rate_hz"] = 1005; }).find("physics_rate_hz: must be a whole multiple"),
        std::string::npos);
    EXPECT_NE(error_after([](json& j) { j["platform"]["crank_radius_m"] = 0.3; }).find("platform.crank_radius_m"),
              std::string::npos);
    EXPECT_NE(error_after([](json& j) { j["scale"]["adc_window_s"] = 0.5; }).find("scale.adc_window_s"),
              std::string::npos);
}

TEST(Scenario, Faults) {
    EXPECT_EQ(error_after([](json& j) {
                  j["faults"] = json::array(
                      {{{"kind", "motor_stall"}, {"at_s", 5}, {"duration_s", 2}}, {{"kind", "brownout"}, {"at_s", 9}}});
              }),
              "");
    EXPECT_NE(error_after([](json& j) {
                  j["faults"] = json::array({{{"kind", "gremlins"}, {"at_s", 5}}});
              }).find("faults[0].kind: unknown fault kind"),
              std::string::npos);
    EXPECT_NE(error_after([](json& j) {
                  j["faults"] = json::array({{{"kind", "imu_stuck"}}});
              }).find("faults[0].at_s: required"),
              std::string::npos);
    EXPECT_NE(error_after([](json& j) {
                  j["faults"] = json::array({{{"kind", "imu_stuck"}, {"at_s", 1}, {"when", 2}}});
              }).find("faults[0].when: unknown field"),
              std::string::npos);
}

TEST(Scenario, RejectsInvalidJson) {
    try {
        parse_scenario("{ not json");
        FAIL() << "accepted broken JSON";
    } catch (const ScenarioError& e) {
        EXPECT_NE(std::string(e.what()).find("not valid JSON"), std::string::npos);
    }
    EXPECT_THROW(load_scenario("/nonexistent/file.json"), ScenarioError);
}

// fuzz_scenario finding: a number no double can hold (1e400) escaped as nlohmann's out_of_range, not a
// ScenarioError, so feeder-sim died with "terminate called" instead of naming the problem. Rule: every bad file
// is a ScenarioError (reproducer: tests/fuzz/corpus/fuzz_scenario/number-overflow).
TEST(Scenario, NumberTooLargeForADoubleIsAScenarioError) {
    for (const std::string& text : {std::string("22222222320e222320ig}\n"), std::string(R"({"schema": 1e400})")}) {
        SCOPED_TRACE(text);
        try {
            parse_scenario(text);
            FAIL() << "accepted";
        } catch (const ScenarioError& e) {
            EXPECT_NE(std::string(e.what()).find("out of range for a double"), std::string::npos) << e.what();
        }
    }
}
