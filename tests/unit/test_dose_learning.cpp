// What the best pipeline learns and waits for: the after-flow learner, the belt-speed noise model
// of the flow filter, the tare after idling or a release, the predicted stop's half-tick, the
// belt's lag and delay from the step test, and the commissioned gains.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "feeder/control.hpp"
#include "feeder/dose.hpp"
#include "feeder/estimator.hpp"
#include "feeder/modbus_bank.hpp"
#include "feeder/proto/codec.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/sim/dose_bench.hpp"
#include "sil_support.hpp"

using namespace feeder;

// ---------------------------------------------------------------- AfterFlowLearner
TEST(AfterFlowLearner, ConvergesToTheTrueAfterFlowFromNoisyCuts) {
    std::mt19937 rng(3);
    std::normal_distribution<float> n01(0.0f, 1.0f);
    std::uniform_real_distribution<float> flow(0.3f, 0.9f);
    AfterFlowLearner l;
    l.reset(0.2f, AfterFlowLearner::kPriorVarS2);
    // each dose stops on the current after_s and misses by what it lacks, times the flow
    const float truth = 0.55f, sd_g = 0.08f;
    for (int i = 0; i < 300; ++i) {
        const float f = flow(rng);
        EXPECT_GT(l.observe(f * (truth - l.after_s()) + sd_g * n01(rng), f, sd_g * sd_g), 0.0f);
    }
    EXPECT_NEAR(l.after_s(), truth, 0.06f);
    // the random walk keeps it from freezing: a floor well above zero, well below the prior
    EXPECT_GT(l.var_s2(), 1.0e-4f);
    EXPECT_LT(l.var_s2(), 0.1f * AfterFlowLearner::kPriorVarS2);
}

TEST(AfterFlowLearner, ACutAtLowFlowTellsLessThanOneAtHighFlow) {
    // the same error in grams is a larger error in seconds at a lower flow
    AfterFlowLearner lo, hi;
    lo.reset(0.4f, 0.01f);
    hi.reset(0.4f, 0.01f);
    const float var_g2 = 0.08f * 0.08f;
    const float k_lo = lo.observe(0.2f * 0.2f, 0.2f, var_g2);  // both 0.2 s short
    const float k_hi = hi.observe(0.8f * 0.2f, 0.8f, var_g2);
    EXPECT_LT(k_lo, 0.5f * k_hi);
    EXPECT_LT(std::fabs(lo.after_s() - 0.4f), std::fabs(hi.after_s() - 0.4f));
    EXPECT_GT(hi.after_s(), lo.after_s());
}

TEST(AfterFlowLearner, AClumpAfterTheCutMovesItByAtMostThreeSigma) {
    AfterFlowLearner l;
    l.reset(0.4f, 0.0025f);
    const float var_g2 = 0.05f * 0.05f, f = 0.4f;
    const float r = var_g2 / (f * f);
    const float prior = 0.0025f + AfterFlowLearner::kDriftVarS2;
    const float k = l.observe(0.8f, f, var_g2);  // a 0.8 g clump landed after the cut
    const float bound = k * 3.0f * std::sqrt(prior + r);
    EXPECT_NEAR(l.after_s(), 0.4f + bound, 1e-5f);
    EXPECT_LT(l.after_s(), 0.4f + 0.8f / f * 0.5f);
}

TEST(AfterFlowLearner, NothingLearnedWithoutFlowAndGuessesGetTheWidePrior) {
    AfterFlowLearner l;
    l.reset(0.45f, 0.0f);
    EXPECT_FLOAT_EQ(l.var_s2(), AfterFlowLearner::kPriorVarS2);
    EXPECT_EQ(l.observe(0.3f, 0.0f, 0.01f), 0.0f);
    EXPECT_EQ(l.observe(NAN, 0.5f, 0.01f), 0.0f);
    EXPECT_FLOAT_EQ(l.after_s(), 0.45f);
    l.reset(-1.0f, 0.01f);
    EXPECT_EQ(l.after_s(), 0.0f);
    l.reset(99.0f, 0.01f);
    EXPECT_EQ(l.after_s(), AfterFlowLearner::kMaxS);
    EXPECT_FLOAT_EQ(l.var_s2(), 0.01f);
}

TEST(AfterFlowLearner, DoseCycleKeepsTheVarianceWithTheLearnedValue) {
    DoseConfig c;
    c.after_s = 0.3f;
    c.after_n = 12;
    c.after_var_s2 = 0.004f;
    DoseCycle d;
    d.configure(c, nullptr);
    EXPECT_FLOAT_EQ(d.after_s(), 0.3f);
    EXPECT_FLOAT_EQ(d.after_var_s2(), 0.004f);
    c.after_var_s2 = 0.0f;  // a value set by hand: only a guess
    d.configure(c, nullptr);
    EXPECT_FLOAT_EQ(d.after_var_s2(), AfterFlowLearner::kPriorVarS2);
}

