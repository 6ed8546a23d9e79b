// The dispenser application: estimator and dose cycle wired together, one call per control tick.
#pragma once
#include "feeder/dose.hpp"
#include "feeder/estimator.hpp"

namespace feeder {

struct AppConfig {
    EstimatorConfig estimator{};
    Pipeline pipeline = Pipeline::kBest;
    DoseConfig dose{};
};

class DispenserApp {
public:
    // False when the estimator rejects the calibration; the app then never drives the motor.
    bool configure(const AppConfig& cfg, JournalStore* store);
    // Power-up: RAM state fresh, the journal from the store (a running dose gets closed).
    void boot(uint32_t uptime_s = 0);
    ActuatorCommand tick(const SensorSample& s);
    StartResult start_dose(const DoseCommand& cmd) { return ok_ ? dose_.start(cmd, uptime_s()) : StartResult::kNotReady; }
    void stop_all() { dose_.stop_all(); }
    bool release() { return dose_.request_release(); }
    const MassEstimate& estimate() const { return est_out_; }
    const DoseCycle& dose() const { return dose_; }
    const MassEstimator& estimator() const { return est_; }
    uint32_t ticks() const { return ticks_; }
    uint32_t uptime_s() const { return static_cast<uint32_t>(static_cast<float>(ticks_) / tick_hz_); }
    bool ok() const { return ok_; }

private:
    MassEstimator est_{};
    DoseCycle dose_{};
    MassEstimate est_out_{};
    float tick_hz_ = 10.0f;
    uint32_t ticks_ = 0;
    bool ok_ = false;
};

}  // namespace feeder
