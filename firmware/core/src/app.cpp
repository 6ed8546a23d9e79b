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
    if (dose_.busy()) return false;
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

ActuatorCommand DispenserApp::tick(const SensorSample& s) {
    ++ticks_;
    last_ = s;
    if (!ok_) return ActuatorCommand{};
    est_out_ = est_.step(s);
    const bool was_releasing = dose_.state() == DoseState::kRelease;
    const ActuatorCommand out = dose_.step(s, est_out_);
    // The tray was tipped: its mass fell gradually over the release, which the slow idle filter
    // would follow for many seconds (a few grams never look like a jump). Start afresh from the
    // tray as it now is, so the next tare waits for a fresh, settled estimate.
    if (was_releasing && dose_.state() != DoseState::kRelease) est_.restart(est_out_.raw_g);
    return out;
}

}  // namespace feeder
