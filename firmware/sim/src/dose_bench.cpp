// Commissioning (calibrate, identify, trial doses, fuzzy training) and the Table 4 dose benchmark.
#include "feeder/sim/dose_bench.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <stdexcept>

#include "feeder/sim/calibration_io.hpp"

namespace feeder::sim {

using nlohmann::json;

Identification identify(const Scenario& scen, uint64_t seed, const EstimatorConfig& cal) {
    Scenario s = scen;
    s.platform.motion = Motion::kStill;  // the paper's step test is run without motion
    s.faults.clear();
    const double rate = s.control_rate_hz;
    Identification id;
    {
        PlantOptions po;
        po.seed = seed;
        Plant p(s, po);
        MassEstimator est;
        est.configure(cal, Pipeline::kUncompensated);
        // baseline, then full duty
        double base = 0;
        const int nb = static_cast<int>(2 * rate);
        for (int k = 0; k < nb; ++k) base += est.step(p.tick({})).mass_g;
        base /= nb;
        std::vector<double> t, m;
        std::vector<uint32_t> enc;
        ActuatorCommand full;
        full.motor_duty = 1.0f;
        const int n = static_cast<int>(25 * rate);
        for (int k = 0; k < n; ++k) {
            const SensorSample smp = p.tick(full);
            t.push_back((k + 1) / rate);
            m.push_back(est.step(smp).mass_g - base);
            enc.push_back(smp.encoder_counts);
        }
        std::vector<double> encd(enc.begin(), enc.end());
        commission::fit_step(t, m, encd, 1.0, rate, id);
    }
    {
        // the belt's own lag from the step's encoder: counts from rest, first order
        PlantOptions po;
        po.seed = seed + 2;
        Plant p(s, po);
        std::vector<double> t, c;
        ActuatorCommand full;
        full.motor_duty = 1.0f;
        const double c0 = p.tick({}).encoder_counts;
        for (int k = 0; k < static_cast<int>(10 * rate); ++k) {
            t.push_back((k + 1) / rate);
            c.push_back(static_cast<double>(p.tick(full).encoder_counts) - c0);
        }
        id.motor_tau_s = fit_motor_lag(t, c);
        // then start/stop pulses for the delay from the belt to the reading: long enough off
        // for the belt to coast out and the last feed to land
        MassEstimator est;
        est.configure(cal, Pipeline::kUncompensated);
        for (int k = 0; k < static_cast<int>(2 * rate); ++k) est.step(p.tick({}));
        const double on_s = std::max(3.0, 6.0 * id.motor_tau_s);
        const double off_s = std::max(4.0, 8.0 * id.motor_tau_s + 2.0);
        std::vector<double> tp, mp, cp;
        std::vector<int> starts;
        const int pulses = 4;
        const int n_on = static_cast<int>(on_s * rate), n_all = static_cast<int>((on_s + off_s) * rate);
        for (int j = 0; j < pulses; ++j) {
            starts.push_back(static_cast<int>(tp.size()));
            for (int k = 0; k < n_all; ++k) {
                ActuatorCommand cmd;
                cmd.motor_duty = k < n_on ? 1.0f : 0.0f;
                const SensorSample smp = p.tick(cmd);
                tp.push_back(static_cast<double>(tp.size() + 1) / rate);
                mp.push_back(est.step(smp).mass_g);
                cp.push_back(static_cast<double>(smp.encoder_counts));
            }
        }
        starts.push_back(static_cast<int>(tp.size()));
        // counts and mass are sampled at the same tick ends: the shift between them is the
        // delay (the impact of the falling feed makes the reading lead the mass a little)
        id.transport_s = fit_transport_delay(tp, mp, cp, starts, 1.5);
    }
    {
        // dead zone: raise the duty slowly until the belt's encoder moves
        PlantOptions po;
        po.seed = seed + 1;
        Plant p(s, po);
        // raise the duty slowly until the belt's encoder moves, as the unit's profile does
        std::vector<double> duty{0.0}, enc{static_cast<double>(p.tick({}).encoder_counts)};
        const int hold = std::max(1, static_cast<int>(0.5 * rate));
        for (int step = 1; step <= 100; ++step) {
            ActuatorCommand c;
            c.motor_duty = 0.01f * step;
            const size_t first = enc.size();
            for (int k = 0; k < hold; ++k) {
                duty.push_back(0.01 * step);
                enc.push_back(static_cast<double>(p.tick(c).encoder_counts));
            }
            if (enc.back() - enc[first] >= IdentProfile::kMoveCounts) break;
        }
        id.deadzone_duty = commission::deadzone_from_ramp(duty, enc);
    }
    return id;
}

DoseOutcome run_dose(SimDispenser& d, const DoseCommand& cmd, double max_s, bool trace) {
    DoseOutcome out;
    const double rate = d.plant().scenario().control_rate_hz;
    const double tray0 = d.plant().truth().tray_g;
    const uint32_t before = d.app().dose().finished_doses();
    if (d.app().start_dose(cmd) != StartResult::kAccepted) return out;
    int ticks = 0;
    const int max_ticks = static_cast<int>(max_s * rate);
    while (ticks < max_ticks) {
        d.tick();
        ++ticks;
        if (trace)
            out.trace.push_back({ticks / rate, d.plant().truth().tray_g - tray0,
                                 d.app().estimate().mass_g - d.app().dose().journal().recent(0)->tare_g,
                                 d.command().motor_duty});
        if (d.app().dose().finished_doses() != before) break;
    }
    out.duration_s = ticks / rate;
    const JournalEntry* e = nullptr;
    // look the dose up by id: a reset may have re-created the firmware in between
    for (int i = 0; i < d.app().dose().journal().count; ++i)
        if (d.app().dose().journal().recent(i)->dose_id == cmd.dose_id) e = d.app().dose().journal().recent(i);
    if (e != nullptr) {
        out.status = static_cast<DoseStatus>(e->status);
        out.fault = static_cast<FaultCode>(e->fault);
        out.reported_g = e->delivered_mg * 1e-3;
    }
    out.finished = out.status != DoseStatus::kNone && out.status != DoseStatus::kRunning;
    // the paper's protocol: the true tray mass 2 s after the dispenser reports done
    for (int k = 0; k < static_cast<int>(2 * rate); ++k) {
        d.tick();
        if (trace)
            out.trace.push_back({(ticks + k + 1) / rate, d.plant().truth().tray_g - tray0,
                                 d.app().estimate().mass_g - (e ? e->tare_g : 0.0f), d.command().motor_duty});
    }
    out.true_delivered_g = d.plant().truth().tray_g - tray0;
    out.error_g = out.true_delivered_g - cmd.target_mg * 1e-3;
    return out;
}

double second_dose_hopper_g(double left_g, double target_g) {
    const double need_g = 1.1 * target_g;
    return left_g < need_g ? need_g : left_g;
}

void release_tray(SimDispenser& d) {
    d.app().release();
    const double rate = d.plant().scenario().control_rate_hz;
    for (int k = 0; k < static_cast<int>(10 * rate); ++k) {
        d.tick();
        if (k > 2 && !d.app().dose().busy()) break;
    }
}

namespace {

void idle(SimDispenser& d, double s) {
    const int n = static_cast<int>(s * d.plant().scenario().control_rate_hz);
    for (int k = 0; k < n; ++k) d.tick();
}

}  // namespace

AppConfig commission_by_harness(const Scenario& s, Pipeline p, const CommissionOptions& o, json* report) {
    const CalibrationResult cal = calibrate(s, o.seed, o.paper_solver);
    const Identification id = identify(s, o.seed + 17, cal.config);
    const float hz = static_cast<float>(s.control_rate_hz);
    // the tray's capacity is a property of the design
    AppConfig cfg = commission::initial_config(cal.config, id, p, hz, static_cast<float>(s.feeder.tray_capacity_g));

    // trial doses with the P controller at full storage: the paper's offset, the best
    // pipeline's after-flow, and the data the fuzzy sets are clustered from
    commission::TrialData td;
    const std::vector<double> targets =
        o.trial_targets_g.empty() ? commission::design_trial_targets_g(s.feeder.tray_capacity_g) : o.trial_targets_g;
    for (int i = 0; i < o.trial_doses; ++i) {
        const double target_g = targets[static_cast<size_t>(i) % targets.size()];
        AppConfig tcfg = cfg;
        tcfg.dose.max_duration_s = 1200.0f;
        PlantOptions po;
        po.seed = o.seed * 7919 + 101 + i;
        SimDispenser d(s, po, tcfg);
        idle(d, 10);
        DoseCommand cmd;
        cmd.dose_id = 900000 + i;
        cmd.target_mg = static_cast<int32_t>(target_g * 1000);
        cmd.controller = ControllerKind::kP;
        cmd.auto_release = false;
        const uint32_t before = d.app().dose().finished_doses();
        d.app().start_dose(cmd);
        for (int k = 0; k < static_cast<int>(900 * hz) && d.app().dose().finished_doses() == before; ++k) {
            d.tick();
            if (d.app().dose().filling())
                td.fill_points.push_back({d.app().dose().controller_error_g(), d.app().dose().controller_output()});
        }
        const JournalEntry* e = d.app().dose().last_result();
        td.target_g.push_back(target_g);
        td.reported_g.push_back(e ? e->delivered_mg * 1e-3 : 0.0);
        // learned, kept in flash: each trial starts from the configuration, as the harness's
        // units do not share a dose cycle; the last trial's learning is what is kept
        td.after_s = d.app().dose().after_s();
        td.after_n = d.app().dose().after_n();
        td.after_var_s2 = d.app().dose().after_var_s2();
        td.learned = true;
        if (p == Pipeline::kBest) {
            cfg.dose.after_s = td.after_s;
            cfg.dose.after_n = td.after_n;
            cfg.dose.after_var_s2 = td.after_var_s2;
        }
    }
    json rep;
    commission::apply_trials(cfg, td, o.seed, &rep);
    if (report != nullptr) {
        (*report)["identification"] = id.to_json();
        (*report)["calibration"] = {{"paper_cost_g2", cal.paper_fit.cost}, {"best_cost_g2", cal.best_fit.cost}};
        for (auto it = rep.begin(); it != rep.end(); ++it) (*report)[it.key()] = it.value();
    }
    return cfg;
}

namespace {

const char* controller_name(int k) { return k == 0 ? "p" : k == 1 ? "fuzzy" : "str"; }

struct Stats {
    double mae = 0, std = 0, max_abs = 0;
};
Stats stats(const std::vector<double>& e) {
    Stats s;
    if (e.empty()) return s;
    double mean = 0;
    for (double x : e) {
        s.mae += std::fabs(x);
        mean += x;
        s.max_abs = std::max(s.max_abs, std::fabs(x));
    }
    s.mae /= e.size();
    mean /= e.size();
    for (double x : e) s.std += (x - mean) * (x - mean);
    s.std = e.size() > 1 ? std::sqrt(s.std / (e.size() - 1)) : 0.0;
    return s;
}
json stats_json(const Stats& s) { return {{"mae_g", s.mae}, {"std_g", s.std}, {"max_abs_g", s.max_abs}}; }

}  // namespace

json bench_table4(const Scenario& s, const Table4Options& o) {
    json out;
    out["scenario"] = s.name;
    out["seed"] = o.seed;
    out["runs"] = o.runs;
    json pipes = json::object();
    json doses = json::array();
    json commissioning = json::object();
    const std::vector<double>& targets = o.targets_g;
    if (targets.empty()) throw std::invalid_argument("bench table4: no targets");
    struct Fig {
        std::vector<DoseTraceRow> first, second;
    };
    std::map<std::string, Fig> figs;
    for (int pi = 0; pi < 2; ++pi) {
        const Pipeline p = pi == 0 ? Pipeline::kPaper : Pipeline::kBest;
        if ((p == Pipeline::kPaper && !o.paper) || (p == Pipeline::kBest && !o.best)) continue;
        const std::string pname = pi == 0 ? "paper" : "best";
        CommissionOptions co;
        co.seed = o.seed;
        co.paper_solver = o.paper_solver;
        json rep;
        const AppConfig cfg = commission_by_harness(s, p, co, &rep);
        commissioning[pname] = rep;
        json ctrls = json::object();
        for (int k = 0; k < 3; ++k) {
            std::vector<double> e1, e2;
            double ratio_sum = 0;
            int n_ratio = 0, over = 0;
            for (double target : targets) {
                for (int r = 0; r < o.runs; ++r) {
                    PlantOptions po;
                    // the same seeds for both pipelines
                    po.seed = o.seed * 1000003ULL + k * 100000ULL + static_cast<uint64_t>(target) * 100 + r;
                    SimDispenser d(s, po, cfg);
                    idle(d, 10);
                    const bool fig = (target == targets.front() && r == 0);  // the figure's responses
                    for (int stage = 0; stage < 2; ++stage) {
                        if (stage == 1) d.plant().set_hopper(second_dose_hopper_g(d.plant().truth().hopper_g, target));
                        const double hopper_g = d.plant().truth().hopper_g;
                        DoseCommand cmd;
                        cmd.dose_id = static_cast<uint32_t>(1 + stage + 2 * (r + 100 * (k + 10 * target)));
                        cmd.target_mg = static_cast<int32_t>(target * 1000);
                        cmd.controller = static_cast<ControllerKind>(k);
                        cmd.auto_release = false;
                        DoseOutcome res = run_dose(d, cmd, 900, fig);
                        const double ratio = res.duration_s / (target / s.feeder.max_flow_g_s);
                        (stage == 0 ? e1 : e2).push_back(res.error_g);
                        ratio_sum += ratio;
                        ++n_ratio;
                        if (res.error_g > 1.0) ++over;
                        doses.push_back({{"pipeline", pname},
                                         {"controller", controller_name(k)},
                                         {"target_g", target},
                                         {"storage", stage == 0 ? "first" : "second"},
                                         {"run", r},
                                         {"error_g", res.error_g},
                                         {"reported_g", res.reported_g},
                                         {"duration_s", res.duration_s},
                                         {"time_ratio", ratio},
                                         {"hopper_start_g", hopper_g},
                                         {"status", static_cast<int>(res.status)},
                                         {"fault", fault_name(res.fault)}});
                        if (fig) {
                            auto& f = figs[pname + "/" + controller_name(k)];
                            (stage == 0 ? f.first : f.second) = std::move(res.trace);
                        }
                        if (stage == 0) release_tray(d);
                    }
                }
            }
            const Stats f = stats(e1), sc = stats(e2);
            ctrls[controller_name(k)] = {
                {"first", stats_json(f)},
                {"second", stats_json(sc)},
                {"robustness_pct", f.mae > 0 ? 100.0 * std::fabs(sc.mae - f.mae) / f.mae : 0.0},
                {"critical_mae_g", std::max(f.mae, sc.mae)},
                {"critical_std_g", std::max(f.std, sc.std)},
                {"overshoots_over_1g", over},
                {"mean_time_ratio", n_ratio ? ratio_sum / n_ratio : 0.0}};
        }
        pipes[pname] = {{"controllers", ctrls}};
    }
    out["pipelines"] = pipes;
    out["doses"] = doses;
    out["commissioning"] = commissioning;
    out["protocol"] = {
        {"targets_g", json(targets)},
        {"trial_targets_g", json(commission::design_trial_targets_g(s.feeder.tray_capacity_g))},
        {"hopper_start_g", s.feeder.hopper_capacity_g},
        {"second_dose_hopper", "what the first dose left, topped up to 1.1 x target when less"},
        {"error", "true tray mass 2 s after done minus the tray mass at the dose's start, minus the target"},
        {"robustness", "|MAE(second) - MAE(first)| / MAE(first), %"},
        {"critical", "the larger of first and second"}};

    if (!o.markdown.empty()) {
        std::ofstream md(o.markdown);
        md << "# Table 4 on " << s.name << " (" << o.runs << " runs per target, seed " << o.seed << ")\n\n";
        md << "| pipeline | controller | first MAE [g] | first SD [g] | second MAE [g] | second SD [g] | robustness "
              "[%] | critical MAE [g] | critical SD [g] | overshoots > 1 g | time ratio |\n";
        md << "|---|---|---|---|---|---|---|---|---|---|---|\n";
        for (auto& [pn, pv] : pipes.items())
            for (auto& [cn, c] : pv["controllers"].items()) {
                char line[512];
                std::snprintf(line, sizeof line,
                              "| %s | %s | %.2f | %.2f | %.2f | %.2f | %.1f | %.2f | %.2f | %d | %.2f |\n", pn.c_str(),
                              cn.c_str(), c["first"]["mae_g"].get<double>(), c["first"]["std_g"].get<double>(),
                              c["second"]["mae_g"].get<double>(), c["second"]["std_g"].get<double>(),
                              c["robustness_pct"].get<double>(), c["critical_mae_g"].get<double>(),
                              c["critical_std_g"].get<double>(), c["overshoots_over_1g"].get<int>(),
                              c["mean_time_ratio"].get<double>());
                md << line;
            }
        md << "\nThe paper (Table 4, its rig): critical MAE 0.70 g (Fuzzy-P), 1.03 g (P), 1.53 g (STR); robustness 2.9 "
              "%, 56.3 %, 18.6 %.\n";
    }
    if (!o.plot_png.empty() && !figs.empty()) {
        const std::string dir = std::filesystem::path(o.plot_png).parent_path().empty()
                                    ? std::string(".")
                                    : std::filesystem::path(o.plot_png).parent_path().string();
        const std::string base = o.plot_png + ".data";
        std::filesystem::create_directories(base);
        std::ofstream gp(base + "/fig12.gp");
        gp << "set terminal png size 1600," << 330 * static_cast<int>(figs.size()) << "\nset output '" << o.plot_png
           << "'\n"
           << "set datafile separator ','\nset grid\nset key bottom right\nset multiplot layout " << figs.size()
           << ",1 title 'Dose responses, " << targets.front() << " g (" << s.name
           << "): mass and duty, first and second dose'\n"
           << "set ylabel 'mass [g]'\nset y2label 'duty'\nset y2range [0:1.05]\nset ytics nomirror\nset y2tics\nset "
              "xlabel 't [s]'\n";
        for (auto& [name, f] : figs) {
            std::string fn = name;
            std::replace(fn.begin(), fn.end(), '/', '_');
            for (int st = 0; st < 2; ++st) {
                std::ofstream csv(base + "/" + fn + (st ? "_second" : "_first") + ".csv");
                csv << "t_s,true_g,estimate_g,duty\n";
                for (const auto& r : st ? f.second : f.first)
                    csv << r.t_s << ',' << r.true_g << ',' << r.estimate_g << ',' << r.duty << '\n';
            }
            gp << "set title '" << name << "'\nplot '" << base << "/" << fn
               << "_first.csv' every ::1 u 1:2 w l lw 2 t 'true, first', '" << base << "/" << fn
               << "_second.csv' every ::1 u 1:2 w l lw 2 t 'true, second', '" << base << "/" << fn
               << "_first.csv' every ::1 u 1:3 w l dt 2 t 'estimate, first', '" << base << "/" << fn
               << "_first.csv' every ::1 u 1:4 axes x1y2 w l lc rgb '#888888' t 'duty, first'\n";
        }
        gp << "unset multiplot\n";
        gp.close();
        const std::string cmd = "gnuplot '" + base + "/fig12.gp' 2>&1";
        if (std::system(cmd.c_str()) != 0) std::fprintf(stderr, "feeder-sim: gnuplot failed; no figure written\n");
        (void)dir;
    }
    return out;
}

json demo_dose(const Scenario& s, uint64_t seed, double target_g) {
    CommissionOptions co;
    co.seed = seed;
    json rep;
    const AppConfig cfg = commission_by_harness(s, Pipeline::kBest, co, &rep);
    json out;
    out["scenario"] = s.name;
    out["commissioning"] = {{"identification", rep["identification"]}, {"after_s", rep["after_s"]}};
    json results = json::array();
    for (int k = 0; k < 3; ++k) {
        PlantOptions po;
        po.seed = seed * 31 + k;
        SimDispenser d(s, po, cfg);
        idle(d, 10);
        DoseCommand cmd;
        cmd.dose_id = 1 + k;
        cmd.target_mg = static_cast<int32_t>(target_g * 1000);
        cmd.controller = static_cast<ControllerKind>(k);
        cmd.auto_release = false;
        const DoseOutcome r = run_dose(d, cmd);
        results.push_back({{"controller", controller_name(k)},
                           {"target_g", target_g},
                           {"reported_g", r.reported_g},
                           {"true_g", r.true_delivered_g},
                           {"error_g", r.error_g},
                           {"duration_s", r.duration_s},
                           {"status", r.status == DoseStatus::kDelivered ? "delivered" : "not delivered"},
                           {"fault", fault_name(r.fault)}});
    }
    out["doses"] = results;
    return out;
}

}  // namespace feeder::sim
