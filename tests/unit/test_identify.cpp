// Step-test identification: known K, T (and dead time) recovered from simulated responses.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "feeder/calib/identify.hpp"

using feeder::calib::fit_step_response;
using feeder::calib::step_response_g;

namespace {
struct Data {
    std::vector<double> t, m;
};
Data simulate(double k, double tc, double duty, double td, double noise_g, unsigned seed, double dt = 0.1,
              double t_end = 20.0, double offset = 0.0) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> n(0.0, noise_g);
    Data d;
    for (double t = 0.0; t <= t_end + 1e-9; t += dt) {
        d.t.push_back(t);
        d.m.push_back(offset + step_response_g(t, k, tc, duty, td) + (noise_g > 0 ? n(rng) : 0.0));
    }
    return d;
}
}  // namespace

TEST(Identify, StepModelMatchesClosedForm) {
    // mass(t) = K u (t - T (1 - exp(-t/T))); at t = T: K u T e^-1.
    EXPECT_NEAR(step_response_g(0.5, 20.0, 0.5, 1.0), 20.0 * 0.5 * std::exp(-1.0), 1e-12);
    EXPECT_DOUBLE_EQ(step_response_g(-1.0, 20.0, 0.5, 1.0), 0.0);
    EXPECT_DOUBLE_EQ(step_response_g(0.3, 20.0, 0.5, 1.0, 0.5), 0.0);  // before the dead time
}

TEST(Identify, PGainFromDampingRatio) {
    // Eq. 11: T s^2 + s + K Kp = 0 has a double root for zeta = 1: 1 - 4 T K Kp = 0.
    const double k = 20.0, t = 0.4;
    const double kp = feeder::calib::p_gain_for_damping(k, t, 1.0);
    EXPECT_DOUBLE_EQ(kp, 1.0 / (4.0 * k * t));
    EXPECT_NEAR(1.0 - 4.0 * t * k * kp, 0.0, 1e-12);
    // zeta = 1.5: wn = sqrt(K Kp / T), 2 zeta wn T = 1.
    const double kp15 = feeder::calib::p_gain_for_damping(k, t, 1.5);
    EXPECT_NEAR(2.0 * 1.5 * std::sqrt(k * kp15 / t) * t, 1.0, 1e-12);
}

TEST(Identify, RecoversExactParameters) {
    const Data d = simulate(25.0, 0.35, 1.0, 0.0, 0.0, 1);
    const auto f = fit_step_response(d.t, d.m, 1.0);
    EXPECT_NEAR(f.k_g_s, 25.0, 1e-6);
    EXPECT_NEAR(f.t_s, 0.35, 1e-6);
    EXPECT_LT(f.rmse_g, 1e-6);
    EXPECT_NEAR(f.kp_duty_per_g, 1.0 / (4.0 * 25.0 * 0.35), 1e-6);
}

TEST(Identify, RecoversParametersUnderNoise) {
    for (unsigned seed : {1u, 2u, 3u}) {
        const Data d = simulate(18.0, 0.6, 0.8, 0.0, 0.5, seed);
        const auto f = fit_step_response(d.t, d.m, 0.8, 1.2);
        EXPECT_NEAR(f.k_g_s, 18.0, 0.01 * 18.0) << seed;
        EXPECT_NEAR(f.t_s, 0.6, 0.1 * 0.6) << seed;
        EXPECT_NEAR(f.rmse_g, 0.5, 0.1) << seed;
        EXPECT_NEAR(f.kp_duty_per_g, 1.0 / (4.0 * f.k_g_s * f.t_s * 1.44), 1e-12);
    }
}

TEST(Identify, OptionalDeadTimeAndOffset) {
    const Data d = simulate(22.0, 0.3, 1.0, 0.4, 0.2, 9, 0.05, 15.0, 3.0);
    feeder::calib::StepFitOptions o;
    o.fit_dead_time = true;
    o.fit_offset = true;
    const auto f = fit_step_response(d.t, d.m, 1.0, o);
    EXPECT_NEAR(f.k_g_s, 22.0, 0.01 * 22.0);
    EXPECT_NEAR(f.t_s, 0.3, 0.05);
    EXPECT_NEAR(f.dead_time_s, 0.4, 0.05);
    EXPECT_NEAR(f.offset_g, 3.0, 0.2);
    EXPECT_LT(f.rmse_g, 0.25);
}

TEST(Identify, RejectsBadInput) {
    const Data d = simulate(25.0, 0.35, 1.0, 0.0, 0.0, 1);
    std::vector<double> short_m(d.m.begin(), d.m.begin() + 3);
    EXPECT_THROW(fit_step_response(d.t, short_m, 1.0), std::invalid_argument);
    EXPECT_THROW(fit_step_response(d.t, d.m, 0.0), std::invalid_argument);
    std::vector<double> flat(d.t.size(), 0.0);
    EXPECT_THROW(fit_step_response(d.t, flat, 1.0), std::runtime_error);
}
