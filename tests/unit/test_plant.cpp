// Plant simulator physics against analytic cases, determinism, and every fault kind.
#include <gtest/gtest.h>

#include <cmath>

#include "feeder/sim/motion.hpp"
#include "feeder/sim/plant.hpp"
#include "feeder/sim/scenario.hpp"
#include "sil_support.hpp"

using namespace feeder;
using namespace feeder::sim;

namespace {
Scenario scenario(const std::string& name) { return load_scenario(std::string(FEEDER_SCENARIO_DIR) + "/" + name); }

// Every noise source off, so analytic values can be compared exactly.
Scenario quiet(Scenario s) {
    s.scale.noise_g_rms = 0;
    s.scale.drift_g_per_sqrt_h = 0;
    s.scale.motor_vibration_g_rms = 0;
    s.feeder.flow_noise_cv = 0;
    s.feeder.clump_rate_hz = 0;
    s.feeder.pellet_mass_cv = 0;
    s.imu.euler_noise_rad = s.imu.gyro_noise_rad_s = s.imu.accel_noise_m_s2 = 0;
    s.imu.gyro_bias_rad_s = s.imu.accel_bias_m_s2 = 0;
    s.imu.euler_resolution_rad = s.imu.gyro_resolution_rad_s = s.imu.accel_resolution_m_s2 = 0;
    return s;
}

double grams(const Scenario& s, int32_t counts) {
    return (counts - s.scale.adc_offset_counts) / s.scale.adc_counts_per_g;
}

ActuatorCommand duty(float d) {
    ActuatorCommand c;
    c.motor_duty = d;
    return c;
}
}  // namespace

TEST(Plant, StillReadingEqualsMass) {
    const Scenario s = quiet(scenario("still.json"));
    for (double m : {0.0, 100.0, 500.0}) {
        PlantOptions po;
        po.tray_g = m;
        Plant p(s, po);
        SensorSample smp;
        for (int i = 0; i < 20; ++i) smp = p.tick({});
        EXPECT_NEAR(grams(s, smp.load_counts), s.scale.tare_mass_g + m, 1.0 / s.scale.adc_counts_per_g + 1e-6);
    }
    // with its noise on, the mean still converges to the mass
    Plant noisy(scenario("still.json"), PlantOptions{7, true, -1, 250.0});
    double sum = 0;
    const int n = 400;
    for (int i = 0; i < n; ++i) sum += grams(noisy.scenario(), noisy.tick({}).load_counts);
    EXPECT_NEAR(sum / n - noisy.scenario().scale.tare_mass_g, 250.0, 0.05);
}

TEST(Plant, SliderCrankAmplitudeAndDerivatives) {
    const double r = 0.05, d = 0.2517, w = 2 * M_PI * 15 / 60.0;
    double peak = 0;
    for (int i = 0; i < 200000; ++i)
        peak = std::max(peak, std::fabs(slider_crank(r, d, w, 2 * M_PI * i / 200000).pitch));
    EXPECT_NEAR(peak, std::asin(r / d), 1e-7);
    // derivatives against central differences in time
    const double h = 1e-5;
    for (double psi : {0.1, 1.0, 2.5, 4.0, 5.5}) {
        const MotionState m0 = slider_crank(r, d, w, psi - w * h), m1 = slider_crank(r, d, w, psi),
                          m2 = slider_crank(r, d, w, psi + w * h);
        EXPECT_NEAR(m1.pitch_rate, (m2.pitch - m0.pitch) / (2 * h), 1e-6);
        EXPECT_NEAR(m1.pitch_acc, (m2.pitch_rate - m0.pitch_rate) / (2 * h), 1e-5);
    }
    // the mechanism is not a sine: the rocker's fastest swing is not at zero angle by symmetry
    const MotionState a = slider_crank(r, d, w, 0.0), b = slider_crank(r, d, w, M_PI);
    EXPECT_GT(std::fabs(a.pitch_rate - (-b.pitch_rate)), 1e-3);
}

