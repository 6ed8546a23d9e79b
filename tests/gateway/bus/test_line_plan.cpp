// LinePlan: the line feeds a handed-over meal only when it is due past its grace, the gateway is gone, nothing holds it, within its window and caps; a restart keeps the plan.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "feeder/bus/line_plan.hpp"

namespace {

namespace fs = std::filesystem;
using feeder::bus::DoseRequest;
using feeder::bus::LineActions;
using feeder::bus::LinePlan;
using feeder::bus::PlannedDoseIn;
using feeder::bus::SubmitResult;

constexpr int64_t kMin = 60'000;
constexpr int64_t kMeal = 1'800'000'000'000;  // farm time of the meal
constexpr int64_t kGrace = 15 * kMin;

// Runs what it is given at once: each started dose delivers `fraction` of its target.
class FakeLine final : public LineActions {
public:
    SubmitResult start(const DoseRequest& r) override {
        ++runs[r.dose_id];
        done[r.dose_id] = static_cast<int32_t>(r.target_mg * fraction);
        return SubmitResult::kQueued;
    }
    void end_unstarted(const DoseRequest& r, const std::string& reason) override { ended[r.dose_id] = reason; }
    std::optional<int32_t> delivered_mg(int, uint32_t id) const override {
        auto it = done.find(id);
        if (it == done.end() || held_back) return std::nullopt;
        return it->second;
    }
    double fraction = 1.0;
    bool held_back = false;  // results not final yet
    std::map<uint32_t, int> runs;
    std::map<uint32_t, int32_t> done;
    std::map<uint32_t, std::string> ended;
};

class LinePlanTest : public ::testing::Test {
protected:
    void SetUp() override {
        dir_ = fs::temp_directory_path() / ("line-plan-" + std::to_string(getpid()) + "-" +
                                            ::testing::UnitTest::GetInstance()->current_test_info()->name());
        fs::remove_all(dir_);
        fs::create_directories(dir_);
    }
    void TearDown() override { fs::remove_all(dir_); }
    fs::path file() const { return dir_ / "line-plan.json"; }

