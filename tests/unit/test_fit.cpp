// Calibration solvers recover known mass-model coefficients from synthetic motion records.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "feeder/calib/fit.hpp"

namespace {

using feeder::BestFeatures;
using feeder::calib::CalibRecord;
using feeder::calib::FitResult;
using feeder::calib::GaOptions;
namespace fc = feeder::calib;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDt = 0.1;  // 10 Hz, as the paper's calibration recordings
const double kMasses[] = {0.0, 100.0, 250.0, 500.0};

// Rocker motion: the paper's 0.25 Hz, 0.2 rad swing plus a smaller second tone (a real
// platform is never a pure sine; with one tone theta^2 and theta_dot^2 would be collinear).
struct Tone {
    double amp, hz, phase;
};
double tone_value(const std::vector<Tone>& tones, double t, int deriv) {
    double v = 0.0;
    for (const Tone& k : tones) {
        const double w = 2.0 * kPi * k.hz, x = w * t + k.phase;
        if (deriv == 0) v += k.amp * std::sin(x);
        if (deriv == 1) v += k.amp * w * std::cos(x);
        if (deriv == 2) v -= k.amp * w * w * std::sin(x);
    }
    return v;
}
const std::vector<Tone> kTheta = {{0.2, 0.25, 0.0}, {0.04, 0.61, 1.0}};
const std::vector<Tone> kPhi = {{0.08, 0.17, 0.5}, {0.02, 0.71, 2.0}};
const std::vector<Tone> kYaw = {{0.05, 0.11, 0.3}};  // wz is given directly as a rate

// ---------------------------------------------------------------------------------------
const std::vector<double> kPaperTruth = {350.0, 1.02, 12.0, -30.0, 4.0, -6.0, 0.004};

// y is what the scale's linear calibration would read; found by inverting the model for the
// known mass (fixed point: the exp factor changes slowly with y), then noise is added.
std::vector<CalibRecord> make_paper_data(int per_mass, double noise_g, unsigned seed) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> noise(0.0, noise_g);
    const std::vector<double>& c = kPaperTruth;
    std::vector<CalibRecord> out;
    double t = 0.0;
    for (double m : kMasses) {
        for (int k = 0; k < per_mass; ++k, t += kDt) {
            const double th = tone_value(kTheta, t, 0), w = tone_value(kTheta, t, 1), a = tone_value(kTheta, t, 2);
            const double dyn = c[2] * th + c[3] * w * w + c[4] * w + c[5] * a;
            double y = m;
            for (int it = 0; it < 50; ++it)
                y = (m + c[0] - std::exp(-c[6] * std::max(y, 0.0)) * dyn) * std::cos(th) / c[1] - c[0];
            CalibRecord r;
            r.paper.y_g = static_cast<float>(y + noise(rng));
            r.paper.theta_rad = static_cast<float>(th);
            r.paper.rate_rad_s = static_cast<float>(w);
            r.paper.accel_rad_s2 = static_cast<float>(a);
            r.known_mass_g = m;
            out.push_back(r);
        }
    }
    return out;
}

// ---------------------------------------------------------------------------------------
std::vector<double> best_truth() {
    std::vector<double> p(feeder::kBestCoeffs, 0.0);
    p[feeder::kOffsetCounts] = 81234.0;
    p[feeder::kCountsPerG] = 421.7;
    p[feeder::kTareG] = 310.0;
    p[feeder::kRadiusM] = 0.27;
    p[feeder::kLagS] = 0.025;
    p[feeder::kCx] = 0.06;
    p[feeder::kCy] = -0.04;
    p[feeder::kCl] = 1.2;
    p[feeder::kCdG] = 150.0;
    p[feeder::kW0] = 0.7;
    p[feeder::kW1] = 0.15;
    p[feeder::kW2] = -0.1;
    p[feeder::kW3] = 0.2;
    return p;
}

