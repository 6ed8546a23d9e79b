// Day plans: the worked example, DO hold/reduce, temperature, tray skip, stale readings, JSON shape, one meal.
#include <gtest/gtest.h>

#include <set>

#include "planner_fixture.hpp"

namespace feeder::planner::test {
namespace {

TEST(Plan, WorkedExample36KgIn3Meals) {
    // DOMAIN.md: 100,000 shrimp x 12 g = 1,200 kg biomass; at 3 %/day = 36 kg/day; 3 equal meals = 12 kg each.
    const farm::Farm f = fixture_farm();
    const Plan p = plan_pond_day(f, "p1", kDay, base_inputs(f));
    EXPECT_DOUBLE_EQ(p.stock.biomass_g, 1.2e6);
    EXPECT_DOUBLE_EQ(p.rate_pct.value, 3.0);
    EXPECT_DOUBLE_EQ(p.daily_ration_g, 36000.0);
    ASSERT_EQ(p.meals.size(), 3u);
    for (const auto& m : p.meals) {
        EXPECT_EQ(m.status, MealStatus::kPlanned) << m.reason;
        EXPECT_DOUBLE_EQ(m.allocation.total_g, 12000.0);
        EXPECT_EQ(dispensed_dg(m.allocation), 120000);  // exactly the meal
        EXPECT_EQ(m.allocation.unserved_g, 0.0);
        // equal priors: 4 kg per zone; z1 has two dispensers at 2 kg each, 4 doses of 500 g
        EXPECT_DOUBLE_EQ(zone_mass(m.allocation, "z1"), 4000.0);
        EXPECT_DOUBLE_EQ(zone_mass(m.allocation, "z3"), 4000.0);
        EXPECT_DOUBLE_EQ(mass_of(m.allocation, "d1a"), 2000.0);
        EXPECT_DOUBLE_EQ(mass_of(m.allocation, "d2"), 4000.0);
        for (const auto& s : m.allocation.dispensers) {
            double sum = 0;
            for (double d : s.doses_g) {
                EXPECT_LE(d, f.policies.max_dose_g);
                sum += d;
            }
            EXPECT_NEAR(sum, s.mass_g, 1e-9);
        }
    }
    EXPECT_EQ(p.meals[0].allocation.dispensers[0].doses_g.size(), 4u);  // 2000 g / 500 g
    EXPECT_TRUE(p.refill_requests.empty());
}

TEST(Plan, MealSharesFromTheConfig) {
    // 30/20/30/20 of 36 kg = 10.8 / 7.2 / 10.8 / 7.2 kg
    json patch = json::parse(R"({"ponds": [{"id": "p1", "name": "Pond 1", "area_m2": 600,
        "stock": {"count": 100000, "abw_g": 12, "sampled_on": "2026-03-10", "growth_g_day": 0},
        "meals": [{"id": "a", "time": "06:00", "share": 0.3}, {"id": "b", "time": "11:30", "share": 0.2},
                  {"id": "c", "time": "17:30", "share": 0.3}, {"id": "d", "time": "22:00", "share": 0.2}]}]})");
    json doc = fixture_doc();
    patch["ponds"][0]["zones"] = doc["ponds"][0]["zones"];
    const farm::Farm f = fixture_farm(patch);
    const Plan p = plan_pond_day(f, "p1", kDay, base_inputs(f));
    ASSERT_EQ(p.meals.size(), 4u);
    const double expect_g[] = {10800, 7200, 10800, 7200};
    for (int i = 0; i < 4; ++i) EXPECT_DOUBLE_EQ(p.meals[i].allocation.total_g, expect_g[i]);
}

TEST(Plan, LowOxygenHoldsEveryMealWithTheReason) {
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    in.do_mg_l = Reading{2.5, in.now};
    const Plan p = plan_pond_day(f, "p1", kDay, in);
    EXPECT_EQ(p.water_quality.value, 0.0);
    EXPECT_EQ(p.daily_ration_g, 0.0);
    for (const auto& m : p.meals) {
        EXPECT_EQ(m.status, MealStatus::kHeld);
        EXPECT_EQ(m.reason, "DO 2.5 mg/L < hold 3.0 mg/L: meal held");
        EXPECT_EQ(m.allocation.total_g, 0.0);
        EXPECT_TRUE(m.allocation.dispensers.empty());
        EXPECT_DOUBLE_EQ(m.nominal_g, 12000.0);  // what was held
    }
}

