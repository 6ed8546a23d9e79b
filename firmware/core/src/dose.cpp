// Dose cycle state machine, its journal, and the sensor-level safety monitor.
#include "feeder/dose.hpp"

#include <math.h>

namespace feeder {

const char* fault_name(FaultCode f) {
    switch (f) {
        case FaultCode::kNone: return "none";
        case FaultCode::kMotorStall: return "motor_stall";
        case FaultCode::kNoFlow: return "no_flow";
        case FaultCode::kLoadcellStuck: return "loadcell_stuck";
        case FaultCode::kLoadcellRange: return "loadcell_range";
        case FaultCode::kLoadcellStale: return "loadcell_stale";
        case FaultCode::kImuStuck: return "imu_stuck";
        case FaultCode::kImuStale: return "imu_stale";
        case FaultCode::kReset: return "reset";
        case FaultCode::kTimeout: return "timeout";
        case FaultCode::kStopped: return "stopped";
        case FaultCode::kOverfill: return "overfill";
    }
    return "?";
}

// ---------------------------------------------------------------- Journal
const JournalEntry* Journal::recent(int i) const {
    if (i < 0 || i >= count) return nullptr;
    const int idx = (static_cast<int>(head) - 1 - i + 2 * kCapacity) % kCapacity;
    return &entries[idx];
}

JournalEntry* Journal::find(uint32_t id) {
    for (int i = 0; i < count; ++i) {
        JournalEntry* e = const_cast<JournalEntry*>(recent(i));
        if (e->dose_id == id) return e;
    }
    return nullptr;
}

JournalEntry& Journal::append(const JournalEntry& e) {
    JournalEntry& slot = entries[head];
    slot = e;
    head = static_cast<uint16_t>((head + 1) % kCapacity);
    if (count < kCapacity) ++count;
    ++sequence;
    return slot;
}

// ---------------------------------------------------------------- SafetyMonitor
void SafetyMonitor::configure(const DoseConfig& cfg) {
    cfg_.pipeline = cfg.pipeline;
    cfg_.tray_capacity_g = cfg.tray_capacity_g;
    cfg_.g_per_count = cfg.g_per_count;
    reset();
}

void SafetyMonitor::reset() {
    same_counts_ = same_imu_ = load_silent_ = imu_silent_ = still_enc_ = 0;
    flow_[0].open = flow_[1].open = false;
    flow_started_ = false;
    ticks_ = 0;
}

namespace {
bool same_imu(const SensorSample& a, const SensorSample& b) {
    if (a.pitch_rad != b.pitch_rad || a.roll_rad != b.roll_rad) return false;
    for (int i = 0; i < 3; ++i)
        if (a.gyro_rad_s[i] != b.gyro_rad_s[i] || a.accel_m_s2[i] != b.accel_m_s2[i]) return false;
    return true;
}
// A healthy converter and IMU never repeat themselves for a whole second: their noise alone
// changes the last bits. Stale means nothing new for a few ticks.
constexpr int kStuckTicks = 10;
constexpr int kStaleTicks = 3;
constexpr int kStallTicks = 5;
}  // namespace

FaultCode SafetyMonitor::step(const SensorSample& s, const MassEstimate& e, bool driving, bool filling) {
    ++ticks_;
    load_silent_ = s.load_new ? 0 : load_silent_ + 1;
    imu_silent_ = s.imu_new ? 0 : imu_silent_ + 1;
    if (s.load_new) {
        same_counts_ = (ticks_ > 1 && s.load_counts == last_counts_) ? same_counts_ + 1 : 0;
        last_counts_ = s.load_counts;
    }
    if (s.imu_new) {
        same_imu_ = (ticks_ > 1 && same_imu(s, last_imu_)) ? same_imu_ + 1 : 0;
        last_imu_ = s;
    }
    uint32_t enc = s.encoder_counts;
    still_enc_ = (ticks_ > 1 && enc == last_enc_) ? still_enc_ + 1 : 0;
    last_enc_ = enc;

    if (load_silent_ > kStaleTicks) return FaultCode::kLoadcellStale;
    if (imu_silent_ > kStaleTicks) return FaultCode::kImuStale;
    if (same_counts_ >= kStuckTicks) return FaultCode::kLoadcellStuck;
    if (same_imu_ >= kStuckTicks) return FaultCode::kImuStuck;
    const float range_g = cfg_.tray_capacity_g + 150.0f;
    if (e.raw_g > range_g || e.raw_g < -150.0f) return FaultCode::kLoadcellRange;
    if (e.mass_g > cfg_.tray_capacity_g) return FaultCode::kOverfill;
    if (driving && still_enc_ >= kStallTicks) return FaultCode::kMotorStall;

    // no flow: the belt carried enough for several grams and the tray did not gain a fifth of it
    // The paper's estimate lags its filter by 4.2 s, so that pipeline compares it with the
    // belt as it was that long ago (its raw model output is far too noisy under waves).
    const bool lagging = cfg_.pipeline != Pipeline::kBest;
    enc_hist_[enc_head_] = enc;
    enc_head_ = static_cast<uint8_t>((enc_head_ + 1) % kEncHist);
    if (lagging) {
        const int back = ticks_ >= kEncHist ? kEncHist : static_cast<int>(ticks_);
        enc = enc_hist_[(enc_head_ + kEncHist - back) % kEncHist];
    }
    const float mass = e.mass_g;
    // The best estimate follows the tray while the belt runs, but over a window it can wander by
    // a sample's noise or two (a wave-correlated residual, a flow that changes under way, the
    // filter catching up): a window of eight sample noises of belt travel, 3 g at least,
    // keeps that well inside the 80 % shortfall that means no flow. On a still platform that
    // is 3 g; in waves it grows. Two windows half a window apart bound the delay to 1.5
    // windows wherever the flow stops (one window alone may need two).
    const float window_g = lagging ? 20.0f : (8.0f * e.noise_g > 3.0f ? 8.0f * e.noise_g : 3.0f);
    const int windows = lagging ? 1 : 2;
    if (filling && cfg_.g_per_count > 0.0f) {
        for (int w = 0; w < windows; ++w) {
            FlowWindow& fw = flow_[w];
            if (!fw.open) {
                fw.open = true;
                fw.enc_start = enc;
                fw.mass_start = mass;
                fw.need_g = (w == 1 && !flow_started_) ? 1.5f * window_g : window_g;
            }
            const float expected_g = cfg_.g_per_count * static_cast<float>(enc - fw.enc_start);
            if (expected_g >= fw.need_g) {
                const float got = mass - fw.mass_start;
                fw.open = false;
                if (got < 0.2f * expected_g) return FaultCode::kNoFlow;
            }
        }
        flow_started_ = true;
    } else {
        flow_[0].open = flow_[1].open = false;
        flow_started_ = false;
    }
    return FaultCode::kNone;
}

// ---------------------------------------------------------------- AfterFlowLearner
void AfterFlowLearner::reset(float after_s, float var_s2) {
    after_s_ = after_s < 0.0f ? 0.0f : (after_s > kMaxS ? kMaxS : after_s);
    if (!(after_s_ == after_s_)) after_s_ = 0.0f;
    var_s2_ = var_s2 > 0.0f && var_s2 <= kPriorVarS2 ? var_s2 : kPriorVarS2;
}

float AfterFlowLearner::observe(float miss_g, float flow_g_s, float var_g2) {
    if (!(flow_g_s > 1.0e-3f) || !(var_g2 > 0.0f) || !(miss_g == miss_g)) return 0.0f;
    const float r = var_g2 / (flow_g_s * flow_g_s);
    const float prior = var_s2_ + kDriftVarS2;
    const float sd = sqrtf(prior + r);
    float nu = miss_g / flow_g_s;  // the observed after_s is after_s_ + nu
    if (nu > 3.0f * sd) nu = 3.0f * sd;
    if (nu < -3.0f * sd) nu = -3.0f * sd;
    const float k = prior / (prior + r);
    after_s_ += k * nu;
    if (after_s_ < 0.0f) after_s_ = 0.0f;
    if (after_s_ > kMaxS) after_s_ = kMaxS;
    var_s2_ = (1.0f - k) * prior;
    return k;
}

// ---------------------------------------------------------------- DoseCycle
void DoseCycle::configure(const DoseConfig& cfg, JournalStore* store) {
    cfg_ = cfg;
    store_ = store;
    after_.reset(cfg.after_s, cfg.after_var_s2);  // 0: unknown, a guess
    after_n_ = cfg.after_n;
    safety_.configure(cfg);
    state_ = DoseState::kIdle;
    settling_fault_ = FaultCode::kNone;
    // A configuration starts the estimator over (MassEstimator::configure resets it): its estimate is young
    // again, as after power-up, so no early decision until it has converged anew. Without this, the first
    // dose after commissioning's new calibration tared early on a young estimate and aborted no_flow.
    converged_ = false;
    converge_ticks_ = 0;
}

// Every save is about the running dose's entry: its start, a cycle's checkpoint, its end.
void DoseCycle::persist() {
    if (store_ != nullptr)
        store_->save(journal_, cur_slot_ != nullptr ? static_cast<int>(cur_slot_ - journal_.entries) : -1);
}

void DoseCycle::boot(uint32_t) {
    journal_ = Journal{};
    if (store_ != nullptr && !store_->load(journal_)) journal_ = Journal{};
    state_ = DoseState::kIdle;
    settling_fault_ = FaultCode::kNone;
    cur_slot_ = nullptr;
    // a dose that was running when the power went: close it with what the tray holds
    for (int i = 0; i < journal_.count; ++i) {
        JournalEntry* e = const_cast<JournalEntry*>(journal_.recent(i));
        if (e->status == static_cast<uint8_t>(DoseStatus::kRunning)) {
            cur_slot_ = e;
            cur_ = *e;
            tare_g_ = e->tare_g;
            state_ = DoseState::kRecover;
            state_ticks_ = 0;
            break;
        }
    }
    safety_.reset();
}

StartResult DoseCycle::start(const DoseCommand& cmd, uint32_t now_s) {
    if (journal_.find(cmd.dose_id) != nullptr || (busy() && cur_.dose_id == cmd.dose_id))
        return StartResult::kDuplicate;  // the same id never doses twice
    if (busy()) return StartResult::kBusy;
    const float target_g = static_cast<float>(cmd.target_mg) * 1e-3f;
    if (cmd.target_mg <= 0 || target_g > cfg_.max_dose_g) return StartResult::kBadTarget;
    if (static_cast<int>(cmd.controller) > 2) return StartResult::kBadTarget;
    // The paper's rule stops the belt when the estimate reaches target - offset: a target at or
    // under the offset would stop it at once and end "delivered" with nothing on the tray.
    if (cfg_.pipeline != Pipeline::kBest && target_g <= cfg_.reference_offset_for(cmd.controller))
        return StartResult::kBadTarget;
    JournalEntry e;
    e.dose_id = cmd.dose_id;
    e.target_mg = cmd.target_mg;
    e.start_s = now_s;
    e.status = static_cast<uint8_t>(DoseStatus::kRunning);
    e.controller = static_cast<uint8_t>(cmd.controller);
    cur_ = e;
    // written before the motor moves: a reset at any later point leaves an honest record
    cur_slot_ = &journal_.append(e);
    persist();
    if (!ctrl_.configure(cfg_.controllers[static_cast<int>(cmd.controller)])) {
        finish(DoseStatus::kFailed, FaultCode::kNone);
        return StartResult::kBadTarget;
    }
    auto_release_ = cmd.auto_release;
    delivered_now_g_ = 0.0f;
    dose_ticks_ = 0;
    state_ = DoseState::kTare;
    state_ticks_ = 0;
    last_fault_ = FaultCode::kNone;
    return StartResult::kAccepted;
}

void DoseCycle::stop_all() {
    release_requested_ = false;
    if (state_ == DoseState::kRelease && !cur_slot_) {
        state_ = DoseState::kIdle;
        return;
    }
    // an abort already settling keeps its own cause; the stop only ends it now
    if (busy())
        finish(DoseStatus::kAborted, settling_fault_ != FaultCode::kNone ? settling_fault_ : FaultCode::kStopped);
}

bool DoseCycle::request_release() {
    if (busy()) return false;
    release_requested_ = true;
    return true;
}

void DoseCycle::finish(DoseStatus st, FaultCode f) {
    duty_ = 0.0f;
    settling_fault_ = FaultCode::kNone;
    last_fault_ = f;
    cur_.status = static_cast<uint8_t>(st);
    cur_.fault = static_cast<uint8_t>(f);
    cur_.delivered_mg = static_cast<int32_t>(lroundf(delivered_now_g_ * 1000.0f));
    cur_.duration_ds = static_cast<uint32_t>(lroundf(static_cast<float>(dose_ticks_) * 10.0f / cfg_.tick_hz));
    if (cur_slot_ != nullptr) *cur_slot_ = cur_;
    persist();
    cur_slot_ = nullptr;
    ++finished_;
    if (st == DoseStatus::kDelivered && auto_release_) {
        state_ = DoseState::kRelease;
        release_then_idle_ = true;
    } else {
        state_ = DoseState::kIdle;
    }
    state_ticks_ = 0;
}

float DoseCycle::drive(float u) const {
    if (u <= 0.0f) return 0.0f;
    if (cfg_.pipeline != Pipeline::kBest) return u;
    // best: compensate the identified dead zone and never crawl slower than the dribble
    const float dz = cfg_.deadzone_duty;
    const float v = u < cfg_.dribble ? cfg_.dribble : (u > 1.0f ? 1.0f : u);
    return dz + (1.0f - dz) * v;
}

void DoseCycle::begin_fill() {
    ctrl_.start();
    cut_ = false;
    state_ = DoseState::kFill;
    state_ticks_ = 0;
    no_motion_ticks_ = 0;
}

FaultCode DoseCycle::watch(const SensorSample& s, const MassEstimate& e, float duty, bool expect_motion, bool filling) {
    const bool driving =
        expect_motion && duty > (cfg_.pipeline == Pipeline::kBest ? cfg_.deadzone_duty + 0.05f : 0.35f);
    const FaultCode f = safety_.step(s, e, driving, filling && duty > 0.0f);
    const bool moved = s.encoder_counts != last_enc_;
    last_enc_ = s.encoder_counts;
    no_motion_ticks_ = moved ? 0 : no_motion_ticks_ + 1;
    // how long the tray has been left alone: no belt, no release (idle time counts too)
    still_ticks_ =
        (moved || state_ == DoseState::kRelease) ? 0 : (still_ticks_ < 60000 ? still_ticks_ + 1 : still_ticks_);
    // Converged since boot: the estimate of a still tray once met the tare's budget before waves
    // were taken into account (half the verify's sigma), or averaged a still tray for as long as
    // the tare's limit lets one tare average. Until then no decision is taken early on the rocking
    // period: right after power-up the heave compensation's biases and the average of the tray are
    // both young, and the stated sigma does not yet cover the first.
    converge_ticks_ =
        (e.valid && still_ticks_ > 0) ? (converge_ticks_ < 60000 ? converge_ticks_ + 1 : converge_ticks_) : 0;
    if (!converged_ && e.valid &&
        (e.sigma_g * e.sigma_g <= 0.25f * cfg_.sigma_ready_g * cfg_.sigma_ready_g ||
         ticks_to_s(converge_ticks_) >= kTareLimitS))
        converged_ = true;
    if (f != FaultCode::kNone) last_fault_ = f;
    return f;
}

bool DoseCycle::out_of_reach(const MassEstimate& e, float share_g2, float left_s) const {
    // averaging white noise of sigma_n per sample from variance p down to share takes
    // sigma_n^2 (1/share - 1/p) more samples (the filter adds 1/sigma_n^2 of information a tick)
    const float p = e.sigma_g * e.sigma_g, r = e.noise_g * e.noise_g;
    if (p <= share_g2 || !(share_g2 > 0.0f) || !(r > 0.0f)) return false;
    const float ticks = r * (1.0f / share_g2 - 1.0f / p);
    return ticks > (left_s > 0.0f ? left_s : 0.0f) * cfg_.tick_hz;
}

FaultCode DoseCycle::guard(const SensorSample& s, const MassEstimate& e, float duty, bool expect_motion) {
    // the cycle stays idle; only its watch runs, on the drive the caller gave the belt
    return watch(s, e, duty, expect_motion, expect_motion);
}

void DoseCycle::restore_learned(float after_s, uint16_t after_n, float after_var_s2) {
    after_.reset(after_s, after_var_s2);
    after_n_ = after_n;
}

ActuatorCommand DoseCycle::step(const SensorSample& s, const MassEstimate& e) {
    ActuatorCommand out;
    const FaultCode f = watch(s, e, duty_, true, state_ == DoseState::kFill);
    ctrl_ran_ = false;
    ++state_ticks_;
    if (busy()) ++dose_ticks_;
    const bool dose_active = cur_slot_ != nullptr;
    if (dose_active && f != FaultCode::kNone) {
        // motor off in this very tick; report what was delivered before the fault plus what
        // the belt had already sent on its way (the estimate itself may be what failed)
        const float after_g = state_ == DoseState::kFill ? last_good_flow_g_s_ * after_.after_s() : 0.0f;
        float mass = last_good_mass_g_;
        if (f == FaultCode::kImuStuck || f == FaultCode::kLoadcellStuck) {
            // found only after a second of repeats: take the mass from before they began and
            // add what the belt carried since, by its encoder
            const int back = (hist_head_ + kHist - (kHist - 1)) % kHist;
            if (hist_count_ >= kHist && cfg_.g_per_count > 0.0f)
                mass = hist_mass_[back] + cfg_.g_per_count * static_cast<float>(s.encoder_counts - hist_enc_[back]);
        }
        delivered_now_g_ = cur_.cycle_delivered_g + (mass - tare_g_) + after_g;
        if ((f == FaultCode::kNoFlow || f == FaultCode::kMotorStall) && settling_fault_ == FaultCode::kNone) {
            // The load cell and the IMU are sound: the record is read off a settled tray, as a
            // delivered dose's is. One reading under way carries the waves' noise (1-1.8 g on a
            // rough pond) and the feed still falling; the figure above is only the fallback.
            duty_ = 0.0f;
            settling_fault_ = f;
            state_ = DoseState::kSettle;
            state_ticks_ = 0;
            return out;
        }
        finish(DoseStatus::kAborted, f);
        return out;
    }
    if (f == FaultCode::kNone) {
        last_good_mass_g_ = e.mass_g;
        last_good_flow_g_s_ = e.flow_g_s;
    }
    hist_mass_[hist_head_] = e.mass_g;
    hist_enc_[hist_head_] = s.encoder_counts;
    hist_head_ = static_cast<uint8_t>((hist_head_ + 1) % kHist);
    if (hist_count_ < kHist) ++hist_count_;
    const float limit_s = cfg_.max_duration_s;
    if (dose_active && state_ != DoseState::kRecover && settling_fault_ == FaultCode::kNone &&
        ticks_to_s(dose_ticks_) > limit_s) {
        delivered_now_g_ = cur_.cycle_delivered_g + (e.mass_g - tare_g_);
        finish(DoseStatus::kAborted, FaultCode::kTimeout);
        return out;
    }

    const bool paper = cfg_.pipeline != Pipeline::kBest;
    const float fir_wait_s = 8.6f;  // the paper's 85-tap filter must see a still tray
    switch (state_) {
        case DoseState::kIdle:
            duty_ = 0.0f;
            if (release_requested_) {
                release_requested_ = false;
                release_then_idle_ = true;
                state_ = DoseState::kRelease;
                state_ticks_ = 0;
            }
            break;

        case DoseState::kRecover: {
            duty_ = 0.0f;
            const bool ready = ticks_to_s(state_ticks_) >= (paper ? fir_wait_s : cfg_.tare_s) &&
                               (paper || e.sigma_g <= cfg_.sigma_ready_g);
            if (ready || ticks_to_s(state_ticks_) > 10.0f) {
                delivered_now_g_ = cur_.cycle_delivered_g + (e.mass_g - cur_.tare_g);
                auto_release_ = false;  // the gateway decides what happens to a tray after a reset
                finish(DoseStatus::kAborted, FaultCode::kReset);
            }
            break;
        }

        case DoseState::kTare:
        case DoseState::kRetare: {
            duty_ = 0.0f;
            const float t = ticks_to_s(state_ticks_);
            // the paper's filter must have seen a still tray for its whole length: after a release
            // (or a hand on the tray) anything sooner is a mix of before and after
            // best: the tray must have been still for tare_s (idle time before the dose counts:
            // the filter has been averaging it all along), and the tare, which enters the delivered
            // mass one to one, is taken at its share of the delivered mass's budget
            // (DoseConfig::sigma_ready_g): half the verify's until the estimator has converged since
            // boot, the even share after. After a release the filter has restarted: without this the
            // second dose of a pair would start from a tare averaged over a second or two, twice as
            // uncertain as the first dose's after idling. At least one whole tick in this state: the
            // tare is a sample taken with the dose under way, and the live state shows the tare.
            // On rough water the share may be out of reach within the tare's limit (averaging noise
            // sigma_n from sigma to the share takes sigma_n^2 (1/share^2 - 1/sigma^2) ticks, and the
            // filter's idle floor (q r)^1/4 can lie above it): once the estimator has converged since
            // boot, the tare is then taken when the still tray has been averaged over two periods of
            // the platform's rocking, so the wave part of the residual, correlated over a period, is
            // averaged out. Waiting longer shrinks only the white part, as 1/sqrt(t), while the
            // verify that ends the dose decides on an average of about one such window
            // (DoseState::kSettle): the delivered mass, verify minus tare, would gain little from a
            // tare many times more certain than that reading. Before that (a unit just powered up:
            // its heave compensation and its average of the empty tray are both young) it is the
            // share or the limit, as without waves.
            const float still_s = ticks_to_s(still_ticks_);
            const float wave_s = 2.0f * e.wave_period_s;
            const float tare_limit_s = kTareLimitS;
            const float share_g2 =
                converged_ ? 0.5f * cfg_.delivered_budget_g2() : 0.25f * cfg_.sigma_ready_g * cfg_.sigma_ready_g;
            const bool early =
                converged_ && wave_s > 0.0f && still_s >= wave_s && out_of_reach(e, share_g2, tare_limit_s - t);
            const bool ready =
                paper ? t >= fir_wait_s
                      : (state_ticks_ >= 2 && still_s >= cfg_.tare_s && (e.sigma_g * e.sigma_g <= share_g2 || early));
            if (ready || t > tare_limit_s) {
                tare_g_ = e.mass_g;
                tare_sigma_g_ = e.sigma_g;
                cur_.tare_g = tare_g_;
                const float remaining = target_g() - cur_.cycle_delivered_g;
                const float room = cfg_.tray_capacity_g - tare_g_ - cfg_.cycle_margin_g;
                if (room <= 1.0f) {
                    finish(DoseStatus::kFailed, FaultCode::kOverfill);
                    break;
                }
                last_cycle_ = remaining <= room;
                cycle_target_g_ = last_cycle_ ? remaining : room;
                ++cur_.cycles;
                topups_ = 0;
                if (cur_slot_ != nullptr) *cur_slot_ = cur_;
                persist();
                begin_fill();
            }
            break;
        }

        case DoseState::kFill: {
            const float m = e.mass_g - tare_g_;
            delivered_now_g_ = cur_.cycle_delivered_g + m;
            if (paper) {
                // the paper's rule: reference lowered by a fixed offset against the filter's delay
                const float ref = cycle_target_g_ - cfg_.reference_offset_for(current_controller());
                const float u = ctrl_.step(ref, m);
                ctrl_error_g_ = ref - m;
                ctrl_out_ = u;
                ctrl_ran_ = true;
                duty_ = u;
                // ends when the estimate reaches the reference or the P law no longer moves the belt
                if (m >= ref || (state_ticks_ > 20 && no_motion_ticks_ >= 20)) {
                    duty_ = 0.0f;
                    cut_mass_g_ = m;
                    state_ = DoseState::kSettle;
                    state_ticks_ = 0;
                }
            } else {
                // best: predicted stop. What lands after the cut scales with the belt's flow. The
                // estimate grows by a tick's flow between two looks, so the crossing is caught
                // anywhere within that tick: looking half a tick ahead centres it on the target.
                const float after_g = e.flow_g_s * (after_.after_s() + 0.5f / cfg_.tick_hz);
                if (m + after_g >= cycle_target_g_) {
                    duty_ = 0.0f;
                    cut_ = true;
                    cut_mass_g_ = m;
                    cut_flow_g_s_ = e.flow_g_s;
                    cut_sigma_g_ = e.sigma_g;
                    state_ = DoseState::kSettle;
                    state_ticks_ = 0;
                } else {
                    const float u = ctrl_.step(cycle_target_g_ - after_g, m);
                    ctrl_error_g_ = cycle_target_g_ - after_g - m;
                    ctrl_out_ = u;
                    ctrl_ran_ = true;
                    duty_ = drive(topups_ > 0 ? cfg_.dribble : u);
                }
            }
            break;
        }

        case DoseState::kSettle: {
            duty_ = 0.0f;
            const float m = e.mass_g - tare_g_;
            delivered_now_g_ = cur_.cycle_delivered_g + m;
            const float t = ticks_to_s(state_ticks_);
            if (settling_fault_ != FaultCode::kNone) {
                // an aborted dose: the same settle as after a cut, then the end with its fault
                const bool settled = paper ? t >= fir_wait_s
                                           : (no_motion_ticks_ >= 3 && t >= after_.after_s() + cfg_.settle_s &&
                                              e.sigma_g <= cfg_.sigma_ready_g) ||
                                                 t > 8.0f;
                if (settled) finish(DoseStatus::kAborted, settling_fault_);
                break;
            }
            bool ready;
            if (paper) {
                ctrl_error_g_ = cycle_target_g_ - cfg_.reference_offset_for(current_controller()) - m;
                ctrl_out_ = 0.0f;
                ctrl_ran_ = true;
                ready = t >= fir_wait_s;
            } else {
                // landed: the belt stands and the after-flow is down; then the reading is good
                // enough once it meets the budget. On rough water the budget may be out of reach
                // within the 8 s limit (as for the tare); once the estimator has converged since
                // boot the cycle then decides from what the estimate's sigma and the rocking period
                // allow. The decision the reading feeds on the last cycle (top up or not) is clear
                // once the shortfall is more than two sigmas from the top-up tolerance, either way:
                // more averaging would not change it. That answer is taken only after a period of
                // the platform's rocking (the sigma, which assumes independent samples, is not yet
                // true over a shorter window). Otherwise, after two periods the estimate is taken as
                // it is (as the tare is). An earlier cycle's reading carries into the next cycle's
                // target, so it waits for the budget or the limit.
                const float after_s = after_.after_s();
                const bool landed = no_motion_ticks_ >= 3 && t >= after_s;
                const float wave_s = e.wave_period_s;
                const float window_s = wave_s > cfg_.settle_s ? wave_s : cfg_.settle_s;
                const float shortfall = cycle_target_g_ - m, two_sigma = 2.0f * e.sigma_g;
                const bool clear =
                    shortfall + two_sigma <= cfg_.verify_tol_g || shortfall - two_sigma > cfg_.verify_tol_g;
                // the verify's share of the delivered mass's budget: what the tare left of it (a
                // tare better than its half, after idling, leaves the verify more), never less
                // than the half an even split gives it
                const float budget_g2 = cfg_.delivered_budget_g2();
                const float left_g2 = budget_g2 - tare_sigma_g_ * tare_sigma_g_;
                const float verify_g2 = left_g2 > 0.5f * budget_g2 ? left_g2 : 0.5f * budget_g2;
                const bool waves = converged_ && last_cycle_ && wave_s > 0.0f && out_of_reach(e, verify_g2, 8.0f - t);
                ready = landed && ((t >= after_s + cfg_.settle_s && e.sigma_g * e.sigma_g <= verify_g2) ||
                                   (waves && t >= after_s + window_s && clear) ||
                                   (waves && t >= after_s + cfg_.settle_s + 2.0f * wave_s));
                ready = ready || t > 8.0f;
            }
            if (!ready) break;
            if (!paper) {
                if (cfg_.learn_after && cut_flow_g_s_ > 0.0f) {
                    // learn how long the flow goes on after the cut from where this stop ended,
                    // weighted by what it can tell: the estimate's uncertainty at the cut and now,
                    // and the grain of what landed in between
                    const float landed = m - cut_mass_g_;
                    const float var_g2 = cut_sigma_g_ * cut_sigma_g_ + e.sigma_g * e.sigma_g +
                                         kFeedGrainG * (landed > 0.0f ? landed : 0.0f);
                    if (after_.observe(m - cycle_target_g_, cut_flow_g_s_, var_g2) > 0.0f && after_n_ < 1000)
                        ++after_n_;
                }
                cut_flow_g_s_ = 0.0f;
                if (cycle_target_g_ - m > cfg_.verify_tol_g && topups_ < cfg_.max_topups) {
                    ++topups_;
                    ctrl_.start();
                    cut_ = false;
                    state_ = DoseState::kFill;
                    state_ticks_ = 0;
                    no_motion_ticks_ = 0;
                    break;
                }
            }
            cur_.cycle_delivered_g += m;
            delivered_now_g_ = cur_.cycle_delivered_g;
            if (last_cycle_) {
                finish(DoseStatus::kDelivered, FaultCode::kNone);
            } else {
                if (cur_slot_ != nullptr) *cur_slot_ = cur_;
                persist();
                release_then_idle_ = false;
                state_ = DoseState::kRelease;
                state_ticks_ = 0;
            }
            break;
        }

        case DoseState::kRelease:
            duty_ = 0.0f;
            out.release = ticks_to_s(state_ticks_) < cfg_.release_s * 0.5f;
            if (ticks_to_s(state_ticks_) >= cfg_.release_s) {
                state_ticks_ = 0;
                state_ = release_then_idle_ ? DoseState::kIdle : DoseState::kRetare;
                release_then_idle_ = false;
            }
            break;
    }
    out.motor_duty = duty_;
    return out;
}

}  // namespace feeder
