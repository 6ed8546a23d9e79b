// Dose controllers against their equations: P law, Fuzzy-P inference, STR gain, RLS, closed loops.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>

#include "feeder/control.hpp"

using feeder::ArxRls;
using feeder::ControllerConfig;
using feeder::ControllerKind;
using feeder::DoseController;
using feeder::FuzzySystem;

namespace {

// Exact zero-order-hold simulation of K/(s(Ts+1)): feed rate lags the duty with T.
struct Plant {
    double k_g_s, t_s, dt_s;
    double mass_g = 0.0, rate_g_s = 0.0;
    void step(double duty) {
        const double p = std::exp(-dt_s / t_s);
        const double ss = k_g_s * duty;
        mass_g += ss * dt_s + (rate_g_s - ss) * t_s * (1.0 - p);
        rate_g_s = p * rate_g_s + (1.0 - p) * ss;
    }
};

// ARX coefficients of the same plant: G(z) = (b1 z + b2) / ((z - 1)(z - p)).
struct Arx {
    double a1, a2, b1, b2;
};
Arx zoh_arx(double k, double t, double dt) {
    const double p = std::exp(-dt / t);
    return {-(1.0 + p), p, k * (dt - t * (1.0 - p)), k * (t * (1.0 - p) - p * dt)};
}

// Evenly spaced output centres 0, .25, .5, .75, 1 with mirrored outer feet: every output
// triangle is symmetric with half-width 0.25.
FuzzySystem even_system(int16_t resolution) {
    FuzzySystem fs;
    const float in[5] = {0.0f, 10.0f, 20.0f, 30.0f, 40.0f};
    for (int i = 0; i < 5; ++i) {
        fs.in_center_g[i] = in[i];
        fs.out_center_duty[i] = 0.25f * static_cast<float>(i);
        fs.out_left_duty[i] = fs.out_center_duty[i] - 0.25f;
        fs.out_right_duty[i] = fs.out_center_duty[i] + 0.25f;
    }
    fs.e_min_g = -5.0f;
    fs.e_max_g = 45.0f;
    fs.out_min_duty = -0.25f;
    fs.out_max_duty = 1.25f;
    fs.resolution = resolution;
    return fs;
}

ControllerConfig p_config(float kp) {
    ControllerConfig c;
    c.kind = ControllerKind::kP;
    c.kp_duty_per_g = kp;
    return c;
}

}  // namespace

TEST(PController, ProportionalToErrorAndClamped) {
    DoseController ctl;
    ASSERT_TRUE(ctl.configure(p_config(0.01f)));
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 40.0f), 0.6f);   // 0.01 * 60
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 0.0f), 1.0f);    // 1.0 exactly at the limit
    EXPECT_FLOAT_EQ(ctl.step(300.0f, 0.0f), 1.0f);    // clipped
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 120.0f), 0.0f);  // overshoot: stop, never reverse
    EXPECT_FLOAT_EQ(ctl.gain(), 0.01f);

    ControllerConfig c = p_config(0.01f);
    c.duty_min = 0.1f;
    c.duty_max = 0.8f;
    ASSERT_TRUE(ctl.configure(c));
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 0.0f), 0.8f);
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 95.0f), 0.1f);
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 70.0f), 0.3f);
}

TEST(PController, RejectsBadConfigAndOutputsMinimum) {
    DoseController ctl;
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 0.0f), 0.0f);  // never configured
    EXPECT_FALSE(ctl.configure(p_config(0.0f)));
    EXPECT_FALSE(ctl.configure(p_config(NAN)));
    ControllerConfig c = p_config(0.01f);
    c.duty_max = 1.5f;
    EXPECT_FALSE(ctl.configure(c));
    c = p_config(0.01f);
    c.duty_min = 0.6f;
    c.duty_max = 0.5f;
    EXPECT_FALSE(ctl.configure(c));
    EXPECT_FALSE(ctl.configured());
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 0.0f), c.duty_min);
    c = p_config(0.01f);
    c.kind = ControllerKind::kFuzzy;  // default FuzzySystem is all zeros: not a system
    EXPECT_FALSE(ctl.configure(c));
}

