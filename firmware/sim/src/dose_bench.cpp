// Commissioning (calibrate, identify, trial doses, fuzzy training) and the Table 4 dose benchmark.
#include "feeder/sim/dose_bench.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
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

namespace {

// The feed that has left the hopper and landed: on the tray, in the pond (released with a full
// tray between the cycles of a large dose, or fallen past the tipped tray) or spilled over a full
// tray's rim. The tray alone would score a dose of several cycles by its last cycle only, and a
// dose whose tray overflowed by less than it delivered; a release moves feed from the tray to the
// pond and leaves this sum unchanged. Feed still in flight is not counted: 2 s after the belt
// stopped it has landed (its fall takes tenths of a second).
double landed_g(const Truth& t) { return t.tray_g + t.pond_g + t.spilled_g; }

}  // namespace

DoseOutcome run_dose(SimDispenser& d, const DoseCommand& cmd, double max_s, bool trace) {
    DoseOutcome out;
    const double rate = d.plant().scenario().control_rate_hz;
    const double landed0 = landed_g(d.plant().truth());
    const uint32_t before = d.app().dose().finished_doses();
    if (d.app().start_dose(cmd) != StartResult::kAccepted) return out;
    int ticks = 0;
    const int max_ticks = static_cast<int>(max_s * rate);
    const bool str = cmd.controller == ControllerKind::kStr;
    const uint32_t at_6_6 = static_cast<uint32_t>(std::lround(6.6 * rate)),
                   at_8 = static_cast<uint32_t>(std::lround(8 * rate));
    int settle_ticks = 0;  // ticks in the current settle (the cycle's own count is private)
    bool tared = false;
    while (ticks < max_ticks) {
        const bool in_tare = d.app().dose().state() == DoseState::kTare;
        d.tick();
        ++ticks;
        {
            const DoseCycle& dc = d.app().dose();
            // the cycle decides on this tick's estimate: the tare when it leaves the tare, the
            // final reading when it finishes
            const MassEstimate& est = d.app().estimate();
            if (in_tare && !tared && dc.state() != DoseState::kTare) {
                tared = true;
                out.tare_error_g = est.mass_g - d.plant().truth().tray_g;
                out.tare_sigma_g = est.sigma_g;
                out.noise_g = est.noise_g;
            }
            if (dc.finished_doses() != before) {
                out.final_error_g = est.mass_g - d.plant().truth().tray_g;
                out.final_sigma_g = est.sigma_g;
            }
            const double dt = 1.0 / rate;
            switch (dc.state()) {
                case DoseState::kTare:
                case DoseState::kRetare: out.tare_s += dt; break;
                case DoseState::kFill: out.fill_s += dt; break;
                case DoseState::kSettle:
                    ++settle_ticks;
                    (settle_ticks / rate <= dc.after_s() + dc.config().settle_s ? out.settle_s : out.verify_s) += dt;
                    break;
                case DoseState::kRelease: out.release_s += dt; break;
                default: break;
            }
            if (dc.state() != DoseState::kSettle) settle_ticks = 0;
        }
        if (str && d.app().dose().filling()) {
            const DoseController& c = d.app().dose().controller();
            StrSnapshot snap;
            snap.taken = true;
            snap.t_s = c.ticks() / rate;
            snap.a1 = c.a1();
            snap.a2 = c.a2();
            snap.b1 = c.b1();
            snap.b2 = c.b2();
            snap.k = str_gain(c.a1(), c.a2(), c.b1(), c.b2());
            snap.k_law = c.gain();
            if (c.ticks() == at_6_6) out.str_at_6_6s = snap;
            if (c.ticks() == at_8) out.str_at_8s = snap;
            out.str_at_end = snap;
        }
        if (trace)
            out.trace.push_back({ticks / rate, landed_g(d.plant().truth()) - landed0,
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
            out.trace.push_back({(ticks + k + 1) / rate, landed_g(d.plant().truth()) - landed0,
                                 d.app().estimate().mass_g - (e ? e->tare_g : 0.0f), d.command().motor_duty});
    }
    out.true_delivered_g = landed_g(d.plant().truth()) - landed0;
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

namespace {

// Trial doses with controller `k` at full storage, each from a fresh unit with `cfg` (the
// harness's units do not share a dose cycle); the reported masses into `reported_g`. With
// `points`, the (error, duty) pairs of every tick the controller ran (on the paper pipeline also
// the settling after the cut), and with `td` the after-flow the last one learned.
void run_trials(const Scenario& s, const AppConfig& cfg, ControllerKind k, const std::vector<double>& targets,
                uint64_t seed_base, uint32_t id_base, std::vector<double>& reported_g, commission::TrialData* td) {
    const float hz = static_cast<float>(s.control_rate_hz);
    for (size_t i = 0; i < targets.size(); ++i) {
        const double target_g = targets[i];
        AppConfig tcfg = cfg;
        tcfg.dose.max_duration_s = 1200.0f;
        PlantOptions po;
        po.seed = seed_base + i;
        SimDispenser d(s, po, tcfg);
        idle(d, 10);
        DoseCommand cmd;
        cmd.dose_id = id_base + static_cast<uint32_t>(i);
        cmd.target_mg = static_cast<int32_t>(target_g * 1000);
        cmd.controller = k;
        cmd.auto_release = false;
        const uint32_t before = d.app().dose().finished_doses();
        d.app().start_dose(cmd);
        for (int t = 0; t < static_cast<int>(900 * hz) && d.app().dose().finished_doses() == before; ++t) {
            d.tick();
            // the best pipeline trains on its fill ticks; the paper pipeline on every tick its
            // controller ran (DoseCycle records the settle after the cut for it)
            const bool take =
                cfg.pipeline == Pipeline::kBest ? d.app().dose().filling() : d.app().dose().controller_ran();
            if (td != nullptr && take)
                td->fill_points.push_back({d.app().dose().controller_error_g(), d.app().dose().controller_output()});
        }
        const JournalEntry* e = d.app().dose().last_result();
        reported_g.push_back(e ? e->delivered_mg * 1e-3 : 0.0);
        if (td != nullptr) {
            td->target_g.push_back(target_g);
            // learned, kept in flash: the last trial's learning is what is kept
            td->after_s = d.app().dose().after_s();
            td->after_n = d.app().dose().after_n();
            td->after_var_s2 = d.app().dose().after_var_s2();
            td->learned = true;
        }
    }
}

}  // namespace

AppConfig commission_by_harness(const Scenario& s, Pipeline p, const CommissionOptions& o, json* report) {
    const CalibrationResult cal = calibrate(s, o.seed, o.paper_solver);
    const Identification id = identify(s, o.seed + 17, cal.config);
    const float hz = static_cast<float>(s.control_rate_hz);
    // the tray's capacity is a property of the design
    AppConfig cfg = commission::initial_config(cal.config, id, p, hz, static_cast<float>(s.feeder.tray_capacity_g));
    if (!o.str_prior) commission::set_str_zero_prior(cfg);

    // trial doses with the P controller at full storage: the paper's offset, the best
    // pipeline's after-flow, and the data the fuzzy sets are clustered from
    commission::TrialData td;
    const std::vector<double> design =
        o.trial_targets_g.empty() ? commission::design_trial_targets_g(s.feeder.tray_capacity_g) : o.trial_targets_g;
    std::vector<double> targets;
    for (int i = 0; i < o.trial_doses; ++i) targets.push_back(design[static_cast<size_t>(i) % design.size()]);
    if (p == Pipeline::kBest) {
        // the best pipeline's after-flow is learned dose by dose, carried from trial to trial
        for (size_t i = 0; i < targets.size(); ++i) {
            std::vector<double> rep1;
            run_trials(s, cfg, ControllerKind::kP, {targets[i]}, o.seed * 7919 + 101 + i,
                       900000 + static_cast<uint32_t>(i), rep1, &td);
            td.reported_g.push_back(rep1.front());
            cfg.dose.after_s = td.after_s;
            cfg.dose.after_n = td.after_n;
            cfg.dose.after_var_s2 = td.after_var_s2;
        }
    } else {
        run_trials(s, cfg, ControllerKind::kP, targets, o.seed * 7919 + 101, 900000, td.reported_g, &td);
    }
    json rep;
    commission::apply_trials(cfg, td, o.seed, &rep, o.offset_rule);
    if (commission::controller_trials_needed(cfg, o.offset_rule)) {
        // the paper's fixed offset for Fuzzy-P and the STR: each from its own trial doses, run
        // with offset 0 on the trained configuration (the same design sizes, other plant seeds)
        for (const ControllerKind k : {ControllerKind::kFuzzy, ControllerKind::kStr}) {
            std::vector<double> reported;
            run_trials(s, cfg, k, targets, o.seed * 7919 + 101 + 1000 * static_cast<uint64_t>(k), 900000, reported,
                       nullptr);
            commission::apply_controller_trials(cfg, k, targets, reported, &rep);
        }
    }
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

// The bootstrap's own seed, fixed: the interval is a property of the runs, and the same runs
// give the same interval whatever seed drew them (so two seeds' intervals differ by their data).
constexpr uint64_t kBootstrapSeed = 20240915;
constexpr int kBootstrapResamples = 2000;

// The 95 % percentile-bootstrap interval of MAE(second) - MAE(first): runs (a first dose and
// the second on the same unit, e1[i] and e2[i]) resampled with replacement within their stratum
// (the target), as the paper's design fixes the count per target. Raw engine bits, not a
// std distribution, so the figures are the same with any standard library.
std::array<double, 2> bootstrap_mae_diff_ci95(const std::vector<double>& e1, const std::vector<double>& e2,
                                              const std::vector<int>& stratum) {
    if (e1.empty() || e1.size() != e2.size() || e1.size() != stratum.size()) return {0.0, 0.0};
    std::map<int, std::vector<size_t>> by;
    for (size_t i = 0; i < stratum.size(); ++i) by[stratum[i]].push_back(i);
    std::mt19937_64 rng(kBootstrapSeed);
    const int kResamples = kBootstrapResamples;
    std::vector<double> d;
    d.reserve(kResamples);
    for (int b = 0; b < kResamples; ++b) {
        double s1 = 0, s2 = 0;
        for (const auto& [k, idx] : by) {
            for (size_t j = 0; j < idx.size(); ++j) {
                const size_t pick = idx[static_cast<size_t>(rng() % idx.size())];
                s1 += std::fabs(e1[pick]);
                s2 += std::fabs(e2[pick]);
            }
        }
        d.push_back((s2 - s1) / static_cast<double>(e1.size()));
    }
    std::sort(d.begin(), d.end());
    return {d[static_cast<size_t>(0.025 * (kResamples - 1))], d[static_cast<size_t>(0.975 * (kResamples - 1))]};
}

json finite_or_null(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

json snapshot_json(const StrSnapshot& x) {
    if (!x.taken) return nullptr;  // the dose ended before
    return {{"t_s", x.t_s},    {"a1", x.a1}, {"a2", x.a2}, {"b1", x.b1}, {"b2", x.b2}, {"k", finite_or_null(x.k)},
            {"k_law", x.k_law}};
}

double median(std::vector<double> v) {
    if (v.empty()) return NAN;
    std::sort(v.begin(), v.end());
    const size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// The STR's logged estimates summarised over its doses (medians; each dose's own under
// doses[].str_parameters) and the checks the paper's text implies, as counts of doses.
json str_parameters_json(const std::vector<std::array<StrSnapshot, 3>>& log, const StrParams& st) {
    json out;
    const double k_model = str_gain(st.theta0[0], st.theta0[1], st.theta0[2], st.theta0[3]);
    const bool prior = std::isfinite(k_model) && k_model > 0;
    out["summary"] = "median over the STR's doses (both storages, every target and run); per dose in doses[]";
    out["prior"] = {
        {"theta0_a1_a2_b1_b2", {st.theta0[0], st.theta0[1], st.theta0[2], st.theta0[3]}},
        {"k_model", prior ? json(k_model) : json(nullptr)},
        {"p0", st.p0},
        {"lambda", st.lambda},
        {"constant_effort_ticks", st.min_ticks},
        {"init_duty", st.init_duty},
        {"source", prior ? "theta0: ZOH of the identified K/(s(Ts+1)) (commissioning); p0, lambda: assumptions"
                         : "no prior (theta0 = 0)"}};
    const char* names[3] = {"at_6_6s", "at_8s", "at_end"};
    for (int w = 0; w < 3; ++w) {
        std::vector<double> a1, a2, b1, b2, k, kl;
        for (const auto& d : log) {
            const StrSnapshot& x = d[static_cast<size_t>(w)];
            if (!x.taken) continue;
            a1.push_back(x.a1), a2.push_back(x.a2), b1.push_back(x.b1), b2.push_back(x.b2), kl.push_back(x.k_law);
            if (std::isfinite(x.k)) k.push_back(x.k);
        }
        out[names[w]] = {{"doses", a1.size()},
                         {"a1", finite_or_null(median(a1))},
                         {"a2", finite_or_null(median(a2))},
                         {"b1", finite_or_null(median(b1))},
                         {"b2", finite_or_null(median(b2))},
                         {"k", finite_or_null(median(k))},
                         {"k_doses_finite", k.size()},
                         {"k_law", finite_or_null(median(kl))}};
    }
    // the paper's account (Section 3.3, Discussion): |1 + a1 + a2| small by 6.6 s and stable by
    // 8 s, the STR then a P controller with a fixed gain
    int n = 0, c8 = 0, a2ok = 0, kmodel = 0, kstable = 0, n8 = 0;
    for (const auto& d : log) {
        const StrSnapshot &at8 = d[1], &end = d[2];
        if (!end.taken) continue;
        ++n;
        if (at8.taken) {
            ++n8;
            if (std::fabs(1.0 + at8.a1 + at8.a2) <= 0.02) ++c8;
            if (at8.k_law > 0 && std::fabs(end.k_law - at8.k_law) < 0.2 * at8.k_law) ++kstable;
        }
        if (end.a2 > 0 && end.a2 < 0.95) ++a2ok;
        if (prior && end.k_law >= 0.5 * k_model && end.k_law <= 2.0 * k_model) ++kmodel;
    }
    out["checks"] = {{"doses", n},
                     {"doses_reaching_8s", n8},
                     {"constraint_within_0_02_at_8s", c8},
                     {"a2_in_0_0_95_at_end", a2ok},
                     {"k_end_within_0_5_2x_model", prior ? json(kmodel) : json(nullptr)},
                     {"k_change_after_8s_under_20pct", kstable}};
    return out;
}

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
    // the paper pipeline, its sensitivity rows (the same method with one ambiguous detail of the
    // paper read the other way) and the best pipeline
    struct Row {
        const char* name;
        Pipeline p;
        commission::OffsetRule offset;
        bool str_prior;
        bool on;
    };
    const Row rows[] = {{"paper", Pipeline::kPaper, commission::OffsetRule::kPerController, true, o.paper},
                        {"paper-shared-offset", Pipeline::kPaper, commission::OffsetRule::kShared, true,
                         o.paper && o.paper_shared_offset},
                        {"paper-str-zero-prior", Pipeline::kPaper, commission::OffsetRule::kPerController, false,
                         o.paper && o.paper_str_zero_prior},
                        {"best", Pipeline::kBest, commission::OffsetRule::kPerController, true, o.best}};
    for (const Row& row : rows) {
        if (!row.on) continue;
        const Pipeline p = row.p;
        const std::string pname = row.name;
        CommissionOptions co;
        co.seed = o.seed;
        co.paper_solver = o.paper_solver;
        co.offset_rule = row.offset;
        co.str_prior = row.str_prior;
        json rep;
        const AppConfig cfg = commission_by_harness(s, p, co, &rep);
        commissioning[pname] = rep;
        json ctrls = json::object();
        std::vector<std::array<StrSnapshot, 3>> str_log_all;  // the STR's doses: at 6.6 s, 8 s, the end
        for (int k = 0; k < 3; ++k) {
            std::vector<double> e1, e2;
            std::vector<int> stratum;  // per run: its target's index (the bootstrap resamples within it)
            double ratio_sum = 0;
            int n_ratio = 0, over = 0;
            std::array<double, 5> phase_sum{};  // tare, fill, settle, verify, release
            for (size_t ti = 0; ti < targets.size(); ++ti) {
                const double target = targets[ti];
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
                        if (stage == 0) stratum.push_back(static_cast<int>(ti));
                        ratio_sum += ratio;
                        ++n_ratio;
                        phase_sum[0] += res.tare_s;
                        phase_sum[1] += res.fill_s;
                        phase_sum[2] += res.settle_s;
                        phase_sum[3] += res.verify_s;
                        phase_sum[4] += res.release_s;
                        if (res.error_g > 1.0) ++over;
                        if (k == 2) str_log_all.push_back({res.str_at_6_6s, res.str_at_8s, res.str_at_end});
                        doses.push_back({{"pipeline", pname},
                                         {"controller", controller_name(k)},
                                         {"target_g", target},
                                         {"storage", stage == 0 ? "first" : "second"},
                                         {"run", r},
                                         {"error_g", res.error_g},
                                         {"reported_g", res.reported_g},
                                         {"duration_s", res.duration_s},
                                         {"phase_s",
                                          {{"tare", res.tare_s},
                                           {"fill", res.fill_s},
                                           {"settle", res.settle_s},
                                           {"verify", res.verify_s},
                                           {"release", res.release_s}}},
                                         {"tare_error_g", res.tare_error_g},
                                         {"tare_sigma_g", res.tare_sigma_g},
                                         {"final_error_g", res.final_error_g},
                                         {"final_sigma_g", res.final_sigma_g},
                                         {"noise_g", res.noise_g},
                                         {"time_ratio", ratio},
                                         {"hopper_start_g", hopper_g},
                                         {"status", static_cast<int>(res.status)},
                                         {"fault", fault_name(res.fault)}});
                        if (k == 2)
                            doses.back()["str_parameters"] = {{"at_6_6s", snapshot_json(res.str_at_6_6s)},
                                                              {"at_8s", snapshot_json(res.str_at_8s)},
                                                              {"at_end", snapshot_json(res.str_at_end)}};
                        if (fig) {
                            auto& f = figs[pname + "/" + controller_name(k)];
                            (stage == 0 ? f.first : f.second) = std::move(res.trace);
                        }
                        if (stage == 0) release_tray(d);
                    }
                }
            }
            const Stats f = stats(e1), sc = stats(e2);
            const auto ci = bootstrap_mae_diff_ci95(e1, e2, stratum);
            ctrls[controller_name(k)] = {
                {"first", stats_json(f)},
                {"second", stats_json(sc)},
                {"robustness_pct", f.mae > 0 ? 100.0 * std::fabs(sc.mae - f.mae) / f.mae : 0.0},
                {"robustness_diff_g", sc.mae - f.mae},
                {"robustness_diff_ci95_g", {ci[0], ci[1]}},
                {"reference_offset_g", p == Pipeline::kPaper
                                           ? json(cfg.dose.reference_offset_for(static_cast<ControllerKind>(k)))
                                           : json(nullptr)},
                {"critical_mae_g", std::max(f.mae, sc.mae)},
                {"critical_std_g", std::max(f.std, sc.std)},
                {"overshoots_over_1g", over},
                {"mean_time_ratio", n_ratio ? ratio_sum / n_ratio : 0.0},
                {"mean_phase_s",
                 {{"tare", n_ratio ? phase_sum[0] / n_ratio : 0.0},
                  {"fill", n_ratio ? phase_sum[1] / n_ratio : 0.0},
                  {"settle", n_ratio ? phase_sum[2] / n_ratio : 0.0},
                  {"verify", n_ratio ? phase_sum[3] / n_ratio : 0.0},
                  {"release", n_ratio ? phase_sum[4] / n_ratio : 0.0}}}};
        }
        if (rep.contains("fuzzy_surface")) ctrls["fuzzy"]["surface"] = rep["fuzzy_surface"];
        {
            const StrParams& st = cfg.dose.controllers[2].str;
            ctrls["str"]["parameters"] = str_parameters_json(str_log_all, st);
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
        {"error",
         "the feed landed (tray + pond + spilled) 2 s after done minus the same at the dose's start, minus the "
         "target"},
        {"phase_s",
         "mean seconds per dose in tare (and re-tare), fill (and top-ups), settle (after_s + settle_s after each "
         "cut), verify (the settle's wait beyond that) and release (between cycles)"},
        {"robustness", "|MAE(second) - MAE(first)| / MAE(first), %"},
        {"robustness_diff", "MAE(second) - MAE(first), g, signed; its 95 % interval: percentile bootstrap, " +
                                std::to_string(kBootstrapResamples) +
                                " resamples of the runs (a run's first and second dose together, resampled within each "
                                "target), bootstrap seed fixed (" +
                                std::to_string(kBootstrapSeed) + ")"},
        {"reference_offset",
         "paper pipelines: the controller's fixed reference offset; paper: from its own "
         "zero-offset trial doses; paper-shared-offset: the P trials' for all three"},
        {"critical", "the larger of first and second"}};

    if (!o.markdown.empty()) {
        std::ofstream md(o.markdown);
        md << "# Table 4 on " << s.name << " (" << o.runs << " runs per target, seed " << o.seed << ")\n\n";
        md << "| pipeline | controller | first MAE [g] | first SD [g] | second MAE [g] | second SD [g] | robustness "
              "[%] | MAE2 - MAE1 [g] (95 % CI) | critical MAE [g] | critical SD [g] | overshoots > 1 g | time ratio "
              "|\n";
        md << "|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for (auto& [pn, pv] : pipes.items())
            for (auto& [cn, c] : pv["controllers"].items()) {
                char line[512];
                std::snprintf(
                    line, sizeof line,
                    "| %s | %s | %.2f | %.2f | %.2f | %.2f | %.1f | %+.2f [%+.2f, %+.2f] | %.2f | %.2f | %d | "
                    "%.2f |\n",
                    pn.c_str(), cn.c_str(), c["first"]["mae_g"].get<double>(), c["first"]["std_g"].get<double>(),
                    c["second"]["mae_g"].get<double>(), c["second"]["std_g"].get<double>(),
                    c["robustness_pct"].get<double>(), c["robustness_diff_g"].get<double>(),
                    c["robustness_diff_ci95_g"][0].get<double>(), c["robustness_diff_ci95_g"][1].get<double>(),
                    c["critical_mae_g"].get<double>(), c["critical_std_g"].get<double>(),
                    c["overshoots_over_1g"].get<int>(), c["mean_time_ratio"].get<double>());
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
