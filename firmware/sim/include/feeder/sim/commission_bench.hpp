// The commissioning bench: a blank simulated unit commissioned over its register map, against the harness, on one seed.
#pragma once
#include <cstdint>

#include <nlohmann/json.hpp>

#include "feeder/sim/scenario.hpp"

namespace feeder::sim {

struct CommissionBenchOptions {
    uint64_t seed = 1;
    int doses = 10;  // evaluation doses after commissioning, alternating 25 g and 100 g
};
// Keys: wire.{mae_g, seconds_simulated, requests, coefficients, report}, harness.{mae_g, coefficients},
// coefficients (the two side by side with their differences), doses.
nlohmann::json bench_commission(const Scenario& s, const CommissionBenchOptions& o);

}  // namespace feeder::sim