// ---------------------------------------------------------------- FlowKalman noise model
TEST(FlowKalman, VibrationNoiseFollowsTheBeltNotTheLastFill) {
    // cell noise 0.1 g, motor vibration 0.3 g at full speed (100 counts a tick), 0.3 g a tick
    std::mt19937 rng(5);
    std::normal_distribution<float> n01(0.0f, 1.0f);
    FlowKalman kf;
    const float gpc = 0.003f;
    kf.configure(0.1f, 2, gpc, 10.0f);
    float mass = 0.0f;
    uint32_t enc = 0, falling[2] = {0, 0};  // what left the belt, landing two ticks later
    auto tick = [&](float speed) {
        const uint32_t d = static_cast<uint32_t>(100.0f * speed);
        enc += d;
        mass += gpc * static_cast<float>(falling[1]);
        falling[1] = falling[0];
        falling[0] = d;
        const float z = mass + 0.1f * n01(rng) + 0.3f * speed * n01(rng);
        return kf.step(z, enc, true);
    };
    for (int i = 0; i < 100; ++i) tick(0.0f);
    EXPECT_NEAR(kf.noise_g(), 0.1f, 0.03f);
    float run_noise = 0.0f;
    for (int i = 0; i < 600; ++i) {
        tick(1.0f);
        if (i >= 300) run_noise += kf.noise_g() / 300.0f;
    }
    EXPECT_NEAR(run_noise, std::sqrt(0.1f * 0.1f + 0.3f * 0.3f), 0.08f);
    // stopped: the still cell's noise at once, and the average converges at its rate
    int ticks_to_tare = -1;
    for (int i = 0; i < 100; ++i) {
        tick(0.0f);
        if (i == 5) {
            EXPECT_NEAR(kf.noise_g(), 0.1f, 0.035f);
        }
        if (ticks_to_tare < 0 && kf.sigma_g() <= 0.02f) ticks_to_tare = i;
    }
    ASSERT_GE(ticks_to_tare, 0);
    EXPECT_LE(ticks_to_tare, 45);  // (0.1 / 0.02)^2 = 25 samples plus the fall and a margin
    EXPECT_NEAR(kf.mass_g(), mass, 0.06f);
}

TEST(FlowKalman, ShiftMovesOnlyTheMass) {
    FlowKalman kf;
    kf.configure(0.1f, 0, 0.003f, 10.0f);
    for (uint32_t i = 0; i < 20; ++i) kf.step(5.0f, 0, true);
    const float s = kf.sigma_g(), g = kf.g_per_count();
    kf.shift(0.25f);
    EXPECT_NEAR(kf.mass_g(), 5.25f, 1e-3f);
    EXPECT_FLOAT_EQ(kf.sigma_g(), s);
    EXPECT_FLOAT_EQ(kf.g_per_count(), g);
}

// ---------------------------------------------------------------- DoseCycle on synthetic inputs
namespace {
// A dose cycle fed by hand: a belt that moves with the duty, an estimate we choose.
struct Bench {
    DoseCycle d;
    SensorSample s;
    MassEstimate e;
    uint32_t tick = 0;
    explicit Bench(float after_s = 0.4f, bool learn = false, float after_var_s2 = 0.001f) {
        DoseConfig c;
        c.pipeline = Pipeline::kBest;
        c.tick_hz = 10.0f;
        for (int k = 0; k < 3; ++k) {
            c.controllers[k].kind = static_cast<ControllerKind>(k);
            c.controllers[k].kp_duty_per_g = 0.3f;
        }
        c.deadzone_duty = 0.1f;
        c.after_s = after_s;
        c.after_n = 5;
        c.after_var_s2 = after_var_s2;
        c.learn_after = learn;
        c.g_per_count = 0.0f;  // no no-flow check: the estimate here is not tied to the belt
        d.configure(c, nullptr);
        d.boot();
        e.sigma_g = 0.01f;
        e.valid = true;
    }
    ActuatorCommand step() {
        ++tick;
        s.load_new = s.imu_new = true;
        s.load_counts = static_cast<int32_t>(1000 + (tick % 7));  // never stuck
        s.pitch_rad = 0.001f * static_cast<float>(tick % 5);
        e.raw_g = e.mass_g;
        const ActuatorCommand out = d.step(s, e);
        if (out.motor_duty > 0.0f) s.encoder_counts += 40;  // the belt moves with the drive
        return out;
    }
    DoseCommand cmd(uint32_t id, float g) const {
        DoseCommand c;
        c.dose_id = id;
        c.target_mg = static_cast<int32_t>(g * 1000.0f);
        c.controller = ControllerKind::kP;
        c.auto_release = false;
        return c;
    }
};
}  // namespace

TEST(DoseTare, AfterIdlingTheTareIsTakenAtOnce) {
    Bench b;
    for (int i = 0; i < 30; ++i) b.step();  // idle, a settled estimate
    ASSERT_EQ(b.d.start(b.cmd(1, 10.0f)), StartResult::kAccepted);
    b.step();
    EXPECT_EQ(b.d.state(), DoseState::kTare);  // one tick in the state, for the live state
    b.step();
    EXPECT_EQ(b.d.state(), DoseState::kFill);
}