TEST(Plan, ModerateOxygenReducesTheRation) {
    // DO 3.5 mg/L: between hold 3 and reduce 4 => x0.7: 36 kg x 0.7 = 25.2 kg, 8.4 kg a meal
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    in.do_mg_l = Reading{3.5, in.now};
    const Plan p = plan_pond_day(f, "p1", kDay, in);
    EXPECT_DOUBLE_EQ(p.daily_ration_g, 25200.0);
    for (const auto& m : p.meals) {
        EXPECT_EQ(m.status, MealStatus::kReduced);
        EXPECT_NE(m.reason.find("DO 3.5 mg/L < reduce 4.0 mg/L"), std::string::npos) << m.reason;
        EXPECT_DOUBLE_EQ(m.allocation.total_g, 8400.0);
    }
}

TEST(Plan, StaleReadingsAreIgnoredAndThePlanSaysSo) {
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    in.do_mg_l = Reading{2.0, in.now + (-7 * 3600)};  // 7 h old > observation_max_age_h 6
    in.temperature_c = Reading{25.0, in.now + (-7 * 3600)};
    const Plan p = plan_pond_day(f, "p1", kDay, in);
    EXPECT_EQ(p.water_quality.value, 1.0);
    EXPECT_NE(p.water_quality.reason.find("7.0 h old"), std::string::npos) << p.water_quality.reason;
    EXPECT_NE(p.water_quality.reason.find("ignored"), std::string::npos);
    EXPECT_EQ(p.temperature.value, 1.0);
    EXPECT_TRUE(has_note(p.reasons, "temperature reading 7.0 h old"));
    EXPECT_DOUBLE_EQ(p.daily_ration_g, 36000.0);
    for (const auto& m : p.meals) EXPECT_EQ(m.status, MealStatus::kPlanned);
}

TEST(Plan, HeatCapsAndColdCuts) {
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    in.temperature_c = Reading{33.0, in.now};
    const Plan hot = plan_pond_day(f, "p1", kDay, in);
    // 33 °C: default table 0.9 => 36 kg x 0.9 = 32.4 kg (never more than the 36 kg at the optimum)
    EXPECT_LE(hot.temperature.value, 1.0);
    EXPECT_DOUBLE_EQ(hot.daily_ration_g, 32400.0);
    EXPECT_EQ(hot.meals[0].status, MealStatus::kReduced);
    EXPECT_NE(hot.meals[0].reason.find("capped"), std::string::npos);

    in.temperature_c = Reading{25.0, in.now};
    const Plan cold = plan_pond_day(f, "p1", kDay, in);
    // 25 °C: 0.75 => 27 kg
    EXPECT_DOUBLE_EQ(cold.daily_ration_g, 27000.0);
    EXPECT_NE(cold.temperature.reason.find("cut"), std::string::npos);
}

TEST(Plan, TrayLeftoverOverHalfSkipsTheNextMealOnly) {
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    // trays read at 08:00 local after the 06:00 meal: 55 % and 69 % left, mean 62 % > 50 % => skip next (14:00)
    in.now = at("2026-03-10T08:30:00+07:00");
    in.last_tray_check = TrayCheck{at("2026-03-10T08:00:00+07:00"), {{"z1", 55}, {"z3", 69}}};
    in.do_mg_l = Reading{6.0, in.now};
    in.temperature_c = Reading{30.0, in.now};
    const Plan p = plan_pond_day(f, "p1", kDay, in);
    ASSERT_EQ(p.meals.size(), 3u);
    EXPECT_EQ(p.meals[0].status, MealStatus::kPlanned);  // 06:00 was before the check
    EXPECT_EQ(p.meals[1].status, MealStatus::kHeld);
    EXPECT_NE(p.meals[1].reason.find("62 % left"), std::string::npos) << p.meals[1].reason;
    EXPECT_NE(p.meals[1].reason.find("next meal skipped"), std::string::npos);
    EXPECT_EQ(p.meals[1].allocation.total_g, 0.0);
    EXPECT_EQ(p.meals[2].status, MealStatus::kPlanned);
    EXPECT_DOUBLE_EQ(p.meals[2].allocation.total_g, 12000.0);  // the skip band adjusts nothing else
}

