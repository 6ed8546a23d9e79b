// The dose cycle on the simulated plant (software in the loop): every transition, repeated ids,
// a brownout mid-dose, a hung firmware, and each fault kind ending safely.
#include <gtest/gtest.h>

#include <set>

#include "feeder/sim/dose_bench.hpp"
#include "feeder/sim/scenario.hpp"
#include "feeder/sim/sim_dispenser.hpp"
#include "sil_support.hpp"

using namespace feeder;
using namespace feeder::sim;

using feeder::test::best_config;
using feeder::test::lab;
using feeder::test::with_fault;

namespace {
DoseCommand dose(uint32_t id, double g, bool release = false, ControllerKind k = ControllerKind::kP) {
    DoseCommand c;
    c.dose_id = id;
    c.target_mg = static_cast<int32_t>(g * 1000);
    c.controller = k;
    c.auto_release = release;
    return c;
}
void run(SimDispenser& d, double s) {
    for (int i = 0; i < static_cast<int>(s * 10); ++i) d.tick();
}
}  // namespace

TEST(DoseCycle, WalksEveryStateAndDeliversOnce) {
    SimDispenser d(lab(), PlantOptions{11}, best_config());
    run(d, 8);
    ASSERT_EQ(d.app().start_dose(dose(1, 60.0, true)), StartResult::kAccepted);
    std::vector<DoseState> seen;
    for (int i = 0; i < 1200 && (seen.empty() || d.app().dose().busy()); ++i) {
        d.tick();
        if (seen.empty() || seen.back() != d.app().dose().state()) seen.push_back(d.app().dose().state());
    }
    const std::vector<DoseState> expect = {DoseState::kTare, DoseState::kFill, DoseState::kSettle, DoseState::kRelease,
                                           DoseState::kIdle};
    // top-ups may revisit fill and settle; the order of first visits is fixed
    std::vector<DoseState> first;
    for (DoseState s : seen)
        if (std::find(first.begin(), first.end(), s) == first.end()) first.push_back(s);
    EXPECT_EQ(first, expect);
    const JournalEntry* e = d.app().dose().last_result();
    ASSERT_NE(e, nullptr);
    EXPECT_EQ(e->dose_id, 1u);
    EXPECT_EQ(e->status, static_cast<uint8_t>(DoseStatus::kDelivered));
    // released: what left the tray is in the pond, and the dispenser's figure is right
    EXPECT_NEAR(d.plant().truth().pond_g, e->delivered_mg * 1e-3 + e->tare_g, 0.6);
    EXPECT_NEAR(e->delivered_mg * 1e-3, 60.0, 0.5);
}

TEST(DoseCycle, SameIdNeverDosesTwice) {
    SimDispenser d(lab(), PlantOptions{12}, best_config());
    run(d, 8);
    ASSERT_EQ(d.app().start_dose(dose(7, 20.0)), StartResult::kAccepted);
    EXPECT_EQ(d.app().start_dose(dose(7, 20.0)), StartResult::kDuplicate);  // while running
    EXPECT_EQ(d.app().start_dose(dose(8, 20.0)), StartResult::kBusy);
    const DoseOutcome o = run_dose(d, dose(9, 1.0), 1);  // busy: refused
    EXPECT_FALSE(o.finished);
    for (int i = 0; i < 900 && d.app().dose().busy(); ++i) d.tick();
    ASSERT_FALSE(d.app().dose().busy());
    const double tray = d.plant().truth().tray_g;
    const uint32_t enc = d.last_sample().encoder_counts;
    EXPECT_EQ(d.app().start_dose(dose(7, 20.0)), StartResult::kDuplicate);  // after it ended
    run(d, 3);
    EXPECT_EQ(d.last_sample().encoder_counts, enc);
    EXPECT_NEAR(d.plant().truth().tray_g, tray, 1e-9);
}

TEST(DoseCycle, RejectsBadTargets) {
    SimDispenser d(lab(), PlantOptions{13}, best_config());
    EXPECT_EQ(d.app().start_dose(dose(1, 0.0)), StartResult::kBadTarget);
    EXPECT_EQ(d.app().start_dose(dose(2, -5.0)), StartResult::kBadTarget);
    EXPECT_EQ(d.app().start_dose(dose(3, 1e6)), StartResult::kBadTarget);
    DoseCommand c = dose(4, 10.0);
    c.controller = static_cast<ControllerKind>(9);
    EXPECT_EQ(d.app().start_dose(c), StartResult::kBadTarget);
    EXPECT_FALSE(d.app().dose().busy());
}