TEST(DoseTare, AfterAReleaseItWaitsForStillnessAndHalfTheDeliveredBudget) {
    Bench b;
    for (int i = 0; i < 30; ++i) b.step();
    ASSERT_TRUE(b.d.request_release());
    for (int i = 0; i < 40 && (i < 2 || b.d.busy()); ++i) b.step();
    ASSERT_FALSE(b.d.busy());
    // the filter restarted: as uncertain as one sample at first, better than the verify alone
    // needs (0.04 g) after a few ticks, but not yet the tare's even share of the delivered
    // mass's budget (0.045 g / sqrt 2 = 0.032 g)
    b.e.sigma_g = 0.034f;
    ASSERT_EQ(b.d.start(b.cmd(2, 10.0f)), StartResult::kAccepted);
    for (int i = 0; i < 40; ++i) {
        b.step();
        ASSERT_EQ(b.d.state(), DoseState::kTare) << "tick " << i;
    }
    b.e.sigma_g = 0.030f;
    b.step();
    EXPECT_EQ(b.d.state(), DoseState::kFill);

    // and a tray released just before the dose is not tared until it was still for tare_s
    Bench c;
    for (int i = 0; i < 30; ++i) c.step();
    ASSERT_TRUE(c.d.request_release());
    for (int i = 0; i < 40 && (i < 2 || c.d.busy()); ++i) c.step();
    ASSERT_EQ(c.d.start(c.cmd(3, 10.0f)), StartResult::kAccepted);
    int ticks = 0;
    while (c.d.state() == DoseState::kTare && ticks < 100) {
        c.step();
        ++ticks;
    }
    // still since the release ended (1 tick before the start) + 15 ticks of tare_s
    EXPECT_GE(ticks, 13);
    EXPECT_LE(ticks, 16);
}

TEST(DoseTare, InWavesAnOutOfReachBudgetEndsAfterTwoRockingPeriods) {
    // after a release, sigma stuck above the tare's budget (rough water): on still water (no
    // rocking seen) the tare waits to its limit; rocking at 1.2 s, it is taken once the tray was
    // still for two periods (24 ticks), not at the limit
    for (const float period_s : {0.0f, 1.2f}) {
        Bench b;
        for (int i = 0; i < 30; ++i) b.step();
        ASSERT_TRUE(b.d.request_release());
        for (int i = 0; i < 40 && (i < 2 || b.d.busy()); ++i) b.step();
        // 1 g a sample: 0.1 g down to the even share (0.032 g) takes ~880 ticks, beyond the limit
        b.e.sigma_g = 0.1f;
        b.e.noise_g = 1.0f;
        b.e.wave_period_s = period_s;
        ASSERT_EQ(b.d.start(b.cmd(7, 10.0f)), StartResult::kAccepted);
        int ticks = 0;
        while (b.d.state() == DoseState::kTare && ticks < 400) {
            b.step();
            ++ticks;
        }
        if (period_s > 0.0f) {
            EXPECT_GE(ticks, 22) << "still for two periods since the release";
            EXPECT_LE(ticks, 25);
        } else {
            EXPECT_GT(ticks, 160) << "no rocking: the budget or the limit";
        }
    }
}

TEST(DoseTare, InWavesAReachableBudgetIsWaitedFor) {
    // the same rocking, but a quiet scale (0.1 g a sample): the even share is 8 ticks of
    // averaging away, well inside the limit, so the tare waits for it instead of the rocking
    Bench b;
    for (int i = 0; i < 30; ++i) b.step();
    ASSERT_TRUE(b.d.request_release());
    for (int i = 0; i < 40 && (i < 2 || b.d.busy()); ++i) b.step();
    b.e.sigma_g = 0.04f;
    b.e.noise_g = 0.1f;
    b.e.wave_period_s = 1.2f;
    ASSERT_EQ(b.d.start(b.cmd(7, 10.0f)), StartResult::kAccepted);
    int ticks = 0;
    while (b.d.state() == DoseState::kTare && ticks < 400) {
        b.step();
        ++ticks;
        if (ticks == 60) b.e.sigma_g = 0.03f;  // the share reached
    }
    EXPECT_GE(ticks, 60) << "not at the rocking's two periods";
    EXPECT_LE(ticks, 62);
}

TEST(DoseTare, AfterPowerUpNoEarlyTareUntilTheEstimatorConverged) {
    // a unit just powered up on rough water: sigma above the tare's budget from the first tick.
    // A dose 10 s after boot waits until the still tray has been averaged for the tare's limit
    // since boot (16.6 s), not for two rocking periods; once converged, the next dose's tare is
    // taken after two periods of still tray
    Bench b;  // not stepped yet: the cycle has seen no estimate since boot
    b.e.sigma_g = 0.1f;
    b.e.noise_g = 1.0f;
    b.e.wave_period_s = 1.2f;
    for (int i = 0; i < 100; ++i) b.step();
    ASSERT_EQ(b.d.start(b.cmd(9, 10.0f)), StartResult::kAccepted);
    int ticks = 0;
    while (b.d.state() == DoseState::kTare && ticks < 400) {
        b.step();
        ++ticks;
    }
    EXPECT_GE(ticks, 64) << "the tare came before the estimator converged since boot";
    EXPECT_LE(ticks, 68);
    // the fill begins; a reading as uncertain, but the unit has converged since boot: after the
    // dose, a second one on the still tray tares after two rocking periods
    b.e.flow_g_s = 1.0f;
    for (int i = 0; i < 300 && b.d.busy(); ++i) {
        if (b.d.state() == DoseState::kFill) b.e.mass_g += 0.1f;
        b.step();
    }
    ASSERT_FALSE(b.d.busy());
    b.e.flow_g_s = 0.0f;
    for (int i = 0; i < 30; ++i) b.step();
    ASSERT_EQ(b.d.start(b.cmd(10, 10.0f)), StartResult::kAccepted);
    ticks = 0;
    while (b.d.state() == DoseState::kTare && ticks < 400) {
        b.step();
        ++ticks;
    }
    EXPECT_LE(ticks, 3) << "still for more than two periods, converged: at once";
}