// Histories hold the last three ticks; the fused angles lag the truth by 30 ms (the model's
// lag term has something to find); the angular-acceleration window means are the rate
// differences, exactly as the firmware forms them; counts come from the model's forward form
// Y = (M + m)(axial + k(m) across) with noise on the reading.
std::vector<CalibRecord> make_best_data(const std::vector<double>& p, int per_mass, double noise_g, unsigned seed) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> noise(0.0, noise_g);
    const Tone heave_tones[4][2] = {{{0.3, 0.31, 0.2}, {0.1, 0.9, 1.0}},
                                    {{0.25, 0.45, 1.3}, {0.05, 1.3, 0.4}},
                                    {{0.2, 0.83, 2.1}, {0.08, 0.2, 0.0}},
                                    {{0.15, 1.1, 0.7}, {0.1, 0.57, 2.5}}};
    std::vector<CalibRecord> out;
    double t = 1.0;
    for (double m : kMasses) {
        for (int k = 0; k < per_mass; ++k, t += kDt) {
            CalibRecord r;
            BestFeatures& f = r.best;
            for (int i = 0; i < 3; ++i) {
                const double ti = t - i * kDt;
                f.theta_rad[i] = static_cast<float>(tone_value(kTheta, ti - 0.03, 0));
                f.phi_rad[i] = static_cast<float>(tone_value(kPhi, ti - 0.03, 0));
                f.wy[i] = static_cast<float>(tone_value(kTheta, ti, 1));
                f.wx[i] = static_cast<float>(tone_value(kPhi, ti, 1));
                f.wz[i] = static_cast<float>(tone_value(kYaw, ti, 0));
            }
            f.alx_mean = (f.wx[0] - f.wx[1]) / static_cast<float>(kDt);
            f.aly_mean = (f.wy[0] - f.wy[1]) / static_cast<float>(kDt);
            for (int j = 0; j < 4; ++j)
                f.heave[j] = static_cast<float>(tone_value({heave_tones[j][0], heave_tones[j][1]}, t, 0));
            double axial, across;
            feeder::best_factors(f, p.data(), axial, across);
            const double kc = 1.0 + p[feeder::kCl] * std::exp(-m / p[feeder::kCdG]);
            const double Y = (p[feeder::kTareG] + m) * (axial + kc * across) + noise(rng);
            f.counts = static_cast<float>(p[feeder::kOffsetCounts] + p[feeder::kCountsPerG] * Y);
            r.known_mass_g = m;
            out.push_back(r);
        }
    }
    return out;
}

void print_fit(const char* name, const FitResult& r) {
    std::printf("[ %-9s] cost %.6g g^2  %.4f s  %d it  %s\n", name, r.cost, r.seconds, r.iterations, r.message.c_str());
}

// ---------------------------------------------------------------------------------------
TEST(FitPaper, CostMatchesModelAtTruth) {
    const auto data = make_paper_data(100, 0.0, 1);
    // without noise only the float storage of y is left
    EXPECT_LT(fc::paper_cost(data, kPaperTruth), 1e-6);
    EXPECT_THROW(fc::paper_cost(data, {1.0, 2.0}), std::invalid_argument);
    EXPECT_THROW(fc::paper_cost({}, kPaperTruth), std::invalid_argument);
}

TEST(FitPaper, InitialGuessIsNearTruth) {
    const auto data = make_paper_data(600, 0.3, 2);
    const auto g = fc::paper_initial_guess(data);
    ASSERT_EQ(g.size(), size_t(feeder::kPaperCoeffs));
    // grid resolution: 10 g on c0, a few steps on c6
    EXPECT_NEAR(g[0], kPaperTruth[0], 60.0);
    EXPECT_NEAR(g[1], kPaperTruth[1], 0.01);
    EXPECT_LT(fc::paper_cost(data, g), 3.0 * fc::paper_cost(data, kPaperTruth));
}

// Perturbed start far from the truth (tare off by 100 g, no dynamic terms at all).
const std::vector<double> kPaperStart = {250.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.002};