TEST(Plant, SpecificForcePurePitchClosedForm) {
    const double g = 9.80665, R = 0.3;
    for (double th : {-0.2, 0.05, 0.19}) {
        MotionState m;
        m.pitch = th;
        m.pitch_rate = 0.31;
        m.pitch_acc = -0.45;
        const double r[3] = {0, 0, R};
        double f[3];
        specific_force_body(m, g, r, f);
        EXPECT_NEAR(f[2], g * std::cos(th) - R * m.pitch_rate * m.pitch_rate, 1e-12);  // axial
        EXPECT_NEAR(f[0], R * m.pitch_acc - g * std::sin(th), 1e-12);                  // tangential
        EXPECT_NEAR(f[1], 0.0, 1e-12);
    }
    // heave adds along the cell axis by cos(theta) cos(phi)
    MotionState m;
    m.pitch = 0.1;
    m.roll = -0.05;
    m.heave_acc = 0.4;
    const double r[3] = {0, 0, R};
    double f[3];
    specific_force_body(m, g, r, f);
    EXPECT_NEAR(f[2], (g + 0.4) * std::cos(0.1) * std::cos(-0.05), 1e-12);
}

TEST(Plant, AccelerometerReadsSpecificForceAtLeverArm) {
    Scenario s = quiet(scenario("paper-lab.json"));
    s.imu.fusion_lag_s = 0;
    s.imu.fusion_accel_sensitivity_rad_per_m_s2 = 0;
    PlantOptions po;
    po.random_phase = false;
    Plant p(s, po);
    for (int k = 0; k < 37; ++k) p.tick({});
    const SensorSample smp = p.tick({});
    const double w = 2 * M_PI * s.platform.crank_rpm / 60.0;
    const MotionState m = slider_crank(s.platform.crank_radius_m, s.platform.pivot_distance_m, w,
                                       w * p.time_s() + s.platform.crank_phase_rad);
    const double r[3] = {s.imu.lever_arm_m[0], s.imu.lever_arm_m[1],
                         s.platform.pivot_to_scale_m + s.imu.lever_arm_m[2]};
    double f[3];
    specific_force_body(m, s.gravity_m_s2, r, f);
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(smp.accel_m_s2[i], f[i], 1e-4);
    EXPECT_NEAR(smp.pitch_rad, m.pitch, 1e-5);
    EXPECT_NEAR(smp.gyro_rad_s[1], m.pitch_rate, 1e-5);
}

TEST(Plant, FullDutyFlowIsMaxFlowAndHopperGainDrops) {
    Scenario s = quiet(scenario("still.json"));
    s.feeder.tray_capacity_g = 1e9;
    for (double hopper : {1000.0, 500.0, 100.0}) {
        PlantOptions po;
        po.hopper_g = hopper;
        Plant p(s, po);
        for (int i = 0; i < 30; ++i) p.tick(duty(1.0f));  // 3 s: motor lag settled
        const Truth& t = p.truth();
        const double expect =
            s.feeder.max_flow_g_s * (1 - s.feeder.hopper_gain_drop * t.hopper_g / s.feeder.hopper_capacity_g);
        EXPECT_NEAR(t.flow_g_s, expect, 1e-3 * expect) << "hopper " << hopper;
        // at an empty-hopper gain the belt delivers exactly max_flow_g_s
        EXPECT_NEAR(t.flow_g_s / (1 - s.feeder.hopper_gain_drop * t.hopper_g / s.feeder.hopper_capacity_g),
                    s.feeder.max_flow_g_s, 1e-3);
    }
    // mass is conserved: hopper loss = tray + in flight
    PlantOptions po;
    Plant p(s, po);
    for (int i = 0; i < 200; ++i) p.tick(duty(0.8f));
    const Truth& t = p.truth();
    EXPECT_NEAR(s.feeder.hopper_capacity_g - t.hopper_g, t.tray_g + t.in_flight_g,
                0.05);  // < 2 pellets in the accumulator
    EXPECT_GT(t.in_flight_g, 0.0);
}