TEST(DoseTare, ANewConfigurationStartsTheConvergenceOver) {
    // a configuration starts the estimator over (MassEstimator::configure resets it), as commissioning's new
    // calibration does: the first dose after it must not tare early on the young estimate. Before, it did,
    // and commissioning's first verification dose on random-sea aborted no_flow (bench commission)
    Bench b;
    b.e.sigma_g = 0.1f;
    b.e.noise_g = 1.0f;
    b.e.wave_period_s = 1.2f;
    for (int i = 0; i < 200; ++i) b.step();  // converged: a still tray averaged past the tare's limit
    const DoseConfig c = b.d.config();
    b.d.configure(c, nullptr);
    for (int i = 0; i < 100; ++i) b.step();
    ASSERT_EQ(b.d.start(b.cmd(11, 10.0f)), StartResult::kAccepted);
    int ticks = 0;
    while (b.d.state() == DoseState::kTare && ticks < 400) {
        b.step();
        ++ticks;
    }
    EXPECT_GE(ticks, 64) << "the tare came before the estimator converged since the new configuration";
}

namespace {
// A dose cut at 10 g that lands `over_g` past it, then a settle with sigma fixed at `sigma_g` and
// rocking of `period_s`: the ticks the settle takes.
int settle_ticks(float over_g, float sigma_g, float period_s, DoseState* after = nullptr) {
    Bench b(0.2f);
    for (int i = 0; i < 30; ++i) b.step();
    b.e.wave_period_s = period_s;
    EXPECT_EQ(b.d.start(b.cmd(8, 10.0f)), StartResult::kAccepted);
    b.step();
    b.step();
    b.e.flow_g_s = 1.0f;
    for (int i = 0; i < 200 && b.d.state() == DoseState::kFill; ++i) {
        b.e.mass_g += 0.1f;
        b.step();
    }
    EXPECT_EQ(b.d.state(), DoseState::kSettle);
    b.e.flow_g_s = 0.0f;
    b.e.mass_g = 10.0f + over_g;
    b.e.sigma_g = sigma_g;
    b.e.noise_g = 1.0f;  // rough water: the verify's budget is out of reach
    int ticks = 0;
    while (b.d.state() == DoseState::kSettle && ticks < 200) {
        b.step();
        ++ticks;
    }
    if (after != nullptr) *after = b.d.state();
    return ticks;
}
}  // namespace

TEST(DoseVerify, AClearTopUpDecisionEndsTheSettleAfterOneRockingPeriod) {
    // 0.3 g over with sigma 0.1 g: no top-up whatever more averaging shows. Rocking at 2 s, the
    // last cycle ends after the after-flow (0.2 s) and one period, not at the 8 s limit
    DoseState st{};
    const int clear = settle_ticks(0.3f, 0.1f, 2.0f, &st);
    EXPECT_GE(clear, 21);
    EXPECT_LE(clear, 24);
    EXPECT_EQ(st, DoseState::kIdle);
    // 0.1 g short (the tolerance is 0.15 g): within two sigmas of it, so it waits for the
    // budget, which rough water never gives: after-flow + settle_s + two periods
    const int unclear = settle_ticks(-0.1f, 0.1f, 2.0f, &st);
    EXPECT_GE(unclear, 53);
    EXPECT_LE(unclear, 56);
    // 0.6 g short: top up at once after the window
    const int topup = settle_ticks(-0.6f, 0.1f, 2.0f, &st);
    EXPECT_LE(topup, 24);
    EXPECT_EQ(st, DoseState::kFill);
    // still water (no rocking): clear or not, the reading waits for the budget or the 8 s
    // limit, as before
    EXPECT_GT(settle_ticks(0.3f, 0.1f, 0.0f), 79);
    EXPECT_GT(settle_ticks(-0.1f, 0.1f, 0.0f), 79);
}

TEST(WavePeriod, FindsTheRockingPeriodAndNothingInTheGyroNoise) {
    WavePeriod w;
    for (int k = 0; k < 400; ++k) w.step(0.05f * sinf(2.0f * 3.14159265f * 0.1f * static_cast<float>(k) / 2.5f), 0.1f);
    EXPECT_NEAR(w.period_s(), 2.5f, 0.15f);
    WavePeriod still;
    // bias and noise of a few mrad/s stay inside the hysteresis band
    for (int k = 0; k < 400; ++k) still.step(0.004f + 0.004f * sinf(1.7f * static_cast<float>(k)), 0.1f);
    EXPECT_EQ(still.period_s(), 0.0f);
}

