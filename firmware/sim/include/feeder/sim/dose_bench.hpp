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
#include "feeder/sim/harness.hpp"
#include "feeder/sim/sitl.hpp"

namespace feeder::sim {

// The paper's step test (full duty, no motion) plus what the best pipeline also needs: the
// belt's dead zone (slow duty sweep) and grams per encoder count.
struct Identification {
    calib::StepFit fit;
    double deadzone_duty = 0;
    double g_per_count = 0;
    nlohmann::json to_json() const;
};
Identification identify(const Scenario& s, uint64_t seed, const EstimatorConfig& cal);

struct DoseTraceRow {
    double t_s, true_g, estimate_g, duty;
};
struct DoseOutcome {
    bool finished = false;
    DoseStatus status = DoseStatus::kNone;
    FaultCode fault = FaultCode::kNone;
    double duration_s = 0;
    double reported_g = 0;       // what the dispenser says it delivered
    double true_delivered_g = 0; // truth: tray 2 s after done minus tray at the start
    double error_g = 0;          // true_delivered - target
    std::vector<DoseTraceRow> trace;
};
// Runs one dose on `d` to its end, then 2 s more for the true mass (the paper's protocol).
DoseOutcome run_dose(SimDispenser& d, const DoseCommand& cmd, double max_s = 900, bool trace = false);
// Tips the tray and waits for the release to finish.
void release_tray(SimDispenser& d);

struct CommissionOptions {
    uint64_t seed = 1;
    FitMethod paper_solver = FitMethod::kLm;
    int trial_doses = 5;
};
// Everything a dispenser is given before it doses on its own: calibration, identification,
// P gain (damping 1), the paper's reference offset or the best pipeline's learned after-flow,
// and fuzzy sets trained on that pipeline's P doses. `report` gets the figures.
AppConfig commission(const Scenario& s, Pipeline p, const CommissionOptions& o, nlohmann::json* report);

struct Table4Options {
    uint64_t seed = 1;
    int runs = 4;
    bool paper = true, best = true;
    FitMethod paper_solver = FitMethod::kLm;
    std::string markdown;  // optional Table 4 in Markdown
    std::string plot_png;  // optional Figure 12 style responses
};
nlohmann::json bench_table4(const Scenario& s, const Table4Options& o);

// The demo: commission a dispenser on `s` and dose once with each controller.
nlohmann::json demo_dose(const Scenario& s, uint64_t seed, double target_g);

}  // namespace feeder::sim
