// Dispenser application: one tick = estimate, then the dose cycle decides the actuators.
#include "feeder/app.hpp"

namespace feeder {

bool DispenserApp::configure(const AppConfig& cfg, JournalStore* store) {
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

ActuatorCommand DispenserApp::tick(const SensorSample& s) {
    ++ticks_;
    if (!ok_) return ActuatorCommand{};
    est_out_ = est_.step(s);
    return dose_.step(s, est_out_);
}

}  // namespace feeder