TEST(FitPaper, LmRecoversCoefficients) {
    const double noise = 0.3;
    const auto data = make_paper_data(600, noise, 3);  // 2400 records
    const double truth_cost = fc::paper_cost(data, kPaperTruth);
    EXPECT_NEAR(truth_cost, noise * noise, 0.25 * noise * noise);  // the noise floor

    const FitResult lm = fc::fit_paper_lm(data, kPaperStart);
    print_fit("paper LM", lm);
    ASSERT_EQ(lm.coeffs.size(), size_t(feeder::kPaperCoeffs));
    EXPECT_TRUE(lm.converged) << lm.message;
    // least squares can only beat the truth on its own data, and only by ~p/N of the floor
    EXPECT_LE(lm.cost, truth_cost * (1.0 + 1e-9));
    EXPECT_GT(lm.cost, truth_cost * (1.0 - 0.02));
    // tolerances are several standard errors for 2400 records at 0.3 g
    EXPECT_NEAR(lm.coeffs[0], kPaperTruth[0], 15.0);
    EXPECT_NEAR(lm.coeffs[1], kPaperTruth[1], 1e-3);
    EXPECT_NEAR(lm.coeffs[2], kPaperTruth[2], 1.0);
    EXPECT_NEAR(lm.coeffs[3], kPaperTruth[3], 1.5);
    EXPECT_NEAR(lm.coeffs[4], kPaperTruth[4], 0.5);
    EXPECT_NEAR(lm.coeffs[5], kPaperTruth[5], 0.5);
    EXPECT_NEAR(lm.coeffs[6], kPaperTruth[6], 4e-4);
}

TEST(FitPaper, GaReachesNoiseFloorAndLmIsAtLeastAsGood) {
    const double noise = 0.3;
    const auto data = make_paper_data(600, noise, 4);
    const double truth_cost = fc::paper_cost(data, kPaperTruth);

    GaOptions opt;  // smaller than the paper's 800 x 10000 to keep the test short
    opt.population = 200;
    opt.max_generations = 3000;
    opt.stall_generations = 50;
    opt.tolerance = 1e-6;
    opt.time_limit_s = 30;
    opt.seed = 7;
    const FitResult ga = fc::fit_paper_ga(data, kPaperStart, opt);
    print_fit("paper GA", ga);
    const FitResult lm = fc::fit_paper_lm(data, kPaperStart);
    print_fit("paper LM", lm);

    ASSERT_EQ(ga.coeffs.size(), size_t(feeder::kPaperCoeffs));
    EXPECT_TRUE(ga.converged) << ga.message;
    EXPECT_LT(ga.cost, truth_cost * 1.10);  // within 10 % of the noise floor
    EXPECT_NEAR(ga.coeffs[1], kPaperTruth[1], 0.01);
    EXPECT_LE(lm.cost, ga.cost * (1.0 + 1e-9));
    std::printf("[ timing   ] GA %.3f s, LM %.4f s, ratio %.0fx\n", ga.seconds, lm.seconds,
                ga.seconds / std::max(lm.seconds, 1e-9));
}

TEST(FitPaper, GaIsDeterministicForASeed) {
    const auto data = make_paper_data(200, 0.3, 5);
    GaOptions opt;
    opt.population = 40;
    opt.max_generations = 60;
    opt.seed = 11;
    const FitResult a = fc::fit_paper_ga(data, kPaperStart, opt);
    const FitResult b = fc::fit_paper_ga(data, kPaperStart, opt);
    EXPECT_EQ(a.coeffs, b.coeffs);
    EXPECT_EQ(a.iterations, b.iterations);
    opt.seed = 12;
    const FitResult c = fc::fit_paper_ga(data, kPaperStart, opt);
    EXPECT_NE(a.coeffs, c.coeffs);
}

// ---------------------------------------------------------------------------------------
TEST(FitBest, CostMatchesModelAtTruth) {
    const auto p = best_truth();
    const auto data = make_best_data(p, 100, 0.0, 1);
    // the two-pass inversion of the coupling and float counts leave a few mg at most
    EXPECT_LT(fc::best_cost(data, p), 1e-3);
}

