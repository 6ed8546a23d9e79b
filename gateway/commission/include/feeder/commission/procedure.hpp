// The commissioning procedure: calibration, step test, trial doses, configuration and verification of one unit, over any link.
//
// The procedure only sees a UnitLink (what a unit can be asked and what it answers) and an
// Operator (the person with the calibration masses). The gateway gives it a link over the
// bridge's register tunnel and the ordinary dose path, and an operator that waits for the
// dashboard; the simulator's bench gives it the firmware's register bank in the same process
// and a pair of simulated hands. Nothing here knows which.
#pragma once
#include <atomic>
#include <cstdint>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/app.hpp"
#include "feeder/commission/analysis.hpp"

namespace feeder::commission {

// One control tick as the unit's recorder kept it.
struct RecordedSample {
    uint32_t number = 0;  // absolute sample number of the recording (0 = its first)
    SensorSample sensors{};
    float duty = 0.0f;     // the drive the tick commanded (dead zone compensated in the best pipeline)
    float error_g = 0.0f;  // the dose controller's error (target minus mass) at that tick
    bool filling = false;  // the controller's law ran (filling; on the paper pipeline also the settle after the cut)
};

// The step test the unit runs itself while recording (times in s, duties 0..1).
struct IdentProfile {
    double baseline_s = 2.0;
    double step_duty = 1.0;
    double step_s = 25.0;
    double rest_s = 4.0;
    int pulses = 4;
    double pulse_on_s = 3.0;
    double pulse_off_s = 6.0;  // the belt coasts out and the last feed lands (4 s left the delay noisy)
    double ramp_step_duty = 0.01;
    double ramp_hold_s = 0.5;
    double ramp_max_duty = 0.5;
    double max_s = 240.0;
    double max_mass_g = 400.0;
};

struct CommitOutcome {
    bool ok = false;
    uint32_t generation = 0;
    std::string reason;  // when not ok: what the unit said
};

struct DoseOutcomeOnLink {
    bool delivered = false;
    double reported_g = 0;
    std::string outcome;  // delivered / aborted / failed / rejected / lost ...
    std::string reason;
};

struct LiveView {
    bool online = false;
    bool configured = false;  // the unit has a calibration it accepts
    bool busy = false;        // a dose, release or recording runs
    double hopper_g = -1;     // -1 = unknown
    std::string mode;
};

// What the procedure needs from one unit. Every call may throw LinkError (the unit did not
// answer, the line refused the request); the procedure then stops the unit and fails the step.
class UnitLink {
public:
    virtual ~UnitLink() = default;
    virtual double now_s() = 0;         // the link's clock
    virtual void wait_s(double s) = 0;  // let time pass (a sleep; in the bench, the plant runs)
    virtual float tick_hz() = 0;        // the unit's control rate
    virtual LiveView live() = 0;
    virtual void start_recording() = 0;  // cleared, one sample per tick
    virtual void stop_recording() = 0;
    // New samples since the last pull, in order; a gap (lost samples) shows in their numbers.
    virtual void pull_samples(std::vector<RecordedSample>& out) = 0;
    virtual void start_identification(const IdentProfile& p) = 0;  // starts its own recording
    // "running", "done" or "aborted: <reason>"
    virtual std::string identification_state() = 0;
    virtual void stop_unit() = 0;  // motor off now, whatever runs
    virtual void release_tray() = 0;
    // The hopper was filled: the unit's estimate restarts at its configured full content.
    virtual void hopper_refilled() = 0;
    // The configuration the unit runs now, as its image (empty when it has none).
    virtual std::vector<uint16_t> read_configuration(uint32_t& generation) = 0;
    virtual CommitOutcome write_configuration(const std::vector<uint16_t>& image) = 0;
    // Back to the factory's state, not configured (a blank unit's "previous configuration").
    virtual CommitOutcome factory_reset() = 0;
    // What the dose cycle learned on the unit since the last commit (after-flow).
    virtual bool read_learned(float& after_s, uint16_t& after_n, float& after_var_s2) = 0;
    // A dose through the ordinary dose path, to its end; `meanwhile` is called at least every
    // second or so while it runs (the procedure pulls the recorder's samples in it).
    virtual DoseOutcomeOnLink dose(double target_g, ControllerKind k, double timeout_s,
                                   const std::function<void()>& meanwhile) = 0;
};

struct LinkError : std::runtime_error {
    using std::runtime_error::runtime_error;
};
struct Aborted : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// The person: asked to place or remove a mass, and to accept what was fitted.
enum class Verdict { kAccept, kRedo, kAbort };
class Operator {
public:
    virtual ~Operator() = default;
    // Returns when the operator says `mass_g` is on the tray (0: the tray is empty); throws
    // Aborted. While waiting it calls `meanwhile` at least every half second or so: the unit
    // records on, and its samples must be pulled before its ring overwrites them.
    virtual void place(double mass_g, const std::string& prompt, const std::function<void()>& meanwhile) = 0;
    virtual void fill_hopper(const std::string& prompt, const std::function<void()>& meanwhile) = 0;
    virtual Verdict review(const std::string& step, const nlohmann::json& figures) = 0;
    // Progress for the dashboard: the step, its share done, a line of text.
    virtual void progress(const std::string& step, double fraction, const std::string& text) = 0;
};

struct CommissionPlan {
    Pipeline pipeline = Pipeline::kBest;
    std::vector<double> masses_g{0, 100, 250, 500};
    // 45 s a mass (the harness holds 60 s): four masses in 3 minutes, so that commissioning
    // stays within 15 minutes on rough water, where doses take longest
    double hold_s = 45.0, settle_s = 3.0;
    double holdout_fraction = 0.2;
    CalibrationOptions calibration{};
    IdentProfile ident{};
    // Empty: from the unit's design (design_trial_targets_g of the tray's capacity), never from
    // the sizes a benchmark scores.
    std::vector<double> trial_targets_g;
    std::vector<double> verify_targets_g{25, 100};
    float tray_capacity_g = 600.0f;  // the dispenser model's
    double hopper_capacity_g = 1000.0;
    uint64_t seed = 1;   // of the fuzzy clustering's initial draw
    int redo_limit = 2;  // a step whose recording lost samples is redone this many times, then fails
    std::vector<double> effective_trial_targets_g() const;
    nlohmann::json to_json() const;
};

// Everything the procedure found, kept as the commissioning report (and the job's state).
struct CommissionRecord {
    std::string step = "prepare";  // the step now, or the last one
    uint32_t previous_generation = 0;
    std::vector<uint16_t> previous_image;  // the configuration before (rollback)
    bool was_blank = false;                // it had none: going back is a factory reset
    std::optional<CalibrationFit> calibration;
    std::optional<Identification> identification;
    nlohmann::json calibration_json, identification_json, trials_json, verification_json;
    nlohmann::json plot;  // fitted against measured, decimated, for the dashboard
    std::vector<uint16_t> final_image;
    uint32_t final_generation = 0;
    double seconds = 0;                                      // link time from start to the end
    nlohmann::json step_seconds = nlohmann::json::object();  // link time each step took
    nlohmann::json to_json() const;
};

// Runs the whole procedure; returns the configuration it committed. Throws Aborted when the
// operator aborts (the previous configuration is then back), LinkError or std::runtime_error
// when a step cannot be done (also after putting the previous configuration back).
class Commissioner {
public:
    Commissioner(UnitLink& link, Operator& op, CommissionPlan plan, std::atomic<bool>* cancel = nullptr);
    AppConfig run();
    const CommissionRecord& record() const { return rec_; }

private:
    CalibrationFit calibrate();
    Identification identify(const EstimatorConfig& cal);
    TrialData trials(const AppConfig& cfg);
    // the paper pipeline: Fuzzy-P's and the STR's own trial doses (offset 0), their offsets into cfg
    void controller_trials(AppConfig& cfg, nlohmann::json& report);
    nlohmann::json verify();
    void commit(const AppConfig& cfg, const char* what, ControllerKind default_controller);
    void fill_hopper(const std::string& why, const std::function<void()>& meanwhile);
    // asks for a fill when the hopper may not hold the dose with a margin
    void ensure_hopper(double target_g, const std::function<void()>& meanwhile);
    void restore_previous();
    void check_cancel() const;
    void pull(std::vector<RecordedSample>& into);

    UnitLink& link_;
    Operator& op_;
    CommissionPlan plan_;
    std::atomic<bool>* cancel_;
    CommissionRecord rec_;
    double t0_ = 0;
    float hz_ = 10.0f;
    double fed_g_ = 0;  // fed since the last fill, for a unit that does not know its hopper
};

// A configuration image into an AppConfig (the generated table of the register map); false for a
// wrong size. The controllers keep their kinds, as the unit indexes them.
bool decode_image(const std::vector<uint16_t>& image, AppConfig& cfg);

}  // namespace feeder::commission
