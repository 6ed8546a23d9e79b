// The paper's FIR low-pass: design, frequency response, delay, and streaming behaviour.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>

#include "feeder/fir.hpp"

using feeder::FirLowpass;

namespace {
double gain_at(const FirLowpass& f, double hz, double rate) {
    std::complex<double> h = 0;
    for (int n = 0; n < f.taps(); ++n)
        h += static_cast<double>(f.coefficient(n)) * std::polar(1.0, -2 * M_PI * hz / rate * n);
    return std::abs(h);
}
}  // namespace

TEST(Fir, PaperDesign) {
    FirLowpass f;
    ASSERT_TRUE(f.design(85, 0.1f, 10.0f));
    EXPECT_EQ(f.taps(), 85);
    EXPECT_FLOAT_EQ(f.delay_samples(), 42.0f);  // 4.2 s at 10 Hz
    double sum = 0;
    for (int n = 0; n < 85; ++n) {
        sum += f.coefficient(n);
        EXPECT_FLOAT_EQ(f.coefficient(n), f.coefficient(84 - n));  // linear phase
    }
    EXPECT_NEAR(sum, 1.0, 1e-5);
    // centre tap by hand: 2 fc w(42) / sum, fc = 0.01 cycles/sample, w(42) = 1
    double s = 0;
    for (int n = 0; n < 85; ++n) {
        const double k = n - 42.0;
        const double sinc = k == 0 ? 0.02 : std::sin(2 * M_PI * 0.01 * k) / (M_PI * k);
        s += sinc * (0.54 - 0.46 * std::cos(2 * M_PI * n / 84.0));
    }
    EXPECT_NEAR(f.coefficient(42), 0.02 / s, 1e-6);
    EXPECT_GT(gain_at(f, 0.02, 10), 0.97);
    // near the cut-off the Hamming window's wide transition band (3.3 fs / N = 0.39 Hz) dominates
    EXPECT_GT(gain_at(f, 0.1, 10), 0.5);
    EXPECT_LT(gain_at(f, 0.1, 10), 0.75);
    EXPECT_LT(gain_at(f, 0.3, 10), 0.01);
    EXPECT_LT(gain_at(f, 0.5, 10), 0.01);  // the 0.5 Hz second harmonic of the rig
}

TEST(Fir, StepResponseDelay) {
    FirLowpass f;
    ASSERT_TRUE(f.design(85, 0.1f, 10.0f));
    for (int i = 0; i < 100; ++i) EXPECT_NEAR(f.step(0.0f), 0.0f, 1e-7f);
    int cross = -1;
    for (int i = 0; i < 200; ++i) {
        const float y = f.step(100.0f);
        if (cross < 0 && y >= 50.0f) cross = i;
        if (i >= 84) {
            EXPECT_NEAR(y, 100.0f, 1e-3f);
        }
    }
    EXPECT_EQ(cross, 42);
}

TEST(Fir, PrimesWithFirstSampleAndRejectsBadDesigns) {
    FirLowpass f;
    ASSERT_TRUE(f.design(21, 0.5f, 10.0f));
    EXPECT_NEAR(f.step(350.0f), 350.0f, 1e-3f);  // no start-up dip towards zero
    EXPECT_FALSE(f.design(84, 0.1f, 10.0f));     // even
    EXPECT_FALSE(f.design(FirLowpass::kMaxTaps + 2, 0.1f, 10.0f));
    EXPECT_FALSE(f.design(85, 6.0f, 10.0f));  // above Nyquist
    EXPECT_FALSE(f.design(85, 0.0f, 10.0f));
    EXPECT_FLOAT_EQ(f.step(3.0f), 3.0f);  // an unusable filter passes through
}
