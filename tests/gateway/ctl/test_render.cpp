// Human-readable output of status, plan, lists and health from the API's JSON shapes.
#include <gtest/gtest.h>

#include "feeder/ctl/render.hpp"

using namespace feeder::ctl;
using json = nlohmann::json;

namespace {

json dispenser(const std::string& id, bool online, json dose_id, json pct) {
    return {{"id", id},
            {"pond", "p1"},
            {"zone", "z1"},
            {"enabled", true},
            {"state",
             {{"online", online},
              {"mode", "auto"},
              {"dose_state", dose_id.is_null() ? json(nullptr) : json("running")},
              {"faults", online ? json::array() : json::array({"no_answer", "low_hopper"})},
              {"hopper_g", 12345.67},
              {"dose_id", dose_id},
              {"progress_pct", pct}}}};
}

}  // namespace

TEST(CtlRender, StatusShowsFarmPausedPondsAndDoseProgress) {
    const json farm = {{"name", "Ao Tôm"}, {"timezone", "Asia/Ho_Chi_Minh"}};
    const json ponds = json::array(
        {{{"id", "p1"},
          {"name", "North"},
          {"paused", false},
          {"conditions", {{"do_mg_l", 5.23}, {"temperature_c", 28.06}, {"do_at", "t1"}, {"temperature_at", "t2"}}}},
         {{"id", "p2"}, {"name", "South"}, {"paused", true}, {"conditions", nullptr}}});
    const json disps = json::array({dispenser("d1", true, 42, 35.4), dispenser("d2", false, nullptr, nullptr)});
    const std::string s = render_status(farm, ponds, disps);
    EXPECT_NE(s.find("farm: Ao Tôm (Asia/Ho_Chi_Minh)\n"), std::string::npos) << s;
    EXPECT_NE(s.find("pond  name   paused  do_mg_l  temperature_c  do_at  temperature_at\n"), std::string::npos) << s;
    EXPECT_NE(s.find("p1    North  no          5.2           28.1  t1     t2\n"), std::string::npos) << s;
    EXPECT_NE(s.find("p2    South  yes           -              -  -      -\n"), std::string::npos) << s;
    EXPECT_NE(s.find("id  pond  zone  online  mode  faults                hopper_g  dose\n"), std::string::npos) << s;
    EXPECT_NE(s.find("d1  p1    z1    yes     auto  -                      12345.7  #42 running 35%\n"),
              std::string::npos)
        << s;
    EXPECT_NE(s.find("d2  p1    z1    no      auto  no_answer,low_hopper   12345.7  -\n"), std::string::npos) << s;
}

TEST(CtlRender, StatusMarksADisabledDispenserAndEmptyFarms) {
    json d = dispenser("d1", true, nullptr, nullptr);
    d["enabled"] = false;
    EXPECT_NE(render_status({}, json::array(), json::array({d})).find("auto (disabled)"), std::string::npos);
    const std::string empty = render_status({{"name", "F"}}, json::array(), json::array());
    EXPECT_NE(empty.find("no ponds\n"), std::string::npos);
    EXPECT_NE(empty.find("no dispensers\n"), std::string::npos);
}

TEST(CtlRender, PlanMealsZonesDispensersHeldReasonAndRefills) {
    const json plan = json::parse(R"({
      "pond": "p1", "date": "2026-03-01", "daily_ration_g": 5400,
      "factors": {"rate_pct": 3.5, "temperature": 0.9, "tray": 1.0, "water_quality": 1.0},
      "reasons": ["temperature below 26 °C"],
      "meals": [
        {"meal": "m1", "time": "06:00", "status": "planned", "reason": null, "total_g": 1350,
         "zones": [{"zone": "z1", "weight": 0.6, "mass_g": 810}, {"zone": "z2", "weight": 0.4, "mass_g": 540}],
         "dispensers": [{"dispenser": "d1", "zone": "z1", "mass_g": 810, "doses": [405, 405]},
                        {"dispenser": "d2", "zone": "z2", "mass_g": 540, "doses": [540]}]},
        {"meal": "m2", "time": "11:00", "status": "held", "reason": "DO 2.1 mg/l below 3.0", "total_g": 0,
         "zones": [], "dispensers": []}],
      "refill_requests": [{"dispenser": "d1", "needed_g": 2000, "hopper_g": 1500.25, "before_meal": "m3"}]})");
    const std::string s = render_plan(plan);
    EXPECT_NE(s.find("plan for pond p1 on 2026-03-01: daily ration 5400.0 g\n"), std::string::npos) << s;
    EXPECT_NE(s.find("factors: rate_pct 3.50, temperature 0.90, tray 1.00, water_quality 1.00\n"), std::string::npos)
        << s;
    EXPECT_NE(s.find("reasons: temperature below 26 °C\n"), std::string::npos) << s;
    EXPECT_NE(s.find("meal m1 at 06:00: planned, 1350.0 g\n"), std::string::npos) << s;
    EXPECT_NE(s.find("  zone  weight  mass_g\n  z1     0.600   810.0\n  z2     0.400   540.0\n"), std::string::npos)
        << s;
    EXPECT_NE(s.find("  d1         z1     810.0  405.0 + 405.0\n"), std::string::npos) << s;
    EXPECT_NE(s.find("meal m2 at 11:00: held, 0.0 g — DO 2.1 mg/l below 3.0\n"), std::string::npos) << s;
    EXPECT_NE(
        s.find("refill requests\ndispenser  needed_g  hopper_g  before_meal\nd1           2000.0    1500.2  m3\n"),
        std::string::npos)
        << s;
}

