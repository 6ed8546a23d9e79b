// Identification profile: the phases of the harness's step test, driven tick by tick, ended by the dose guards or its bounds.
#include "feeder/ident.hpp"

#include <math.h>

namespace feeder {

uint32_t IdentProfile::ds_ticks(uint16_t ds) const {
    return static_cast<uint32_t>(lroundf(static_cast<float>(ds) * 0.1f * tick_hz_));
}

StartResult IdentProfile::start(float tick_hz, float mass_g, float tray_limit_g) {
    if (running()) return StartResult::kBusy;
    const float max_g = static_cast<float>(p_.max_mass_mg) * 1e-3f;
    if (!(mass_g + max_g <= tray_limit_g)) return StartResult::kBadTarget;
    tick_hz_ = tick_hz > 0.0f ? tick_hz : 10.0f;
    start_mass_g_ = mass_g;
    limit_g_ = tray_limit_g;
    state_ = IdentState::kRunning;
    reason_ = FaultCode::kNone;
    ticks_ = 0;
    pulse_ = 0;
    moved_cp_ = 0;
    enter(IdentPhase::kBaseline);
    return StartResult::kAccepted;
}

void IdentProfile::enter(IdentPhase ph) {
    phase_ = ph;
    phase_ticks_ = 0;
    ramp_cp_ = 0;
}

void IdentProfile::end(IdentState st, FaultCode f) {
    state_ = st;
    reason_ = f;
    phase_ = IdentPhase::kFinished;
    duty_ = 0.0f;
}

void IdentProfile::abort(FaultCode f) {
    if (running()) end(IdentState::kAborted, f);
}

float IdentProfile::step(const MassEstimate& e, uint32_t enc, FaultCode guard) {
    if (!running()) return 0.0f;
    ++ticks_;
    if (guard != FaultCode::kNone) {
        end(IdentState::kAborted, guard);
        return 0.0f;
    }
    if (static_cast<float>(ticks_) > static_cast<float>(p_.max_s) * tick_hz_) {
        end(IdentState::kAborted, FaultCode::kTimeout);
        return 0.0f;
    }
    // the estimate is what the dose cycle trusts too; a bounded test must not fill the tray
    const float max_g = static_cast<float>(p_.max_mass_mg) * 1e-3f;
    if (e.mass_g - start_mass_g_ > max_g || e.mass_g > limit_g_) {
        end(IdentState::kAborted, FaultCode::kOverfill);
        return 0.0f;
    }
    const float step_duty = static_cast<float>(p_.step_duty_cp) * 1e-4f;
    // Phases run back to back; a zero-length phase falls through in the same tick, so the
    // drive of each tick comes from the phase that owns it.
    for (;;) {
        ++phase_ticks_;
        switch (phase_) {
            case IdentPhase::kBaseline:
                if (phase_ticks_ > ds_ticks(p_.baseline_ds)) {
                    enter(IdentPhase::kStep);
                    continue;
                }
                duty_ = 0.0f;
                return duty_;
            case IdentPhase::kStep:
                if (phase_ticks_ > ds_ticks(p_.step_ds)) {
                    enter(IdentPhase::kRest);
                    continue;
                }
                duty_ = step_duty;
                return duty_;
            case IdentPhase::kRest:
                if (phase_ticks_ > ds_ticks(p_.rest_ds)) {
                    enter(IdentPhase::kPulses);
                    continue;
                }
                duty_ = 0.0f;
                return duty_;
            case IdentPhase::kPulses: {
                const uint32_t on = ds_ticks(p_.pulse_on_ds), all = on + ds_ticks(p_.pulse_off_ds);
                if (pulse_ >= p_.pulses) {
                    enter(IdentPhase::kRamp);
                    ramp_enc_ = enc;
                    continue;
                }
                if (phase_ticks_ > all) {
                    ++pulse_;
                    phase_ticks_ = 0;
                    continue;
                }
                duty_ = phase_ticks_ <= on ? step_duty : 0.0f;
                return duty_;
            }
            case IdentPhase::kRamp: {
                // the belt has come to rest after the last pulse (its off time); raise the duty
                // one step per hold until the encoder moves: the step before is the dead zone.
                // Moved means kMoveCounts within the step: a shaft at rest may still flip one
                // edge (a quadrature edge on the threshold, the last of the coast)
                if (p_.ramp_step_cp == 0) {
                    end(IdentState::kDone, FaultCode::kNone);
                    return 0.0f;
                }
                if (ramp_cp_ > 0 && enc - ramp_enc_ >= kMoveCounts) {
                    moved_cp_ = ramp_cp_;
                    end(IdentState::kDone, FaultCode::kNone);
                    return 0.0f;
                }
                if (ramp_cp_ == 0 || phase_ticks_ > ds_ticks(p_.ramp_hold_ds)) {
                    const uint32_t next = static_cast<uint32_t>(ramp_cp_) + p_.ramp_step_cp;
                    if (next > p_.ramp_max_cp) {
                        end(IdentState::kDone, FaultCode::kNone);  // never moved: moved_duty stays 0
                        return 0.0f;
                    }
                    ramp_cp_ = static_cast<uint16_t>(next);
                    ramp_enc_ = enc;  // each step counts from its own start
                    phase_ticks_ = 1;
                }
                duty_ = static_cast<float>(ramp_cp_) * 1e-4f;
                return duty_;
            }
            case IdentPhase::kNone:
            case IdentPhase::kFinished: end(IdentState::kDone, FaultCode::kNone); return 0.0f;
        }
    }
}

}  // namespace feeder