TEST(DoseStop, PredictedStopLooksHalfATickAhead) {
    // the estimate grows by 0.1 g a tick at 1 g/s: cut when m + 1 g/s * (0.4 + 0.05) s >= 10 g
    Bench b(0.4f);
    for (int i = 0; i < 30; ++i) b.step();
    ASSERT_EQ(b.d.start(b.cmd(4, 10.0f)), StartResult::kAccepted);
    b.step();
    b.step();
    ASSERT_EQ(b.d.state(), DoseState::kFill);
    b.e.flow_g_s = 1.0f;
    float cut_at = -1.0f;
    for (int i = 0; i < 200 && cut_at < 0.0f; ++i) {
        b.e.mass_g += 0.1f;
        b.step();
        if (b.d.state() == DoseState::kSettle) cut_at = b.e.mass_g;
    }
    // 9.5 + 0.45 < 10 <= 9.6 + 0.45: the first estimate at or past 9.55 g
    EXPECT_NEAR(cut_at, 9.6f, 1e-3f);
}

TEST(DoseStop, TheCycleLearnsAfterFlowFromTheCutWeightedBySigma) {
    Bench b(0.2f, true, 0.02f);
    for (int i = 0; i < 30; ++i) b.step();
    ASSERT_EQ(b.d.start(b.cmd(5, 10.0f)), StartResult::kAccepted);
    b.step();
    b.step();
    ASSERT_EQ(b.d.state(), DoseState::kFill);
    b.e.flow_g_s = 1.0f;
    for (int i = 0; i < 200 && b.d.state() == DoseState::kFill; ++i) {
        b.e.mass_g += 0.1f;
        b.e.sigma_g = 0.05f;
        b.step();
    }
    ASSERT_EQ(b.d.state(), DoseState::kSettle);
    // 0.6 g land after the cut at 1 g/s (cut at 9.8 g, 0.25 s looked ahead): 0.4 g over
    b.e.flow_g_s = 0.0f;
    b.e.mass_g += 0.6f;
    b.e.sigma_g = 0.02f;
    for (int i = 0; i < 100 && b.d.state() == DoseState::kSettle; ++i) b.step();
    // gain (0.02 + drift) / (that + var_g / f^2), var_g = 0.05^2 + 0.02^2 + grain * 0.6 g
    const float var_g = 0.05f * 0.05f + 0.02f * 0.02f + kFeedGrainG * 0.6f;
    const float prior = 0.02f + AfterFlowLearner::kDriftVarS2;
    const float k = prior / (prior + var_g);
    EXPECT_NEAR(b.d.after_s(), 0.2f + k * 0.4f, 2e-3f);
    EXPECT_GT(b.d.after_s(), 0.4f);  // a real step towards 0.6 s
    EXPECT_NEAR(b.d.after_var_s2(), (1.0f - k) * prior, 1e-5f);
    EXPECT_EQ(b.d.after_n(), 6);
    EXPECT_EQ(b.d.state(), DoseState::kIdle);  // over the target: no top-up, delivered
    EXPECT_EQ(b.d.last_result()->status, static_cast<uint8_t>(DoseStatus::kDelivered));
}

// ---------------------------------------------------------------- identification
TEST(BeltIdentify, MotorLagFromTheEncoderCounts) {
    for (double tau : {0.1, 0.25, 0.8}) {
        std::vector<double> t, c;
        for (int k = 1; k <= 100; ++k) {
            const double tt = 0.1 * k;
            t.push_back(tt);
            c.push_back(std::floor(1200.0 * (tt - tau * (1.0 - std::exp(-tt / tau)))));  // counts are whole
        }
        EXPECT_NEAR(feeder::sim::fit_motor_lag(t, c), tau, 0.02 * tau + 0.003) << tau;
    }
}

TEST(BeltIdentify, TransportDelayFromPulsesDespiteAWanderingFlow) {
    std::mt19937 rng(9);
    std::normal_distribution<double> n01(0.0, 1.0);
    for (double d : {0.12, 0.3}) {
        const double tau = 0.25, dt = 0.1, on = 3.0, per = 7.0;
        const int pulses = 4;
        // belt counts from a first-order speed; mass follows them d later with a per-pulse gain
        std::vector<double> t, c, m;
        std::vector<int> start;
        double speed = 0, counts = 0;
        const int n = static_cast<int>(pulses * per / dt);
        std::vector<double> cfine, tfine;
        const double h = 0.001;
        for (int i = 0; i <= static_cast<int>(pulses * per / h); ++i) {
            const double tt = i * h;
            const double u = std::fmod(tt, per) < on ? 1.0 : 0.0;
            speed += (u - speed) * (1.0 - std::exp(-h / tau));
            counts += 1200.0 * speed * h;
            tfine.push_back(tt);
            cfine.push_back(counts);
        }
        const auto at = [&](double tt) {
            if (tt <= 0) return 0.0;
            const size_t i = std::min(cfine.size() - 1, static_cast<size_t>(tt / h));
            return cfine[i];
        };
        double level = 0;
        for (int k = 0; k < n; ++k) {
            const double tt = (k + 1) * dt;
            if (k % static_cast<int>(per / dt) == 0) start.push_back(k);
            t.push_back(tt);
            c.push_back(std::floor(at(tt)));
            m.push_back(0.0);
        }
        start.push_back(n);
        for (size_t j = 0; j + 1 < start.size(); ++j) {
            const double gain = 0.0028 * (1.0 + 0.1 * n01(rng));  // the flow differs per pulse
            const double c0 = at(t[start[j]] - dt);
            for (int k = start[j]; k < start[j + 1]; ++k) m[k] = level + gain * (at(t[k] - d) - c0);
            level = m[start[j + 1] - 1];
        }
        for (double& x : m) x += 0.1 * n01(rng);
        EXPECT_NEAR(feeder::sim::fit_transport_delay(t, m, c, start, 1.5), d, 0.04) << d;
    }
}

