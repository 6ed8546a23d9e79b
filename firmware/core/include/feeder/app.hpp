// The dispenser application: estimator and dose cycle wired together, one call per control tick.
#pragma once
#include "feeder/dose.hpp"
#include "feeder/estimator.hpp"
#include "feeder/ident.hpp"
#include "feeder/recorder.hpp"

namespace feeder {

struct AppConfig {
    EstimatorConfig estimator{};
    Pipeline pipeline = Pipeline::kBest;
    DoseConfig dose{};
};

// The factory configuration, constant-initialised once in flash. `AppConfig{}` written out at
// each place that needs the defaults is a few hundred bytes of code storing them one by one,
// and 708 B of stack while it lives; a reference to this costs neither.
inline constexpr AppConfig kFactoryConfig{};

class DispenserApp {
public:
    // False when the estimator rejects the calibration; the app then never drives the motor.
    bool configure(const AppConfig& cfg, JournalStore* store);
    // Power-up: RAM state fresh, the journal from the store (a running dose gets closed).
    void boot(uint32_t uptime_s = 0);
    ActuatorCommand tick(const SensorSample& s);
    StartResult start_dose(const DoseCommand& cmd) { return start_dose(cmd, uptime_s()); }
    // start_s: what the journal records as the start (synced time when the unit has it).
    StartResult start_dose(const DoseCommand& cmd, uint32_t start_s) {
        if (!ok_) return StartResult::kNotReady;
        return ident_.running() ? StartResult::kBusy : dose_.start(cmd, start_s);
    }
    // The identification profile: only configured (the estimator must be calibrated: the
    // profile is bounded by the tray mass it estimates) and idle. Clears the recorder and
    // records every tick until the profile ends.
    StartResult start_ident();
    IdentProfile& ident() { return ident_; }
    const IdentProfile& ident() const { return ident_; }
    // The calibration recorder runs configured or not (a blank unit is calibrated from what it
    // records); false while the profile owns it.
    bool start_recording(uint16_t period_ticks);
    void stop_recording();
    void clear_recording();
    const SampleRecorder& recorder() const { return rec_; }
    // A dose or the profile drives the belt: no other may start, no configuration applies.
    bool busy() const { return dose_.busy() || ident_.running(); }
    float duty() const { return ident_.running() ? ident_.duty() : dose_.duty(); }
    // The after-flow learned before a reset, put back over the configured values at boot.
    void restore_learned(float after_s, uint16_t after_n, float after_var_s2) {
        dose_.restore_learned(after_s, after_n, after_var_s2);
    }
    // A new configuration while no dose runs (the register bank's commit). Refused (false) when
    // busy or when the estimator rejects it; a refused set leaves the previous one running
    // (the estimator's filters restart either way). cfg.dose.pipeline and tick_hz must equal
    // cfg.pipeline and cfg.estimator.tick_hz (configure() patches them; this refuses instead).
    bool reconfigure(const AppConfig& cfg);
    // Puts back a configuration taken from config()/ok() before a change that must be undone
    // (the register bank's commit whose flash write failed): exactly, valid or not.
    void restore(const AppConfig& cfg, bool ok) {
        est_.configure(cfg.estimator, cfg.pipeline);
        dose_.configure(cfg.dose, store_);
        tick_hz_ = cfg.estimator.tick_hz;
        ok_ = ok;
    }
    // What runs now, learned after-flow included (the counterpart of restore()). Written into
    // `out`: an AppConfig is 708 B, not something to return through the stack.
    void config(AppConfig& out) const;
    void stop_all();
    bool release() { return !ident_.running() && dose_.request_release(); }
    const MassEstimate& estimate() const { return est_out_; }
    const DoseCycle& dose() const { return dose_; }
    const MassEstimator& estimator() const { return est_; }
    const SensorSample& last_sample() const { return last_; }  // what the last tick() got
    float tick_hz() const { return tick_hz_; }
    uint32_t ticks() const { return ticks_; }
    uint32_t uptime_s() const { return static_cast<uint32_t>(static_cast<float>(ticks_) / tick_hz_); }
    bool ok() const { return ok_; }

private:
    MassEstimator est_{};
    DoseCycle dose_{};
    MassEstimate est_out_{};
    SensorSample last_{};
    SampleRecorder rec_{};
    IdentProfile ident_{};
    JournalStore* store_ = nullptr;
    float tick_hz_ = 10.0f;
    uint32_t ticks_ = 0;
    bool ok_ = false;
};

}  // namespace feeder
