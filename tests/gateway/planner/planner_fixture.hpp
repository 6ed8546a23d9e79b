// The planner tests' farm: DOMAIN.md's worked example pond (100,000 shrimp at 12 g) with zones in a row.
#pragma once

#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "feeder/farm/config.hpp"
#include "feeder/planner/plan.hpp"

namespace feeder::planner::test {

using nlohmann::json;

// Pond "p1": zones z1 | z2 | z3 along x (10 m each), neighbours z1-z2, z2-z1,z3, z3-z2.
// Dispensers: d1a and d1b in z1, d2 in z2, d3 in z3; hoppers of 50 kg so the worked example is not hopper
// bound unless a test says so. Stock: 100,000 at 12 g sampled on the plan day, no growth, no mortality.
// Three equal meals at 06:00, 14:00, 20:00 local. Default policies and feeding table.
inline json fixture_doc() {
    return json::parse(R"({
      "format": "feeder-farm/1",
      "farm": {"name": "Planner test farm", "timezone": "Asia/Ho_Chi_Minh"},
      "ponds": [{
        "id": "p1", "name": "Pond 1", "area_m2": 600,
        "stock": {"count": 100000, "abw_g": 12, "sampled_on": "2026-03-10", "growth_g_day": 0},
        "meals": [{"id": "m1", "time": "06:00"}, {"id": "m2", "time": "14:00"}, {"id": "m3", "time": "20:00"}],
        "zones": [
          {"id": "z1", "name": "West", "rect_m": {"x": 0, "y": 0, "w": 10, "h": 20}, "neighbours": ["z2"]},
          {"id": "z2", "name": "Centre", "rect_m": {"x": 10, "y": 0, "w": 10, "h": 20}, "neighbours": ["z1", "z3"]},
          {"id": "z3", "name": "East", "rect_m": {"x": 20, "y": 0, "w": 10, "h": 20}, "neighbours": ["z2"]}
        ]
      }],
      "dispensers": [
        {"id": "d1a", "pond": "p1", "zone": "z1", "bus": "l", "unit_id": 1, "position_m": {"x": 3, "y": 10}, "hopper_capacity_g": 50000},
        {"id": "d1b", "pond": "p1", "zone": "z1", "bus": "l", "unit_id": 2, "position_m": {"x": 7, "y": 10}, "hopper_capacity_g": 50000},
        {"id": "d2", "pond": "p1", "zone": "z2", "bus": "l", "unit_id": 3, "position_m": {"x": 15, "y": 10}, "hopper_capacity_g": 50000},
        {"id": "d3", "pond": "p1", "zone": "z3", "bus": "l", "unit_id": 4, "position_m": {"x": 25, "y": 10}, "hopper_capacity_g": 50000}
      ]
    })");
}

inline farm::Farm fixture_farm(const json& patch = json::object()) {
    json doc = fixture_doc();
    doc.merge_patch(patch);
    farm::LoadResult r = farm::load_farm(doc);
    std::string all;
    for (const auto& e : r.errors) all += farm::to_string(e) + "\n";
    EXPECT_TRUE(r.ok()) << all;
    return r.farm ? *r.farm : farm::Farm{};
}

inline farm::UtcTime at(const char* rfc3339) { return *farm::parse_rfc3339(rfc3339); }

inline time::Zone farm_zone() { return time::Zone("Asia/Ho_Chi_Minh"); }  // the fixture's farm.timezone (UTC+7)
inline const farm::Date kDay{2026, 3, 10};
// 05:00 local on the plan day: before every meal.
inline farm::UtcTime morning() { return at("2026-03-10T05:00:00+07:00"); }

inline Availability all_online(const farm::Farm& f, double hopper_g = 50000) {
    Availability a;
    for (const auto& d : f.dispensers) a[d.id] = DispenserStatus{true, true, false, hopper_g};
    return a;
}

inline PlanInputs base_inputs(const farm::Farm& f) {
    PlanInputs in;
    in.now = morning();
    in.zone = farm_zone();
    in.temperature_c = Reading{30.0, in.now};  // within the optimum
    in.do_mg_l = Reading{6.0, in.now};         // no limit
    in.zones = ZoneEstimator::for_pond(f.ponds[0], f.policies.zone_model);
    in.dispensers = all_online(f);
    return in;
}

inline double mass_of(const MealAllocation& a, const std::string& dispenser) {
    for (const auto& s : a.dispensers)
        if (s.dispenser == dispenser) return s.mass_g;
    return 0.0;
}

inline double zone_mass(const MealAllocation& a, const std::string& zone) {
    for (const auto& z : a.zones)
        if (z.zone == zone) return z.mass_g;
    return -1.0;
}

// Sum over dispensers in exact 0.1 g units.
inline std::int64_t dispensed_dg(const MealAllocation& a) {
    std::int64_t sum = 0;
    for (const auto& s : a.dispensers) sum += std::llround(s.mass_g * 10);
    return sum;
}

inline bool has_note(const std::vector<std::string>& notes, const std::string& part) {
    for (const auto& n : notes)
        if (n.find(part) != std::string::npos) return true;
    return false;
}

}  // namespace feeder::planner::test