TEST(FuzzyInfer, InputDegreesArePartitionOfUnityWithShoulders) {
    const FuzzySystem fs = even_system(200);
    ASSERT_TRUE(feeder::fuzzy_valid(fs));
    EXPECT_FLOAT_EQ(feeder::fuzzy_input_degree(fs, 0, -5.0f), 1.0f);  // left shoulder
    EXPECT_FLOAT_EQ(feeder::fuzzy_input_degree(fs, 4, 45.0f), 1.0f);  // right shoulder
    EXPECT_FLOAT_EQ(feeder::fuzzy_input_degree(fs, 1, 12.5f), 0.75f);
    EXPECT_FLOAT_EQ(feeder::fuzzy_input_degree(fs, 2, 12.5f), 0.25f);
    EXPECT_FLOAT_EQ(feeder::fuzzy_input_degree(fs, 4, 1000.0f), 1.0f);  // saturated
    for (float e = -10.0f; e <= 50.0f; e += 0.37f) {
        float s = 0.0f;
        int firing = 0;
        for (int i = 0; i < 5; ++i) {
            const float w = feeder::fuzzy_input_degree(fs, i, e);
            s += w;
            firing += (w > 0.0f) ? 1 : 0;
        }
        EXPECT_NEAR(s, 1.0f, 1e-6f) << e;
        EXPECT_LE(firing, 2) << e;
    }
}

TEST(FuzzyInfer, LoneSetDefuzzifiesToItsCentre) {
    // Error on an input centre fires one rule fully: the centroid of one symmetric triangle.
    const FuzzySystem fs = even_system(1000);
    for (int i = 0; i < 5; ++i)
        EXPECT_NEAR(feeder::fuzzy_infer(fs, fs.in_center_g[i]), fs.out_center_duty[i], 1e-4f) << i;
}

TEST(FuzzyInfer, HalfwayBetweenCentresIsTheMidpoint) {
    // Degrees 0.5 / 0.5 on d1 (0.25) and d2 (0.5): the aggregate is symmetric about 0.375.
    const FuzzySystem fs = even_system(1000);
    EXPECT_NEAR(feeder::fuzzy_infer(fs, 15.0f), 0.375f, 1e-4f);
}

TEST(FuzzyInfer, HandComputedAsymmetricBlend) {
    // Error 12.5 g: degrees 0.75 on d1 = Tri(0, .25, .5), 0.25 on d2 = Tri(.25, .5, .75).
    // Aggregate mu(x): 4x on [0, 3/16], 3/4 on [3/16, 5/16], 4(1/2 - x) on [5/16, 7/16],
    // 1/4 on [7/16, 11/16], 4(3/4 - x) on [11/16, 3/4]. Area 19/64, moment 49/512,
    // centroid 49/152.
    const FuzzySystem fs = even_system(4000);
    EXPECT_NEAR(feeder::fuzzy_infer(fs, 12.5f), 49.0f / 152.0f, 2e-4f);
}

TEST(FuzzyInfer, InputSaturatedToTrainingRange) {
    FuzzySystem fs = even_system(500);
    fs.e_min_g = 5.0f;  // saturation inside the first set
    fs.e_max_g = 35.0f;
    EXPECT_FLOAT_EQ(feeder::fuzzy_infer(fs, -100.0f), feeder::fuzzy_infer(fs, 5.0f));
    EXPECT_FLOAT_EQ(feeder::fuzzy_infer(fs, 1.0e6f), feeder::fuzzy_infer(fs, 35.0f));
    EXPECT_NEAR(feeder::fuzzy_infer(fs, 5.0f), 0.125f, 1e-3f);  // 0.5/0.5 on d0, d1
}

TEST(FuzzyController, ClampsAndReportsSecantGain) {
    ControllerConfig c;
    c.kind = ControllerKind::kFuzzy;
    c.fuzzy = even_system(200);
    DoseController ctl;
    ASSERT_TRUE(ctl.configure(c));
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 100.0f + 5.0f), 0.0f);  // d0 centre is 0, mirrored foot below
    const float u = ctl.step(100.0f, 80.0f);
    EXPECT_NEAR(u, 0.5f, 1e-3f);
    EXPECT_NEAR(ctl.gain(), u / 20.0f, 1e-6f);
    EXPECT_LE(ctl.step(100.0f, -500.0f), 1.0f);
    FuzzySystem bad = even_system(200);
    bad.in_center_g[2] = bad.in_center_g[1];  // not strictly ascending
    c.fuzzy = bad;
    EXPECT_FALSE(ctl.configure(c));
}

