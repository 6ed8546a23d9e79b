// feeder-sim: the simulated rig on the command line (calibrate, benchmark, trace, dose).
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>

#include <CLI/CLI.hpp>

#include "feeder/calib/fuzzy_train.hpp"
#include "feeder/sim/calibration_io.hpp"
#include "feeder/sim/commission_bench.hpp"
#include "feeder/sim/dose_bench.hpp"
#include "feeder/sim/harness.hpp"
#include "feeder/sim/scenario.hpp"

using namespace feeder;
using namespace feeder::sim;

namespace {

// Exit codes: 0 ok, 1 runtime failure, 2 bad input (scenario, calibration, arguments).
constexpr int kBadInput = 2;

bool write_json(const std::string& path, const nlohmann::json& j) {
    if (path.empty() || path == "-") {
        std::cout << j.dump(2) << "\n";
        return true;
    }
    const std::string tmp = path + ".tmp";
    {
        std::ofstream out(tmp, std::ios::trunc);
        if (!out) return false;
        out << j.dump(2) << "\n";
        if (!out) return false;
    }
    return std::rename(tmp.c_str(), path.c_str()) == 0;
}

// Writes JSON (atomically) or says which file could not be written; returns the exit code.
int emit(const std::string& path, const nlohmann::json& j) {
    if (write_json(path, j)) return 0;
    std::cerr << "feeder-sim: cannot write " << path << "\n";
    return 1;
}

FitMethod parse_method(const std::string& m) { return m == "lm" ? FitMethod::kLm : FitMethod::kGa; }

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"feeder-sim: plant simulator of a wave-proof feed dispenser (scenario files: feeder-scenario/1)"};
    app.require_subcommand(1);

    std::string scenario_path, out_path, json_path, method = "lm", pipeline = "both", plot_png, trace_path;
    uint64_t seed = 1;
    double seconds = 100.0, duty = 0.5;
    int eval_seeds = 3, population = 800, generations = 10000;

    auto* check = app.add_subcommand("check", "Validate a scenario file");
    check->add_option("--scenario", scenario_path, "scenario JSON")->required();

    auto* trace = app.add_subcommand("trace", "Run the plant at a fixed duty and write the per-tick CSV trace");
    trace->add_option("--scenario", scenario_path, "scenario JSON")->required();
    trace->add_option("--seed", seed, "random seed");
    trace->add_option("--seconds", seconds, "simulated time")->check(CLI::PositiveNumber);
    trace->add_option("--duty", duty, "belt motor duty [0, 1]")->check(CLI::Range(0.0, 1.0));
    trace->add_option("--calibration", out_path, "calibration JSON for the estimators (default: calibrate first)");
    trace->add_option("--trace", trace_path, "CSV output")->required();

    auto* cal = app.add_subcommand("calibrate", "Record known masses under motion and fit the estimators");
    cal->add_option("--scenario", scenario_path, "scenario JSON")->required();
    cal->add_option("--method", method, "solver for the paper model: ga or lm")->check(CLI::IsMember({"ga", "lm"}));
    cal->add_option("--seed", seed, "random seed of the recording and the GA");
    cal->add_option("--population", population, "GA population")->check(CLI::PositiveNumber);
    cal->add_option("--generations", generations, "GA generation limit")->check(CLI::PositiveNumber);
    cal->add_option("--out", out_path, "calibration JSON to write")->required();

    auto* bench = app.add_subcommand("bench", "Benchmarks (JSON)");
    bench->require_subcommand(1);
    auto* best = bench->add_subcommand("estimator", "Steady error, step delay and ramp lag of the estimators");
    best->add_option("--scenario", scenario_path, "scenario JSON")->required();
    best->add_option("--pipeline", pipeline, "paper, best or both")->check(CLI::IsMember({"paper", "best", "both"}));
    best->add_option("--seed", seed, "calibration seed; evaluation uses other seeds");
    best->add_option("--eval-seeds", eval_seeds, "evaluation runs per case")->check(CLI::Range(1, 50));
    best->add_option("--paper-solver", method, "solver for the paper pipeline's coefficients")
        ->check(CLI::IsMember({"ga", "lm"}));
    best->add_option("--population", population, "GA population")->check(CLI::PositiveNumber);
    best->add_option("--generations", generations, "GA generation limit")->check(CLI::PositiveNumber);
    best->add_option("--json", json_path, "output JSON (default: stdout)");
    best->add_option("--plot", plot_png, "PNG of estimate against truth (gnuplot)");
    best->add_option("--trace-dir", trace_path, "folder for the CSV traces behind the figure");
    int runs = 4;
    std::string markdown;
    auto* t4 = bench->add_subcommand(
        "table4", "The paper's Table 4: P, Fuzzy-P and STR doses of 100/250/500 g (or --targets), first and second");
    t4->add_option("--scenario", scenario_path, "scenario JSON")->required();
    t4->add_option("--pipeline", pipeline, "paper, best or both")->check(CLI::IsMember({"paper", "best", "both"}));
    t4->add_option("--runs", runs, "runs per controller and target")->check(CLI::Range(1, 200));
    t4->add_option("--seed", seed, "random seed");
    t4->add_option("--paper-solver", method, "solver of the paper model's coefficients: ga or lm (same cost)")
        ->check(CLI::IsMember({"ga", "lm"}));
    std::vector<double> t4_targets{100, 250, 500};
    t4->add_option("--targets", t4_targets, "dose sizes to score, g (default the paper's 100,250,500)")
        ->delimiter(',')
        ->check(CLI::Range(1.0, 2000.0));
    t4->add_option("--json", json_path, "output JSON (default: stdout)");
    t4->add_option("--markdown", markdown, "Table 4 in Markdown");
    t4->add_option("--plot", plot_png, "PNG of 100 g dose responses (gnuplot)");

    int commission_doses = 10;
    auto* bc = bench->add_subcommand(
        "commission", "A blank unit commissioned over its registers by the gateway's procedure, against the harness");
    bc->add_option("--scenario", scenario_path, "scenario JSON")->required();
    bc->add_option("--seed", seed, "random seed (plant and commissioning)");
    bc->add_option("--doses", commission_doses, "evaluation doses after commissioning (25 g and 100 g)")
        ->check(CLI::Range(2, 100));
    bc->add_option("--json", json_path, "output JSON (default: stdout)");

    auto* ident = app.add_subcommand("identify",
                                     "The step test (full duty, no motion): K and T of K/(s(Ts+1)), P gain, dead zone");
    ident->add_option("--scenario", scenario_path, "scenario JSON")->required();
    ident->add_option("--seed", seed, "random seed");
    ident->add_option("--json", json_path, "output JSON (default: stdout)");

    auto* fz = app.add_subcommand("train-fuzzy",
                                  "Fuzzy-P sets by Fuzzy C-Means on P-controller doses; JSON and fuzzylite FLL");
    fz->add_option("--scenario", scenario_path, "scenario JSON")->required();
    fz->add_option("--pipeline", pipeline, "whose P doses: paper or best")->check(CLI::IsMember({"paper", "best"}));
    fz->add_option("--seed", seed, "random seed");
    fz->add_option("--out", out_path, "FIS JSON to write (the FLL goes beside it, .fll)")->required();

    double target_g = 100.0;
    auto* demo = app.add_subcommand("demo", "Commission a simulated dispenser and dose with each controller");
    demo->add_option("--scenario", scenario_path, "scenario JSON")->required();
    demo->add_option("--seed", seed, "random seed");
    demo->add_option("--target", target_g, "dose in grams")->check(CLI::Range(1.0, 5000.0));
    bool bench_method_given = false;
    best->callback([&] { bench_method_given = best->count("--paper-solver") > 0; });

    CLI11_PARSE(app, argc, argv);

    Scenario sc;
    try {
        sc = load_scenario(scenario_path);
    } catch (const ScenarioError& e) {
        std::cerr << "feeder-sim: bad scenario: " << e.what() << "\n";
        return kBadInput;
    }

    try {
        if (check->parsed()) {
            std::cout << sc.name << ": ok\n";
            return 0;
        }
        calib::GaOptions ga;
        ga.population = population;
        ga.max_generations = generations;
        ga.seed = seed;
        if (cal->parsed()) {
            const CalibrationResult r = calibrate(sc, seed, parse_method(method), ga);
            save_calibration(out_path, r.to_json());
            std::cerr << "feeder-sim: calibration written to " << out_path << " (paper " << method << " cost "
                      << r.paper_fit.cost << " g^2 in " << r.paper_fit.seconds << " s; best cost " << r.best_fit.cost
                      << " g^2 in " << r.best_fit.seconds << " s)\n";
            return 0;
        }
        if (trace->parsed()) {
            EstimatorConfig cfg;
            if (!out_path.empty())
                cfg = load_calibration(out_path);
            else
                cfg = calibrate(sc, seed, FitMethod::kLm, ga).config;
            PlantOptions po;
            po.seed = seed;
            const int ticks = static_cast<int>(seconds * sc.control_rate_hz);
            const float d = static_cast<float>(duty);
            const auto rows = run_pipelines(sc, cfg, po, ticks, [d](Plant&, int) {
                ActuatorCommand c;
                c.motor_duty = d;
                return c;
            });
            write_trace_csv(trace_path, rows);
            return 0;
        }
        if (bc->parsed()) {
            CommissionBenchOptions o;
            o.seed = seed;
            o.doses = commission_doses;
            return emit(json_path, bench_commission(sc, o));
        }
        if (t4->parsed()) {
            Table4Options o;
            o.seed = seed;
            o.runs = runs;
            o.paper = pipeline != "best";
            o.best = pipeline != "paper";
            o.paper_solver = parse_method(method);
            o.markdown = markdown;
            o.plot_png = plot_png;
            o.targets_g = t4_targets;
            const auto j = bench_table4(sc, o);
            return emit(json_path, j);
        }
        if (ident->parsed()) {
            const CalibrationResult cal = calibrate(sc, seed, FitMethod::kLm, ga);
            const Identification id = identify(sc, seed, cal.config);
            nlohmann::json j = id.to_json();
            j["scenario"] = sc.name;
            return emit(json_path, j);
        }
        if (fz->parsed()) {
            CommissionOptions co;
            co.seed = seed;
            nlohmann::json rep;
            const AppConfig cfg =
                commission_by_harness(sc, pipeline == "paper" ? Pipeline::kPaper : Pipeline::kBest, co, &rep);
            nlohmann::json j;
            j["schema"] = "feeder-fuzzy/1";
            j["scenario"] = sc.name;
            j["pipeline"] = pipeline == "paper" ? "paper" : "best";
            j["training_points"] = rep["fuzzy_training_points"];
            j["system"] = cfg.dose.controllers[1].fuzzy;
            std::string fll_path = out_path;
            const auto dot = fll_path.rfind(".json");
            fll_path = (dot != std::string::npos ? fll_path.substr(0, dot) : fll_path) + ".fll";
            if (!write_json(out_path, j)) {
                std::cerr << "feeder-sim: cannot write " << out_path << "\n";
                return 1;
            }
            std::ofstream fll(fll_path);
            fll << calib::to_fll(cfg.dose.controllers[1].fuzzy);
            if (!fll) {
                std::cerr << "feeder-sim: cannot write " << fll_path << "\n";
                return 1;
            }
            std::cerr << "feeder-sim: fuzzy system written to " << out_path << " and " << fll_path << "\n";
            return 0;
        }
        if (demo->parsed()) {
            std::cerr << "feeder-sim: commissioning a simulated dispenser on " << sc.name
                      << " (calibration, step test, trial doses), then one dose per controller...\n";
            const auto j = demo_dose(sc, seed, target_g);
            std::cout << j.dump(2) << "\n";
            std::cout << "\nResult on " << sc.name << ":\n";
            for (const auto& d : j["doses"]) {
                char line[256];
                std::snprintf(
                    line, sizeof line,
                    "  %-6s target %.1f g  delivered %.2f g (dispenser says %.2f g)  error %+.2f g  in %.1f s  %s\n",
                    d["controller"].get<std::string>().c_str(), d["target_g"].get<double>(), d["true_g"].get<double>(),
                    d["reported_g"].get<double>(), d["error_g"].get<double>(), d["duration_s"].get<double>(),
                    d["status"].get<std::string>().c_str());
                std::cout << line;
            }
            return 0;
        }
        if (best->parsed()) {
            EstimatorBenchOptions o;
            o.seed = seed;
            o.eval_seeds = eval_seeds;
            o.paper = pipeline != "best";
            o.best = pipeline != "paper";
            o.paper_method = bench_method_given ? parse_method(method) : FitMethod::kGa;
            o.ga = ga;
            o.plot_png = plot_png;
            o.trace_dir = trace_path;
            const auto j = bench_estimator(sc, o);
            return emit(json_path, j);
        }
    } catch (const CalibrationError& e) {
        std::cerr << "feeder-sim: bad calibration: " << e.what() << "\n";
        return kBadInput;
    } catch (const std::exception& e) {
        std::cerr << "feeder-sim: " << e.what() << "\n";
        return 1;
    }
    return 0;
}
