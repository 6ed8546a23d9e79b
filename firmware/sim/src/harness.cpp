// Calibration protocol, pipeline runs on shared samples, and the estimator benchmark of issue 2.
#include "feeder/sim/harness.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <stdexcept>

#include "feeder/commission/analysis.hpp"
#include "feeder/sim/calibration_io.hpp"

namespace feeder::sim {

using nlohmann::json;

// The best model is fitted per sample (calib::fit_best_lm's `average` = 1). Not a property of the
// unit but of the data: the converter's window is one tick and every record holds that tick's own
// motion, so per-tick residuals (white cell noise, the aliased part of the wave) are close to
// independent and the per-sample fit is plain least squares over every excitation the motion
// gave. Block means of k ticks average the motion's regressors away first, and with them what
// separates the mass-dependent terms; they would be warranted only by errors correlated over k
// ticks. Block means were measured worse on random-sea, but on both check rigs a block of 5 gave
// a lower steady error (p95 0.066 against 0.077 g, 0.065 against 0.086 g; docs/constants.md): the
// choice is the plain estimator, not one the rigs confirm, and it is not retuned on them.
constexpr int kBestFitBlock = 1;

EstimatorConfig base_config(const Scenario& s) {
    EstimatorConfig c;
    c.tick_hz = static_cast<float>(s.control_rate_hz);
    return c;
}

CalibrationRecording record_calibration(const Scenario& s, uint64_t seed, const std::vector<double>& masses,
                                        double hold_s, double settle_s) {
    PlantOptions po;
    po.seed = seed;
    Plant plant(s, po);
    const EstimatorConfig base = base_config(s);
    // the same builder the gateway feeds with a unit's recorded samples
    commission::CalibrationBuilder b(base.tick_hz, base.washout_s);
    const int hold = static_cast<int>(std::lround(hold_s * s.control_rate_hz));
    const int settle = static_cast<int>(std::lround(settle_s * s.control_rate_hz));
    for (double m : masses) {
        plant.set_tray(m);
        b.begin_mass(m, settle);  // the converter window and the hand placing the weight
        for (int k = 0; k < hold; ++k) b.add(plant.tick(ActuatorCommand{}));
    }
    const commission::CalibrationData d = b.finish(0.0);
    CalibrationRecording rec;
    rec.records = d.records;
    rec.lin_offset_counts = d.lin_offset_counts;
    rec.lin_counts_per_g = d.lin_counts_per_g;
    return rec;
}

CalibrationResult calibrate(const Scenario& s, uint64_t seed, FitMethod method, const calib::GaOptions& ga) {
    const CalibrationRecording rec = record_calibration(s, seed);
    commission::CalibrationData d;
    d.records = rec.records;
    d.held_out.assign(rec.records.size(), false);
    d.lin_offset_counts = rec.lin_offset_counts;
    d.lin_counts_per_g = rec.lin_counts_per_g;
    commission::CalibrationOptions o;
    o.paper_ga = method == FitMethod::kGa;
    o.ga = ga;
    o.best_block = kBestFitBlock;
    const commission::CalibrationFit f = commission::fit_calibration(d, base_config(s), o);
    CalibrationResult out;
    out.config = f.config;
    out.paper_fit = f.paper;
    out.best_fit = f.best;
    return out;
}

json CalibrationResult::to_json() const {
    json j = calibration_to_json(config);
    j["fit"] = {{"paper",
                 {{"cost_g2", paper_fit.cost},
                  {"seconds", paper_fit.seconds},
                  {"iterations", paper_fit.iterations},
                  {"converged", paper_fit.converged}}},
                {"best",
                 {{"cost_g2", best_fit.cost},
                  {"seconds", best_fit.seconds},
                  {"iterations", best_fit.iterations},
                  {"converged", best_fit.converged}}}};
    return j;
}

std::vector<TickRecord> run_pipelines(const Scenario& s, const EstimatorConfig& cfg, const PlantOptions& po, int ticks,
                                      const Script& script) {
    Plant plant(s, po);
    MassEstimator est[3];
    const Pipeline kinds[3] = {Pipeline::kPaper, Pipeline::kBest, Pipeline::kUncompensated};
    for (int i = 0; i < 3; ++i)
        if (!est[i].configure(cfg, kinds[i])) throw std::runtime_error("calibration rejected by the estimator");
    std::vector<TickRecord> rows;
    rows.reserve(ticks);
    for (int k = 0; k < ticks; ++k) {
        const ActuatorCommand cmd = script(plant, k);
        const SensorSample smp = plant.tick(cmd);
        TickRecord r{};
        r.t_s = plant.time_s();
        r.tray_g = plant.truth().tray_g;
        r.in_flight_g = plant.truth().in_flight_g;
        r.hopper_g = plant.truth().hopper_g;
        r.true_pitch_rad = plant.truth().pitch_rad;
        r.true_roll_rad = plant.truth().roll_rad;
        r.true_heave_m = plant.truth().heave_m;
        r.sensors = smp;
        r.duty = cmd.motor_duty;
        r.release = cmd.release;
        for (int i = 0; i < 3; ++i) {
            const MassEstimate e = est[i].step(smp);
            r.est_g[static_cast<int>(kinds[i])] = e.mass_g;
            r.raw_g[static_cast<int>(kinds[i])] = e.raw_g;
        }
        rows.push_back(r);
    }
    return rows;
}

void write_trace_csv(const std::string& path, const std::vector<TickRecord>& rows) {
    std::ofstream out(path);
    if (!out) throw std::runtime_error(path + ": cannot write trace");
    // columns 1-9 are what the figures plot; the rest: sensors, actuators, ground truth
    out << "t_s,tray_g,in_flight_g,duty,paper_g,best_g,uncompensated_g,paper_raw_g,best_raw_g,"
           "load_counts,load_new,pitch_rad,roll_rad,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,"
           "accel_x_m_s2,accel_y_m_s2,accel_z_m_s2,imu_new,encoder_counts,release,"
           "hopper_g,true_pitch_rad,true_roll_rad,true_heave_m\n";
    out.precision(9);
    for (const auto& r : rows) {
        const SensorSample& s = r.sensors;
        out << r.t_s << ',' << r.tray_g << ',' << r.in_flight_g << ',' << r.duty << ',' << r.est_g[0] << ','
            << r.est_g[1] << ',' << r.est_g[2] << ',' << r.raw_g[0] << ',' << r.raw_g[1] << ',' << s.load_counts << ','
            << s.load_new << ',' << s.pitch_rad << ',' << s.roll_rad << ',' << s.gyro_rad_s[0] << ',' << s.gyro_rad_s[1]
            << ',' << s.gyro_rad_s[2] << ',' << s.accel_m_s2[0] << ',' << s.accel_m_s2[1] << ',' << s.accel_m_s2[2]
            << ',' << s.imu_new << ',' << s.encoder_counts << ',' << r.release << ',' << r.hopper_g << ','
            << r.true_pitch_rad << ',' << r.true_roll_rad << ',' << r.true_heave_m << '\n';
    }
}

namespace {

double percentile(std::vector<double> v, double p) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    const double idx = p * (v.size() - 1);
    const size_t lo = static_cast<size_t>(std::floor(idx));
    const size_t hi = std::min(v.size() - 1, lo + 1);
    return v[lo] + (v[hi] - v[lo]) * (idx - lo);
}

const char* pipeline_name(int i) { return i == 0 ? "paper" : i == 1 ? "best" : "uncompensated"; }

// gnuplot figure like the paper's Figs. 9-10: estimate against truth for a hold, the step, the ramp
void plot(const std::string& png, const std::string& dir, const std::string& title) {
    const std::string script = dir + "/plot.gp";
    std::ofstream gp(script);
    gp << "set terminal png size 1400,1000\nset output '" << png << "'\n"
       << "set datafile separator ','\nset key top left\nset grid\nset multiplot layout 3,1 title '" << title << "'\n"
       << "set xlabel 't [s]'\nset ylabel 'mass [g]'\n"
       << "set title 'hold 100 g under motion'\n"
       << "plot '" << dir
       << "/hold100.csv' every ::1 u 1:7 w l lc rgb '#bbbbbb' t 'uncompensated', '' every ::1 u 1:5 w l lw 2 t "
          "'paper', '' every ::1 u 1:2 w l lw 3 lc rgb 'black' t 'true', '' every ::1 u 1:6 w l lw 1 lc rgb '#0072b2' "
          "t 'best'\n"
       << "set title 'step 0 -> 100 g'\n"
       << "plot '" << dir
       << "/step.csv' every ::1 u 1:7 w l lc rgb '#bbbbbb' t 'uncompensated', '' every ::1 u 1:5 w l lw 2 t 'paper', "
          "'' every ::1 u 1:2 w l lw 3 lc rgb 'black' t 'true', '' every ::1 u 1:6 w l lw 1 lc rgb '#0072b2' t 'best'\n"
       << "set title 'ramp from the belt, about 3 g/s'\n"
       << "plot '" << dir
       << "/ramp.csv' every ::1 u 1:7 w l lc rgb '#bbbbbb' t 'uncompensated', '' every ::1 u 1:5 w l lw 2 t 'paper', "
          "'' every ::1 u 1:2 w l lw 3 lc rgb 'black' t 'true', '' every ::1 u 1:6 w l lw 1 lc rgb '#0072b2' t 'best'\n"
       << "unset multiplot\n";
    gp.close();
    const std::string cmd = "gnuplot '" + script + "' 2>&1";
    if (std::system(cmd.c_str()) != 0) std::fprintf(stderr, "feeder-sim: gnuplot failed; no figure written\n");
}

}  // namespace