TEST(StrGain, HandComputedCriticalGain) {
    // a1 = -1.5, a2 = 0.5 (poles 1, 0.5), b1 = 1, b2 = 0.5:
    // D(K) = (K - 1.5)^2 - 4 (0.5 + 0.5 K) = K^2 - 5 K + 0.25, roots (5 -+ sqrt 24) / 2.
    const float k = feeder::str_gain(-1.5f, 0.5f, 1.0f, 0.5f);
    EXPECT_NEAR(k, (5.0 - std::sqrt(24.0)) / 2.0, 1e-6);
    // The paper's closed form of the upper bound: (2 b2 - a1 b1 - 2 sqrt(b2^2 - a1 b1 b2 + a2 b1^2)) / b1^2.
    EXPECT_NEAR(k, 2.5 - 2.0 * std::sqrt(1.5), 1e-6);
    // At that gain the closed-loop poles coincide (discriminant zero), a bit more makes them complex.
    const double p1 = -1.5 + k * 1.0, p0 = 0.5 + k * 0.5;
    EXPECT_NEAR(p1 * p1 - 4.0 * p0, 0.0, 1e-5);
    const double q1 = -1.5 + 1.01 * k, q0 = 0.5 + 1.01 * k * 0.5;
    EXPECT_LT(q1 * q1 - 4.0 * q0, 0.0);
}

TEST(StrGain, LinearCaseAndNoBound) {
    // b1 = 0: D(K) = C - 4 b2 K, C = a1^2 - 4 a2 = 0.25, so K = C / (4 b2) = 0.125.
    EXPECT_NEAR(feeder::str_gain(-1.5f, 0.5f, 0.0f, 0.5f), 0.125f, 1e-6f);
    // b1 = 0, b2 < 0: D grows with K, poles stay real: no upper end.
    EXPECT_TRUE(std::isinf(feeder::str_gain(-1.5f, 0.5f, 0.0f, -0.5f)));
    // Complex poles already at K = 0 (a1^2 < 4 a2): no interval starts at 0.
    EXPECT_TRUE(std::isnan(feeder::str_gain(0.0f, 0.5f, 1.0f, 0.5f)));
    EXPECT_TRUE(std::isnan(feeder::str_gain(NAN, 0.5f, 1.0f, 0.5f)));
}

TEST(StrGain, MatchesContinuousCriticalGainForFastSampling) {
    // With dt << T the discrete critical gain tends to Eq. 11 with zeta = 1: 1 / (4 K T).
    const double k = 20.0, t = 0.5;
    const Arx m = zoh_arx(k, t, 0.005);
    const float g = feeder::str_gain(static_cast<float>(m.a1), static_cast<float>(m.a2), static_cast<float>(m.b1),
                                     static_cast<float>(m.b2));
    EXPECT_NEAR(g, 1.0 / (4.0 * k * t), 0.03 / (4.0 * k * t));
}

TEST(ArxRls, ConvergesOnKnownArxPlant) {
    const Arx m = {-1.6, 0.6, 0.4, 0.3};  // pole at 1 and 0.6
    ArxRls rls;
    const float theta0[4] = {0, 0, 0, 0};
    rls.configure(0.99f, 1000.0f, 0.0f, theta0);
    std::mt19937 rng(7);
    double y1 = 0, y2 = 0, u1 = 0, u2 = 0;
    for (int k = 0; k < 400; ++k) {
        const double u = (rng() & 1u) ? 1.0 : 0.0;  // random binary: persistently exciting
        const double y = -m.a1 * y1 - m.a2 * y2 + m.b1 * u1 + m.b2 * u2;
        const float phi[4] = {static_cast<float>(-y1), static_cast<float>(-y2), static_cast<float>(u1),
                              static_cast<float>(u2)};
        rls.update(phi, static_cast<float>(y));
        y2 = y1;
        y1 = y;
        u2 = u1;
        u1 = u;
    }
    EXPECT_NEAR(rls.theta(0), m.a1, 1e-3);
    EXPECT_NEAR(rls.theta(1), m.a2, 1e-3);
    EXPECT_NEAR(rls.theta(2), m.b1, 1e-2);
    EXPECT_NEAR(rls.theta(3), m.b2, 1e-2);
}

