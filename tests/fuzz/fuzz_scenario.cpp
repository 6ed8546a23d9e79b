// libFuzzer target: the input is a scenario file's text; parse_scenario must return a scenario or throw ScenarioError.
//
// Promise of the loader (firmware/sim/src/scenario.cpp): every bad file is one ScenarioError naming the field;
// anything else escaping (a json exception, std::out_of_range, a crash) is a finding. A scenario it accepts
// must be accepted again, with the same name, when loaded twice (the loader keeps no state).
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include <string>

#include "feeder/sim/scenario.hpp"

#define CHECK(c)                                                                              \
    do {                                                                                      \
        if (!(c)) {                                                                           \
            fprintf(stderr, "fuzz_scenario: invariant failed: %s (line %d)\n", #c, __LINE__); \
            abort();                                                                          \
        }                                                                                     \
    } while (0)

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const std::string text(reinterpret_cast<const char*>(data), size);
    feeder::sim::Scenario s;
    try {
        s = feeder::sim::parse_scenario(text);
    } catch (const feeder::sim::ScenarioError& e) {
        CHECK(e.what()[0] != '\0');
        return 0;
    }
    CHECK(!s.name.empty());
    CHECK(feeder::sim::parse_scenario(text).name == s.name);
    return 0;
}