TEST(Plan, TrayCheckAfterTheLastMealSkipsTomorrowsFirst) {
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    in.last_tray_check = TrayCheck{at("2026-03-09T22:00:00+07:00"), {{"z2", 80}}};  // after yesterday's 20:00
    const Plan p = plan_pond_day(f, "p1", kDay, in);
    EXPECT_EQ(p.meals[0].status, MealStatus::kHeld);
    EXPECT_EQ(p.meals[1].status, MealStatus::kPlanned);
}

TEST(Plan, TrayBandsAdjustTheDay) {
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    in.last_tray_check = TrayCheck{in.now + (-3600), {{"z1", 30}, {"z2", 40}, {"z3", 35}}};  // mean 35 %: -30 %
    const Plan p = plan_pond_day(f, "p1", kDay, in);
    EXPECT_DOUBLE_EQ(p.tray.value, 0.7);
    EXPECT_DOUBLE_EQ(p.daily_ration_g, 25200.0);  // 36 kg x 0.7
    EXPECT_EQ(p.meals[0].status, MealStatus::kPlanned);

    in.last_tray_check = TrayCheck{in.now + (-3600), {{"z1", 0}, {"z2", 0}}};  // all eaten: +5 %
    EXPECT_DOUBLE_EQ(plan_pond_day(f, "p1", kDay, in).daily_ration_g, 37800.0);

    in.last_tray_check = TrayCheck{in.now + (-30 * 3600), {{"z1", 0}}};  // 30 h old > 24 h: ignored
    const Plan old = plan_pond_day(f, "p1", kDay, in);
    EXPECT_DOUBLE_EQ(old.daily_ration_g, 36000.0);
    EXPECT_NE(old.tray.reason.find("ignored"), std::string::npos);
}

TEST(Plan, GrowthSinceSamplingRaisesBiomass) {
    // Sampled 10 days before at 10 g, +0.2 g/day => 12 g on the plan day: same 36 kg as the worked example.
    json doc = fixture_doc();
    doc["ponds"][0]["stock"] = {{"count", 100000}, {"abw_g", 10}, {"sampled_on", "2026-02-28"}, {"growth_g_day", 0.2}};
    farm::LoadResult r = farm::load_farm(doc);
    ASSERT_TRUE(r.ok());
    const Plan p = plan_pond_day(*r.farm, "p1", kDay, base_inputs(*r.farm));
    EXPECT_EQ(p.stock.days_since_sampling, 10);
    EXPECT_NEAR(p.stock.abw_g, 12.0, 1e-9);
    EXPECT_DOUBLE_EQ(p.daily_ration_g, 36000.0);
}

TEST(Plan, HopperRunsDownOverTheDayAndOneRefillIsAsked) {
    // d3 has 3,000 g: usable 2,980 g above the 20 g margin, but z3 wants 4,000 g a meal (12,000 g a day).
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    in.dispensers["d3"].hopper_g = 3000;
    const Plan p = plan_pond_day(f, "p1", kDay, in);
    // meal 1: d3 gives 2,980 g, the other 1,020 g goes to neighbour z2; afterwards d3 is at its margin
    EXPECT_DOUBLE_EQ(mass_of(p.meals[0].allocation, "d3"), 2980.0);
    EXPECT_DOUBLE_EQ(zone_mass(p.meals[0].allocation, "z2"), 5020.0);
    EXPECT_DOUBLE_EQ(mass_of(p.meals[1].allocation, "d3"), 0.0);
    EXPECT_DOUBLE_EQ(zone_mass(p.meals[1].allocation, "z2"), 8000.0);
    for (const auto& m : p.meals) EXPECT_EQ(dispensed_dg(m.allocation), 120000);
    // one request, before the first meal it cannot serve, for the day's 12,000 g + 20 g margin - 3,000 g
    ASSERT_EQ(p.refill_requests.size(), 1u);
    EXPECT_EQ(p.refill_requests[0].dispenser, "d3");
    EXPECT_EQ(p.refill_requests[0].before_meal, "m1");
    EXPECT_DOUBLE_EQ(p.refill_requests[0].needed_g, 9020.0);
    EXPECT_EQ(*p.refill_requests[0].hopper_g, 3000.0);
}

