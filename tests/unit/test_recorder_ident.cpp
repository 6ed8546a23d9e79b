// Calibration recorder, its batch window, the identification profile and a blank unit, through the register bank on a simulated dispenser.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <fstream>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/ident.hpp"
#include "feeder/modbus_bank.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/proto/codec.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/recorder.hpp"
#include "feeder/sim/sim_dispenser.hpp"
#include "sil_support.hpp"

namespace {

using namespace feeder;
namespace pr = feeder::proto;
using Words = std::vector<uint16_t>;

// A dispenser and its bank, requests straight into the bank (the RTU framing has its own tests).
struct Rig {
    sim::SimDispenser d;
    DispenserRegisters bank;
    std::vector<SensorSample> seen;  // what the firmware got at tick t (index t, from 1)
    std::vector<float> errors;       // the controller's input at tick t, NaN when it did not run

    explicit Rig(const sim::Scenario& s = test::lab(), uint64_t seed = 11, const AppConfig& cfg = test::best_config())
        : d(s, sim::PlantOptions{seed}, cfg), bank(d.app(), id()), seen(1), errors(1) {}
    static UnitIdentity id() {
        UnitIdentity u;
        u.unit_id = 7;
        return u;
    }
    void tick(int n = 1) {
        for (int i = 0; i < n; ++i) {
            d.tick();
            bank.tick();
            seen.push_back(d.app().last_sample());
            const DoseCycle& c = d.app().dose();
            errors.push_back(c.controller_ran() ? c.controller_error_g() : NAN);
        }
    }
    uint8_t write(uint16_t addr, const Words& w, bool broadcast = false) {
        return bank.write_holding(addr, static_cast<uint16_t>(w.size()), w.data(), broadcast);
    }
    Words read(uint16_t addr, uint16_t n, uint8_t* ex = nullptr) {
        Words w(n);
        const uint8_t e = bank.read_holding(addr, n, w.data());
        if (ex != nullptr) *ex = e;
        return w;
    }
    pr::SampleBatch batch() {
        const Words w = read(pr::kSampleBatchAddress, pr::kSampleBatchWords);
        pr::SampleBatch b;
        EXPECT_TRUE(pr::decode_sample_batch(w.data(), w.size(), b));
        return b;
    }
    pr::SampleStatus status() {
        const Words w = read(pr::kSampleStatusAddress, pr::kSampleStatusWords);
        pr::SampleStatus s;
        EXPECT_TRUE(pr::decode_sample_status(w.data(), w.size(), s));
        return s;
    }
    pr::IdentStatus ident() {
        const Words w = read(pr::kIdentStatusAddress, pr::kIdentStatusWords);
        pr::IdentStatus s;
        EXPECT_TRUE(pr::decode_ident_status(w.data(), w.size(), s));
        return s;
    }
    pr::LiveState live() {
        Words w(pr::kLiveStateWords);
        EXPECT_EQ(bank.read_input(pr::kLiveStateAddress, pr::kLiveStateWords, w.data()), 0);
        pr::LiveState s;
        EXPECT_TRUE(pr::decode_live_state(w.data(), w.size(), s));
        return s;
    }
    uint8_t dose(uint32_t id, int32_t mg) {
        pr::DoseCommand c;
        c.dose_id = id;
        c.target_mg = mg;
        c.controller = pr::controller::kFuzzy;
        c.flags = 0;
        Words w(pr::kDoseCommandWords);
        EXPECT_TRUE(pr::encode_dose_command(c, w.data(), w.size()));
        return write(pr::kDoseCommandAddress, w);
    }
    uint16_t res_result() { return read(pr::kRegResResult, 1)[0]; }
    // A short profile: the test's time goes into the phases, not into waiting.
    void short_profile(uint16_t pulses = 2) {
        pr::IdentProfile p;
        p.baseline_ds = 10;
        p.step_duty = 100.0;
        p.step_ds = 40;
        p.rest_ds = 20;
        p.pulses = pulses;
        p.pulse_on_ds = 10;
        p.pulse_off_ds = 20;
        p.ramp_step_duty = 1.0;
        p.ramp_hold_ds = 5;
        p.ramp_max_duty = 60.0;
        p.max_s = 120;
        p.max_mass_mg = 100000;
        write_profile(p);
    }
    void write_profile(const pr::IdentProfile& p) {
        Words w(pr::kIdentProfileWords);
        ASSERT_TRUE(pr::encode_ident_profile(p, w.data(), w.size()));
        ASSERT_EQ(write(pr::kIdentProfileAddress, w), 0);
    }
    pr::IdentProfile profile() {
        const Words w = read(pr::kIdentProfileAddress, pr::kIdentProfileWords);
        pr::IdentProfile p;
        EXPECT_TRUE(pr::decode_ident_profile(w.data(), w.size(), p));
        return p;
    }
};

int32_t mg(float g) { return static_cast<int32_t>(std::lround(g * 1000.0f)); }

// ---------------------------------------------------------------- the ring
TEST(SampleRecorder, NumbersFollowTheTicksAndTheOldestAreOverwritten) {
    SampleRecorder r;
    EXPECT_FALSE(r.recording());
    EXPECT_EQ(r.at(0), nullptr);
    r.start(10, 2);
    SensorSample s;
    for (uint32_t t = 10; t < 10 + 2 * 50; ++t) {
        s.load_counts = static_cast<int32_t>(1000 + t);
        s.encoder_counts = 0x10000u + t;
        s.pitch_rad = 0.12345f;
        s.roll_rad = -4.0f;  // beyond the register's +-pi: saturated
        s.gyro_rad_s[2] = 0.5f;
        s.accel_m_s2[2] = 9.80665f;
        s.load_new = (t % 4) == 0;
        s.imu_new = true;
        r.record(t, s, 0.5f, t % 3 == 0, 1.2345f);
    }
    EXPECT_EQ(r.next(), 50u);  // ticks 10, 12, ... 108
    EXPECT_EQ(r.first(), 50u - SampleRecorder::kCapacity);
    EXPECT_EQ(r.at(r.first() - 1), nullptr);
    EXPECT_EQ(r.at(r.next()), nullptr);
    for (uint32_t n = r.first(); n < r.next(); ++n) {
        const CompactSample* c = r.at(n);
        ASSERT_NE(c, nullptr);
        const uint32_t t = 10 + 2 * n;  // the tick is implied by the number
        EXPECT_EQ(c->load_counts, static_cast<int32_t>(1000 + t));
        EXPECT_EQ(c->encoder_low, static_cast<uint16_t>(t));
        EXPECT_EQ(c->pitch_e4, 1235);  // 1e-4 rad, rounded
        EXPECT_EQ(c->roll_e4, -31416);
        EXPECT_EQ(c->gyro_e3[2], 500);
        EXPECT_EQ(c->accel_e3[2], 9807);
        EXPECT_EQ(c->duty_cp(), 5000);
        EXPECT_EQ(c->fresh(), (t % 4 == 0 ? 1 : 0) | 2);
        EXPECT_EQ(c->error_mg, t % 3 == 0 ? 1235 : SampleRecorder::kNoError);
    }
    r.stop();
    r.record(200, s, 0.0f, false, 0.0f);
    EXPECT_EQ(r.next(), 50u) << "stopped: nothing more";
    r.clear();
    EXPECT_EQ(r.next(), 0u);
    EXPECT_EQ(r.at(0), nullptr);
}

// ---------------------------------------------------------------- the batch window
TEST(SampleBatch, OneReadPerBatchPullsEverySampleOnceThenTheGapShows) {
    Rig r;
    r.tick(5);
    EXPECT_EQ(r.read(pr::kIdentifyAddress, 1, nullptr).size(), 1u);
    EXPECT_EQ(r.write(pr::kRegSmpCommand, {pr::sample_command::kStart}), 0);
    const uint32_t start_tick = r.d.app().ticks() + 1;
    r.tick(20);
    const pr::SampleStatus st = r.status();
    EXPECT_EQ(st.state, pr::sample_state::kRecording);
    EXPECT_EQ(st.first, 0u);
    EXPECT_EQ(st.next, 20u);
    EXPECT_EQ(st.start_tick, start_tick);
    EXPECT_EQ(st.period_ticks, 1);
    EXPECT_EQ(r.live().mode, pr::unit_mode::kRecording);

    // 20 samples: 8, 8, 4, then nothing until the next tick
    uint32_t expect = 0;
    for (uint16_t want : {8, 8, 4, 0}) {
        const pr::SampleBatch b = r.batch();
        ASSERT_EQ(b.count, want);
        EXPECT_EQ(b.first, expect);
        for (uint16_t i = 0; i < b.count; ++i) {
            const SensorSample& s = r.seen[st.start_tick + b.first + i];
            EXPECT_EQ(b.load_counts[i], s.load_counts) << i;
            EXPECT_NEAR(b.pitch[i], s.pitch_rad, 0.6e-4);
            EXPECT_NEAR(b.accel_z[i], s.accel_m_s2[2], 0.6e-3);
            EXPECT_EQ(b.encoder[i], s.encoder_counts & 0xFFFFu);
            EXPECT_EQ(b.fresh[i], (s.load_new ? 1 : 0) | (s.imu_new ? 2 : 0));
            EXPECT_EQ(b.duty[i], 0.0) << "idle: belt off";
            EXPECT_EQ(b.error_mg[i], SampleRecorder::kNoError);
        }
        for (uint16_t i = b.count; i < 8; ++i) EXPECT_EQ(b.load_counts[i], 0) << "unused slots read 0";
        expect += want;
    }
    EXPECT_EQ(r.read(pr::kRegSmpSelect, 2), (Words{0, 20}));

    // a lost reply: the master writes the cursor back and reads the same batch again
    ASSERT_EQ(r.write(pr::kRegSmpSelect, {0, 8}), 0);
    const pr::SampleBatch again = r.batch();
    EXPECT_EQ(again.first, 8u);
    EXPECT_EQ(again.load_counts[0], r.seen[st.start_tick + 8].load_counts);
    // a partial read only looks
    EXPECT_EQ(r.read(pr::kRegSmpBFirst, 3), (Words{0, 16, 4}));
    EXPECT_EQ(r.read(pr::kRegSmpBFirst, 3), (Words{0, 16, 4}));

    // the master falls behind by more than the ring: the batch starts at the oldest held
    r.tick(SampleRecorder::kCapacity + 10);
    const pr::SampleBatch late = r.batch();
    EXPECT_EQ(late.first, r.status().first);
    EXPECT_GT(late.first, 16u) << "samples 16.. were overwritten: the gap is visible";
    EXPECT_EQ(late.count, 8);

    // stop keeps, clear forgets
    EXPECT_EQ(r.write(pr::kRegSmpCommand, {pr::sample_command::kStop}), 0);
    r.tick(3);
    EXPECT_EQ(r.status().state, pr::sample_state::kIdle);
    EXPECT_EQ(r.live().mode, pr::unit_mode::kReady);
    const uint32_t next = r.status().next;
    r.tick(3);
    EXPECT_EQ(r.status().next, next);
    EXPECT_EQ(r.write(pr::kRegSmpCommand, {pr::sample_command::kClear}), 0);
    EXPECT_EQ(r.status().next, 0u);
    EXPECT_EQ(r.batch().count, 0);
}

TEST(SampleBatch, ADoseRecordsTheControllersErrorWithTheDutyItCommanded) {
    Rig r;
    r.tick(40);
    // a start after the samples were taken: the pairs the gateway trains the Fuzzy-P sets from
    EXPECT_EQ(r.write(pr::kRegSmpCommand, {pr::sample_command::kStart}), 0);
    const uint32_t t0 = r.status().start_tick;
    ASSERT_EQ(r.dose(1, 20000), 0);
    ASSERT_EQ(r.res_result(), pr::start_result::kAccepted);
    int pairs = 0, fills = 0;
    for (int k = 0; k < 3000 && (r.d.app().dose().busy() || k < 10); ++k) {
        r.tick();
        if (r.d.app().dose().state() == DoseState::kFill) ++fills;
        for (pr::SampleBatch b = r.batch(); b.count > 0; b = r.batch()) {
            for (uint16_t i = 0; i < b.count; ++i) {
                const uint32_t t = t0 + b.first + i;
                if (std::isnan(r.errors[t])) {
                    EXPECT_EQ(b.error_mg[i], SampleRecorder::kNoError);
                    continue;
                }
                EXPECT_EQ(b.error_mg[i], mg(r.errors[t])) << t;
                ++pairs;
            }
        }
    }
    EXPECT_FALSE(r.d.app().dose().busy());
    EXPECT_GT(fills, 20);
    EXPECT_GT(pairs, 20) << "every fill tick's error reached the master";
}

// ---------------------------------------------------------------- the identification profile
TEST(IdentProfile, RunsItsPhasesInOrderRecordingEveryTickAndFindsTheDeadZone) {
    Rig r;
    r.tick(30);
    r.short_profile();
    EXPECT_EQ(r.profile().step_ds, 40);
    ASSERT_EQ(r.write(pr::kRegUnitCommand, {pr::unit_command::kIdentifyProfile}), 0);
    EXPECT_EQ(r.ident().result, pr::start_result::kAccepted);
    EXPECT_EQ(r.ident().state, pr::ident_state::kRunning);
    // what else would drive the belt is refused while it runs
    EXPECT_EQ(r.dose(1, 5000), 0);
    EXPECT_EQ(r.res_result(), pr::start_result::kBusy);
    EXPECT_EQ(r.write(pr::kRegUnitCommand, {pr::unit_command::kIdentifyProfile}), kMbServerBusy);
    EXPECT_EQ(r.ident().result, pr::start_result::kBusy);
    EXPECT_EQ(r.write(pr::kRegSmpCommand, {pr::sample_command::kClear}), kMbServerBusy);
    EXPECT_EQ(r.write(pr::kRegIdpStepDs, {10}), kMbServerBusy);

    std::vector<uint16_t> phases;
    std::vector<float> duty;
    const float mass0 = r.d.app().estimate().mass_g;
    int ticks = 0;
    for (; ticks < 2000 && r.d.app().ident().running(); ++ticks) {
        r.tick();
        const pr::IdentStatus s = r.ident();
        if (phases.empty() || phases.back() != s.phase) phases.push_back(s.phase);
        duty.push_back(r.d.command().motor_duty);
        if (r.d.app().ident().running()) {
            EXPECT_EQ(r.live().mode, pr::unit_mode::kRecording);
        }
        EXPECT_EQ(r.live().dose_state, pr::dose_state::kIdle);
    }
    const pr::IdentStatus s = r.ident();
    EXPECT_EQ(s.state, pr::ident_state::kDone);
    EXPECT_EQ(s.reason, pr::fault_code::kNone);
    EXPECT_EQ(phases,
              (std::vector<uint16_t>{pr::ident_phase::kBaseline, pr::ident_phase::kStep, pr::ident_phase::kRest,
                                     pr::ident_phase::kPulses, pr::ident_phase::kRamp, pr::ident_phase::kFinished}));
    // baseline 1 s off, 4 s full, 2 s off, then two pulses of 1 s on / 2 s off
    for (int k = 0; k < 10; ++k) EXPECT_EQ(duty[k], 0.0f) << k;
    for (int k = 10; k < 50; ++k) EXPECT_EQ(duty[k], 1.0f) << k;
    for (int k = 50; k < 70; ++k) EXPECT_EQ(duty[k], 0.0f) << k;
    for (int p = 0; p < 2; ++p) {
        for (int k = 0; k < 10; ++k) EXPECT_EQ(duty[70 + 30 * p + k], 1.0f) << p << " " << k;
        for (int k = 10; k < 30; ++k) EXPECT_EQ(duty[70 + 30 * p + k], 0.0f) << p << " " << k;
    }
    EXPECT_FLOAT_EQ(duty[130], 0.01f) << "the ramp's first step";
    EXPECT_EQ(duty.back(), 0.0f) << "motor off at the end";
    // the ramp stops where the plant's dead zone ends
    const double dz = test::lab().feeder.deadzone_duty;
    EXPECT_GT(s.moved_duty / 100.0, dz - 0.005);
    EXPECT_LT(s.moved_duty / 100.0, dz + 0.03);
    EXPECT_NEAR(s.elapsed_ds, ticks, 1);
    EXPECT_NEAR(s.start_mass_mg, mg(mass0), 1);
    EXPECT_GT(r.d.app().estimate().mass_g - mass0, 5.0f) << "the step put feed on the tray";
    // one sample per tick from the first baseline tick to the last, then the recorder stops
    const pr::SampleStatus st = r.status();
    EXPECT_EQ(st.state, pr::sample_state::kIdle);
    EXPECT_EQ(st.next, static_cast<uint32_t>(ticks));
    EXPECT_EQ(st.period_ticks, 1);
    EXPECT_EQ(r.live().mode, pr::unit_mode::kReady);
    // the newest held samples carry the ramp's duty
    ASSERT_EQ(r.write(pr::kRegSmpSelect, {0, static_cast<uint16_t>(ticks - 8)}), 0);
    const pr::SampleBatch b = r.batch();
    ASSERT_EQ(b.count, 8);
    for (int i = 0; i < 8; ++i) EXPECT_NEAR(b.duty[i], 100.0 * duty[ticks - 8 + i], 0.006) << i;
    // and a dose is accepted again
    EXPECT_EQ(r.dose(2, 5000), 0);
    EXPECT_EQ(r.res_result(), pr::start_result::kAccepted);
}

void expect_abort(Rig& r, uint16_t reason, int max_ticks = 2000) {
    for (int k = 0; k < max_ticks && r.d.app().ident().running(); ++k) r.tick();
    const pr::IdentStatus s = r.ident();
    EXPECT_EQ(s.state, pr::ident_state::kAborted);
    EXPECT_EQ(s.reason, reason);
    EXPECT_EQ(s.phase, pr::ident_phase::kFinished);
    r.tick();
    EXPECT_EQ(r.d.command().motor_duty, 0.0f);
    EXPECT_EQ(r.status().state, pr::sample_state::kIdle) << "the recorder stopped with it";
    EXPECT_GT(r.status().next, 0u) << "what was recorded stays readable";
}

TEST(IdentProfile, TheStopCommandAndTheBroadcastStopEndItAtOnce) {
    for (bool broadcast : {false, true}) {
        Rig r;
        r.tick(30);
        r.short_profile();
        ASSERT_EQ(r.write(pr::kRegUnitCommand, {pr::unit_command::kIdentifyProfile}), 0);
        r.tick(25);  // in the step
        ASSERT_GT(r.d.command().motor_duty, 0.0f);
        if (broadcast)
            ASSERT_EQ(r.write(pr::kRegBcStopAll, {pr::stop_all::kStop}, true), 0);
        else
            ASSERT_EQ(r.write(pr::kRegUnitCommand, {pr::unit_command::kStop}), 0);
        EXPECT_FALSE(r.d.app().ident().running());
        expect_abort(r, pr::fault_code::kStopped, 0);
    }
}

TEST(IdentProfile, TheDoseGuardsEndIt) {
    // the belt stalls 3 s into the step: the dose cycle's stall rule, not a copy of it
    Rig r(test::with_fault(sim::FaultKind::kMotorStall, 6.0));
    r.tick(30);
    r.short_profile();
    ASSERT_EQ(r.write(pr::kRegUnitCommand, {pr::unit_command::kIdentifyProfile}), 0);
    expect_abort(r, pr::fault_code::kMotorStall);
    EXPECT_EQ(r.live().last_fault, pr::fault_code::kMotorStall);

    Rig imu(test::with_fault(sim::FaultKind::kImuStuck, 4.0));
    imu.tick(30);
    imu.short_profile();
    ASSERT_EQ(imu.write(pr::kRegUnitCommand, {pr::unit_command::kIdentifyProfile}), 0);
    expect_abort(imu, pr::fault_code::kImuStuck);
}

TEST(IdentProfile, BoundedInTimeAndInMass) {
    Rig t;
    t.tick(30);
    t.short_profile();
    ASSERT_EQ(t.write(pr::kRegIdpMaxS, {3}), 0);
    ASSERT_EQ(t.write(pr::kRegUnitCommand, {pr::unit_command::kIdentifyProfile}), 0);
    expect_abort(t, pr::fault_code::kTimeout);
    EXPECT_NEAR(t.ident().elapsed_ds, 31, 1);

    Rig m;
    m.tick(30);
    m.short_profile();
    ASSERT_EQ(m.write(pr::kRegIdpMaxMassMg, {0, 3000}), 0);
    ASSERT_EQ(m.write(pr::kRegUnitCommand, {pr::unit_command::kIdentifyProfile}), 0);
    const float mass0 = m.d.app().estimate().mass_g;
    expect_abort(m, pr::fault_code::kOverfill);
    EXPECT_LT(m.d.plant().truth().tray_g - mass0, 3.0 + 3.0) << "stopped near 3 g (what was in flight lands)";

    // more than the tray can take is refused before the motor moves
    Rig big;
    big.tick(30);
    ASSERT_EQ(big.write(pr::kRegIdpMaxMassMg,
                        {static_cast<uint16_t>(5000000 >> 16), static_cast<uint16_t>(5000000 & 0xFFFF)}),
              0);
    EXPECT_EQ(big.write(pr::kRegUnitCommand, {pr::unit_command::kIdentifyProfile}), kMbServerBusy);
    EXPECT_EQ(big.ident().result, pr::start_result::kBadTarget);
    EXPECT_EQ(big.ident().state, pr::ident_state::kIdle);
}

TEST(IdentProfile, RefusedWhileADoseRuns) {
    Rig r;
    r.tick(30);
    ASSERT_EQ(r.dose(1, 20000), 0);
    r.tick(3);
    EXPECT_EQ(r.write(pr::kRegUnitCommand, {pr::unit_command::kIdentifyProfile}), kMbServerBusy);
    EXPECT_EQ(r.ident().result, pr::start_result::kBusy);
    EXPECT_EQ(r.ident().state, pr::ident_state::kIdle);
}

TEST(IdentProfile, TheFirmwareDefaultsAreTheSchemasAndOutOfRangeWritesAreRefused) {
    std::ifstream f(FEEDER_PROTOCOL_SCHEMA);
    const nlohmann::json s = nlohmann::json::parse(f);
    const IdentParams d{};
    const std::vector<std::pair<std::string, int64_t>> firmware = {{"idp_baseline_ds", d.baseline_ds},
                                                                   {"idp_step_duty", d.step_duty_cp},
                                                                   {"idp_step_ds", d.step_ds},
                                                                   {"idp_rest_ds", d.rest_ds},
                                                                   {"idp_pulses", d.pulses},
                                                                   {"idp_pulse_on_ds", d.pulse_on_ds},
                                                                   {"idp_pulse_off_ds", d.pulse_off_ds},
                                                                   {"idp_ramp_step_duty", d.ramp_step_cp},
                                                                   {"idp_ramp_hold_ds", d.ramp_hold_ds},
                                                                   {"idp_ramp_max_duty", d.ramp_max_cp},
                                                                   {"idp_max_s", d.max_s},
                                                                   {"idp_max_mass_mg", d.max_mass_mg}};
    int found = 0;
    for (const auto& b : s["blocks"])
        for (const auto& reg : b["registers"])
            for (const auto& [name, v] : firmware)
                if (reg["name"] == name) {
                    EXPECT_EQ(reg["default"].get<int64_t>(), v) << name;
                    ++found;
                }
    EXPECT_EQ(found, static_cast<int>(firmware.size()));
    Rig r;
    EXPECT_EQ(r.write(pr::kRegIdpPulses, {51}), kMbIllegalDataValue);
    EXPECT_EQ(r.profile().pulses, d.pulses);
}

// A guard verdict on a synthetic stream: the IMU repeats itself while the profile drives.
TEST(IdentProfile, DoseCycleGuardFindsAStuckImuOnASyntheticStream) {
    DoseCycle c;
    c.configure(DoseConfig{}, nullptr);
    SensorSample s;
    s.imu_new = s.load_new = true;
    s.pitch_rad = 0.01f;
    MassEstimate e;
    FaultCode f = FaultCode::kNone;
    int k = 0;
    for (; k < 30 && f == FaultCode::kNone; ++k) {
        s.load_counts += 3 + k % 2;  // the cell is alive
        s.encoder_counts += 5;       // the belt moves
        f = c.guard(s, e, 1.0f, true);
    }
    EXPECT_EQ(f, FaultCode::kImuStuck);
    EXPECT_EQ(k, 11);
    EXPECT_FALSE(c.busy());
    EXPECT_EQ(c.last_fault(), FaultCode::kImuStuck);
    // the same drive against a belt that never moves: a stall, unless the caller expects none
    DoseCycle q;
    q.configure(DoseConfig{}, nullptr);
    FaultCode g = FaultCode::kNone;
    for (int i = 0; i < 10; ++i) {
        s.load_counts += 1 + i % 2;
        s.pitch_rad += 1e-4f;
        g = q.guard(s, e, 0.3f, false);
    }
    EXPECT_EQ(g, FaultCode::kNone) << "a dead-zone search expects no motion";
    for (int i = 0; i < 10 && g == FaultCode::kNone; ++i) {
        s.load_counts += 1 + i % 2;
        s.pitch_rad += 1e-4f;
        g = q.guard(s, e, 0.3f, true);
    }
    EXPECT_EQ(g, FaultCode::kMotorStall);
}

// ---------------------------------------------------------------- a blank unit
TEST(BlankUnit, AnswersRefusesDosesAndTheProfileRecordsAndTakesACommit) {
    // what the board boots with when its flash holds no configuration: the factory defaults
    sim::SimDispenser d(test::lab(), sim::PlantOptions{3}, AppConfig{});
    ASSERT_FALSE(d.app().ok());
    UnitIdentity id;
    id.unit_id = 247;
    DispenserRegisters bank(d.app(), id);
    auto write = [&](uint16_t a, const Words& w) {
        return bank.write_holding(a, static_cast<uint16_t>(w.size()), w.data(), false);
    };
    auto read = [&](uint8_t table, uint16_t a, uint16_t n) {
        Words w(n);
        EXPECT_EQ(table == pr::kInput ? bank.read_input(a, n, w.data()) : bank.read_holding(a, n, w.data()), 0);
        return w;
    };
    for (int i = 0; i < 20; ++i) d.tick();
    pr::Identify ident;
    Words w = read(pr::kInput, pr::kIdentifyAddress, pr::kIdentifyWords);
    ASSERT_TRUE(pr::decode_identify(w.data(), w.size(), ident));
    EXPECT_EQ(ident.vendor, pr::kVendorId);
    EXPECT_EQ(ident.unit_id, 247);
    EXPECT_EQ(ident.sample_capacity, SampleRecorder::kCapacity);
    pr::LiveState live;
    w = read(pr::kInput, pr::kLiveStateAddress, pr::kLiveStateWords);
    ASSERT_TRUE(pr::decode_live_state(w.data(), w.size(), live));
    EXPECT_EQ(live.mode, pr::unit_mode::kNotConfigured);
    EXPECT_NE(live.fault_bits & pr::fault_bits::kConfigInvalid, 0);
    EXPECT_NE(live.load_counts, 0) << "the raw converter output is live";

    // a dose: refused, and the reason is on the bus
    pr::DoseCommand c;
    c.dose_id = 77;
    c.target_mg = 5000;
    c.controller = pr::controller::kFuzzy;
    Words cw(pr::kDoseCommandWords);
    ASSERT_TRUE(pr::encode_dose_command(c, cw.data(), cw.size()));
    EXPECT_EQ(write(pr::kDoseCommandAddress, cw), 0);
    pr::DoseResult res;
    w = read(pr::kHolding, pr::kDoseResultAddress, pr::kDoseResultWords);
    ASSERT_TRUE(pr::decode_dose_result(w.data(), w.size(), res));
    EXPECT_EQ(res.dose_id, 77u);
    EXPECT_EQ(res.result, pr::start_result::kNotReady);
    // the profile: refused (its bounds need a calibrated estimate)
    EXPECT_EQ(write(pr::kRegUnitCommand, {pr::unit_command::kIdentifyProfile}), kMbServerBusy);
    EXPECT_EQ(read(pr::kHolding, pr::kRegIdsResult, 1)[0], pr::start_result::kNotReady);
    // the recorder: works, raw counts and all (calibration starts from a blank unit)
    EXPECT_EQ(write(pr::kRegSmpCommand, {pr::sample_command::kStart}), 0);
    for (int i = 0; i < 10; ++i) d.tick();
    pr::SampleBatch b;
    w = read(pr::kHolding, pr::kSampleBatchAddress, pr::kSampleBatchWords);
    ASSERT_TRUE(pr::decode_sample_batch(w.data(), w.size(), b));
    EXPECT_EQ(b.count, 8);
    EXPECT_NE(b.load_counts[7], 0);
    EXPECT_EQ(b.duty[7], 0.0);

    // a configuration commit: the commissioned image, staged block by block as a gateway writes it
    DispenserApp donor;
    ASSERT_TRUE(donor.configure(test::best_config(), nullptr));
    UnitIdentity did;
    did.unit_id = 247;
    DispenserRegisters dbank(donor, did);
    uint16_t crc = 0xFFFF;
    for (uint8_t blk :
         {pr::kBlockConfigUnit, pr::kBlockConfigDose, pr::kBlockConfigController, pr::kBlockConfigCalibration}) {
        Words img(pr::kBlocks[blk].words);
        ASSERT_EQ(dbank.read_holding(pr::kBlocks[blk].first, pr::kBlocks[blk].words, img.data()), 0);
        crc = pr::crc16_modbus(img.data(), img.size(), crc);
        // the writes go in pieces within the 123-word limit
        for (size_t o = 0; o < img.size(); o += 100) {
            const size_t n = std::min<size_t>(100, img.size() - o);
            // never across a 32-bit value: the pieces here start at register boundaries
            ASSERT_EQ(bank.write_holding(static_cast<uint16_t>(pr::kBlocks[blk].first + o), static_cast<uint16_t>(n),
                                         img.data() + o, false),
                      0)
                << int(blk) << " @" << o;
        }
    }
    EXPECT_EQ(write(pr::kRegCfgCrc, {crc, pr::config_command::kCommit}), 0);
    EXPECT_EQ(bank.config_state(), pr::config_state::kActive);
    EXPECT_EQ(bank.config_generation(), 1u);
    EXPECT_TRUE(d.app().ok());
    for (int i = 0; i < 40; ++i) d.tick();
    w = read(pr::kInput, pr::kLiveStateAddress, pr::kLiveStateWords);
    ASSERT_TRUE(pr::decode_live_state(w.data(), w.size(), live));
    EXPECT_EQ(live.mode, pr::unit_mode::kRecording) << "still recording: now configured";
    EXPECT_EQ(write(pr::kRegSmpCommand, {pr::sample_command::kStop}), 0);
    c.dose_id = 78;
    ASSERT_TRUE(pr::encode_dose_command(c, cw.data(), cw.size()));
    EXPECT_EQ(write(pr::kDoseCommandAddress, cw), 0);
    EXPECT_EQ(read(pr::kHolding, pr::kRegResResult, 1)[0], pr::start_result::kAccepted);
}

}  // namespace
