// Commissioning analysis: calibration records and fits, identification fits, and the configuration they make.
#include "feeder/commission/analysis.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include "feeder/ident.hpp"
#include "feeder/mass_model.hpp"

namespace feeder::commission {

using nlohmann::json;

// ---- calibration --------------------------------------------------------------------------------

CalibrationBuilder::CalibrationBuilder(float tick_hz, float washout_s) { ft_.configure(tick_hz, washout_s, 9.80665f); }

void CalibrationBuilder::begin_mass(double mass_g, int settle_samples) {
    masses_.push_back(mass_g);
    settle_left_ = std::max(0, settle_samples);
    on_ = true;
}

void CalibrationBuilder::add(const SensorSample& s) {
    ft_.step(s);
    if (!on_) return;
    if (settle_left_ > 0) {
        --settle_left_;
        return;
    }
    calib::CalibRecord r;
    r.best = ft_.best();
    r.paper.theta_rad = ft_.pitch_rad();
    r.paper.rate_rad_s = ft_.pitch_rate_rad_s();
    r.paper.accel_rad_s2 = ft_.pitch_accel_rad_s2();
    r.paper.y_g = static_cast<float>(s.load_counts);  // converted by finish()
    r.known_mass_g = masses_.back();
    recs_.push_back(r);
    mass_of_.push_back(static_cast<int>(masses_.size()) - 1);
}

CalibrationData CalibrationBuilder::finish(double holdout_fraction) const {
    CalibrationData d;
    d.records = recs_;
    d.masses = static_cast<int>(masses_.size());
    d.held_out.assign(recs_.size(), false);
    // per-mass mean of the raw counts, for the scale's ordinary linear calibration
    std::vector<double> sum(masses_.size(), 0.0);
    std::vector<int> n(masses_.size(), 0);
    for (size_t i = 0; i < recs_.size(); ++i) {
        sum[mass_of_[i]] += recs_[i].paper.y_g;
        ++n[mass_of_[i]];
    }
    std::vector<double> mx, my;
    for (size_t k = 0; k < masses_.size(); ++k)
        if (n[k] > 0) mx.push_back(masses_[k]), my.push_back(sum[k] / n[k]);
    if (mx.size() < 2) throw std::invalid_argument("calibration: at least two known masses with samples are needed");
    const double ax = std::accumulate(mx.begin(), mx.end(), 0.0) / static_cast<double>(mx.size());
    const double ay = std::accumulate(my.begin(), my.end(), 0.0) / static_cast<double>(my.size());
    double sxy = 0, sxx = 0;
    for (size_t i = 0; i < mx.size(); ++i) {
        sxy += (mx[i] - ax) * (my[i] - ay);
        sxx += (mx[i] - ax) * (mx[i] - ax);
    }
    if (!(sxx > 0)) throw std::invalid_argument("calibration: the known masses must not all be equal");
    d.lin_counts_per_g = sxy / sxx;
    d.lin_offset_counts = ay - d.lin_counts_per_g * ax;
    for (auto& r : d.records)
        r.paper.y_g = static_cast<float>((r.paper.y_g - d.lin_offset_counts) / d.lin_counts_per_g);
    // the end of each mass's hold is held out: the samples a check fit never sees
    const double f = std::clamp(holdout_fraction, 0.0, 0.5);
    std::vector<int> seen(masses_.size(), 0);
    for (size_t i = 0; i < recs_.size(); ++i) {
        const int k = mass_of_[i];
        d.held_out[i] = seen[k]++ >= static_cast<int>(std::lround((1.0 - f) * n[k]));
    }
    return d;
}

namespace {

double p95(std::vector<double> v) {
    if (v.empty()) return 0.0;
    std::sort(v.begin(), v.end());
    const size_t i = std::min(v.size() - 1, static_cast<size_t>(std::ceil(0.95 * static_cast<double>(v.size()))) - 1);
    return v[i];
}

bool finite(const calib::FitResult& f) {
    if (!std::isfinite(f.cost)) return false;
    for (double c : f.coeffs)
        if (!std::isfinite(c)) return false;
    return true;
}

// A solver that diverged (a model term the data does not excite: on still water the angle, rate
// and acceleration are only the IMU's quantisation) is not taken: the linear starting point is,
// which the data did determine, and the result says so.
calib::FitResult guarded(calib::FitResult f, const std::vector<double>& start, double start_cost) {
    if (finite(f) && f.cost <= start_cost) return f;
    calib::FitResult g;
    g.coeffs = start;
    g.cost = start_cost;
    g.converged = false;
    g.iterations = f.iterations;
    g.seconds = f.seconds;
    g.message = "the solver diverged (" + f.message + "); the linear starting point is kept";
    return g;
}

calib::FitResult fit_paper(const std::vector<calib::CalibRecord>& r, const CalibrationOptions& o) {
    const auto p0 = calib::paper_initial_guess(r);
    return guarded(o.paper_ga ? calib::fit_paper_ga(r, p0, o.ga) : calib::fit_paper_lm(r, p0), p0,
                   calib::paper_cost(r, p0));
}

calib::FitResult fit_best(const std::vector<calib::CalibRecord>& r, const CalibrationOptions& o) {
    const auto b0 = calib::best_initial_guess(r);
    return guarded(calib::fit_best_lm(r, b0, {}, o.best_block), b0, calib::best_cost(r, b0));
}

json fit_json(const calib::FitResult& f) {
    json j = {{"cost_g2", f.cost}, {"seconds", f.seconds}, {"iterations", f.iterations}, {"converged", f.converged}};
    if (!f.converged && !f.message.empty()) j["message"] = f.message;
    return j;
}

}  // namespace

CalibrationFit fit_calibration(const CalibrationData& d, const EstimatorConfig& base, const CalibrationOptions& o) {
    if (d.records.size() < 50) throw std::invalid_argument("calibration: fewer than 50 records");
    CalibrationFit out;
    out.config = base;
    out.config.lin_offset_counts = static_cast<float>(d.lin_offset_counts);
    out.config.lin_counts_per_g = static_cast<float>(d.lin_counts_per_g);
    out.paper = fit_paper(d.records, o);
    for (int i = 0; i < kPaperCoeffs; ++i) out.config.paper_c[i] = static_cast<float>(out.paper.coeffs[i]);
    out.best = fit_best(d.records, o);
    for (int i = 0; i < kBestCoeffs; ++i) out.config.best_p[i] = static_cast<float>(out.best.coeffs[i]);
    // The load scale cd is kept positive (log-parametrised) but, where the data does not excite
    // the load term (still water), it may run below float's range; the firmware refuses cd = 0.
    // Any tiny cd gives the same model: exp(-load / cd) is 0 for a load and 1 at none.
    if (!(out.config.best_p[kCdG] > 0.0f)) out.config.best_p[kCdG] = 1e-30f;
    out.config.noise_g = static_cast<float>(std::max(0.05, std::sqrt(out.best.cost)));
    out.paper_rmse_g = std::sqrt(out.paper.cost);
    out.best_rmse_g = std::sqrt(out.best.cost);
    out.records = d.records.size();

    // the check: fitted without the held-out records, scored on them
    std::vector<calib::CalibRecord> fit_on, check;
    for (size_t i = 0; i < d.records.size(); ++i) (d.held_out[i] ? check : fit_on).push_back(d.records[i]);
    out.held_out = check.size();
    if (!check.empty() && fit_on.size() >= 50) {
        CalibrationOptions lm = o;
        lm.paper_ga = false;  // the check is about the data, not the solver: the fast one
        const auto pc = fit_paper(fit_on, lm).coeffs;
        const auto bc = fit_best(fit_on, lm).coeffs;
        std::vector<double> ep, eb;
        for (const auto& r : check) {
            ep.push_back(std::fabs(paper_mass<double>(r.paper, pc.data()) - r.known_mass_g));
            eb.push_back(std::fabs(best_mass<double>(r.best, bc.data()) - r.known_mass_g));
        }
        out.paper_heldout_p95_g = p95(ep);
        out.best_heldout_p95_g = p95(eb);
    }
    return out;
}

json CalibrationFit::to_json() const {
    json pc = json::array(), bp = json::array();
    for (float c : config.paper_c) pc.push_back(c);
    for (float p : config.best_p) bp.push_back(p);
    return {{"lin_offset_counts", config.lin_offset_counts},
            {"lin_counts_per_g", config.lin_counts_per_g},
            {"paper_c", pc},
            {"best_p", bp},
            {"noise_g", config.noise_g},
            {"records", records},
            {"held_out", held_out},
            {"paper", {{"rmse_g", paper_rmse_g}, {"heldout_p95_g", paper_heldout_p95_g}, {"fit", fit_json(paper)}}},
            {"best", {{"rmse_g", best_rmse_g}, {"heldout_p95_g", best_heldout_p95_g}, {"fit", fit_json(best)}}}};
}

// ---- identification -----------------------------------------------------------------------------

json Identification::to_json() const {
    return {{"k_g_s", fit.k_g_s},
            {"t_s", fit.t_s},
            {"dead_time_s", fit.dead_time_s},
            {"rmse_g", fit.rmse_g},
            {"kp_duty_per_g", fit.kp_duty_per_g},
            {"deadzone_duty", deadzone_duty},
            {"g_per_count", g_per_count},
            {"motor_tau_s", motor_tau_s},
            {"transport_s", transport_s}};
}

double fit_motor_lag(const std::vector<double>& t, const std::vector<double>& c) {
    if (t.size() != c.size() || t.size() < 3) throw std::invalid_argument("fit_motor_lag: too few samples");
    const auto sse = [&](double tau) {
        double sxy = 0, sxx = 0;
        std::vector<double> x(t.size());
        for (size_t i = 0; i < t.size(); ++i) {
            x[i] = tau > 0 ? t[i] - tau * (1.0 - std::exp(-t[i] / tau)) : t[i];
            sxy += x[i] * c[i];
            sxx += x[i] * x[i];
        }
        const double a = sxx > 0 ? sxy / sxx : 0.0;
        double r = 0;
        for (size_t i = 0; i < t.size(); ++i) r += (c[i] - a * x[i]) * (c[i] - a * x[i]);
        return r;
    };
    // coarse scan up to a third of the record, then golden section around the best
    const double hi = t.back() / 3.0, step = hi / 300.0;
    double best = 0, best_r = sse(0);
    for (double tau = step; tau <= hi; tau += step) {
        const double r = sse(tau);
        if (r < best_r) best_r = r, best = tau;
    }
    double a = std::max(0.0, best - step), b = best + step;
    const double gr = 0.5 * (std::sqrt(5.0) - 1.0);
    for (int it = 0; it < 60; ++it) {
        const double x1 = b - gr * (b - a), x2 = a + gr * (b - a);
        if (sse(x1) < sse(x2))
            b = x2;
        else
            a = x1;
    }
    return 0.5 * (a + b);
}

double fit_transport_delay(const std::vector<double>& t, const std::vector<double>& m, const std::vector<double>& c,
                           const std::vector<int>& start, double max_s) {
    if (t.size() != m.size() || t.size() != c.size() || t.size() < 4 || start.size() < 2)
        throw std::invalid_argument("fit_transport_delay: too few samples or pulses");
    const double dt = t[1] - t[0];
    // counts at any time, by linear interpolation between the samples
    const auto counts_at = [&](double tt) {
        const double x = (tt - t[0]) / dt;
        if (x <= 0) return c.front();
        const size_t i = static_cast<size_t>(x);
        if (i + 1 >= c.size()) return c.back();
        const double f = x - static_cast<double>(i);
        return c[i] * (1.0 - f) + c[i + 1] * f;
    };
    const auto sse = [&](double d) {
        double r = 0;
        for (size_t j = 0; j + 1 < start.size(); ++j) {
            const int a = start[j], b = start[j + 1];
            const double c0 = c[a], carried = c[b - 1] - c0;
            double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
            for (int i = a; i < b; ++i) {
                const double x = std::clamp(counts_at(t[i] - d) - c0, 0.0, carried);
                n += 1, sx += x, sy += m[i], sxx += x * x, sxy += x * m[i];
            }
            const double det = n * sxx - sx * sx;
            const double g = det > 0 ? (n * sxy - sx * sy) / det : 0.0;
            const double lvl = (sy - g * sx) / n;
            for (int i = a; i < b; ++i) {
                const double x = std::clamp(counts_at(t[i] - d) - c0, 0.0, carried);
                const double e = m[i] - lvl - g * x;
                r += e * e;
            }
        }
        return r;
    };
    double best = 0, best_r = sse(0);
    for (double d = 0.005; d <= max_s; d += 0.005) {
        const double r = sse(d);
        if (r < best_r) best_r = r, best = d;
    }
    return best;
}

void fit_step(const std::vector<double>& t, const std::vector<double>& m, const std::vector<double>& enc, double duty,
              double rate_hz, Identification& id) {
    if (t.size() != m.size() || t.size() != enc.size()) throw std::invalid_argument("fit_step: mismatched samples");
    // The paper's structure, K/(s(Ts+1)) without dead time: T then carries every lag of the
    // loop (motor, fall, converter), which is what the P gain of Eq. (11) must respect. A
    // second fit with a dead time gives the fall delay for the flow model only: with both
    // free, T and the delay trade against each other and T can collapse to zero.
    calib::StepFitOptions fo;
    fo.fit_offset = true;
    id.fit = calib::fit_step_response(t, m, duty, fo);
    calib::StepFitOptions fd = fo;
    fd.fit_dead_time = true;
    id.fit.dead_time_s = calib::fit_step_response(t, m, duty, fd).dead_time_s;
    // grams per encoder count over the steady part, encoder shifted by the dead time
    const int n = static_cast<int>(t.size());
    const int lag = static_cast<int>(std::lround(id.fit.dead_time_s * rate_hz));
    const int a = std::min(n - 1, static_cast<int>(5 * rate_hz)), b = n - 1;
    const int ea = std::max(0, a - lag), eb = std::max(0, b - lag);
    const double dc = enc[eb] - enc[ea];
    id.g_per_count = dc > 0 ? (m[b] - m[a]) / dc : 0.0;
}

double deadzone_from_ramp(const std::vector<double>& duty, const std::vector<double>& enc) {
    if (duty.size() != enc.size()) throw std::invalid_argument("deadzone_from_ramp: mismatched samples");
    // the firmware's rule (IdentProfile::kMoveCounts): a duty step moved the belt when the
    // encoder gained that many counts from the step's first sample to the next step's first
    // (the last step: to its last sample); the answer is the duty of the step before
    double prev_duty = 0.0;
    size_t start = 0;
    for (size_t i = 1; i <= enc.size(); ++i) {
        if (i < enc.size() && duty[i] == duty[start]) continue;
        const double gained = (i < enc.size() ? enc[i] : enc[i - 1]) - enc[start];
        if (duty[start] > 0 && gained >= IdentProfile::kMoveCounts) return prev_duty;
        if (i == enc.size()) break;
        prev_duty = duty[start];
        start = i;
    }
    return 1.0;
}

// ---- the configuration --------------------------------------------------------------------------

namespace {

ControllerConfig base_controller(ControllerKind k, float tick_hz) {
    ControllerConfig c;
    c.kind = k;
    c.tick_hz = tick_hz;
    c.duty_min = 0.0f;
    c.duty_max = 1.0f;
    return c;
}

}  // namespace

void set_str_prior(AppConfig& cfg, const Identification& id, float hz) {
    StrParams& st = cfg.dose.controllers[2].str;
    // From the paper: the 8 s of constant effort (min_ticks, 80 at 10 Hz; the default) and the
    // model, Eq. 15, the ZOH discretisation of the identified K/(s(Ts+1)) (Eq. 8) as the prior.
    // From commissioning: K and T of the step test. Assumptions (the paper leaves them to its
    // Appendix A): P0 = 1 (the prior weighs about one tick of unit regressors: the dose's own
    // data outweigh it within the constant effort), lambda = 0.98 (this project's value before,
    // kept: a memory of about 50 ticks, 5 s). Neither was chosen on a scenario's results.
    if (!(id.fit.k_g_s > 0) || !(id.fit.t_s > 0) || !(hz > 0)) return;  // no model: no prior
    const calib::ArxModel m = calib::zoh_arx(id.fit.k_g_s, id.fit.t_s, 1.0 / hz);
    st.theta0[0] = static_cast<float>(m.a1);
    st.theta0[1] = static_cast<float>(m.a2);
    st.theta0[2] = static_cast<float>(m.b1);
    st.theta0[3] = static_cast<float>(m.b2);
    st.p0 = 1.0f;
    st.lambda = 0.98f;
}

void set_str_zero_prior(AppConfig& cfg) {
    StrParams& st = cfg.dose.controllers[2].str;
    for (float& t : st.theta0) t = 0.0f;
    st.p0 = StrParams{}.p0;
    st.lambda = StrParams{}.lambda;
}

AppConfig initial_config(const EstimatorConfig& cal, const Identification& id, Pipeline p, float hz,
                         float tray_capacity_g) {
    AppConfig cfg;
    cfg.pipeline = p;
    cfg.estimator = cal;
    DoseConfig& dc = cfg.dose;
    dc.tick_hz = hz;
    dc.pipeline = p;
    for (int k = 0; k < 3; ++k) dc.controllers[k] = base_controller(static_cast<ControllerKind>(k), hz);
    const float kp = static_cast<float>(id.fit.kp_duty_per_g);  // damping ratio 1, Eq. (11)
    for (auto& c : dc.controllers) c.kp_duty_per_g = kp;
    dc.controllers[2].str.init_duty = 0.6f;
    dc.controllers[2].str.kmax = 20.0f * kp;  // a tuned gain far beyond the identified one is not believed
    dc.nominal_flow_g_s = static_cast<float>(id.fit.k_g_s);
    dc.g_per_count = static_cast<float>(id.g_per_count);
    dc.tray_capacity_g = tray_capacity_g;
    if (p == Pipeline::kPaper) set_str_prior(cfg, id, hz);
    if (p == Pipeline::kBest) {
        cfg.estimator.g_per_count = static_cast<float>(id.g_per_count);
        // The step fit cannot tell the motor's lag from a slow wander of the flow (its T and
        // dead time trade against each other and against the flow noise from one run to the
        // next); the encoder shows the belt itself, and pulses the delay from belt to reading.
        cfg.estimator.flow_delay_ticks = static_cast<int16_t>(std::clamp<long>(std::lround(id.transport_s * hz), 0, 7));
        dc.deadzone_duty = static_cast<float>(id.deadzone_duty);
        // what lands after a cut: the belt's coast plus the feed in flight, refined by the trial
        // doses; known to about a tenth of a second (the filter's whole-tick delay, the impact)
        dc.after_s = static_cast<float>(id.motor_tau_s + id.transport_s);
        dc.after_var_s2 = 0.01f;
        // Eq. 11 on the lag that is left in the loop: the predicted stop already accounts for
        // the transport, so the motor's lag is what the P gain must respect.
        const float kp_best = static_cast<float>(
            calib::p_gain_for_damping(id.fit.k_g_s, std::max<double>(id.motor_tau_s, 1.0 / hz), 1.0));
        for (auto& c : dc.controllers) c.kp_duty_per_g = kp_best;
        dc.controllers[2].str.kmax = 20.0f * kp_best;
    }
    return cfg;
}

void apply_trials(AppConfig& cfg, const TrialData& t, uint64_t fcm_seed, json* report, OffsetRule rule) {
    DoseConfig& dc = cfg.dose;
    const Pipeline p = cfg.pipeline;
    double offset_sum = 0;
    json trials = json::array();
    for (size_t i = 0; i < t.target_g.size(); ++i) {
        offset_sum += t.reported_g[i] - t.target_g[i];
        trials.push_back({{"target_g", t.target_g[i]}, {"reported_g", t.reported_g[i]}});
    }
    if (p == Pipeline::kPaper && !t.target_g.empty()) {
        dc.reference_offset_g = static_cast<float>(offset_sum / static_cast<double>(t.target_g.size()));
        const bool shared = rule == OffsetRule::kShared;
        dc.reference_offset_fuzzy_g = shared ? dc.reference_offset_g : 0.0f;
        dc.reference_offset_str_g = shared ? dc.reference_offset_g : 0.0f;
    }
    if (p == Pipeline::kBest && t.learned) {  // learned on the unit, kept in its configuration
        dc.after_s = t.after_s;
        dc.after_n = t.after_n;
        dc.after_var_s2 = t.after_var_s2;
    }
    dc.max_duration_s = 1200.0f;

    std::vector<calib::Point2> pts = t.fill_points;
    calib::FuzzyTrainOptions fo;
    fo.fcm.seed = fcm_seed;
    if (p == Pipeline::kBest) {
        // Most of a P dose is spent saturated at full duty far from the target: clustered as
        // they are, those points take four of the five rules and leave one to span the whole
        // approach, which then crawls over tens of grams. The law only has a shape where it
        // is not saturated, so the best pipeline trains on the approach: errors up to three
        // times the P law's saturation knee (1 / kp); beyond that the input saturates to the
        // last rule, full duty.
        const double knee_g = 1.0 / std::max(1e-6f, dc.controllers[0].kp_duty_per_g);
        std::vector<calib::Point2> near;
        for (const auto& q : pts)
            if (q[0] <= 3.0 * knee_g) near.push_back(q);
        if (near.size() >= 50) pts.swap(near);
    }
    dc.controllers[1].fuzzy = calib::train_fuzzy(pts, fo);
    if (report != nullptr) {
        (*report)["trial_doses"] = trials;
        (*report)["reference_offset_g"] = dc.reference_offset_g;
        (*report)["offset_rule"] = rule == OffsetRule::kShared ? "shared" : "per_controller";
        (*report)["after_s"] = dc.after_s;
        (*report)["fuzzy"] = dc.controllers[1].fuzzy;
        (*report)["fuzzy_training_points"] = pts.size();
        const std::string clustering =
            std::string("fcm: ") + std::to_string(fo.fcm.clusters) + " centres on joint (error, duty), " +
            (fo.normalize ? "min-max scaled, " : "") + "m = " + std::to_string(fo.fcm.m).substr(0, 3) +
            (p == Pipeline::kBest ? "; the P doses' approach (error up to 3 / kp)"
                                  : "; the P doses' whole time response (fill, cut, settle)");
        (*report)["fuzzy_surface"] =
            fuzzy_surface(dc.controllers[1].fuzzy, dc.controllers[1].kp_duty_per_g, clustering);
    }
}

bool controller_trials_needed(const AppConfig& cfg, OffsetRule rule) {
    return cfg.pipeline == Pipeline::kPaper && rule == OffsetRule::kPerController;
}

void apply_controller_trials(AppConfig& cfg, ControllerKind k, const std::vector<double>& target_g,
                             const std::vector<double>& reported_g, json* report) {
    if (target_g.empty() || target_g.size() != reported_g.size())
        throw std::invalid_argument("apply_controller_trials: one reported mass per target");
    double sum = 0;
    json trials = json::array();
    for (size_t i = 0; i < target_g.size(); ++i) {
        sum += reported_g[i] - target_g[i];
        trials.push_back({{"target_g", target_g[i]}, {"reported_g", reported_g[i]}});
    }
    // The paper's offset counteracts "the delay-induced overshoot": a controller whose trials end
    // short on average has none to counteract, and raising its reference is a correction the paper
    // does not make; its offset is 0 (the measured mean is reported).
    const double mean_over_g = sum / static_cast<double>(target_g.size());
    const float off = static_cast<float>(std::max(0.0, mean_over_g));
    DoseConfig& dc = cfg.dose;
    (k == ControllerKind::kFuzzy ? dc.reference_offset_fuzzy_g
     : k == ControllerKind::kStr ? dc.reference_offset_str_g
                                 : dc.reference_offset_g) = off;
    if (report != nullptr) {
        const char* name = k == ControllerKind::kFuzzy ? "fuzzy" : k == ControllerKind::kStr ? "str" : "p";
        (*report)["controller_trials"][name] = {
            {"trial_doses", trials}, {"mean_overshoot_g", mean_over_g}, {"reference_offset_g", off}};
    }
}

json fuzzy_surface(const FuzzySystem& fs, float kp_duty_per_g, const std::string& clustering) {
    json out;
    out["clustering"] = clustering;
    out["duty_at_zero_error"] = fuzzy_infer(fs, 0.0f);
    out["e_min_g"] = fs.e_min_g;
    out["e_max_g"] = fs.e_max_g;
    // a fine scan of the training range (the input is clipped to it; beyond it the surface is flat)
    const int n = 2000;
    const double lo = fs.e_min_g, hi = fs.e_max_g;
    json at95 = nullptr;
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    int m = 0;
    for (int i = 0; i <= n; ++i) {
        const double e = lo + (hi - lo) * i / n;
        const double u = fuzzy_infer(fs, static_cast<float>(e));
        if (at95.is_null() && u >= 0.95) at95 = e;
        if (u >= 0.1 && u <= 0.9) sx += e, sy += u, sxx += e * e, sxy += e * u, ++m;
    }
    out["error_at_duty_0_95_g"] = at95;
    const double det = m * sxx - sx * sx;
    out["mid_slope_over_kp"] =
        (m >= 3 && det > 0 && kp_duty_per_g > 0) ? json((m * sxy - sx * sy) / det / kp_duty_per_g) : json(nullptr);
    out["kp_duty_per_g"] = kp_duty_per_g;
    return out;
}

std::vector<double> design_trial_targets_g(double tray_capacity_g) {
    std::vector<double> out;
    for (const double f : {0.35, 0.15, 0.65, 0.25, 0.10}) out.push_back(std::round(f * tray_capacity_g));
    return out;
}

}  // namespace feeder::commission
