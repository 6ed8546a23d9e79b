// Ration factors against DOMAIN.md's worked examples, computed by hand in the comments.
#include <gtest/gtest.h>

#include "planner_fixture.hpp"

namespace feeder::planner::test {
namespace {

TEST(Ration, FeedingTableInterpolatesOnAbwAndClamps) {
    const auto table = farm::default_feeding_table();      // 0.1:25, 1:11, 3:7, 12:3, 25:1.3 (% per day)
    EXPECT_DOUBLE_EQ(feeding_rate_pct(table, 12.0), 3.0);  // Kasetsart: a 12 g shrimp at 3 %/day
    // 7.5 g lies halfway between 3 g (7 %) and 12 g (3 %): 7 - 0.5 x 4 = 5 %
    EXPECT_NEAR(feeding_rate_pct(table, 7.5), 5.0, 1e-12);
    // 2 g: halfway between 1 g (11 %) and 3 g (7 %): 9 %
    EXPECT_NEAR(feeding_rate_pct(table, 2.0), 9.0, 1e-12);
    EXPECT_DOUBLE_EQ(feeding_rate_pct(table, 0.01), 25.0);  // below the first row: clamped
    EXPECT_DOUBLE_EQ(feeding_rate_pct(table, 40.0), 1.3);   // above the last row: clamped
    EXPECT_NE(rate_factor(table, 40.0).reason.find("above its last row"), std::string::npos);
}

TEST(Ration, StockProjectionGrowsAndLoses) {
    farm::Stock s;
    s.count = 2000;
    s.abw_g = 5;
    s.sampled_on = {2026, 3, 1};
    s.growth_g_day = 0.2;
    s.daily_mortality_pct = 0.1;
    // 10 days on: ABW 5 + 10 x 0.2 = 7 g; count 2000 x 0.999^10 = 1980.09; biomass 13,860.6 g
    const StockProjection p = project_stock(s, {2026, 3, 11});
    EXPECT_EQ(p.days_since_sampling, 10);
    EXPECT_NEAR(p.abw_g, 7.0, 1e-12);
    EXPECT_NEAR(p.count, 1980.09, 0.01);
    EXPECT_NEAR(p.biomass_g, 13860.6, 0.1);
    // a plan date before the sampling uses the sampling as is
    EXPECT_EQ(project_stock(s, {2026, 2, 20}).abw_g, 5.0);
}

TEST(Ration, TrayRuleEachBand) {
    const farm::TrayPolicy tray{farm::default_tray_rules(), 24};
    // aqtinfo: all eaten +5 %; <= 10 % keep; 11-25 % -10 %; 26-50 % -30 %; > 50 % skip the next meal
    EXPECT_DOUBLE_EQ(tray_rule(tray, 0).factor.value, 1.05);
    EXPECT_DOUBLE_EQ(tray_rule(tray, 8).factor.value, 1.0);
    EXPECT_DOUBLE_EQ(tray_rule(tray, 10).factor.value, 1.0);  // "up to 10 %" includes 10
    EXPECT_DOUBLE_EQ(tray_rule(tray, 11).factor.value, 0.9);
    EXPECT_DOUBLE_EQ(tray_rule(tray, 25).factor.value, 0.9);
    EXPECT_DOUBLE_EQ(tray_rule(tray, 26).factor.value, 0.7);
    EXPECT_DOUBLE_EQ(tray_rule(tray, 50).factor.value, 0.7);
    EXPECT_FALSE(tray_rule(tray, 50).skip_next_meal);
    const TrayOutcome skip = tray_rule(tray, 62);
    EXPECT_TRUE(skip.skip_next_meal);
    EXPECT_NE(skip.factor.reason.find("next meal skipped"), std::string::npos) << skip.factor.reason;
    EXPECT_NE(tray_rule(tray, 0).factor.reason.find("all eaten"), std::string::npos);
    EXPECT_NE(tray_rule(tray, 20).factor.reason.find("-10 %"), std::string::npos) << tray_rule(tray, 20).factor.reason;
}

TEST(Ration, DissolvedOxygenGate) {
    const farm::Policies pol = farm::default_policies();  // hold < 3, reduce < 4 at x0.7
    const WaterQuality held = water_quality_gate(pol, 2.5);
    EXPECT_EQ(held.gate, Gate::kHold);
    EXPECT_EQ(held.factor.value, 0.0);
    EXPECT_EQ(held.factor.reason, "DO 2.5 mg/L < hold 3.0 mg/L: meal held");
    const WaterQuality reduced = water_quality_gate(pol, 3.5);
    EXPECT_EQ(reduced.gate, Gate::kReduce);
    EXPECT_DOUBLE_EQ(reduced.factor.value, 0.7);
    EXPECT_EQ(reduced.factor.reason, "DO 3.5 mg/L < reduce 4.0 mg/L: ration x0.70");
    EXPECT_EQ(water_quality_gate(pol, 3.0).gate, Gate::kReduce);  // the hold bound itself is not a hold
    EXPECT_EQ(water_quality_gate(pol, 5.0).gate, Gate::kOpen);
    EXPECT_EQ(water_quality_gate(pol, 5.0).factor.value, 1.0);
}

TEST(Ration, TemperatureCapsInHeatAndCutsInCold) {
    const farm::Policies pol = farm::default_policies();  // rows 25:0.75, 29:1, 31:1, 33:0.9
    const Factor hot = temperature_factor(pol.temperature, 33.0);
    EXPECT_LE(hot.value, 1.0);
    EXPECT_DOUBLE_EQ(hot.value, 0.9);
    EXPECT_NE(hot.reason.find("capped"), std::string::npos) << hot.reason;
    const Factor cold = temperature_factor(pol.temperature, 25.0);
    EXPECT_DOUBLE_EQ(cold.value, 0.75);
    EXPECT_NE(cold.reason.find("cut"), std::string::npos) << cold.reason;
    // 27 °C: halfway between 25 (0.75) and 29 (1.0) = 0.875
    EXPECT_NEAR(temperature_factor(pol.temperature, 27.0).value, 0.875, 1e-12);
    EXPECT_DOUBLE_EQ(temperature_factor(pol.temperature, 30.0).value, 1.0);
}

TEST(Ration, HeatCapHoldsEvenWhenTheTableWouldRaise) {
    // A table whose in-optimum row is 1.2 would interpolate to 1.1 at 32 °C; above the optimum the cap wins.
    farm::TemperaturePolicy t;
    t.table = {{31.0, 1.2}, {33.0, 1.0}};
    EXPECT_DOUBLE_EQ(temperature_factor(t, 32.0).value, 1.0);
    EXPECT_DOUBLE_EQ(temperature_factor(t, 30.0).value, 1.2);  // within the optimum the table is free
}

}  // namespace
}  // namespace feeder::planner::test
