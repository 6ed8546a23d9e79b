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
    return dose_.step(s, est_out_);
}

}  // namespace feeder
