// Identification (step-test) profile run by the unit itself: rest, step, rest, pulses, dead-zone ramp; one tick at a time.
#pragma once
#include <stdint.h>

#include "feeder/dose.hpp"
#include "feeder/estimator.hpp"

namespace feeder {

// The profile's parameters in the units of the ident_profile registers (ds = 0.1 s, duty in
// 0.01 %), so the bank stores what the master wrote without a conversion that could round.
struct IdentParams {
    uint16_t baseline_ds = 20;
    uint16_t step_duty_cp = 10000;
    uint16_t step_ds = 250;
    uint16_t rest_ds = 60;
    uint16_t pulses = 4;
    uint16_t pulse_on_ds = 30;
    uint16_t pulse_off_ds = 40;
    uint16_t ramp_step_cp = 100;
    uint16_t ramp_hold_ds = 5;
    uint16_t ramp_max_cp = 10000;
    uint16_t max_s = 300;
    int32_t max_mass_mg = 200000;
};

enum class IdentState : uint8_t { kIdle = 0, kRunning, kDone, kAborted };
enum class IdentPhase : uint8_t { kNone = 0, kBaseline, kStep, kRest, kPulses, kRamp, kFinished };

// The host harness's identify() (firmware/sim/src/dose_bench.cpp) as a profile the unit runs:
// the gateway records it and fits K, T, the motor lag, the belt-to-reading delay and the dead
// zone from the samples. It only decides the drive; the safety rules are the dose cycle's
// (DoseCycle::guard), their verdict is handed in every tick, and the first fault ends it.
// Its own bounds: max_s (timeout) and the tray (overfill: a rise beyond max_mass_mg or the
// tray's capacity less the cycle margin).
class IdentProfile {
public:
    // Encoder counts within one ramp step that mean the belt moved (the gateway's analysis,
    // commission::deadzone_from_ramp, uses the same rule on the recorded samples).
    static constexpr uint32_t kMoveCounts = 3;
    void set_params(const IdentParams& p) { p_ = p; }
    const IdentParams& params() const { return p_; }
    // Refused (kBadTarget, nothing changes) when max_mass_mg does not fit between the tray's
    // mass now and `tray_limit_g`; the caller checks idle and configured first.
    StartResult start(float tick_hz, float mass_g, float tray_limit_g);
    // One control tick: `guard` is what the dose cycle's guards found on this tick's sensors.
    // Returns the drive for the next period (0 once it ended).
    float step(const MassEstimate& e, uint32_t encoder_counts, FaultCode guard);
    void abort(FaultCode f);  // motor off now; no-op unless running

    bool running() const { return state_ == IdentState::kRunning; }
    // Whether the belt is expected to follow the drive now: not while the ramp looks for the
    // dead zone (a stall is what it is searching for) nor in the tick a pulse starts.
    bool expects_motion() const { return running() && phase_ != IdentPhase::kRamp && duty_ > 0.0f; }
    IdentState state() const { return state_; }
    IdentPhase phase() const { return phase_; }
    FaultCode reason() const { return reason_; }
    float duty() const { return duty_; }
    uint32_t elapsed_ticks() const { return ticks_; }
    float tick_hz() const { return tick_hz_; }
    uint16_t moved_duty_cp() const { return moved_cp_; }
    float start_mass_g() const { return start_mass_g_; }

private:
    void enter(IdentPhase ph);
    uint32_t ds_ticks(uint16_t ds) const;
    void end(IdentState st, FaultCode f);

    IdentParams p_{};
    IdentState state_ = IdentState::kIdle;
    IdentPhase phase_ = IdentPhase::kNone;
    FaultCode reason_ = FaultCode::kNone;
    float tick_hz_ = 10.0f;
    float duty_ = 0.0f;
    float start_mass_g_ = 0.0f, limit_g_ = 0.0f;
    uint32_t ticks_ = 0, phase_ticks_ = 0;
    uint32_t ramp_enc_ = 0;
    uint16_t pulse_ = 0, ramp_cp_ = 0, moved_cp_ = 0;
};

}  // namespace feeder
