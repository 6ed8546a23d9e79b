// Shared fixtures of the software-in-the-loop tests: the paper's rig, a commissioned dispenser, faults.
#pragma once
#include <string>

#include "feeder/sim/dose_bench.hpp"
#include "feeder/sim/scenario.hpp"

namespace feeder::test {

inline const sim::Scenario& lab() {
    static const sim::Scenario s = sim::load_scenario(std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json");
    return s;
}

// commissioning is the expensive part: once per test executable
inline const AppConfig& best_config() {
    static const AppConfig c = [] {
        sim::CommissionOptions o;
        o.seed = 5;
        return sim::commission_by_harness(lab(), Pipeline::kBest, o, nullptr);
    }();
    return c;
}

// paper-lab with one injected fault
inline sim::Scenario with_fault(sim::FaultKind k, double at_s, double duration_s = 1e9) {
    sim::Scenario s = lab();
    sim::Fault f;
    f.kind = k;
    f.at_s = at_s;
    f.duration_s = duration_s;
    s.faults.push_back(f);
    return s;
}

}  // namespace feeder::test