json bench_estimator(const Scenario& s, const EstimatorBenchOptions& o) {
    json out;
    out["scenario"] = s.name;
    out["seed"] = o.seed;
    const double rate = s.control_rate_hz;
    const int hold_ticks = static_cast<int>(std::lround(120.0 * rate));
    const int drop_ticks = static_cast<int>(std::lround(30.0 * rate));

    // calibration on the bench seed; evaluation on other seeds (other phases, biases, noise)
    const CalibrationRecording rec = record_calibration(s, o.seed);
    EstimatorConfig cfg = base_config(s);
    cfg.lin_offset_counts = static_cast<float>(rec.lin_offset_counts);
    cfg.lin_counts_per_g = static_cast<float>(rec.lin_counts_per_g);
    const auto p0 = calib::paper_initial_guess(rec.records);
    json calj;
    calib::FitResult paper_fit;
    calib::FitResult ga, lm;
    if (o.compare_solvers || o.paper_method == FitMethod::kGa) ga = calib::fit_paper_ga(rec.records, p0, o.ga);
    if (o.compare_solvers || o.paper_method == FitMethod::kLm) lm = calib::fit_paper_lm(rec.records, p0);
    if (!ga.coeffs.empty()) calj["ga"] = {{"cost", ga.cost}, {"seconds", ga.seconds}, {"generations", ga.iterations}};
    if (!lm.coeffs.empty()) calj["lm"] = {{"cost", lm.cost}, {"seconds", lm.seconds}, {"iterations", lm.iterations}};
    if (!ga.coeffs.empty() && !lm.coeffs.empty()) {
        calj["lm_speedup"] = lm.seconds > 0 ? ga.seconds / lm.seconds : 0.0;
        calj["lm_cost_le_ga"] = lm.cost <= ga.cost * (1 + 1e-9);
    }
    // the paper pipeline uses the paper's own solver (GA) unless told otherwise
    paper_fit = (o.paper_method == FitMethod::kGa) ? ga : lm;
    for (int i = 0; i < kPaperCoeffs; ++i) cfg.paper_c[i] = static_cast<float>(paper_fit.coeffs[i]);
    const auto b0 = calib::best_initial_guess(rec.records);
    const calib::FitResult best_fit = calib::fit_best_lm(rec.records, b0, {}, kBestFitBlock);
    for (int i = 0; i < kBestCoeffs; ++i) cfg.best_p[i] = static_cast<float>(best_fit.coeffs[i]);
    cfg.noise_g = static_cast<float>(std::max(0.05, std::sqrt(best_fit.cost)));
    calj["best_lm"] = {{"cost", best_fit.cost}, {"seconds", best_fit.seconds}, {"iterations", best_fit.iterations}};
    calj["paper_pipeline_solver"] = o.paper_method == FitMethod::kGa ? "ga" : "lm";
    out["calibration"] = calj;
    out["calibration_file"] = calibration_to_json(cfg);

    const std::vector<double> masses = {0, 50, 100, 175, 250, 400, 500};
    std::vector<double> pooled[3];
    json per_mass[3] = {json::array(), json::array(), json::array()};
    std::vector<TickRecord> example_hold;
    for (double m : masses) {
        std::vector<double> errs[3];
        for (int k = 1; k <= o.eval_seeds; ++k) {
            PlantOptions po;
            po.seed = o.seed + 1000 * k + static_cast<uint64_t>(m);
            po.tray_g = m;
            const auto rows = run_pipelines(s, cfg, po, hold_ticks, [](Plant&, int) { return ActuatorCommand{}; });
            for (int t = drop_ticks; t < hold_ticks; ++t)
                for (int i = 0; i < 3; ++i) errs[i].push_back(rows[t].est_g[i] - rows[t].tray_g);
            if (m == 100 && k == 1) example_hold = rows;
        }
        for (int i = 0; i < 3; ++i) {
            std::vector<double> a;
            double bias = 0;
            for (double e : errs[i]) {
                a.push_back(std::fabs(e));
                bias += e;
            }
            bias /= std::max<size_t>(1, errs[i].size());
            per_mass[i].push_back({{"mass_g", m},
                                   {"p95_abs_error_g", percentile(a, 0.95)},
                                   {"max_abs_error_g", a.empty() ? 0 : *std::max_element(a.begin(), a.end())},
                                   {"bias_g", bias}});
            pooled[i].insert(pooled[i].end(), a.begin(), a.end());
        }
    }

    // step 0 -> 100 g placed at once after 30 s
    const int step_at = static_cast<int>(std::lround(30.0 * rate));
    double step_delay[3] = {0, 0, 0};
    std::vector<TickRecord> step_rows;
    {
        double sum_delay[3] = {0, 0, 0};
        bool reached_all[3] = {true, true, true};
        for (int k = 1; k <= o.eval_seeds; ++k) {
            PlantOptions po;
            po.seed = o.seed + 7000 + k;
            const auto rows = run_pipelines(s, cfg, po, step_at + static_cast<int>(30 * rate), [&](Plant& p, int t) {
                if (t == step_at) p.place_mass(100.0);
                return ActuatorCommand{};
            });
            const double t_jump = rows[step_at].t_s - 1.0 / rate;  // placed at the start of that tick
            for (int i = 0; i < 3; ++i) {
                double d = -1;
                for (size_t t = step_at; t < rows.size(); ++t)
                    if (rows[t].est_g[i] >= 50.0) {
                        d = rows[t].t_s - t_jump;
                        break;
                    }
                if (d < 0) reached_all[i] = false;
                sum_delay[i] += d < 0 ? 30.0 : d;
            }
            if (k == 1) step_rows = rows;
        }
        for (int i = 0; i < 3; ++i) step_delay[i] = reached_all[i] ? sum_delay[i] / o.eval_seeds : -1;
    }

    // ramp: the belt fills the empty tray at about 3 g/s for 40 s
    double ramp_lag[3] = {0, 0, 0};
    std::vector<TickRecord> ramp_rows;
    {
        const Feeder& fd = s.feeder;
        const double gain = fd.max_flow_g_s * (1.0 - fd.hopper_gain_drop);  // full hopper
        const double speed = std::min(1.0, 3.0 / gain);
        const float duty = static_cast<float>(fd.deadzone_duty + (1.0 - fd.deadzone_duty) * speed);
        const int start = static_cast<int>(std::lround(20.0 * rate));
        const int stop = start + static_cast<int>(std::lround(40.0 * rate));
        double sum[3] = {0, 0, 0};
        int n = 0;
        for (int k = 1; k <= o.eval_seeds; ++k) {
            PlantOptions po;
            po.seed = o.seed + 9000 + k;
            const auto rows = run_pipelines(s, cfg, po, stop + static_cast<int>(20 * rate), [&](Plant&, int t) {
                ActuatorCommand c;
                c.motor_duty = (t >= start && t < stop) ? duty : 0.0f;
                return c;
            });
            // skip the belt's start-up and the first fall: the lag is a property of the ramp itself
            for (int t = start + static_cast<int>(std::lround(3.0 * rate)); t < stop; ++t) {
                for (int i = 0; i < 3; ++i) sum[i] += rows[t].tray_g - rows[t].est_g[i];
                ++n;
            }
            if (k == 1) ramp_rows = rows;
        }
        for (int i = 0; i < 3; ++i) ramp_lag[i] = sum[i] / std::max(1, n);
    }

    json pipes;
    for (int i = 0; i < 3; ++i) {
        if (i == 0 && !o.paper) continue;
        if (i == 1 && !o.best) continue;
        pipes[pipeline_name(i)] = {
            {"steady_p95_abs_error_g", percentile(pooled[i], 0.95)},
            {"steady_max_abs_error_g", pooled[i].empty() ? 0 : *std::max_element(pooled[i].begin(), pooled[i].end())},
            {"step_delay_s", step_delay[i]},
            {"ramp_lag_g", ramp_lag[i]},
            {"per_mass", per_mass[i]}};
    }
    out["pipelines"] = pipes;
    out["protocol"] = {{"eval_seeds", o.eval_seeds},
                       {"hold_s", 120},
                       {"dropped_s", 30},
                       {"masses_g", masses},
                       {"step", "0 -> 100 g at t = 30 s"},
                       {"ramp", "belt duty for about 3 g/s at a full hopper, 40 s, first 3 s skipped"}};

    if (!o.trace_dir.empty() || !o.plot_png.empty()) {
        std::string dir = o.trace_dir;
        if (dir.empty()) {
            char tmpl[] = "/tmp/feeder-bench-XXXXXX";
            const char* d = mkdtemp(tmpl);
            if (d == nullptr) throw std::runtime_error("cannot create a temporary folder for the figure");
            dir = d;
        }
        std::error_code ec;
        std::filesystem::create_directories(dir, ec);
        if (ec) throw std::runtime_error(dir + ": cannot create folder: " + ec.message());
        write_trace_csv(dir + "/hold100.csv", example_hold);
        write_trace_csv(dir + "/step.csv", step_rows);
        write_trace_csv(dir + "/ramp.csv", ramp_rows);
        if (!o.plot_png.empty()) plot(o.plot_png, dir, "estimator on " + s.name);
    }
    return out;
}

}  // namespace feeder::sim
