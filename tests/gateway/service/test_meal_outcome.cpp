// The meal outcome rule: done within max(1 g, 1 % of planned), short beyond it with the grams, stopped by an emergency stop.
#include <gtest/gtest.h>

#include "feeder/service/meal_outcome.hpp"

namespace feeder::service {
namespace {

store::DoseRecord dose(double target_g, std::optional<double> delivered_g,
                       store::DoseStatus status = store::DoseStatus::kDelivered, const std::string& fault = "") {
    store::DoseRecord d;
    d.target_g = target_g;
    d.delivered_g = delivered_g;
    d.status = status;
    d.fault = fault;
    return d;
}

TEST(MealOutcome, TheToleranceIsOneGramOrOnePercentWhicheverIsMore) {
    EXPECT_DOUBLE_EQ(short_tolerance_g(50), 1.0);
    EXPECT_DOUBLE_EQ(short_tolerance_g(100), 1.0);
    EXPECT_DOUBLE_EQ(short_tolerance_g(162.1), 1.621);
    EXPECT_DOUBLE_EQ(short_tolerance_g(0), 1.0);
}

TEST(MealOutcome, DoneWithinTheToleranceShortBeyondItWithTheGrams) {
    // 162.1 g planned: 1.621 g may be missing
    auto o = meal_outcome(162.1, {dose(81.05, 81.0), dose(81.05, 80.5)});
    ASSERT_TRUE(o);
    EXPECT_EQ(o->status, store::MealStatus::kDone) << o->reason;
    EXPECT_NEAR(o->short_g, 0.6, 1e-9);
    o = meal_outcome(162.1, {dose(81.05, 81.0), dose(81.05, 79.4)});
    ASSERT_TRUE(o);
    EXPECT_EQ(o->status, store::MealStatus::kShort) << o->reason;
    EXPECT_NEAR(o->short_g, 1.7, 1e-9);
    EXPECT_NE(o->reason.find("160.4 g of 162.1 g delivered, 1.7 g short"), std::string::npos) << o->reason;
    // a small meal: the 1 g floor
    EXPECT_EQ(meal_outcome(50, {dose(50, 49.1)})->status, store::MealStatus::kDone);
    EXPECT_EQ(meal_outcome(50, {dose(50, 48.9)})->status, store::MealStatus::kShort);
    // over the plan is done
    EXPECT_EQ(meal_outcome(50, {dose(50, 50.4)})->status, store::MealStatus::kDone);
    EXPECT_DOUBLE_EQ(meal_outcome(50, {dose(50, 50.4)})->short_g, 0.0);
}

TEST(MealOutcome, AFaultedDoseMakesItShortAndTheReasonSaysWhich) {
    const auto o = meal_outcome(150, {dose(50, 50.0), dose(50, 12.5, store::DoseStatus::kAborted, "motor_stall"),
                                      dose(50, std::nullopt, store::DoseStatus::kLost, "unknown")});
    ASSERT_TRUE(o);
    EXPECT_EQ(o->status, store::MealStatus::kShort);
    EXPECT_DOUBLE_EQ(o->short_g, 87.5);
    EXPECT_NE(o->reason.find("2 of 3 doses not delivered (motor_stall, unknown)"), std::string::npos) << o->reason;
}

// Issue 14, finding 1: "Done" in green with 0.0 g of 162.1 g delivered after stop-all.
TEST(MealOutcome, AnEmergencyStopMakesItStoppedWithItsReasonAndGramsShort) {
    const auto o = meal_outcome(162.1,
                                {dose(54.0, 0.0, store::DoseStatus::kAborted, "stopped"),
                                 dose(54.0, 0.0, store::DoseStatus::kFailed, "stopped"),
                                 dose(54.1, 0.0, store::DoseStatus::kFailed, "stopped")},
                                "stop-all: storm (ana)");
    ASSERT_TRUE(o);
    EXPECT_EQ(o->status, store::MealStatus::kStopped);
    EXPECT_DOUBLE_EQ(o->short_g, 162.1);
    EXPECT_EQ(o->reason,
              "stopped (stop-all: storm (ana)): 0.0 g of 162.1 g delivered, 162.1 g short; 3 of 3 doses not "
              "delivered (stopped x3)");
    // stopped even when what landed is within the tolerance: the operator stopped it
    const auto late = meal_outcome(100, {dose(50, 50.0), dose(50, 49.5, store::DoseStatus::kAborted, "stopped")});
    ASSERT_TRUE(late);
    EXPECT_EQ(late->status, store::MealStatus::kStopped);
    EXPECT_NE(late->reason.find("by an emergency stop"), std::string::npos) << late->reason;
}

TEST(MealOutcome, NothingUntilEveryDoseIsFinalAndNoDosesIsShort) {
    EXPECT_FALSE(meal_outcome(100, {dose(50, 50.0), dose(50, 20.0, store::DoseStatus::kRunning)}));
    const auto none = meal_outcome(100, {});
    ASSERT_TRUE(none);
    EXPECT_EQ(none->status, store::MealStatus::kShort);
    EXPECT_DOUBLE_EQ(none->short_g, 100);
    EXPECT_EQ(meal_outcome(0, {})->status, store::MealStatus::kDone);
}

}  // namespace
}  // namespace feeder::service