TEST(CtlRender, DoseHistoryHasUnitsInHeadersAndDashesForNull) {
    const json doses = json::array({{{"id", 7},
                                     {"created_at", "2026-03-01T06:00:01Z"},
                                     {"pond", "p1"},
                                     {"zone", "z1"},
                                     {"dispenser", "d1"},
                                     {"meal", 3},
                                     {"controller", "fuzzy"},
                                     {"status", "delivered"},
                                     {"target_g", 405},
                                     {"delivered_g", 404.58},
                                     {"error_g", -0.42},
                                     {"fault", nullptr}},
                                    {{"id", 8},
                                     {"created_at", "2026-03-01T06:00:02Z"},
                                     {"pond", "p1"},
                                     {"zone", "z2"},
                                     {"dispenser", "d2"},
                                     {"meal", nullptr},
                                     {"controller", "p"},
                                     {"status", "running"},
                                     {"target_g", 50},
                                     {"delivered_g", nullptr},
                                     {"error_g", nullptr},
                                     {"fault", nullptr}}});
    const std::string s = render_doses(doses);
    EXPECT_EQ(s,
              "id  created_at            pond  zone  dispenser  meal  controller  status     target_g  delivered_g  "
              "error_g  fault\n"
              " 7  2026-03-01T06:00:01Z  p1    z1    d1         3     fuzzy       delivered     405.0        404.6     "
              "-0.4  -\n"
              " 8  2026-03-01T06:00:02Z  p1    z2    d2         -     p           running        50.0            -     "
              "   -  -\n");
    EXPECT_EQ(render_doses(json::array()), "no doses\n");
}

TEST(CtlRender, MealsAndEvents) {
    const std::string m = render_meals(json::array({{{"id", 3},
                                                     {"pond", "p1"},
                                                     {"meal", "m1"},
                                                     {"date", "2026-03-01"},
                                                     {"time", "06:00"},
                                                     {"status", "done"},
                                                     {"planned_g", 1350},
                                                     {"delivered_g", 1348.9},
                                                     {"doses", {7, 8}},
                                                     {"reason", nullptr}}}));
    EXPECT_NE(m.find("planned_g  delivered_g  doses  reason\n"), std::string::npos) << m;
    EXPECT_NE(m.find("1350.0       1348.9      2  -\n"), std::string::npos) << m;
    const std::string e = render_events(json::array({{{"id", 5},
                                                      {"at", "t"},
                                                      {"severity", "alarm"},
                                                      {"kind", "jam"},
                                                      {"pond", "p1"},
                                                      {"dispenser", "d1"},
                                                      {"dose", nullptr},
                                                      {"text", "auger jammed"},
                                                      {"active", true},
                                                      {"acked_by", nullptr}}}));
    EXPECT_NE(e.find("5  t   alarm     jam   p1    d1         -     yes     -         auger jammed\n"),
              std::string::npos)
        << e;
}

TEST(CtlRender, HealthFlattensNestedChecks) {
    const json h = {{"status", "degraded"},
                    {"checks", {{"store", "ok"}, {"dds", "ok"}, {"buses", {{"bus0", "ok"}, {"bus1", "no bridge"}}}}}};
    EXPECT_EQ(render_health(h),
              "status: degraded\n"
              "check       value\n"
              "buses.bus0  ok\n"
              "buses.bus1  no bridge\n"
              "dds         ok\n"
              "store       ok\n");
}

TEST(CtlRender, DoseSummaryAndProgress) {
    const json d = {{"id", 42},         {"dispenser", "d1"},     {"pond", "p1"},          {"zone", "z1"},
                    {"target_g", 120},  {"controller", "fuzzy"}, {"status", "delivered"}, {"delivered_g", 119.84},
                    {"error_g", -0.16}, {"fault", nullptr}};
    EXPECT_EQ(
        describe_dose(d),
        "dose 42: dispenser d1 (pond p1, zone z1), target 120.0 g, controller fuzzy, delivered, delivered 119.8 g "
        "(error -0.2 g)\n");
    json running = d;
    running["status"] = "running";
    running["delivered_g"] = nullptr;
    const json disp_on_it = {{"state", {{"dose_id", 42}, {"progress_pct", 35.2}}}};
    const json disp_on_next = {{"state", {{"dose_id", 43}, {"progress_pct", 5}}}};
    EXPECT_EQ(progress_line(running, disp_on_it), "dose 42: running 35% of 120.0 g\n");
    EXPECT_EQ(progress_line(running, disp_on_next), "dose 42: running\n");
    EXPECT_EQ(progress_line(running, nullptr), "dose 42: running\n");
    EXPECT_TRUE(dose_is_final("lost"));
    EXPECT_FALSE(dose_is_final("sent"));
}