TEST(StrEstimator, ConvergesOnIntegratingPlantWithNoise) {
    // The dispenser's own ARX model (ZOH of 20/(s(0.4 s + 1)) at 10 Hz) over a long run where
    // the mass grows to ~1 kg: the float covariance update has to stay sound.
    const Arx m = zoh_arx(20.0, 0.4, 0.1);
    feeder::StrEstimator est;
    const float theta0[4] = {0, 0, 0, 0};
    est.configure(1.0f, 1000.0f, 0.0f, theta0);
    std::mt19937 rng(11);
    std::normal_distribution<double> noise(0.0, 0.01);
    double y1 = 0, y2 = 0, u1 = 0, u2 = 0;
    for (int k = 0; k < 1000; ++k) {
        const double u = (k / 7) % 2 ? 0.8 : 0.2;
        const double y = -m.a1 * y1 - m.a2 * y2 + m.b1 * u1 + m.b2 * u2 + noise(rng);  // equation error
        est.update(static_cast<float>(y), static_cast<float>(u1));
        y2 = y1;
        y1 = y;
        u2 = u1;
        u1 = u;
    }
    EXPECT_GT(y1, 900.0);
    EXPECT_EQ(est.updates(), 998u);
    EXPECT_NEAR(est.a1(), m.a1, 0.01);
    EXPECT_NEAR(est.a2(), m.a2, 0.01);
    EXPECT_NEAR(est.constraint(), 0.0f, 1e-4f);  // the integrator is seen (Eq. 17)
    EXPECT_NEAR(est.b1(), m.b1, 0.02);
    EXPECT_NEAR(est.b2(), m.b2, 0.02);
}

TEST(StrEstimator, ExactOnNoiseFreeKnownPlant) {
    const Arx m = {-1.6, 0.6, 0.4, 0.3};
    feeder::StrEstimator est;
    est.configure(0.99f, 1000.0f, 0.0f, nullptr);
    std::mt19937 rng(3);
    double y1 = 0, y2 = 0, u1 = 0, u2 = 0;
    for (int k = 0; k < 300; ++k) {
        const double u = (rng() & 1u) ? 1.0 : 0.0;
        const double y = -m.a1 * y1 - m.a2 * y2 + m.b1 * u1 + m.b2 * u2;
        est.update(static_cast<float>(y), static_cast<float>(u1));
        y2 = y1;
        y1 = y;
        u2 = u1;
        u1 = u;
    }
    EXPECT_NEAR(est.a1(), -1.6f, 1e-3f);
    EXPECT_NEAR(est.a2(), 0.6f, 1e-3f);
    EXPECT_NEAR(est.b1(), 0.4f, 1e-3f);
    EXPECT_NEAR(est.b2(), 0.3f, 1e-3f);
}

TEST(StrController, ConstantEffortUntilValidThenTunedGain) {
    const double kp = 20.0, tp = 0.4, dt = 0.1;
    ControllerConfig c;
    c.kind = ControllerKind::kStr;
    c.tick_hz = 10.0f;
    c.str.init_duty = 0.3f;
    c.str.min_ticks = 20;
    c.str.lambda = 0.99f;
    DoseController ctl;
    ASSERT_TRUE(ctl.configure(c));
    Plant plant{kp, tp, dt};
    plant.mass_g = 50.0;  // feed left on the tray: the STR works on the increment
    const float target = 400.0f;
    int first_valid = -1;
    for (int k = 0; k < 400; ++k) {
        const float u = ctl.step(target, static_cast<float>(plant.mass_g));
        if (first_valid < 0 && ctl.str_valid()) first_valid = k;
        if (!ctl.str_valid()) {
            EXPECT_FLOAT_EQ(u, 0.3f) << k;
            EXPECT_FLOAT_EQ(ctl.gain(), 0.0f);
        } else {
            const float e = target - static_cast<float>(plant.mass_g);
            EXPECT_FLOAT_EQ(u, std::fmin(1.0f, std::fmax(0.0f, ctl.gain() * e))) << k;
        }
        plant.step(u);
    }
    ASSERT_GE(first_valid, 20);  // min_ticks of constant effort at least
    ASSERT_LT(first_valid, 40);
    const Arx m = zoh_arx(kp, tp, dt);
    EXPECT_NEAR(ctl.a1(), m.a1, 0.02);
    EXPECT_NEAR(ctl.a2(), m.a2, 0.02);
    EXPECT_NEAR(ctl.gain(),
                feeder::str_gain(static_cast<float>(m.a1), static_cast<float>(m.a2), static_cast<float>(m.b1),
                                 static_cast<float>(m.b2)),
                0.1 * ctl.gain());
    EXPECT_NEAR(plant.mass_g, target, 1.0);
    EXPECT_LE(plant.mass_g, target + 0.05);

    ctl.start();  // new segment: everything learned is dropped
    EXPECT_FALSE(ctl.str_valid());
    EXPECT_EQ(ctl.ticks(), 0u);
    EXPECT_FLOAT_EQ(ctl.a1(), 0.0f);
    EXPECT_FLOAT_EQ(ctl.step(target, 0.0f), 0.3f);
}