TEST(DoseCycle, LargeDoseSplitsIntoCycles) {
    SimDispenser d(lab(), PlantOptions{14}, best_config());
    run(d, 8);
    ASSERT_EQ(d.app().start_dose(dose(1, 700.0, true)), StartResult::kAccepted);
    int releases = 0;
    bool was = false;
    for (int i = 0; i < 6000 && d.app().dose().busy(); ++i) {
        d.tick();
        if (d.command().release && !was) ++releases;
        was = d.command().release;
        ASSERT_LE(d.plant().truth().tray_g, lab().feeder.tray_capacity_g);
    }
    const JournalEntry* e = d.app().dose().last_result();
    ASSERT_NE(e, nullptr);
    EXPECT_EQ(e->status, static_cast<uint8_t>(DoseStatus::kDelivered));
    EXPECT_EQ(e->cycles, 2);
    EXPECT_EQ(releases, 2);  // between the cycles and at the end
    EXPECT_EQ(d.plant().truth().spilled_g, 0.0);
    EXPECT_NEAR(d.plant().truth().pond_g, 700.0, 1.5);  // residues stay on the tray
}

TEST(DoseCycle, BrownoutMidDoseClosesItAsAbortedWithTheMassOnTheTray) {
    SimDispenser d(with_fault(FaultKind::kBrownout, 25.05, 1.0), PlantOptions{15}, best_config());
    run(d, 8);
    ASSERT_EQ(d.app().start_dose(dose(42, 200.0)), StartResult::kAccepted);
    run(d, 17.5);  // into the brownout
    EXPECT_FALSE(d.plant().mcu_powered());
    EXPECT_EQ(d.command().motor_duty, 0.0f);
    run(d, 1.0);
    EXPECT_EQ(d.boots(), 2u);
    for (int i = 0; i < 200 && d.app().dose().busy(); ++i) d.tick();
    const JournalEntry* e = d.app().dose().last_result();
    ASSERT_NE(e, nullptr);
    EXPECT_EQ(e->dose_id, 42u);
    EXPECT_EQ(e->status, static_cast<uint8_t>(DoseStatus::kAborted));
    EXPECT_EQ(e->fault, static_cast<uint8_t>(FaultCode::kReset));
    EXPECT_NEAR(e->delivered_mg * 1e-3, d.plant().truth().tray_g, 0.5);
    EXPECT_GT(e->delivered_mg, 10000);
    EXPECT_EQ(d.app().start_dose(dose(42, 200.0)), StartResult::kDuplicate);  // never twice, even after a reset
    const uint32_t enc = d.last_sample().encoder_counts;
    run(d, 2);
    EXPECT_EQ(d.last_sample().encoder_counts, enc);  // nothing resumed on its own
}

TEST(DoseCycle, HungFirmwareLosesTheMotorAndIsReset) {
    SimDispenser d(lab(), PlantOptions{16}, best_config());
    run(d, 8);
    ASSERT_EQ(d.app().start_dose(dose(5, 100.0)), StartResult::kAccepted);
    run(d, 10);
    ASSERT_GT(d.command().motor_duty, 0.0f);
    d.hang(20);
    d.tick();
    d.tick();
    EXPECT_EQ(d.command().motor_duty, 0.0f);  // the lease ran out after two ticks
    run(d, 1);
    EXPECT_EQ(d.boots(), 2u);  // the watchdog reset it
    for (int i = 0; i < 200 && d.app().dose().busy(); ++i) d.tick();
    const JournalEntry* e = d.app().dose().last_result();
    ASSERT_NE(e, nullptr);
    EXPECT_EQ(e->fault, static_cast<uint8_t>(FaultCode::kReset));
}

TEST(DoseCycle, StopAllAbortsInTheSameTick) {
    SimDispenser d(lab(), PlantOptions{17}, best_config());
    run(d, 8);
    ASSERT_EQ(d.app().start_dose(dose(3, 100.0)), StartResult::kAccepted);
    run(d, 8);
    ASSERT_GT(d.command().motor_duty, 0.0f);
    d.app().stop_all();
    d.tick();
    EXPECT_EQ(d.command().motor_duty, 0.0f);
    const JournalEntry* e = d.app().dose().last_result();
    EXPECT_EQ(e->status, static_cast<uint8_t>(DoseStatus::kAborted));
    EXPECT_EQ(e->fault, static_cast<uint8_t>(FaultCode::kStopped));
}

