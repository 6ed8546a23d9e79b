// The check rigs (tests/data/rigs, units unlike the public one) load, and calibration finds their own scale.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "feeder/calib/fit.hpp"
#include "feeder/mass_model.hpp"
#include "feeder/sim/harness.hpp"
#include "feeder/sim/scenario.hpp"

namespace {

using feeder::sim::FitMethod;
using feeder::sim::Scenario;

Scenario rig(const std::string& name) {
    return feeder::sim::load_scenario(std::string(FEEDER_TEST_DATA_DIR) + "/rigs/" + name);
}

}  // namespace

// No fixed counts per gram or tray mass stands in for the unit's: the fit recovers each rig's own
// cell gain (212 and 1050 counts/g, against the public 420) and tare (520 and 240 g, against
// 350) from its recorded calibration. The bounds are the scale's: a 0.5 % gain error is 2 g on a
// 420 g dose, so the dosing goals need the gain far tighter than that anyway.
TEST(CheckRigs, CalibrationFindsEachUnitsOwnGainAndTare) {
    for (const char* f : {"check-calm-pond.json", "check-windy-pond.json"}) {
        SCOPED_TRACE(f);
        const Scenario s = rig(f);
        const auto cal = feeder::sim::calibrate(s, 1, FitMethod::kLm);
        const float s_counts_per_g = cal.config.best_p[feeder::kCountsPerG];
        const float tare_g = cal.config.best_p[feeder::kTareG];
        EXPECT_NEAR(s_counts_per_g, s.scale.adc_counts_per_g, 0.005 * s.scale.adc_counts_per_g);
        EXPECT_NEAR(tare_g, s.scale.tare_mass_g, 0.05 * s.scale.tare_mass_g);
        // (the plain linear calibration, the uncompensated scale's, is not held to this: under
        // motion its mean axial factor is below one, 1036 counts/g on the windy rig)
    }
}

// Records whose reading does not change with the mass do not determine the gain: refused, not
// given a datasheet's.
TEST(CheckRigs, RecordsThatDoNotDetermineTheGainAreRefusedNotGivenAFixedOne) {
    std::vector<feeder::calib::CalibRecord> recs(200);
    for (size_t i = 0; i < recs.size(); ++i) {
        auto& r = recs[i];
        r.known_mass_g = 100.0 * static_cast<double>(i % 5);
        r.best.gravity_m_s2 = 9.80665f;
        r.best.counts = 50000.0f;  // a converter repeating one value, still platform
    }
    EXPECT_THROW(feeder::calib::best_initial_guess(recs), std::invalid_argument);
}