TEST(StrController, ConstantEffortStopsAtTarget) {
    ControllerConfig c;
    c.kind = ControllerKind::kStr;
    c.str.init_duty = 0.5f;
    DoseController ctl;
    ASSERT_TRUE(ctl.configure(c));
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 0.0f), 0.5f);
    EXPECT_FLOAT_EQ(ctl.step(100.0f, 100.0f), 0.0f);  // reached during the constant phase
    c.str.lambda = 1.5f;
    EXPECT_FALSE(ctl.configure(c));
    c.str.lambda = 0.98f;
    c.str.init_duty = 2.0f;
    EXPECT_FALSE(ctl.configure(c));
}

TEST(StrController, DitherExcitesTheConstantPhase) {
    // A constant effort only reveals b1 + b2; with 0.05 g of measurement noise the gain tuned
    // at the end of the constant phase is then far off. The optional PRBS dither fixes that.
    const double kp = 20.0, tp = 0.4, dt = 0.1;
    const Arx m = zoh_arx(kp, tp, dt);
    const float k_true = feeder::str_gain(static_cast<float>(m.a1), static_cast<float>(m.a2), static_cast<float>(m.b1),
                                          static_cast<float>(m.b2));
    float k_at_valid[2] = {0.0f, 0.0f};
    for (int with_dither = 0; with_dither < 2; ++with_dither) {
        ControllerConfig c;
        c.kind = ControllerKind::kStr;
        c.str.init_duty = 0.4f;
        c.str.dither_duty = with_dither ? 0.2f : 0.0f;
        DoseController ctl;
        ASSERT_TRUE(ctl.configure(c));
        Plant plant{kp, tp, dt};
        std::mt19937 rng(1);
        std::normal_distribution<double> noise(0.0, 0.05);
        for (int k = 0; k < 200 && !ctl.str_valid(); ++k) {
            const float u = ctl.step(250.0f, static_cast<float>(plant.mass_g + noise(rng)));
            if (!ctl.str_valid()) {
                if (with_dither)
                    EXPECT_TRUE(std::fabs(u - 0.6f) < 1e-6f || std::fabs(u - 0.2f) < 1e-6f) << u;
                else
                    EXPECT_FLOAT_EQ(u, 0.4f);
            }
            plant.step(u);
        }
        ASSERT_TRUE(ctl.str_valid());
        k_at_valid[with_dither] = ctl.gain();
    }
    EXPECT_GT(k_at_valid[0], 3.0f * k_true);
    EXPECT_LT(k_at_valid[1], 2.0f * k_true);
    EXPECT_GT(k_at_valid[1], 0.5f * k_true);
}

TEST(ClosedLoop, EveryControllerDosesWithoutOvershoot) {
    const double kp = 20.0, tp = 0.4, dt = 0.1;
    // A Fuzzy-P curve below the critical P gain 1/(4 K T) = 0.03125 duty/g, saturating at 1;
    // symmetric output triangles as the trainer builds them.
    FuzzySystem fs;
    const float in[5] = {0.0f, 5.0f, 15.0f, 40.0f, 120.0f};
    const float out[5] = {0.0f, 0.05f, 0.18f, 0.5f, 1.0f};
    const float half[5] = {0.05f, 0.09f, 0.225f, 0.41f, 0.5f};
    for (int i = 0; i < 5; ++i) {
        fs.in_center_g[i] = in[i];
        fs.out_center_duty[i] = out[i];
        fs.out_left_duty[i] = out[i] - half[i];
        fs.out_right_duty[i] = out[i] + half[i];
    }
    fs.e_min_g = -10.0f;
    fs.e_max_g = 250.0f;
    fs.out_min_duty = -0.05f;
    fs.out_max_duty = 1.5f;
    fs.resolution = 200;
    float max_secant = 0.0f;
    for (float e = 0.25f; e < 250.0f; e += 0.25f) max_secant = std::fmax(max_secant, feeder::fuzzy_infer(fs, e) / e);
    ASSERT_LT(max_secant, 0.03125f);

    for (ControllerKind kind : {ControllerKind::kP, ControllerKind::kFuzzy, ControllerKind::kStr}) {
        ControllerConfig c;
        c.kind = kind;
        c.kp_duty_per_g = static_cast<float>(1.0 / (4.0 * kp * tp));
        c.fuzzy = fs;
        c.str.min_ticks = 20;
        c.str.init_duty = 0.4f;
        DoseController ctl;
        ASSERT_TRUE(ctl.configure(c)) << static_cast<int>(kind);
        Plant plant{kp, tp, dt};
        double peak = 0.0;
        for (int k = 0; k < 600; ++k) {
            plant.step(ctl.step(200.0f, static_cast<float>(plant.mass_g)));
            peak = std::max(peak, plant.mass_g);
        }
        EXPECT_LE(peak, 200.0 + 0.1) << static_cast<int>(kind);
        EXPECT_NEAR(plant.mass_g, 200.0, 1.0) << static_cast<int>(kind);
    }
}