TEST(Table4Protocol, TheSecondTable4DoseNeverRunsTheHopperDry) {
    EXPECT_DOUBLE_EQ(feeder::sim::second_dose_hopper_g(900.0, 100.0), 900.0);  // partial, kept
    EXPECT_DOUBLE_EQ(feeder::sim::second_dose_hopper_g(499.9, 500.0), 550.0);  // topped up
}

// ---------------------------------------------------------------- commissioning (best)
TEST(BestCommissioning, PGainFromTheBeltLagAndAFuzzySurfaceOverTheApproach) {
    const sim::Scenario& s = feeder::test::lab();
    const AppConfig& c = feeder::test::best_config();
    const float kp = c.dose.controllers[0].kp_duty_per_g;
    // Eq. 11 on the motor's own lag: 1 / (4 K tau) with K about the full-hopper flow
    const double k_full = s.feeder.max_flow_g_s * (1.0 - s.feeder.hopper_gain_drop);
    const double expect = 1.0 / (4.0 * k_full * s.feeder.motor_time_constant_s);
    EXPECT_NEAR(kp, expect, 0.15 * expect);
    // the transport delay the filter uses: the fall, less the impact's lead, within a tick
    EXPECT_NEAR(c.estimator.flow_delay_ticks, s.feeder.fall_time_s * s.control_rate_hz, 1.0);
    // Fuzzy-P: full duty a few knees out, a real slope in the approach
    const FuzzySystem& fz = c.dose.controllers[1].fuzzy;
    const float knee = 1.0f / kp;
    EXPECT_GT(fuzzy_infer(fz, 3.0f * knee), 0.95f);
    EXPECT_LT(fuzzy_infer(fz, 0.3f * knee), 0.6f);
    EXPECT_LT(fz.e_max_g, 10.0f * knee);
    // the learned after-flow, with its variance, near the belt's coast plus the fall
    EXPECT_GT(c.dose.after_n, 0);
    EXPECT_GT(c.dose.after_var_s2, 0.0f);
    EXPECT_LT(c.dose.after_var_s2, AfterFlowLearner::kPriorVarS2);
    EXPECT_NEAR(c.dose.after_s, s.feeder.motor_time_constant_s + s.feeder.fall_time_s, 0.2);
}

// ---------------------------------------------------------------- no-flow detection
TEST(NoFlow, ABridgedHopperIsFoundWithinTwoSecondsWhereverTheWindowsStand) {
    // the belt turns, nothing lands: wherever the flow stops relative to the detector's
    // windows, no_flow is found within two seconds, the motor off in that tick, and the dose
    // ends aborted no_flow once the tray has settled
    for (int k = 0; k < 8; ++k) {
        const double at_s = 20.05 + 0.25 * k;
        sim::SimDispenser d(feeder::test::with_fault(sim::FaultKind::kHopperBridge, at_s), sim::PlantOptions{31},
                            feeder::test::best_config());
        for (int i = 0; i < 80; ++i) d.tick();
        DoseCommand c;
        c.dose_id = 500 + k;
        c.target_mg = 200000;
        c.controller = ControllerKind::kP;
        c.auto_release = false;
        ASSERT_EQ(d.app().start_dose(c), StartResult::kAccepted);
        double found_s = -1.0;
        for (int i = 0; i < 600 && d.app().dose().busy(); ++i) {
            d.tick();
            if (found_s < 0.0 && d.app().dose().last_fault() != FaultCode::kNone) {
                found_s = d.plant().time_s();
                EXPECT_EQ(d.command().motor_duty, 0.0f) << at_s;
            }
        }
        ASSERT_FALSE(d.app().dose().busy()) << at_s;
        EXPECT_EQ(d.command().motor_duty, 0.0f);
        ASSERT_GE(found_s, 0.0) << at_s;
        EXPECT_LT(found_s, at_s + 2.0) << at_s;
        EXPECT_EQ(d.app().dose().last_result()->fault, static_cast<uint8_t>(FaultCode::kNoFlow)) << at_s;
    }
}