    // A meal of two doses on unit 1 and one on unit 2, 100 g each, fed at x1 (farm = system time).
    static void hand_over(LinePlan& p, const std::string& meal = "pond-a/early/2027-01-15", uint32_t first_id = 100,
                          int64_t start = kMeal) {
        for (uint32_t i = 0; i < 3; ++i) {
            PlannedDoseIn d;
            d.unit = i < 2 ? 1 : 2;
            d.dose_id = first_id + i;
            d.target_mg = 100'000;
            d.pond = "pond-a";
            d.meal_key = meal;
            d.local_date = "2027-01-15";
            d.start_ms = start;
            d.grace_ms = kGrace;
            d.window_end_ms = start + 60 * kMin;
            d.meal_doses = 3;
            p.on_planned(d);
        }
    }
    fs::path dir_;
};

// steady and system ms: the gateway beats until `gone`, farm time runs with system time
TEST_F(LinePlanTest, FedOnceByTheLineWhenTheGatewayIsGonePastTheGrace) {
    LinePlan p(file(), "line-a");
    FakeLine line;
    hand_over(p);
    const int64_t gone = kMeal - 5 * kMin;  // kill -9 five minutes before the meal
    p.on_heartbeat(gone, 1.0, gone, gone);
    p.tick(kMeal + 10 * kMin, kMeal + 10 * kMin, line);  // gone 15 min, but not yet start + grace
    EXPECT_TRUE(line.runs.empty());
    for (int64_t t = kMeal + kGrace + 1; t < kMeal + kGrace + 10 * kMin; t += kMin) p.tick(t, t, line);
    EXPECT_EQ(line.runs, (std::map<uint32_t, int>{{100, 1}, {101, 1}, {102, 1}}));
    EXPECT_TRUE(line.ended.empty());
    ASSERT_EQ(p.meals().size(), 1u);
    EXPECT_EQ(p.meals()[0].state, "ended");
    EXPECT_EQ(p.meals()[0].why, "fed by the line");
}

TEST_F(LinePlanTest, APresentGatewayOrItsClaimKeepsTheLineOff) {
    LinePlan p(file(), "line-a");
    FakeLine line;
    hand_over(p);
    hand_over(p, "pond-a/midday/2027-01-15", 200);
    p.on_claim("pond-a/midday/2027-01-15", "fed");
    for (int64_t t = kMeal; t < kMeal + 90 * kMin; t += kMin) {
        p.on_heartbeat(t, 1.0, t, t);  // the gateway beats on (and has not claimed early: it is late)
        p.tick(t, t, line);
    }
    // then it goes: the claimed meal stays the gateway's, the unclaimed one's window has passed
    for (int64_t t = kMeal + 90 * kMin; t < kMeal + 200 * kMin; t += kMin) p.tick(t, t, line);
    EXPECT_TRUE(line.runs.empty());
    EXPECT_TRUE(line.ended.empty()) << "the doses of a meal the line never took are the gateway's to end";
}

TEST_F(LinePlanTest, AHoldWinsAndEndsTheDosesWithItsReason) {
    LinePlan p(file(), "line-a");
    FakeLine line;
    hand_over(p);
    p.on_hold("pond-a", true, "DO gate: 2.1 mg/L below 3");
    p.on_heartbeat(kMeal - 5 * kMin, 1.0, kMeal - 5 * kMin, kMeal - 5 * kMin);
    for (int64_t t = kMeal; t < kMeal + 60 * kMin; t += kMin) p.tick(t, t, line);
    EXPECT_TRUE(line.runs.empty());
    ASSERT_EQ(line.ended.size(), 3u);
    EXPECT_EQ(line.ended[100], "held at the line: DO gate: 2.1 mg/L below 3");
}

TEST_F(LinePlanTest, TheGatewayGivingAMealBackLetsTheLineEndIt) {
    LinePlan p(file(), "line-a");
    FakeLine line;
    hand_over(p);
    p.on_claim("pond-a/early/2027-01-15", "line");
    // the gateway is present again, the window is over: the line ends what it never started
    const int64_t t = kMeal + 61 * kMin;
    p.on_heartbeat(t, 1.0, t, t);
    p.tick(t, t, line);
    EXPECT_TRUE(line.runs.empty());
    ASSERT_EQ(line.ended.size(), 3u);
    EXPECT_EQ(line.ended[102], "its window passed before the line could start it");
}

TEST_F(LinePlanTest, AUnitsNextDoseWaitsForItsLastAndStopsAtTheMealCap) {
    LinePlan p(file(), "line-a");
    FakeLine line;
    line.fraction = 1.25;  // each dose overshoots by 25 %
    hand_over(p);
    p.on_heartbeat(kMeal - 5 * kMin, 1.0, kMeal - 5 * kMin, kMeal - 5 * kMin);
    line.held_back = true;
    p.tick(kMeal + kGrace + kMin, kMeal + kGrace + kMin, line);
    EXPECT_EQ(line.runs, (std::map<uint32_t, int>{{100, 1}, {102, 1}})) << "one dose per unit at a time";
    line.held_back = false;
    p.tick(kMeal + kGrace + 2 * kMin, kMeal + kGrace + 2 * kMin, line);
    // unit 1: 125 g done + 100 g > 1.1 x 200 g planned: its second dose is not started
    EXPECT_EQ(line.runs.count(101), 0u);
    EXPECT_EQ(line.ended[101], "over the meal cap (110 % of the plan)");
}

TEST_F(LinePlanTest, ARestartedBridgeFeedsFromItsStoredPlanAndDecidesNothingTwice) {
    const int64_t gone = kMeal - 5 * kMin;
    {
        LinePlan p(file(), "line-a");
        hand_over(p);
        hand_over(p, "pond-a/midday/2027-01-15", 200, kMeal + 330 * kMin);
        p.on_heartbeat(gone, 1.0, gone, gone);
        p.on_hold("pond-b", true, "paused");
    }
    FakeLine line;
    {
        // the bridge restarts at kMeal + 20 min (steady time restarts too); the gateway is still gone
        LinePlan p(file(), "line-a");
        const int64_t t0 = kMeal + 20 * kMin;
        p.tick(5'000, t0, line);  // first tick: absence is counted from here
        EXPECT_TRUE(line.runs.empty()) << "absent only after the grace in real time since this start";
        p.tick(5'000 + kGrace + 1, t0 + kGrace + 1, line);
        EXPECT_EQ(line.runs.size(), 2u) << "one dose per unit at a time";
        p.tick(5'000 + kGrace + 2, t0 + kGrace + 2, line);
        EXPECT_EQ(line.runs.size(), 3u);
    }
    LinePlan again(file(), "line-a");
    const int64_t t1 = kMeal + 40 * kMin;
    again.tick(1, t1, line);
    again.tick(2 + kGrace, t1 + kGrace + 1, line);
    for (const auto& [id, n] : line.runs) EXPECT_EQ(n, 1) << "dose " << id;
    EXPECT_EQ(line.runs.size(), 3u) << "the midday meal is not due yet";
}

TEST_F(LinePlanTest, AClaimThatCameBeforeThePlanStillKeepsTheLineOff) {
    LinePlan p(file(), "line-a");
    FakeLine line;
    p.on_claim("pond-a/early/2027-01-15", "fed");
    hand_over(p);
    p.on_heartbeat(kMeal - 5 * kMin, 1.0, kMeal - 5 * kMin, kMeal - 5 * kMin);
    for (int64_t t = kMeal; t < kMeal + 60 * kMin; t += kMin) p.tick(t, t, line);
    EXPECT_TRUE(line.runs.empty());
    EXPECT_TRUE(line.ended.empty());
}

TEST_F(LinePlanTest, AnUnreadablePlanIsRefusedWithWhatToDo) {
    { std::ofstream(file()) << "{not json"; }
    try {
        LinePlan p(file(), "line-a");
        FAIL() << "accepted";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("move it away"), std::string::npos) << e.what();
    }
}

}  // namespace