TEST(DoseCycle, TimeoutAbortsTheDose) {
    AppConfig c = best_config();
    c.dose.max_duration_s = 6.0f;
    SimDispenser d(lab(), PlantOptions{18}, c);
    run(d, 8);
    const DoseOutcome o = run_dose(d, dose(1, 200.0), 60);
    EXPECT_EQ(o.status, DoseStatus::kAborted);
    EXPECT_EQ(o.fault, FaultCode::kTimeout);
    EXPECT_EQ(d.command().motor_duty, 0.0f);
}

struct FaultCase {
    FaultKind kind;
    FaultCode expect;
    bool mass_trusted;  // the estimate before the fault is still right
    bool settles;       // the sensors are sound: the dose ends on a settled tray
};

class DoseFaults : public ::testing::TestWithParam<FaultCase> {};

TEST_P(DoseFaults, EndsAbortedWithMotorOffAndTheMassSoFar) {
    const FaultCase fc = GetParam();
    SimDispenser d(with_fault(fc.kind, 20.05), PlantOptions{21}, best_config());
    run(d, 8);
    ASSERT_EQ(d.app().start_dose(dose(77, 200.0)), StartResult::kAccepted);
    bool ended = false;
    double t_found = -1.0;
    for (int i = 0; i < 600; ++i) {
        d.tick();
        if (t_found < 0.0 && d.app().dose().last_fault() != FaultCode::kNone) {
            t_found = d.plant().time_s();
            EXPECT_EQ(d.command().motor_duty, 0.0f) << "motor must stop in the tick of detection";
        }
        if (t_found >= 0.0) EXPECT_EQ(d.command().motor_duty, 0.0f) << "and stay off while the tray settles";
        if (!d.app().dose().busy()) {
            ended = true;
            break;
        }
    }
    ASSERT_TRUE(ended);
    EXPECT_GE(t_found, 0.0);
    EXPECT_LT(t_found, 20.05 + 2.0) << "detected within two seconds";
    // a fault that leaves the sensors sound ends after the tray settled, the others at once
    if (fc.settles)
        EXPECT_LT(d.plant().time_s(), t_found + 8.5) << "the settle is bounded as after a cut";
    else
        EXPECT_EQ(d.plant().time_s(), t_found) << "a sensor fault ends the dose in the tick it is found";
    const JournalEntry* e = d.app().dose().last_result();
    ASSERT_NE(e, nullptr);
    EXPECT_EQ(e->status, static_cast<uint8_t>(DoseStatus::kAborted));
    EXPECT_EQ(e->fault, static_cast<uint8_t>(fc.expect)) << fault_name(static_cast<FaultCode>(e->fault));
    run(d, 3);
    EXPECT_EQ(d.command().motor_duty, 0.0f);
    if (fc.settles) {
        // read off a settled tray, as a delivered dose is: within the verify's own tolerance
        EXPECT_NEAR(e->delivered_mg * 1e-3, d.plant().truth().tray_g, 3.0 * d.app().dose().config().sigma_ready_g);
    } else if (fc.mass_trusted) {
        // what the tray holds once the last feed landed, against what the dispenser reported
        EXPECT_NEAR(e->delivered_mg * 1e-3, d.plant().truth().tray_g, 1.5);
    }
}

INSTANTIATE_TEST_SUITE_P(
    EveryKind, DoseFaults,
    ::testing::Values(FaultCase{FaultKind::kMotorStall, FaultCode::kMotorStall, true, true},
                      FaultCase{FaultKind::kHopperBridge, FaultCode::kNoFlow, true, true},
                      FaultCase{FaultKind::kLoadcellStuck, FaultCode::kLoadcellStuck, false, false},
                      FaultCase{FaultKind::kLoadcellDisconnected, FaultCode::kLoadcellRange, true, false},
                      FaultCase{FaultKind::kImuStuck, FaultCode::kImuStuck, true, false},
                      FaultCase{FaultKind::kImuSilent, FaultCode::kImuStale, true, false}),
    [](const ::testing::TestParamInfo<FaultCase>& i) { return std::string(fault_kind_name(i.param.kind)); });
