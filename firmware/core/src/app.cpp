// Dispenser application: one tick = estimate, then the dose cycle decides the actuators.
#include "feeder/app.hpp"

namespace feeder {

bool DispenserApp::configure(const AppConfig& cfg, JournalStore* store) {
    store_ = store;
    ok_ = est_.configure(cfg.estimator, cfg.pipeline);
    DoseConfig d = cfg.dose;
    d.pipeline = cfg.pipeline;
    d.tick_hz = cfg.estimator.tick_hz;
    tick_hz_ = cfg.estimator.tick_hz;
    dose_.configure(d, store);
    return ok_;
}

void DispenserApp::boot(uint32_t uptime_s) {
    est_.reset();
    ticks_ = 0;
    dose_.boot(uptime_s);
    // A dose the power cut left running cannot be recovered without a configuration (tick()
    // does nothing then): close it now, aborted, or it would hold the unit busy for ever and
    // every commit would be refused.
    if (!ok_ && dose_.busy()) dose_.stop_all();
}

void DispenserApp::config(AppConfig& c) const {
    c.estimator = est_.config();
    c.pipeline = est_.pipeline();
    c.dose = dose_.config();
    c.dose.after_s = dose_.after_s();
    c.dose.after_n = dose_.after_n();
    c.dose.after_var_s2 = dose_.after_var_s2();
}

bool DispenserApp::reconfigure(const AppConfig& cfg) {
    if (busy()) return false;
    if (cfg.dose.pipeline != cfg.pipeline || !(cfg.dose.tick_hz == cfg.estimator.tick_hz)) return false;
    // kept for the way back: MassEstimator::configure overwrites its copy before it checks
    const EstimatorConfig old = est_.config();
    const Pipeline old_pipeline = est_.pipeline();
    if (!est_.configure(cfg.estimator, cfg.pipeline)) {
        ok_ = est_.configure(old, old_pipeline) && ok_;
        return false;
    }
    ok_ = true;
    tick_hz_ = cfg.estimator.tick_hz;
    // cfg.dose is taken as it is (no patched copy: that would put 580 B more on the stack
    // inside the Modbus handler), so the caller sets pipeline and tick_hz as configure() does
    dose_.configure(cfg.dose, store_);
    return true;
}

StartResult DispenserApp::start_ident() {
    if (!ok_) return StartResult::kNotReady;
    if (busy()) return StartResult::kBusy;
    const DoseConfig& d = dose_.config();
    const StartResult r = ident_.start(tick_hz_, est_out_.mass_g, d.tray_capacity_g - d.cycle_margin_g);
    // sample 0 is the next tick: the profile's first baseline tick
    if (r == StartResult::kAccepted) rec_.start(ticks_ + 1, 1);
    return r;
}

bool DispenserApp::start_recording(uint16_t period_ticks) {
    if (ident_.running()) return false;
    rec_.start(ticks_ + 1, period_ticks);
    return true;
}
void DispenserApp::stop_recording() {
    if (!ident_.running()) rec_.stop();
}
void DispenserApp::clear_recording() {
    if (!ident_.running()) rec_.clear();
}

void DispenserApp::stop_all() {
    dose_.stop_all();
    if (ident_.running()) {
        ident_.abort(FaultCode::kStopped);
        rec_.stop();  // what was recorded up to the stop stays readable
    }
}

ActuatorCommand DispenserApp::tick(const SensorSample& s) {
    ++ticks_;
    last_ = s;
    ActuatorCommand out{};
    const bool profiling = ident_.running();
    if (ok_) {
        est_out_ = est_.step(s);
        if (ident_.running()) {
            // the dose cycle's guards watch the profile's drive: one set of safety rules
            const FaultCode f = dose_.guard(s, est_out_, ident_.duty(), ident_.expects_motion());
            out.motor_duty = ident_.step(est_out_, s.encoder_counts, f);
        } else {
            const bool was_releasing = dose_.state() == DoseState::kRelease;
            out = dose_.step(s, est_out_);
            // The tray was tipped: its mass fell gradually over the release, which the slow idle
            // filter would follow for many seconds (a few grams never look like a jump). Start
            // afresh from the tray as it now is, so the next tare waits for a fresh, settled estimate.
            if (was_releasing && dose_.state() != DoseState::kRelease) est_.restart(est_out_.raw_g);
        }
    }
    // after the decision: the sample pairs what was seen with what was commanded
    rec_.record(ticks_, s, out.motor_duty, ok_ && dose_.controller_ran(), dose_.controller_error_g());
    // the tick the profile ended in (motor off) is its last sample
    if (profiling && !ident_.running()) rec_.stop();
    return out;
}

}  // namespace feeder
