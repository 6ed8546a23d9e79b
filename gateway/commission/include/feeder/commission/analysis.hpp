// Commissioning analysis shared by the gateway's jobs and the simulator's harness: from recorded samples to a configuration.
//
// Whoever records (the simulator's harness ticking a plant, or the gateway pulling a unit's
// sample recorder over the line), the data goes through these functions: the coefficients
// of a unit commissioned over the wire and of one commissioned by the harness differ only by
// what was recorded, never by how it was fitted.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/app.hpp"
#include "feeder/calib/fit.hpp"
#include "feeder/calib/fuzzy_train.hpp"
#include "feeder/calib/identify.hpp"
#include "feeder/estimator.hpp"

namespace feeder::commission {

// ---- calibration with known masses --------------------------------------------------------------

// Records of the paper's protocol: known masses on the tray under the platform's own motion.
struct CalibrationData {
    std::vector<calib::CalibRecord> records;
    std::vector<bool> held_out;  // per record: kept out of the check fit (the end of each mass's hold)
    double lin_offset_counts = 0, lin_counts_per_g = 1;  // mean counts against known mass
    int masses = 0;
};

// Feeds the firmware's own feature tracker one sample at a time, as the unit saw them, and
// keeps a record per sample while a known mass is on the tray. The tracker runs across the
// placements (it did on the unit too); the first samples after each placement are skipped:
// the converter's window and the hand that placed the weight.
class CalibrationBuilder {
public:
    CalibrationBuilder(float tick_hz, float washout_s);
    // From the next sample on, `mass_g` is on the tray; the first `settle_samples` are not kept.
    void begin_mass(double mass_g, int settle_samples);
    // The mass is being changed: samples go on feeding the tracker but are not kept.
    void pause() { on_ = false; }
    void add(const SensorSample& s);
    // The last `holdout_fraction` of each mass's records are marked held out; the scale's line
    // is fitted on the per-mass mean counts and the records converted to grams with it.
    CalibrationData finish(double holdout_fraction) const;
    size_t records() const { return recs_.size(); }

private:
    FeatureTracker ft_{};
    std::vector<calib::CalibRecord> recs_;
    std::vector<int> mass_of_;  // per record: index into masses_
    std::vector<double> masses_;
    int settle_left_ = 0;
    bool on_ = false;
};

struct CalibrationOptions {
    bool paper_ga = false;  // the paper's GA for its model (the baseline); Levenberg-Marquardt otherwise
    calib::GaOptions ga{};
    int best_block = 1;  // see fit_best_lm's `average`
};

struct CalibrationFit {
    EstimatorConfig config;        // base with the scale line, both models' coefficients, noise_g
    calib::FitResult paper, best;  // fitted on every record
    double paper_rmse_g = 0, best_rmse_g = 0;
    // A second fit on the records that are not held out, scored on the ones that are: the
    // error a model fitted on this recording makes on samples it never saw (95th percentile).
    double paper_heldout_p95_g = 0, best_heldout_p95_g = 0;
    size_t records = 0, held_out = 0;
    nlohmann::json to_json() const;
};
CalibrationFit fit_calibration(const CalibrationData& d, const EstimatorConfig& base, const CalibrationOptions& o);

// ---- identification (the paper's step test and what the best pipeline adds) ---------------------

struct Identification {
    calib::StepFit fit;
    double deadzone_duty = 0;
    double g_per_count = 0;
    double motor_tau_s = 0;  // first-order lag of the belt speed, fitted to the encoder
    double transport_s = 0;  // belt slot to the reading (fall, converter, impact), from pulses
    nlohmann::json to_json() const;
};
// The encoder's counts after a duty step at t = 0 from rest: A (t - tau (1 - exp(-t / tau))).
// Least squares over tau (A in closed form for each); samples at t_s[i] > 0.
double fit_motor_lag(const std::vector<double>& t_s, const std::vector<double>& counts);
// Delay d of the mass behind the belt over start/stop pulses: in pulse j (samples
// [start[j], start[j+1]) ), mass = b_j + g_j * (counts(t - d) - counts at the pulse's start),
// capped at what the pulse carried; b_j and g_j in closed form, d by a scan to max_s.
// The per-pulse gain absorbs the flow's slow irregularity, the free level its drift.
double fit_transport_delay(const std::vector<double>& t_s, const std::vector<double>& mass_g,
                           const std::vector<double>& counts, const std::vector<int>& pulse_start, double max_s = 1.5);
// The step: mass (tared to the baseline) and encoder after a duty step from rest, at t_s > 0.
// Fills fit (K, T without dead time; the dead time from a second fit) and g_per_count.
void fit_step(const std::vector<double>& t_s, const std::vector<double>& mass_g,
              const std::vector<double>& encoder_counts, double duty, double rate_hz, Identification& id);
// The dead zone from a slow duty ramp: the last duty before the encoder moved (1 if it never did).
double deadzone_from_ramp(const std::vector<double>& duty, const std::vector<double>& encoder_counts);

// ---- the configuration --------------------------------------------------------------------------

// The paper pipeline's STR prior (initial_config sets it): theta0 the ZOH discretisation of the
// identified K/(s(Ts+1)) at the tick, P0 and lambda stated in the code as assumptions.
void set_str_prior(AppConfig& cfg, const Identification& id, float tick_hz);
// The STR as this project ran it before (the `paper-str-zero-prior` sensitivity row): theta0 = 0,
// P0 = 1000, lambda 0.98, no prior K (the constant effort lasts until the first valid estimate).
void set_str_zero_prior(AppConfig& cfg);

// Everything known before the trial doses: calibration, identification, P gain (damping 1),
// the best pipeline's flow model and after-flow guess. tray_capacity_g is the design's.
AppConfig initial_config(const EstimatorConfig& cal, const Identification& id, Pipeline p, float tick_hz,
                         float tray_capacity_g);

// What the trial doses (P controller, full storage) leave: the reported masses, the learned
// after-flow, the (error, duty) pairs the unit recorded while its controller ran: while filling,
// and on the paper pipeline also while settling after the cut (duty 0), the P controller's whole
// time response the paper trains Fuzzy-P on.
struct TrialData {
    std::vector<double> target_g, reported_g;
    float after_s = 0, after_var_s2 = 0;
    uint16_t after_n = 0;
    bool learned = false;  // after_* were learned on the unit
    std::vector<calib::Point2> fill_points;
};
// The paper's "fixed offset" on the reference: measured per controller from each one's own
// zero-offset trial doses (the paper pipeline), or the P trials' offset for all three (the
// reading this project used before; the `paper-shared-offset` row of the benchmark).
enum class OffsetRule : uint8_t { kPerController, kShared };
// The paper's reference offset (P's; with kShared every controller's) or the best pipeline's
// after-flow, and the fuzzy sets trained on the trial doses. With kPerController, Fuzzy-P's and
// the STR's offsets are left 0: their own trial doses (controller_trials_needed) run next, and
// apply_controller_trials sets them. `report` (optional) gets the figures.
void apply_trials(AppConfig& cfg, const TrialData& t, uint64_t fcm_seed, nlohmann::json* report,
                  OffsetRule rule = OffsetRule::kPerController);
// Whether Fuzzy-P and the STR need trial doses of their own after apply_trials.
bool controller_trials_needed(const AppConfig& cfg, OffsetRule rule);
// A controller's fixed offset from its own trial doses run with offset 0: the mean of what the
// unit reported over the target (what its approach and the filter's delay overshoot by), 0 when they end short.
// `report` (optional) gets the trials and the offset under "controller_trials".<controller>.
void apply_controller_trials(AppConfig& cfg, ControllerKind k, const std::vector<double>& target_g,
                             const std::vector<double>& reported_g, nlohmann::json* report);
// The trained Fuzzy-P surface in figures (the paper's Fig. 11c is linear through the middle and
// saturates at 0 and 1): duty at zero error, the error where the duty first reaches 0.95 (null:
// never), and the slope over the surface's middle (duty 0.1 to 0.9, least squares) over kp.
nlohmann::json fuzzy_surface(const FuzzySystem& fs, float kp_duty_per_g, const std::string& clustering);

// The trial doses a unit is commissioned with, from its design alone: fractions of its tray's
// capacity over the range a meal asks of it (a tenth of the tray, where the after-flow weighs
// most, to two thirds, where the fill rate does), large and small alternating so that the learned
// after-flow is not a drift of one size. Whole grams; 210, 90, 390, 150, 60 g (900 g) for a 600 g
// tray. Not the benchmark's targets: a unit is scored on sizes its commissioning never ran.
std::vector<double> design_trial_targets_g(double tray_capacity_g);

}  // namespace feeder::commission
