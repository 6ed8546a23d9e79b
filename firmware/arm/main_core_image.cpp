// Placeholder main that links both estimator pipelines into the image until the board layer exists.
#include <stdint.h>

#include <new>

#include "feeder/estimator.hpp"
#include "feeder/sample.hpp"

// TODO(lead): wire feeder::DoseController (feeder/control.hpp) here once it lands; until then
// only the estimators are exercised, so the flash/RAM figures do not include the controller.

namespace {

// Volatile so the compiler cannot fold the inputs or drop the outputs: the image must contain
// the real code paths so that check_elf.sh judges what the board build will carry.
struct VolatileSource {
    int32_t load_counts;
    uint8_t load_new;
    float pitch_rad, roll_rad;
    float gyro_rad_s[3];
    float accel_m_s2[3];
    uint8_t imu_new;
    uint32_t encoder_counts;
};
volatile VolatileSource g_source;

struct VolatileSink {
    float best_mass_g, best_sigma_g, best_flow_g_s;
    float paper_mass_g;
    uint8_t valid_mask;
    uint8_t configured_mask;
};
volatile VolatileSink g_sink;

// Static, not on the 2 KB stack: each estimator holds two 129-tap FIR buffers (~1.5 KB in all).
// Raw .bss storage constructed in main(): as plain globals their few non-zero member
// initialisers put the whole objects in .data, i.e. ~3 KB of mostly zeros copied from flash.
// Placement new is inline (<new>) and allocates nothing.
alignas(feeder::MassEstimator) uint8_t g_best_storage[sizeof(feeder::MassEstimator)];
alignas(feeder::MassEstimator) uint8_t g_paper_storage[sizeof(feeder::MassEstimator)];

feeder::SensorSample read_source() {
    feeder::SensorSample s;
    s.load_counts = g_source.load_counts;
    s.load_new = g_source.load_new != 0;
    s.pitch_rad = g_source.pitch_rad;
    s.roll_rad = g_source.roll_rad;
    for (int i = 0; i < 3; ++i) {
        s.gyro_rad_s[i] = g_source.gyro_rad_s[i];
        s.accel_m_s2[i] = g_source.accel_m_s2[i];
    }
    s.imu_new = g_source.imu_new != 0;
    s.encoder_counts = g_source.encoder_counts;
    return s;
}

}  // namespace

int main() {
    // Default configuration, except the two `best` coefficients configure() rejects at zero:
    // nominal placeholders until calibration values are read from flash by the board layer.
    feeder::EstimatorConfig best_cfg{};
    best_cfg.best_p[feeder::kCountsPerG] = 1.0f;
    best_cfg.best_p[feeder::kCdG] = 50.0f;
    const feeder::EstimatorConfig paper_cfg{};

    feeder::MassEstimator& best_est = *new (g_best_storage) feeder::MassEstimator();
    feeder::MassEstimator& paper_est = *new (g_paper_storage) feeder::MassEstimator();

    uint8_t configured = 0;
    if (best_est.configure(best_cfg, feeder::Pipeline::kBest)) configured |= 1u;
    if (paper_est.configure(paper_cfg, feeder::Pipeline::kPaper)) configured |= 2u;
    g_sink.configured_mask = configured;

    for (;;) {
        const feeder::SensorSample s = read_source();
        const feeder::MassEstimate best = best_est.step(s);
        const feeder::MassEstimate paper = paper_est.step(s);
        g_sink.best_mass_g = best.mass_g;
        g_sink.best_sigma_g = best.sigma_g;
        g_sink.best_flow_g_s = best.flow_g_s;
        g_sink.paper_mass_g = paper.mass_g;
        g_sink.valid_mask = static_cast<uint8_t>((best.valid ? 1u : 0u) | (paper.valid ? 2u : 0u));
    }
}