TEST(Plant, DeadZoneAndEmptyHopper) {
    Scenario s = quiet(scenario("still.json"));
    Plant p(s, PlantOptions{});
    for (int i = 0; i < 30; ++i) p.tick(duty(static_cast<float>(s.feeder.deadzone_duty * 0.9)));
    EXPECT_EQ(p.truth().belt_speed, 0.0);
    EXPECT_EQ(p.truth().tray_g, 0.0);
    PlantOptions po;
    po.hopper_g = 2.0;
    Plant e(s, po);
    SensorSample a = e.tick(duty(1.0f)), b;
    for (int i = 0; i < 30; ++i) b = e.tick(duty(1.0f));
    EXPECT_EQ(e.truth().hopper_g, 0.0);
    EXPECT_GT(b.encoder_counts, a.encoder_counts);  // motor still turns
    EXPECT_NEAR(e.truth().tray_g, 2.0, 0.03);
}

TEST(Plant, DeterministicForASeed) {
    const Scenario s = scenario("random-sea.json");
    Plant a(s, PlantOptions{42}), b(s, PlantOptions{42}), c(s, PlantOptions{43});
    bool differs = false;
    for (int i = 0; i < 50; ++i) {
        const SensorSample x = a.tick(duty(0.6f)), y = b.tick(duty(0.6f)), z = c.tick(duty(0.6f));
        ASSERT_EQ(x.load_counts, y.load_counts);
        ASSERT_EQ(x.pitch_rad, y.pitch_rad);
        ASSERT_EQ(x.encoder_counts, y.encoder_counts);
        differs |= x.load_counts != z.load_counts;
    }
    EXPECT_TRUE(differs);
}

TEST(Plant, RandomSeaReachesItsRms) {
    const Scenario s = scenario("random-sea.json");
    MotionModel mm(s, 3, true);
    double sp = 0, sr = 0, sh = 0;
    const int n = 300000;  // 300 s
    for (int i = 0; i < n; ++i) {
        const MotionState m = mm.at_step();
        sp += m.pitch * m.pitch;
        sr += m.roll * m.roll;
        sh += m.heave * m.heave;
        mm.advance();
    }
    EXPECT_NEAR(std::sqrt(sp / n), s.platform.pitch.rms, 0.15 * s.platform.pitch.rms);
    EXPECT_NEAR(std::sqrt(sr / n), s.platform.roll.rms, 0.15 * s.platform.roll.rms);
    EXPECT_NEAR(std::sqrt(sh / n), s.platform.heave.rms, 0.15 * s.platform.heave.rms);
}

TEST(Plant, ReleaseLeavesResidue) {
    Scenario s = quiet(scenario("still.json"));
    PlantOptions po;
    po.tray_g = 120;
    Plant p(s, po);
    ActuatorCommand rel;
    rel.release = true;
    p.tick(rel);
    for (int i = 0; i < 30; ++i) p.tick({});
    EXPECT_GE(p.truth().tray_g, s.feeder.residue_min_g);
    EXPECT_LE(p.truth().tray_g, s.feeder.residue_max_g);
    EXPECT_NEAR(p.truth().pond_g + p.truth().tray_g, 120.0, 1e-9);
}

using feeder::test::with_fault;

