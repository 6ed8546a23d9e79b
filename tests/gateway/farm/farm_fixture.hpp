// A small valid farm document for the farm tests, to be broken one field at a time.
#pragma once

#include <algorithm>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "feeder/farm/config.hpp"

namespace feeder::farm::test {

using nlohmann::json;

// One pond with two zones side by side (x 0-10 and 10-20 m) and one dispenser in each, on bus "line-1".
inline json small_doc() {
    return json::parse(R"({
      "format": "feeder-farm/1",
      "farm": {"name": "Test farm", "timezone": "Asia/Ho_Chi_Minh"},
      "buses": [{"name": "line-1", "device": "/dev/ttyUSB0", "baud": 115200}],
      "ponds": [{
        "id": "p1", "name": "Pond 1", "area_m2": 400,
        "stock": {"count": 1000, "abw_g": 5, "sampled_on": "2026-03-01", "growth_g_day": 0.2},
        "meals": [{"id": "m1", "time": "06:00", "share": 0.6}, {"id": "m2", "time": "18:00", "share": 0.4}],
        "zones": [
          {"id": "z1", "name": "West", "rect_m": {"x": 0, "y": 0, "w": 10, "h": 20}, "neighbours": ["z2"]},
          {"id": "z2", "name": "East", "rect_m": {"x": 10, "y": 0, "w": 10, "h": 20}, "neighbours": ["z1"]}
        ]
      }],
      "dispensers": [
        {"id": "d1", "pond": "p1", "zone": "z1", "bus": "line-1", "unit_id": 1, "position_m": {"x": 5, "y": 10}},
        {"id": "d2", "pond": "p1", "zone": "z2", "bus": "line-1", "unit_id": 2, "position_m": {"x": 15, "y": 10}}
      ],
      "users": [{"name": "admin", "role": "admin",
                 "token_hash": "4ec6a9890c7c7f829e0a40507d40c9b3dd6056d052cefe5d4dafb2fa20f11ce4"}]
    })");
}

inline Farm load_ok(const json& doc) {
    LoadResult r = load_farm(doc);
    std::string all;
    for (const auto& e : r.errors) all += to_string(e) + "\n";
    EXPECT_TRUE(r.ok()) << all;
    return r.farm ? *r.farm : Farm{};
}

// The error at `pointer`, or nullptr.
inline const ConfigError* error_at(const std::vector<ConfigError>& errors, const std::string& pointer) {
    auto it = std::find_if(errors.begin(), errors.end(), [&](const ConfigError& e) { return e.pointer == pointer; });
    return it == errors.end() ? nullptr : &*it;
}

inline std::string dump(const std::vector<ConfigError>& errors) {
    std::string all;
    for (const auto& e : errors) all += to_string(e) + "\n";
    return all;
}

}  // namespace feeder::farm::test