TEST(Plan, PastMealsDoNotDrawOnTheHoppers) {
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    in.now = at("2026-03-10T15:00:00+07:00");  // m1 and m2 are past
    in.do_mg_l = Reading{6.0, in.now};
    in.temperature_c = Reading{30.0, in.now};
    in.dispensers["d3"].hopper_g = 4020;  // exactly m3's 4,000 g + margin
    const Plan p = plan_pond_day(f, "p1", kDay, in);
    EXPECT_DOUBLE_EQ(mass_of(p.meals[2].allocation, "d3"), 4000.0);
    EXPECT_TRUE(p.refill_requests.empty());
}

TEST(Plan, JsonHasTheApiShape) {
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    in.dispensers["d3"].hopper_g = 100;
    const json j = to_json(plan_pond_day(f, "p1", kDay, in));
    for (const char* k : {"pond", "date", "daily_ration_g", "factors", "reasons", "meals", "refill_requests"})
        EXPECT_TRUE(j.contains(k)) << k;
    EXPECT_EQ(j["date"], "2026-03-10");
    for (const char* k : {"rate_pct", "temperature", "tray", "water_quality"}) {
        ASSERT_TRUE(j["factors"].contains(k)) << k;
        EXPECT_TRUE(j["factors"][k]["value"].is_number());
        EXPECT_TRUE(j["factors"][k]["reason"].is_string());
    }
    const json& m = j["meals"][0];
    for (const char* k : {"meal", "time", "status", "reason", "total_g", "zones", "dispensers"})
        EXPECT_TRUE(m.contains(k)) << k;
    EXPECT_EQ(m["time"], "06:00");
    EXPECT_EQ(m["at"], "2026-03-09T23:00:00Z");
    EXPECT_EQ(m["status"], "planned");
    const json& z = m["zones"][0];
    EXPECT_TRUE(z.contains("zone") && z.contains("weight") && z.contains("mass_g"));
    const json& d = m["dispensers"][0];
    EXPECT_TRUE(d.contains("dispenser") && d.contains("zone") && d.contains("mass_g") && d["doses"].is_array());
    ASSERT_EQ(j["refill_requests"].size(), 1u);
    const json& r = j["refill_requests"][0];
    EXPECT_EQ(r["dispenser"], "d3");
    EXPECT_EQ(r["before_meal"], "m1");
    EXPECT_TRUE(r["needed_g"].is_number() && r["hopper_g"].is_number());
}

TEST(Plan, OneMealAtMealTimeMatchesThePreviewWithFreshState) {
    const farm::Farm f = fixture_farm();
    PlanInputs in = base_inputs(f);
    const Plan day = plan_pond_day(f, "p1", kDay, in);
    in.now = day.meals[1].at;
    in.do_mg_l = Reading{6.0, in.now};
    in.temperature_c = Reading{30.0, in.now};
    PlannedMeal m = plan_meal(f, "p1", kDay, "m2", in);
    EXPECT_EQ(m.status, MealStatus::kPlanned);
    EXPECT_DOUBLE_EQ(m.allocation.total_g, day.meals[1].allocation.total_g);
    EXPECT_DOUBLE_EQ(mass_of(m.allocation, "d2"), mass_of(day.meals[1].allocation, "d2"));

    // fresh availability at meal time: d2 has gone offline since the preview
    in.dispensers["d2"].online = false;
    m = plan_meal(f, "p1", kDay, "m2", in);
    EXPECT_EQ(mass_of(m.allocation, "d2"), 0.0);
    EXPECT_EQ(dispensed_dg(m.allocation), 120000);
    EXPECT_THROW(plan_meal(f, "p1", kDay, "nope", in), std::invalid_argument);
    EXPECT_THROW(plan_pond_day(f, "nope", kDay, in), std::invalid_argument);
}