TEST(PlantFaults, MotorStallStopsBeltAndEncoder) {
    Plant p(with_fault(FaultKind::kMotorStall, 2.05, 3.0), PlantOptions{});
    for (int i = 0; i < 25; ++i) p.tick(duty(1.0f));
    const double tray = p.truth().tray_g + p.truth().in_flight_g;
    const uint32_t enc = p.tick(duty(1.0f)).encoder_counts;
    for (int i = 0; i < 10; ++i) p.tick(duty(1.0f));
    EXPECT_EQ(p.tick(duty(1.0f)).encoder_counts, enc);
    EXPECT_NEAR(p.truth().tray_g + p.truth().in_flight_g, tray, 1.0);  // at most the pellets already leaving
    for (int i = 0; i < 30; ++i) p.tick(duty(1.0f));                   // fault over
    EXPECT_GT(p.tick(duty(1.0f)).encoder_counts, enc);
}

TEST(PlantFaults, HopperBridgeTurnsBeltWithoutFlow) {
    Plant p(with_fault(FaultKind::kHopperBridge, 0.0, 1e9), PlantOptions{});
    SensorSample a = p.tick(duty(1.0f)), b;
    for (int i = 0; i < 50; ++i) b = p.tick(duty(1.0f));
    EXPECT_GT(b.encoder_counts, a.encoder_counts + 1000);
    EXPECT_EQ(p.truth().tray_g, 0.0);
    EXPECT_EQ(p.truth().hopper_g, p.scenario().feeder.hopper_capacity_g);
}

TEST(PlantFaults, LoadcellStuckRepeatsAndDisconnectedReadsFullScale) {
    Plant p(with_fault(FaultKind::kLoadcellStuck, 1.05, 2.0), PlantOptions{});
    for (int i = 0; i < 11; ++i) p.tick({});
    const int32_t c = p.tick({}).load_counts;
    for (int i = 0; i < 10; ++i) EXPECT_EQ(p.tick({}).load_counts, c);
    Plant q(with_fault(FaultKind::kLoadcellDisconnected, 1.05, 2.0), PlantOptions{});
    for (int i = 0; i < 12; ++i) q.tick({});
    const Scale& sc = q.scenario().scale;
    EXPECT_EQ(q.tick({}).load_counts,
              static_cast<int32_t>(std::lround(sc.adc_offset_counts + sc.adc_counts_per_g * sc.adc_full_scale_g)));
}

TEST(PlantFaults, ImuStuckAndSilent) {
    Plant p(with_fault(FaultKind::kImuStuck, 1.05, 2.0), PlantOptions{});
    for (int i = 0; i < 11; ++i) p.tick({});
    const SensorSample a = p.tick({});
    for (int i = 0; i < 5; ++i) {
        const SensorSample b = p.tick({});
        EXPECT_TRUE(b.imu_new);
        EXPECT_EQ(b.pitch_rad, a.pitch_rad);
        EXPECT_EQ(b.gyro_rad_s[1], a.gyro_rad_s[1]);
        EXPECT_EQ(b.accel_m_s2[2], a.accel_m_s2[2]);
    }
    Plant q(with_fault(FaultKind::kImuSilent, 1.05, 2.0), PlantOptions{});
    for (int i = 0; i < 10; ++i) EXPECT_TRUE(q.tick({}).imu_new);
    for (int i = 0; i < 5; ++i) EXPECT_FALSE(q.tick({}).imu_new);
    for (int i = 0; i < 20; ++i) q.tick({});
    EXPECT_TRUE(q.tick({}).imu_new);
}

TEST(PlantFaults, BrownoutCutsPowerAndCountsAReset) {
    Plant p(with_fault(FaultKind::kBrownout, 1.05, 0.5), PlantOptions{});
    for (int i = 0; i < 12; ++i) p.tick(duty(1.0f));
    EXPECT_FALSE(p.mcu_powered());
    const SensorSample off = p.tick(duty(1.0f));
    EXPECT_FALSE(off.load_new);
    EXPECT_LT(p.truth().belt_speed, 0.5);  // unpowered motor spins down
    EXPECT_EQ(p.resets(), 0u);
    for (int i = 0; i < 10; ++i) p.tick({});
    EXPECT_TRUE(p.mcu_powered());
    EXPECT_EQ(p.resets(), 1u);
}
