// Commissioning of a simulated dispenser (calibrate, identify, trial doses, fuzzy training) and
// the paper's Table 4 benchmark of the dose controllers.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/app.hpp"
#include "feeder/calib/fuzzy_train.hpp"
#include "feeder/calib/identify.hpp"
#include "feeder/commission/analysis.hpp"
#include "feeder/sim/harness.hpp"
#include "feeder/sim/sim_dispenser.hpp"

namespace feeder::sim {

// The paper's step test (full duty, no motion) plus what the best pipeline also needs: the
// belt's dead zone (slow duty sweep), grams per encoder count, the motor's own lag from the
// encoder (which the flow noise does not touch, unlike the mass) and the delay from the belt to
// the reading from a few start/stop pulses.
using commission::fit_motor_lag;
using commission::fit_transport_delay;
using commission::Identification;
Identification identify(const Scenario& s, uint64_t seed, const EstimatorConfig& cal);

struct DoseTraceRow {
    double t_s, true_g, estimate_g, duty;
};
// The STR's estimates at one instant of a dose: a1..b2, the K Eqs. 15-22 give on them (NaN:
// none) and the K the law holds (tuned, else the prior's; 0: none yet).
struct StrSnapshot {
    bool taken = false;
    double t_s = 0, a1 = 0, a2 = 0, b1 = 0, b2 = 0, k = 0, k_law = 0;
};
struct DoseOutcome {
    // STR doses: at 6.6 s (where the paper's |1 + a1 + a2| is small), at 8 s (the end of the
    // constant effort) and on the dose's last controller tick
    StrSnapshot str_at_6_6s, str_at_8s, str_at_end;
    bool finished = false;
    DoseStatus status = DoseStatus::kNone;
    FaultCode fault = FaultCode::kNone;
    double duration_s = 0;
    double reported_g = 0;  // what the dispenser says it delivered
    // truth: what left the hopper and landed (tray + pond + spilled) 2 s after done, minus the
    // same at the start: a dose of several cycles releases its full trays into the pond
    double true_delivered_g = 0;
    double error_g = 0;  // true_delivered - target
    // where the dose's time went, s: tare (and re-tare), fill (and top-ups), settle (the belt
    // stopping and the after-flow landing: after_s + settle_s), verify (waiting beyond that for
    // the estimate to be certain enough), release (a full tray tipped between cycles)
    double tare_s = 0, fill_s = 0, settle_s = 0, verify_s = 0, release_s = 0;
    // the estimator's claims against the truth: the (first) tare's error and the sigma it was
    // taken at, and the same for the reading the dose ended on (what the stated sigma is worth)
    double tare_error_g = 0, tare_sigma_g = 0, final_error_g = 0, final_sigma_g = 0, noise_g = 0;
    std::vector<DoseTraceRow> trace;
};
// Runs one dose on `d` to its end, then 2 s more for the true mass (the paper's protocol).
DoseOutcome run_dose(SimDispenser& d, const DoseCommand& cmd, double max_s = 900, bool trace = false);
// Tips the tray and waits for the release to finish.
void release_tray(SimDispenser& d);
// Table 4's second dose runs on what the first left in the hopper (the paper's partial
// storage). A hopper that cannot hold the whole second dose would score the feed that is
// missing, not the controller (two 500 g doses from a 1000 g hopper end short by the first
// one's excess), so it is topped up to the dose plus a tenth, which keeps it partial.
double second_dose_hopper_g(double left_g, double target_g);

struct CommissionOptions {
    uint64_t seed = 1;
    FitMethod paper_solver = FitMethod::kLm;
    int trial_doses = 5;
    // empty: from the unit's design (commission::design_trial_targets_g of the tray's capacity), as
    // the gateway's commissioning does; never the sizes a benchmark scores
    std::vector<double> trial_targets_g;
    // the paper pipeline's reference offset: each controller's own (the paper pipeline) or the
    // P trials' for all three (the `paper-shared-offset` sensitivity row)
    commission::OffsetRule offset_rule = commission::OffsetRule::kPerController;
    // the paper pipeline's STR: the identified model as its prior (the paper pipeline), or none
    // (the `paper-str-zero-prior` sensitivity row, this project's STR before)
    bool str_prior = true;
};
// Everything a dispenser is given before it doses on its own: calibration, identification,
// P gain (damping 1), the paper's reference offset or the best pipeline's learned after-flow,
// and fuzzy sets trained on that pipeline's P doses. `report` gets the figures.
AppConfig commission_by_harness(const Scenario& s, Pipeline p, const CommissionOptions& o, nlohmann::json* report);

struct Table4Options {
    uint64_t seed = 1;
    int runs = 4;
    bool paper = true, best = true;
    bool paper_shared_offset = true;   // with paper: the row `paper-shared-offset` too
    bool paper_str_zero_prior = true;  // with paper: the row `paper-str-zero-prior` too
    FitMethod paper_solver = FitMethod::kLm;
    std::vector<double> targets_g{100, 250, 500};  // the paper's Table 4 sizes; any others can be scored
    std::string markdown;                          // optional Table 4 in Markdown
    std::string plot_png;                          // optional Figure 12 style responses
};
nlohmann::json bench_table4(const Scenario& s, const Table4Options& o);

// The demo: commission a dispenser on `s` and dose once with each controller.
nlohmann::json demo_dose(const Scenario& s, uint64_t seed, double target_g);

}  // namespace feeder::sim