// A plan on the day clocks change puts every meal at its local time on that day (the tz database, not one
// offset for the whole day), the same instants the scheduler's calendar fires at.
TEST(Plan, MealsKeepTheirLocalTimeAcrossDaylightSavingChanges) {
    const farm::Farm f = fixture_farm({{"farm", {{"timezone", "Europe/Berlin"}}}});
    PlanInputs in = base_inputs(f);
    in.zone = time::Zone("Europe/Berlin");
    // 2026-03-29: 02:00 CET -> 03:00 CEST. 06:00, 14:00 and 20:00 are all after it: UTC+2.
    in.now = at("2026-03-29T00:30:00Z");
    in.do_mg_l = Reading{6.0, in.now};
    in.temperature_c = Reading{30.0, in.now};
    Plan p = plan_pond_day(f, "p1", {2026, 3, 29}, in);
    ASSERT_EQ(p.meals.size(), 3u);
    EXPECT_EQ(farm::to_rfc3339(p.meals[0].at), "2026-03-29T04:00:00Z");
    EXPECT_EQ(farm::to_rfc3339(p.meals[1].at), "2026-03-29T12:00:00Z");
    EXPECT_EQ(farm::to_rfc3339(p.meals[2].at), "2026-03-29T18:00:00Z");
    // the day before is still on CET (UTC+1): one offset taken at `now` would put these an hour off
    p = plan_pond_day(f, "p1", {2026, 3, 28}, in);
    EXPECT_EQ(farm::to_rfc3339(p.meals[0].at), "2026-03-28T05:00:00Z");
    // 2026-10-25: 03:00 CEST -> 02:00 CET; a plan made the evening before (CEST) for that day is on CET
    in.now = at("2026-10-24T18:00:00Z");
    in.do_mg_l = Reading{6.0, in.now};
    in.temperature_c = Reading{30.0, in.now};
    p = plan_pond_day(f, "p1", {2026, 10, 25}, in);
    EXPECT_EQ(farm::to_rfc3339(p.meals[0].at), "2026-10-25T05:00:00Z");
    EXPECT_EQ(farm::to_rfc3339(p.meals[2].at), "2026-10-25T19:00:00Z");
    // and plan_meal (what the scheduler runs at meal time) agrees with the preview
    in.now = p.meals[0].at;
    EXPECT_EQ(plan_meal(f, "p1", {2026, 10, 25}, "m1", in).at, p.meals[0].at);
}

TEST(Plan, ExampleFarmDayIsSmall) {
    farm::LoadResult r = farm::load_farm_file(std::string(FEEDER_CONFIG_DIR) + "/farm-example.json");
    ASSERT_TRUE(r.ok());
    const farm::Farm& f = *r.farm;
    PlanInputs in;
    in.now = at("2026-03-01T05:00:00+07:00");
    in.zone = time::Zone(f.timezone);
    in.dispensers = all_online(f, 1000);
    const Plan p = plan_pond_day(f, "pond-a", {2026, 3, 1}, in);
    // 2,000 x 5 g = 10 kg at 7 - 4 x 2/9 = 6.111 %/day = 611.1 g/day
    EXPECT_NEAR(p.daily_ration_g, 611.1, 0.05);
    for (const auto& m : p.meals)
        for (const auto& s : m.allocation.dispensers) {
            EXPECT_GT(s.mass_g, 10.0);
            EXPECT_LT(s.mass_g, 100.0);
        }
    EXPECT_TRUE(has_note(p.reasons, "no zone estimate yet"));
}

}  // namespace
}  // namespace feeder::planner::test
