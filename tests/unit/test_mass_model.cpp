// Mass model terms against hand-computed values (paper Eq. 5 rebuild, Eq. 3, the rigid-body model).
#include <gtest/gtest.h>

#include <cmath>

#include "feeder/mass_model.hpp"

using namespace feeder;

TEST(MassModel, PaperTermsByHand) {
    PaperFeatures f;
    f.y_g = 101.5f;
    f.theta_rad = 0.15f;
    f.rate_rad_s = -0.2f;
    f.accel_rad_s2 = 0.4f;
    const double c[kPaperCoeffs] = {350.0, 0.998, 2.0, -30.0, 1.5, 0.7, 0.004};
    const double y = 101.5, th = 0.15, w = -0.2, a = 0.4;
    const double expect = 0.998 * (y + 350.0) / std::cos(th) - 350.0 +
                          std::exp(-0.004 * y) * (2.0 * th - 30.0 * w * w + 1.5 * w + 0.7 * a);
    EXPECT_NEAR(paper_mass(f, c), expect, 1e-4);
    // the exponential modulation sees no negative load
    f.y_g = -5.0f;
    const double e2 = 0.998 * (-5.0 + 350.0) / std::cos(th) - 350.0 + (2.0 * th - 30.0 * w * w + 1.5 * w + 0.7 * a);
    EXPECT_NEAR(paper_mass(f, c), e2, 1e-4);
    // float evaluation (the firmware's) agrees with double
    const float cf[kPaperCoeffs] = {350.0f, 0.998f, 2.0f, -30.0f, 1.5f, 0.7f, 0.004f};
    EXPECT_NEAR(paper_mass(f, cf), e2, 2e-3);
}

TEST(MassModel, PhysicsEq3ByHand) {
    // reading (M + m)(cos th - R w^2 / g) solved for m
    const double M = 350, m = 120, th = 0.2, w = 0.3, R = 0.3, g = 9.81;
    const double total = (M + m) * (std::cos(th) - R * w * w / g);
    EXPECT_NEAR(physics_mass(total, th, w, R, M, g), m, 1e-9);
    EXPECT_NEAR(physics_mass(470.0, 0.0, 0.0, R, M, g), 120.0, 1e-12);
}

namespace {
double best_params_nominal(double (&p)[kBestCoeffs]) {
    for (double& v : p) v = 0;
    p[kOffsetCounts] = 83500;
    p[kCountsPerG] = 420;
    p[kTareG] = 350;
    p[kRadiusM] = 0.3;
    p[kCdG] = 250;
    return 0;
}
BestFeatures constant_state(double th, double ph, double w[3]) {
    BestFeatures f;
    for (int i = 0; i < 3; ++i) {
        f.theta_rad[i] = static_cast<float>(th);
        f.phi_rad[i] = static_cast<float>(ph);
        f.wx[i] = static_cast<float>(w[0]);
        f.wy[i] = static_cast<float>(w[1]);
        f.wz[i] = static_cast<float>(w[2]);
    }
    return f;
}
}  // namespace

TEST(MassModel, BestInvertsStaticTilt) {
    double p[kBestCoeffs];
    best_params_nominal(p);
    double w[3] = {0, 0, 0};
    BestFeatures f = constant_state(0.12, -0.04, w);
    const double m = 240;
    f.counts = static_cast<float>(83500 + 420 * (350 + m) * std::cos(0.12) * std::cos(-0.04));
    EXPECT_NEAR(best_mass(f, p), m, 1e-3);  // features are float, as in the firmware
}

TEST(MassModel, BestCentripetalAndCouplingByHand) {
    double p[kBestCoeffs];
    best_params_nominal(p);
    p[kCx] = 0.03;
    p[kCl] = 1.0;
    const double th = 0.1, wy = 0.3, g = 9.80665, R = 0.3, m = 60;
    double w[3] = {0, wy, 0};
    BestFeatures f = constant_state(th, 0, w);
    const double axial = std::cos(th) - R / g * wy * wy;
    const double across = 0.03 * (-std::sin(th));  // constant rates: no angular acceleration
    const double k = 1 + std::exp(-m / 250.0);
    f.counts = static_cast<float>(83500 + 420 * (350 + m) * (axial + k * across));
    // the coupling depends on m, solved by two fixed-point passes: within a few mg
    EXPECT_NEAR(best_mass(f, p), m, 0.02);
    // window mean of a ramp is its value half a tick back: (5 x0 + 8 x1 - x2) / 12
    EXPECT_NEAR(window_mean(1.0, 0.0, -1.0), 0.5, 1e-12);
    EXPECT_NEAR(window_mean(4.0, 1.0, 0.0), (4.0 * 5 + 8 * 1.0) / 12.0, 1e-12);
}

TEST(MassModel, BestHeaveWeightsEnterAxially) {
    double p[kBestCoeffs];
    best_params_nominal(p);
    p[kW0] = 1.0;
    double w[3] = {0, 0, 0};
    BestFeatures f = constant_state(0, 0, w);
    f.heave[0] = 0.5f;  // m/s^2 of heave acceleration
    const double m = 100;
    f.counts = static_cast<float>(83500 + 420 * (350 + m) * (1 + 0.5 / 9.80665));
    EXPECT_NEAR(best_mass(f, p), m, 1e-3);
}