TEST(NoFlow, ARunningBeltIsNeverTakenForABridge) {
    // whole doses, full flow and dribble, first and second: no false no_flow
    for (int r = 0; r < 4; ++r) {
        sim::SimDispenser d(feeder::test::lab(), sim::PlantOptions{static_cast<uint64_t>(41 + r)},
                            feeder::test::best_config());
        for (int i = 0; i < 80; ++i) d.tick();
        for (int stage = 0; stage < 2; ++stage) {
            DoseCommand c;
            c.dose_id = 600 + 2 * r + stage;
            c.target_mg = 60000;
            c.controller = r % 2 ? ControllerKind::kFuzzy : ControllerKind::kP;
            c.auto_release = false;
            const sim::DoseOutcome o = sim::run_dose(d, c, 300);
            EXPECT_EQ(o.status, DoseStatus::kDelivered) << fault_name(o.fault);
            EXPECT_NEAR(o.error_g, 0.0, 0.5);
            if (stage == 0) sim::release_tray(d);
        }
    }
}

TEST(NoFlow, NoFalseBridgeUnderRandomSeaNoise) {
    // a small platform in waves: the estimate wanders by a gram at a heavy tray, which a fixed
    // 3 g window would take for a bridged hopper now and then
    const sim::Scenario s = sim::load_scenario(std::string(FEEDER_SCENARIO_DIR) + "/random-sea.json");
    sim::CommissionOptions o;
    o.seed = 3;
    const AppConfig cfg = sim::commission_by_harness(s, Pipeline::kBest, o, nullptr);
    for (int r = 0; r < 3; ++r) {
        sim::SimDispenser d(s, sim::PlantOptions{static_cast<uint64_t>(71 + r)}, cfg);
        for (int i = 0; i < 100; ++i) d.tick();
        DoseCommand c;
        c.dose_id = 700 + r;
        c.target_mg = 450000;
        c.controller = ControllerKind::kP;
        c.auto_release = false;
        const sim::DoseOutcome out = sim::run_dose(d, c, 400);
        EXPECT_EQ(out.status, DoseStatus::kDelivered) << fault_name(out.fault);
        EXPECT_NEAR(out.error_g, 0.0, 1.5);
    }
}

TEST(NoFlow, ABridgeInWavesIsRecordedOffASettledTray) {
    // An emptied or bridged hopper on a rough pond: the dose ends aborted no_flow, and its record
    // is read off the tray once it has settled, as a delivered dose's is. Read in the tick the
    // fault was found (what the unit recorded before), one wave-tossed reading carried 0.5-1.2 g
    // of error in the week run; the settled one carries the final reading's own uncertainty.
    const sim::Scenario base = sim::load_scenario(std::string(FEEDER_SCENARIO_DIR) + "/random-sea.json");
    sim::CommissionOptions o;
    o.seed = 3;
    const AppConfig cfg = sim::commission_by_harness(base, Pipeline::kBest, o, nullptr);
    double worst_settled_g = 0.0, worst_at_fault_g = 0.0;
    for (int r = 0; r < 4; ++r) {
        sim::Scenario s = base;
        sim::Fault f;
        f.kind = sim::FaultKind::kHopperBridge;
        f.at_s = 30.0 + 1.7 * r;  // mid-fill: the tare on this rig may take up to 16.6 s
        f.duration_s = 1e9;
        s.faults.push_back(f);
        sim::SimDispenser d(s, sim::PlantOptions{static_cast<uint64_t>(91 + r)}, cfg);
        for (int i = 0; i < 100; ++i) d.tick();
        DoseCommand c;
        c.dose_id = 900 + r;
        c.target_mg = 200000;
        c.controller = ControllerKind::kP;
        c.auto_release = false;
        const double tray_before_g = d.plant().truth().tray_g;
        ASSERT_EQ(d.app().start_dose(c), StartResult::kAccepted);
        double at_fault_g = -1.0;
        for (int i = 0; i < 1200 && d.app().dose().busy(); ++i) {
            d.tick();
            if (at_fault_g < 0.0 && d.app().dose().last_fault() != FaultCode::kNone)
                at_fault_g = d.app().dose().delivered_g();
        }
        ASSERT_FALSE(d.app().dose().busy()) << r;
        for (int i = 0; i < 30; ++i) d.tick();  // anything still falling has landed
        const JournalEntry* e = d.app().dose().last_result();
        ASSERT_NE(e, nullptr);
        EXPECT_EQ(e->fault, static_cast<uint8_t>(FaultCode::kNoFlow)) << r;
        const double landed_g = d.plant().truth().tray_g - tray_before_g;
        const double settled_err_g = std::abs(e->delivered_mg * 1e-3 - landed_g);
        worst_settled_g = std::max(worst_settled_g, settled_err_g);
        worst_at_fault_g = std::max(worst_at_fault_g, std::abs(at_fault_g - landed_g));
        // the bound a delivered dose's final reading is held to on this rig: three of the
        // estimator's sea-state sigmas at a settled tray (0.208 g stated in the benchmarks)
        EXPECT_LT(settled_err_g, 0.6) << "dose " << r << ": recorded " << e->delivered_mg * 1e-3 << " g, landed "
                                      << landed_g << " g; read at the fault " << at_fault_g << " g";
    }
    std::printf("no_flow records on random-sea: worst settled %.3f g, worst read at the fault %.3f g\n",
                worst_settled_g, worst_at_fault_g);
}

