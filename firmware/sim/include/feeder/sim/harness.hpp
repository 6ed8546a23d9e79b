// Host harness around the plant: the calibration protocol, the estimator benchmark, traces.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/calib/fit.hpp"
#include "feeder/estimator.hpp"
#include "feeder/sim/plant.hpp"
#include "feeder/sim/scenario.hpp"

namespace feeder::sim {

// The paper's protocol: known masses on the tray under the scenario's motion, at the control
// rate. Records what the firmware's feature tracker sees; the known mass is the only truth used.
struct CalibrationRecording {
    std::vector<calib::CalibRecord> records;
    double lin_offset_counts = 0, lin_counts_per_g = 1;  // mean counts against known mass
};
CalibrationRecording record_calibration(const Scenario& s, uint64_t seed,
                                        const std::vector<double>& masses_g = {0, 100, 250, 500}, double hold_s = 60.0,
                                        double settle_s = 3.0);

enum class FitMethod { kGa, kLm };
struct CalibrationResult {
    EstimatorConfig config;
    calib::FitResult paper_fit;  // with the chosen method
    calib::FitResult best_fit;
    nlohmann::json to_json() const;  // the calibration file, plus fit metadata
};
CalibrationResult calibrate(const Scenario& s, uint64_t seed, FitMethod method, const calib::GaOptions& ga = {});
// Fills config defaults that come from the firmware's own build (tick rate of its timer).
EstimatorConfig base_config(const Scenario& s);

// One evaluation run: the plant, plus every pipeline fed the very same samples.
struct TickRecord {
    double t_s, tray_g, in_flight_g, hopper_g;
    double true_pitch_rad, true_roll_rad, true_heave_m;
    SensorSample sensors;  // what the firmware saw
    float est_g[3];        // indexed by Pipeline
    float raw_g[3];
    float duty;
    bool release;
};
using Script = std::function<ActuatorCommand(Plant&, int tick)>;
std::vector<TickRecord> run_pipelines(const Scenario& s, const EstimatorConfig& cfg, const PlantOptions& po, int ticks,
                                      const Script& script);

struct EstimatorBenchOptions {
    uint64_t seed = 1;
    int eval_seeds = 3;  // evaluated on seed+1 .. seed+eval_seeds
    bool paper = true, best = true;
    FitMethod paper_method = FitMethod::kGa;
    bool compare_solvers = true;  // run both GA and LM on the paper model and report both
    calib::GaOptions ga{};
    std::string plot_png;   // optional figure of estimate against truth
    std::string trace_dir;  // optional CSV traces
};
nlohmann::json bench_estimator(const Scenario& s, const EstimatorBenchOptions& o);

void write_trace_csv(const std::string& path, const std::vector<TickRecord>& rows);

}  // namespace feeder::sim