TEST(FitBest, LmRecoversCoefficientsFromDataGuess) {
    const double noise = 0.3;
    const auto p = best_truth();
    const auto data = make_best_data(p, 750, noise, 2);  // 3000 records
    const double truth_cost = fc::best_cost(data, p);
    EXPECT_NEAR(truth_cost, noise * noise, 0.3 * noise * noise);

    const auto guess = fc::best_initial_guess(data);
    ASSERT_EQ(guess.size(), size_t(feeder::kBestCoeffs));
    EXPECT_NEAR(guess[feeder::kCountsPerG], p[feeder::kCountsPerG], 0.02 * p[feeder::kCountsPerG]);
    EXPECT_EQ(guess[feeder::kSpare], 0.0);

    const FitResult lm = fc::fit_best_lm(data, guess);
    print_fit("best LM", lm);
    ASSERT_EQ(lm.coeffs.size(), size_t(feeder::kBestCoeffs));
    EXPECT_TRUE(lm.converged) << lm.message;
    EXPECT_LE(lm.cost, truth_cost * (1.0 + 1e-6));
    EXPECT_GT(lm.cost, truth_cost * (1.0 - 0.02));
    EXPECT_EQ(lm.coeffs[feeder::kSpare], 0.0);
    // the zero reading o + s M is sharp; o and M apart only through the axial swing
    const double z_true = p[feeder::kOffsetCounts] + p[feeder::kCountsPerG] * p[feeder::kTareG];
    const double z_fit = lm.coeffs[feeder::kOffsetCounts] + lm.coeffs[feeder::kCountsPerG] * lm.coeffs[feeder::kTareG];
    EXPECT_NEAR(z_fit, z_true, 0.1 * p[feeder::kCountsPerG]);
    EXPECT_NEAR(lm.coeffs[feeder::kCountsPerG], p[feeder::kCountsPerG], 0.05);
    EXPECT_NEAR(lm.coeffs[feeder::kTareG], p[feeder::kTareG], 3.0);
    EXPECT_NEAR(lm.coeffs[feeder::kRadiusM], p[feeder::kRadiusM], 0.03);
    EXPECT_NEAR(lm.coeffs[feeder::kLagS], p[feeder::kLagS], 0.005);
    EXPECT_NEAR(lm.coeffs[feeder::kCx], p[feeder::kCx], 0.005);
    EXPECT_NEAR(lm.coeffs[feeder::kCy], p[feeder::kCy], 0.01);
    EXPECT_NEAR(lm.coeffs[feeder::kCl], p[feeder::kCl], 0.15);
    EXPECT_NEAR(lm.coeffs[feeder::kCdG], p[feeder::kCdG], 15.0);
    for (int j = 0; j < 4; ++j) EXPECT_NEAR(lm.coeffs[feeder::kW0 + j], p[feeder::kW0 + j], 0.02) << "w" << j;
}

TEST(FitBest, FixedParametersStayPut) {
    const auto p = best_truth();
    const auto data = make_best_data(p, 400, 0.3, 3);
    auto start = p;
    start[feeder::kTareG] = 300.0;  // held at a wrong value...
    start[feeder::kLagS] = 0.0;
    start[feeder::kCl] = 0.5;
    start[feeder::kSpare] = 0.0;
    const FitResult lm = fc::fit_best_lm(data, start, {feeder::kTareG, feeder::kOffsetCounts});
    print_fit("best LM*", lm);
    EXPECT_EQ(lm.coeffs[feeder::kTareG], 300.0);
    EXPECT_EQ(lm.coeffs[feeder::kOffsetCounts], p[feeder::kOffsetCounts]);
    EXPECT_EQ(lm.coeffs[feeder::kSpare], 0.0);
    // ...the others still move and bring the cost down from the start
    EXPECT_NE(lm.coeffs[feeder::kLagS], 0.0);
    EXPECT_LT(lm.cost, fc::best_cost(data, start));
    EXPECT_THROW(fc::fit_best_lm(data, start, {feeder::kBestCoeffs}), std::invalid_argument);
}

}  // namespace