namespace {

// The inference as it was first written: every sample point, each fired set by comparing x.
// fuzzy_infer() now finds each set's pieces as index ranges once; the sums must not change.
float triangle_ref(float x, float l, float c, float r) {
    if (x < l || x > r) return 0.0f;
    if (x == c) return 1.0f;
    if (x < c) return (x - l) / (c - l);
    return (r - x) / (r - c);
}
float fuzzy_infer_reference(const FuzzySystem& fs, float error_g) {
    float w[feeder::kFuzzySets];
    int best = 0;
    for (int i = 0; i < feeder::kFuzzySets; ++i) {
        w[i] = feeder::fuzzy_input_degree(fs, i, error_g);
        if (w[i] > w[best]) best = i;
    }
    const int n = fs.resolution;
    const float lo = fs.out_min_duty;
    const float dx = (fs.out_max_duty - lo) / static_cast<float>(n);
    float area = 0.0f, moment = 0.0f;
    for (int j = 0; j < n; ++j) {
        const float x = lo + (static_cast<float>(j) + 0.5f) * dx;
        float mu = 0.0f;
        for (int i = 0; i < feeder::kFuzzySets; ++i) {
            if (!(w[i] > 0.0f)) continue;
            float m = triangle_ref(x, fs.out_left_duty[i], fs.out_center_duty[i], fs.out_right_duty[i]);
            if (m > w[i]) m = w[i];
            if (m > mu) mu = m;
        }
        area += mu;
        moment += mu * x;
    }
    if (!(area > 0.0f)) return fs.out_center_duty[best];
    return moment / area;
}

}  // namespace

TEST(FuzzyInfer, IndexRangesGiveTheSameResultToTheBit) {
    std::mt19937 rng(20261213);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    int compared = 0;
    for (int sys = 0; sys < 300; ++sys) {
        FuzzySystem fs;
        fs.e_min_g = 0.0f;
        fs.e_max_g = 10.0f + 490.0f * u(rng);
        float c = 0.0f;
        for (int i = 0; i < feeder::kFuzzySets; ++i) {
            c += (i == 0 ? 0.0f : 0.05f + u(rng)) * fs.e_max_g / 4.0f;
            fs.in_center_g[i] = c;
        }
        fs.out_min_duty = sys % 3 == 0 ? -0.1f * u(rng) : 0.0f;
        fs.out_max_duty = 1.0f + (sys % 5 == 0 ? 0.2f * u(rng) : 0.0f);
        fs.resolution = static_cast<int16_t>(sys % 4 == 0 ? 10 + sys : 200);
        for (int i = 0; i < feeder::kFuzzySets; ++i) {
            const float centre = fs.out_min_duty + (fs.out_max_duty - fs.out_min_duty) * (0.1f + 0.8f * u(rng));
            fs.out_center_duty[i] = centre;
            // some sets on exact sample points or degenerate (left == centre): the boundaries
            fs.out_left_duty[i] = sys % 7 == 0 ? centre : centre - 0.4f * u(rng);
            fs.out_right_duty[i] = centre + 0.4f * u(rng) + 1e-3f;
        }
        if (!feeder::fuzzy_valid(fs)) continue;
        for (int k = 0; k <= 60; ++k) {
            const float e = -20.0f + (fs.e_max_g + 40.0f) * static_cast<float>(k) / 60.0f;
            const float got = feeder::fuzzy_infer(fs, e), want = fuzzy_infer_reference(fs, e);
            // bit for bit (a -0 or a NaN must match too), not by value
            ASSERT_EQ(std::memcmp(&got, &want, sizeof got), 0)  // NOLINT(bugprone-suspicious-memory-comparison)
                << "system " << sys << " error " << e << ": " << got << " vs " << want;
            ++compared;
        }
    }
    EXPECT_GT(compared, 3000);
}
