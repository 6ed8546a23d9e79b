// The make-up rule's caps: policy none, held or reduced meals, trays with feed left, make_up_max_pct and the day's ration.
#include <gtest/gtest.h>

#include "planner_fixture.hpp"

namespace feeder::planner::test {
namespace {

farm::Policies next_meal() {
    farm::Policies p = farm::default_policies();
    p.make_up = farm::MakeUp::kNextMeal;
    return p;
}

TEST(MakeUp, NothingUnderPolicyNoneOrIntoAHeldOrReducedMealOrWhenTraysHadFeedLeft) {
    farm::Policies none = farm::default_policies();
    EXPECT_EQ(none.make_up, farm::MakeUp::kNone) << "the default carries nothing";
    auto g = cap_make_up(none, 30, 100, 1000, 1.0, false);
    EXPECT_DOUBLE_EQ(g.granted_g, 0);
    EXPECT_NE(g.reason.find("policy none"), std::string::npos) << g.reason;
    EXPECT_DOUBLE_EQ(cap_make_up(next_meal(), 30, 100, 1000, 1.0, true).granted_g, 0);
    g = cap_make_up(next_meal(), 30, 100, 1000, 0.9, false);
    EXPECT_DOUBLE_EQ(g.granted_g, 0);
    EXPECT_NE(g.reason.find("trays had feed left"), std::string::npos) << g.reason;
    EXPECT_EQ(cap_make_up(next_meal(), 0, 100, 1000, 1.0, false).reason, "") << "nothing asked, nothing said";
}

TEST(MakeUp, CappedByTheMealsOwnPlanAndByTheDaysRation) {
    auto g = cap_make_up(next_meal(), 30, 100, 1000, 1.0, false);
    EXPECT_DOUBLE_EQ(g.granted_g, 30);
    g = cap_make_up(next_meal(), 80, 100, 1000, 1.0, false);
    EXPECT_DOUBLE_EQ(g.granted_g, 50) << "make_up_max_pct 50 of a 100 g meal";
    EXPECT_NE(g.reason.find("make_up_max_pct"), std::string::npos) << g.reason;
    g = cap_make_up(next_meal(), 30, 100, 12.34, 1.0, false);
    EXPECT_DOUBLE_EQ(g.granted_g, 12.3) << "the day's ration left, to 0.1 g";
    EXPECT_NE(g.reason.find("ration"), std::string::npos) << g.reason;
    EXPECT_DOUBLE_EQ(cap_make_up(next_meal(), 30, 100, -5, 1.0, false).granted_g, 0) << "the day is fed in full";
}

// The worked example: 36 kg/day in three 12 kg meals.
TEST(MakeUp, PlanMealAddsTheGrantedMakeUpToItsTotal) {
    farm::Farm f = fixture_farm();
    f.policies.make_up = farm::MakeUp::kNextMeal;
    PlanInputs in = base_inputs(f);
    const Plan day = plan_pond_day(f, "p1", kDay, in);
    in.now = day.meals[1].at;
    // m1 delivered 9 kg of 12 kg: 3 kg made up, within both caps
    in.make_up_g = 3000;
    in.delivered_today_g = 9000;
    PlannedMeal m = plan_meal(f, "p1", kDay, "m2", in);
    EXPECT_DOUBLE_EQ(m.make_up_g, 3000);
    EXPECT_DOUBLE_EQ(m.allocation.total_g, 15000);
    EXPECT_EQ(to_json(m)["make_up_g"], 3000.0);
    // m1 missed (12 kg short): at most half of m2's own 12 kg
    in.make_up_g = 12000;
    in.delivered_today_g = 0;
    m = plan_meal(f, "p1", kDay, "m2", in);
    EXPECT_DOUBLE_EQ(m.make_up_g, 6000);
    EXPECT_DOUBLE_EQ(m.allocation.total_g, 18000);
    // policy none: the plan says what it did not make up
    f.policies.make_up = farm::MakeUp::kNone;
    m = plan_meal(f, "p1", kDay, "m2", in);
    EXPECT_DOUBLE_EQ(m.make_up_g, 0);
    EXPECT_DOUBLE_EQ(m.allocation.total_g, 12000);
    EXPECT_NE(m.make_up_reason.find("not made up"), std::string::npos) << m.make_up_reason;
}

}  // namespace
}  // namespace feeder::planner::test