TEST(NoFlow, TheWindowGrowsWithTheSampleNoise) {
    // 4 g/s flowing, the estimate right on average but wandering by half a sample's noise:
    // never a bridge. (With a fixed 3 g window, 1.2 g samples would make false no_flows.)
    for (float noise : {0.1f, 1.2f}) {
        DoseConfig c;
        c.pipeline = Pipeline::kBest;
        c.g_per_count = 0.01f;
        SafetyMonitor m;
        m.configure(c);
        std::mt19937 rng(17);
        std::normal_distribution<float> n01(0.0f, 1.0f);
        SensorSample s;
        s.load_new = s.imu_new = true;
        MassEstimate e;
        e.noise_g = noise;
        e.sigma_g = 0.5f * noise;
        float truth = 0.0f;
        int false_alarms = 0;
        for (int k = 0; k < 20000; ++k) {
            s.encoder_counts += 40;
            truth += 0.4f;
            s.load_counts = 1000 + k % 7;
            s.pitch_rad = 0.001f * static_cast<float>(k % 5);
            e.mass_g = e.raw_g = std::fmod(truth, 400.0f) + e.sigma_g * n01(rng);  // (emptied now and then)
            if (std::fmod(truth, 400.0f) < 0.4f) m.reset();                        // a new dose
            if (m.step(s, e, true, true) == FaultCode::kNoFlow) ++false_alarms;
        }
        EXPECT_EQ(false_alarms, 0) << noise;
        // and a real bridge is still found, within 1.5 windows of belt travel
        int found_after = -1;
        for (int k = 0; k < 400 && found_after < 0; ++k) {
            s.encoder_counts += 40;
            s.load_counts = 2000 + k % 7;
            s.pitch_rad = 0.001f * static_cast<float>(k % 5);
            e.mass_g = e.raw_g = std::fmod(truth, 400.0f) + e.sigma_g * n01(rng);  // nothing lands
            if (m.step(s, e, true, true) == FaultCode::kNoFlow) found_after = k;
        }
        ASSERT_GE(found_after, 0) << noise;
        const float window_g = std::max(3.0f, 8.0f * noise);
        EXPECT_LE(0.4f * static_cast<float>(found_after + 1), 1.5f * window_g + 0.8f) << noise;
    }
}

// ---------------------------------------------------------------- the register bank keeps it
TEST(AfterFlowLearner, ACommitKeepsWhatWasLearnedUnlessAfterSIsGivenAnew) {
    namespace pr = feeder::proto;
    sim::SimDispenser d(feeder::test::lab(), sim::PlantOptions{61}, feeder::test::best_config());
    UnitIdentity id;
    id.unit_id = 5;
    DispenserRegisters bank(d.app(), id);
    auto tick = [&](int n) {
        for (int i = 0; i < n; ++i) {
            d.tick();
            bank.tick();
        }
    };
    tick(80);
    DoseCommand c;
    c.dose_id = 1;
    c.target_mg = 40000;
    c.controller = ControllerKind::kP;
    c.auto_release = false;
    ASSERT_EQ(d.app().start_dose(c), StartResult::kAccepted);
    for (int i = 0; i < 3000 && d.app().dose().busy(); ++i) tick(1);
    ASSERT_FALSE(d.app().dose().busy());
    const float learned = d.app().dose().after_s(), var = d.app().dose().after_var_s2();
    ASSERT_NE(learned, feeder::test::best_config().dose.after_s);
    ASSERT_NE(var, feeder::test::best_config().dose.after_var_s2);
    auto commit = [&]() {
        uint16_t crc = 0xFFFF;
        for (uint8_t b :
             {pr::kBlockConfigUnit, pr::kBlockConfigDose, pr::kBlockConfigController, pr::kBlockConfigCalibration}) {
            std::vector<uint16_t> w(pr::kBlocks[b].words);
            EXPECT_EQ(bank.read_holding(pr::kBlocks[b].first, pr::kBlocks[b].words, w.data()), 0);
            crc = pr::crc16_modbus(w.data(), w.size(), crc);
        }
        const uint16_t cmd[2] = {crc, pr::config_command::kCommit};
        return bank.write_holding(pr::kRegCfgCrc, 2, cmd, false);
    };
    // a commit that leaves after_s alone keeps the learned value and its variance
    ASSERT_EQ(commit(), 0);
    EXPECT_FLOAT_EQ(d.app().dose().after_s(), learned);
    EXPECT_FLOAT_EQ(d.app().dose().after_var_s2(), var);
    // a new after_s is a value given by hand: learned afresh from it, with the wide prior
    const uint32_t bits = pr::f32_to_bits(0.5f);
    const uint16_t w[2] = {pr::high16(bits), pr::low16(bits)};
    ASSERT_EQ(bank.write_holding(pr::kRegAfterS, 2, w, false), 0);
    ASSERT_EQ(commit(), 0);
    EXPECT_FLOAT_EQ(d.app().dose().after_s(), 0.5f);
    EXPECT_FLOAT_EQ(d.app().dose().after_var_s2(), AfterFlowLearner::kPriorVarS2);
    EXPECT_EQ(d.app().dose().after_n(), 0);
}
