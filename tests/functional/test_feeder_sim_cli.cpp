// feeder-sim as a user runs it: bad input gets exit 2, a clear message and no output file.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "feeder/sim/calibration_io.hpp"

namespace fs = std::filesystem;

namespace {
struct CliRun {
    int code;
    std::string out;
};
CliRun sh(const std::string& args) {
    const std::string cmd = std::string(FEEDER_SIM_EXE) + " " + args + " 2>&1";
    FILE* p = popen(cmd.c_str(), "r");
    std::string out;
    char buf[4096];
    while (p && fgets(buf, sizeof buf, p)) out += buf;
    const int st = p ? pclose(p) : -1;
    return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, out};
}
std::string tmpdir() {
    const fs::path d = fs::temp_directory_path() / ("feeder-cli-" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d.string();
}
}  // namespace

TEST(FeederSimCli, BadScenarioExitsTwoNamingTheFieldAndWritesNothing) {
    const std::string d = tmpdir();
    {
        std::ifstream in(std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json");
        std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        const auto pos = text.find("\"max_flow_g_s\"");
        ASSERT_NE(pos, std::string::npos);
        text.replace(pos, 14, "\"max_flow_gs\"");
        std::ofstream(d + "/bad.json") << text;
    }
    const CliRun r = sh("calibrate --scenario " + d + "/bad.json --out " + d + "/cal.json");
    EXPECT_EQ(r.code, 2);
    EXPECT_NE(r.out.find("feeder.max_flow_g_s: required field missing"), std::string::npos) << r.out;
    EXPECT_FALSE(fs::exists(d + "/cal.json"));
    const CliRun r2 = sh("bench estimator --scenario " + d + "/missing.json --json " + d + "/b.json");
    EXPECT_EQ(r2.code, 2);
    EXPECT_NE(r2.out.find("cannot open"), std::string::npos);
    EXPECT_FALSE(fs::exists(d + "/b.json"));
    fs::remove_all(d);
}

TEST(FeederSimCli, CalibrateWritesAFileTheFirmwareConfigurationLoads) {
    const std::string d = tmpdir();
    const CliRun r = sh("calibrate --scenario " + std::string(FEEDER_SCENARIO_DIR) + "/still.json --method lm --out " +
                        d + "/cal.json");
    ASSERT_EQ(r.code, 0) << r.out;
    const feeder::EstimatorConfig c = feeder::sim::load_calibration(d + "/cal.json");
    EXPECT_NEAR(c.lin_counts_per_g, 420.0f, 2.0f);
    // without motion the tare and the converter's offset are one number: counts at an empty tray
    const double empty = c.best_p[feeder::kOffsetCounts] + c.best_p[feeder::kCountsPerG] * c.best_p[feeder::kTareG];
    EXPECT_NEAR(empty, 83500 + 420.0 * 350, 420.0 * 0.3);
    // a damaged file is refused with the field named
    std::ofstream(d + "/broken.json") << R"({"schema": "feeder-calibration/1", "tick_hz": 10})";
    try {
        feeder::sim::load_calibration(d + "/broken.json");
        FAIL() << "accepted a calibration without coefficients";
    } catch (const feeder::sim::CalibrationError& e) {
        EXPECT_NE(std::string(e.what()).find("linear: required field missing"), std::string::npos) << e.what();
    }
    fs::remove_all(d);
}

TEST(FeederSimCli, DemoDosesWithEveryController) {
    const CliRun r = sh("demo --scenario " + std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json --seed 3 --target 40");
    ASSERT_EQ(r.code, 0) << r.out;
    EXPECT_NE(r.out.find("p      target 40.0 g"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("fuzzy"), std::string::npos);
    EXPECT_NE(r.out.find("str"), std::string::npos);
}
