// Our float Fuzzy-P inference against Debian's libfuzzylite running the exported FLL of the same system.
#include <gtest/gtest.h>

#include <fl/Headers.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <random>

#include "feeder/calib/fuzzy_train.hpp"
#include "feeder/control.hpp"

using feeder::FuzzySystem;
using feeder::calib::Point2;

namespace {

std::unique_ptr<fl::Engine> load(const FuzzySystem& fs) {
    std::unique_ptr<fl::Engine> e(fl::FllImporter().fromString(feeder::calib::to_fll(fs)));
    std::string why;
    EXPECT_TRUE(e->isReady(&why)) << why;
    return e;
}

// Compares both over inputs reaching well beyond the training range (the saturation).
void expect_equivalent(const FuzzySystem& fs, int points, double tol) {
    auto engine = load(fs);
    fl::InputVariable* in = engine->getInputVariable("error");
    fl::OutputVariable* out = engine->getOutputVariable("duty");
    ASSERT_NE(in, nullptr);
    ASSERT_NE(out, nullptr);
    const double span = fs.e_max_g - fs.e_min_g;
    const double lo = fs.e_min_g - 0.2 * span, hi = fs.e_max_g + 0.2 * span;
    double worst = 0.0;
    for (int i = 0; i <= points; ++i) {
        const double e = lo + (hi - lo) * i / points;
        in->setValue(e);
        engine->process();
        const double ref = out->getValue();
        const double ours = feeder::fuzzy_infer(fs, static_cast<float>(e));
        ASSERT_TRUE(std::isfinite(ref)) << e;
        worst = std::max(worst, std::fabs(ref - ours));
        EXPECT_NEAR(ours, ref, tol) << "error " << e;
    }
    ::testing::Test::RecordProperty("worst_abs_diff", std::to_string(worst));
}

FuzzySystem hand_system(int16_t resolution) {
    const std::vector<Point2> c = {{0, 0.0}, {6, 0.2}, {15, 0.45}, {40, 0.8}, {120, 1.0}};
    return feeder::calib::build_fuzzy_system(c, -3.0, 180.0, resolution);
}

std::vector<Point2> p_controller_data() {
    std::vector<Point2> pts;
    const double k = 20.0, t = 0.4, dt = 0.1, kp = 0.02;
    for (double target : {100.0, 250.0, 500.0}) {
        double m = 0.0, r = 0.0;
        const double p = std::exp(-dt / t);
        for (int i = 0; i < 400; ++i) {
            const double e = target - m;
            const double u = std::clamp(kp * e, 0.0, 1.0);
            pts.push_back({e, u});
            const double ss = k * u;
            m += ss * dt + (r - ss) * t * (1.0 - p);
            r = p * r + (1.0 - p) * ss;
        }
    }
    return pts;
}

}  // namespace

TEST(FuzzyliteEquivalence, FllDescribesTheSameSystem) {
    const FuzzySystem fs = hand_system(150);
    auto engine = load(fs);
    EXPECT_EQ(engine->numberOfInputVariables(), 1u);
    EXPECT_EQ(engine->numberOfOutputVariables(), 1u);
    EXPECT_EQ(engine->getRuleBlock(0)->numberOfRules(), 5u);
    auto* centroid = dynamic_cast<fl::Centroid*>(engine->getOutputVariable("duty")->getDefuzzifier());
    ASSERT_NE(centroid, nullptr);
    EXPECT_EQ(centroid->getResolution(), 150);
    EXPECT_EQ(engine->getInputVariable("error")->getMinimum(), static_cast<double>(fs.e_min_g));
    EXPECT_TRUE(engine->getInputVariable("error")->isLockValueInRange());
    EXPECT_EQ(engine->getOutputVariable("duty")->getMaximum(), static_cast<double>(fs.out_max_duty));
}

TEST(FuzzyliteEquivalence, HandSystemAtSeveralResolutions) {
    for (int16_t res : {int16_t{50}, int16_t{100}, int16_t{257}, int16_t{1000}}) {
        SCOPED_TRACE(res);
        expect_equivalent(hand_system(res), 1500, 1e-4);
    }
}

TEST(FuzzyliteEquivalence, TrainedSystemFromPControllerData) {
    FuzzySystem fs = feeder::calib::train_fuzzy(p_controller_data());
    expect_equivalent(fs, 3000, 1e-4);
}

TEST(FuzzyliteEquivalence, RandomSystemsIncludingNonMonotoneOutputs) {
    std::mt19937 rng(2024);
    std::uniform_real_distribution<double> ue(-50.0, 400.0), ud(0.0, 1.0);
    for (int trial = 0; trial < 20; ++trial) {
        std::vector<Point2> c;
        for (int i = 0; i < 5; ++i) c.push_back({ue(rng), ud(rng)});
        double lo = 1e9, hi = -1e9;
        for (const auto& p : c) {
            lo = std::min(lo, p[0]);
            hi = std::max(hi, p[0]);
        }
        const FuzzySystem fs = feeder::calib::build_fuzzy_system(c, lo - 10.0, hi + 10.0, 200);
        SCOPED_TRACE(trial);
        expect_equivalent(fs, 400, 1e-4);
    }
}
