// The commissioning procedure over a UnitLink: each step records on the unit, fits on the host, commits, verifies.
#include "feeder/commission/procedure.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>

#include "feeder/proto/config_image.hpp"

namespace feeder::commission {

using nlohmann::json;

namespace {

// Unwraps the recorder's 16-bit encoder into a count that only grows (the belt never runs back).
std::vector<double> unwrap_encoder(const std::vector<RecordedSample>& s, size_t a, size_t b) {
    std::vector<double> out;
    out.reserve(b - a);
    double acc = 0;
    uint32_t last = a < s.size() ? s[a].sensors.encoder_counts : 0;
    for (size_t i = a; i < b; ++i) {
        const uint32_t e = s[i].sensors.encoder_counts;
        acc += static_cast<double>(static_cast<uint16_t>(e - last));
        last = e;
        out.push_back(acc);
    }
    return out;
}

// The sample numbers must follow each other: a lost sample would feed the tracker a step in time.
void check_contiguous(const std::vector<RecordedSample>& s, const char* what) {
    for (size_t i = 1; i < s.size(); ++i)
        if (s[i].number != s[i - 1].number + 1) {
            std::ostringstream os;
            os << what << ": samples " << s[i - 1].number + 1 << ".." << s[i].number - 1
               << " were lost before the gateway read them (the line was too busy or a reply was lost twice)";
            throw std::runtime_error(os.str());
        }
}

json decimate_plot(const std::vector<double>& t, const std::vector<double>& measured, const std::vector<double>& fitted,
                   size_t points) {
    json p = {{"t_s", json::array()}, {"measured_g", json::array()}, {"fitted_g", json::array()}};
    const size_t step = std::max<size_t>(1, t.size() / std::max<size_t>(1, points));
    for (size_t i = 0; i < t.size(); i += step) {
        p["t_s"].push_back(std::round(t[i] * 100) / 100);
        p["measured_g"].push_back(std::round(measured[i] * 100) / 100);
        p["fitted_g"].push_back(std::round(fitted[i] * 100) / 100);
    }
    return p;
}

}  // namespace

bool decode_image(const std::vector<uint16_t>& image, AppConfig& cfg) {
    if (image.size() != proto::kConfigImageWords) return false;
    proto::decode_config(image.data(), cfg);
    for (int k = 0; k < 3; ++k) cfg.dose.controllers[k].kind = static_cast<ControllerKind>(k);
    return true;
}

std::vector<double> CommissionPlan::effective_trial_targets_g() const {
    return trial_targets_g.empty() ? design_trial_targets_g(tray_capacity_g) : trial_targets_g;
}

json CommissionPlan::to_json() const {
    return {{"pipeline", pipeline == Pipeline::kPaper ? "paper" : "best"},
            {"masses_g", masses_g},
            {"hold_s", hold_s},
            {"settle_s", settle_s},
            {"holdout_fraction", holdout_fraction},
            {"paper_solver", calibration.paper_ga ? "ga" : "lm"},
            {"trial_targets_g", effective_trial_targets_g()},
            {"verify_targets_g", verify_targets_g},
            {"tray_capacity_g", tray_capacity_g}};
}

json CommissionRecord::to_json() const {
    return {{"step", step},
            {"previous_generation", previous_generation},
            {"was_blank", was_blank},
            {"calibration", calibration_json},
            {"identification", identification_json},
            {"trials", trials_json},
            {"verification", verification_json},
            {"final_generation", final_generation},
            {"seconds", seconds},
            {"step_seconds", step_seconds}};
}

Commissioner::Commissioner(UnitLink& link, Operator& op, CommissionPlan plan, std::atomic<bool>* cancel)
    : link_(link), op_(op), plan_(std::move(plan)), cancel_(cancel) {}

void Commissioner::check_cancel() const {
    if (cancel_ != nullptr && cancel_->load()) throw Aborted("commissioning aborted");
}

void Commissioner::pull(std::vector<RecordedSample>& into) {
    check_cancel();
    link_.pull_samples(into);
}

void Commissioner::commit(const AppConfig& cfg, const char* what, ControllerKind default_controller) {
    AppConfig prev;
    proto::ConfigImageOnly only{};
    if (rec_.previous_image.size() == proto::kConfigImageWords)
        proto::decode_config(rec_.previous_image.data(), prev, &only);
    // what is the unit's own (its address, the recorder's period) stays; it learns its hopper
    only.default_controller = static_cast<uint16_t>(default_controller);
    if (only.hopper_full_mg <= 0)
        only.hopper_full_mg = static_cast<int32_t>(std::lround(plan_.hopper_capacity_g * 1000.0));
    std::vector<uint16_t> img(proto::kConfigImageWords);
    proto::encode_config(only, cfg.pipeline, cfg.dose, cfg.estimator, img.data());
    // a unit takes a configuration only when idle: the last dose's tray may still be tipping
    // after its result came (the result is final once measured, the release follows)
    for (int i = 0; i < 300 && link_.live().busy; ++i) {
        check_cancel();
        link_.wait_s(0.2);
    }
    const CommitOutcome c = link_.write_configuration(img);
    if (!c.ok) throw std::runtime_error(std::string("the unit refused the ") + what + " configuration: " + c.reason);
    uint32_t gen = 0;
    const std::vector<uint16_t> back = link_.read_configuration(gen);
    if (back != img)
        throw std::runtime_error(std::string("the ") + what +
                                 " configuration read back differs from what was written: not trusted");
    rec_.final_image = img;
    rec_.final_generation = gen;
}

void Commissioner::restore_previous() {
    try {
        link_.stop_unit();
    } catch (const std::exception&) {}
    if (rec_.previous_image.empty() || rec_.final_image.empty()) return;  // nothing was changed
    try {
        const CommitOutcome c = rec_.was_blank ? link_.factory_reset() : link_.write_configuration(rec_.previous_image);
        if (c.ok) rec_.final_image.clear();
    } catch (const std::exception&) {}
}

CalibrationFit Commissioner::calibrate() {
    rec_.step = "calibration";
    for (int attempt = 0;; ++attempt) {
        const EstimatorConfig base = [&] {
            EstimatorConfig c;
            c.tick_hz = hz_;
            return c;
        }();
        CalibrationBuilder b(base.tick_hz, base.washout_s);
        std::vector<RecordedSample> s;
        size_t fed = 0;
        const auto feed = [&] {
            for (; fed < s.size(); ++fed) b.add(s[fed].sensors);
        };
        link_.start_recording();
        const auto meanwhile = [&] {
            pull(s);
            check_contiguous(s, "calibration");
            feed();
        };
        try {
            for (size_t k = 0; k < plan_.masses_g.size(); ++k) {
                const double m = plan_.masses_g[k];
                std::ostringstream prompt;
                if (m <= 0)
                    prompt << "Empty the tray: take every mass off and confirm.";
                else
                    prompt << "Place the " << m << " g calibration mass on the tray"
                           << (k > 0 ? " (take the previous one off)" : "") << " and confirm.";
                op_.progress("calibration", static_cast<double>(k) / static_cast<double>(plan_.masses_g.size()),
                             prompt.str());
                b.pause();
                op_.place(m, prompt.str(), meanwhile);
                meanwhile();
                b.begin_mass(m, static_cast<int>(std::lround(plan_.settle_s * hz_)));
                const size_t want = s.size() + static_cast<size_t>(std::lround((plan_.hold_s) * hz_));
                while (s.size() < want) {
                    link_.wait_s(0.2);
                    meanwhile();
                    std::ostringstream t;
                    t << "Recording " << m << " g: " << std::min<size_t>(b.records(), want) << " samples";
                    op_.progress("calibration",
                                 (static_cast<double>(k) + 1.0 -
                                  static_cast<double>(want - std::min(want, s.size())) / (plan_.hold_s * hz_)) /
                                     static_cast<double>(plan_.masses_g.size()),
                                 t.str());
                }
            }
            b.pause();
            // the step test must start from an empty tray (it is bounded by what the tray holds)
            if (plan_.masses_g.back() > 0) {
                op_.progress("calibration", 1.0, "Take the calibration mass off the tray and confirm.");
                op_.place(0.0, "Take the calibration mass off the tray and confirm.", meanwhile);
            }
            link_.stop_recording();
            meanwhile();
        } catch (const std::runtime_error& e) {
            if (dynamic_cast<const Aborted*>(&e) != nullptr || dynamic_cast<const LinkError*>(&e) != nullptr) throw;
            link_.stop_recording();
            if (attempt >= plan_.redo_limit) throw;
            op_.progress("calibration", 0, std::string(e.what()) + "; recording again");
            continue;
        }
        const CalibrationData d = b.finish(plan_.holdout_fraction);
        CalibrationFit f = fit_calibration(d, base, plan_.calibration);
        json fig = f.to_json();
        // fitted against measured: the best model's mass over the records (decimated)
        {
            std::vector<double> t, meas, fit;
            for (size_t i = 0; i < d.records.size(); ++i) {
                t.push_back(static_cast<double>(i) / hz_);
                meas.push_back(d.records[i].known_mass_g);
                fit.push_back(best_mass<double>(d.records[i].best, f.best.coeffs.data()));
            }
            rec_.plot["calibration"] = decimate_plot(t, meas, fit, 400);
        }
        rec_.calibration_json = fig;
        const Verdict v = op_.review("calibration", fig);
        if (v == Verdict::kAbort) throw Aborted("the operator aborted at the calibration's review");
        if (v == Verdict::kAccept) return f;
    }
}

Identification Commissioner::identify(const EstimatorConfig& cal) {
    rec_.step = "identification";
    for (int attempt = 0;; ++attempt) {
        std::vector<RecordedSample> s;
        op_.progress("identification", 0, "The unit runs its step test: belt steps and pulses, then a slow ramp");
        link_.start_identification(plan_.ident);
        std::string st = "running";
        const double expect_s = plan_.ident.baseline_s + plan_.ident.step_s + plan_.ident.rest_s +
                                plan_.ident.pulses * (plan_.ident.pulse_on_s + plan_.ident.pulse_off_s) + 10.0;
        while ((st = link_.identification_state()) == "running") {
            link_.wait_s(0.2);
            pull(s);
            op_.progress("identification", std::min(0.99, static_cast<double>(s.size()) / (expect_s * hz_)),
                         "step test: " + std::to_string(s.size()) + " samples");
        }
        pull(s);
        try {
            if (st != "done") throw std::runtime_error("the unit's step test ended " + st);
            check_contiguous(s, "identification");
            if (s.size() < static_cast<size_t>(20 * hz_))
                throw std::runtime_error("the step test recorded too little (" + std::to_string(s.size()) +
                                         " samples)");
        } catch (const Aborted&) {
            throw;
        } catch (const std::runtime_error& e) {
            link_.release_tray();
            if (attempt >= plan_.redo_limit) throw;
            op_.progress("identification", 0, std::string(e.what()) + "; running it again");
            continue;
        }
        link_.release_tray();

        // The mass, replayed with the new calibration through the firmware's own estimator. The
        // harness runs its step test on still water and reads the uncompensated pipeline; a unit
        // on a pond cannot stop the waves, so this reads the best model's compensated output
        // before any filter (raw_g): the motion taken out, no filter lag added to T.
        MassEstimator est;
        EstimatorConfig ec = cal;
        ec.g_per_count = 0.0f;  // not known yet: nothing but the load cell and the IMU
        est.configure(ec, Pipeline::kBest);
        std::vector<double> mass(s.size());
        for (size_t i = 0; i < s.size(); ++i) mass[i] = est.step(s[i].sensors).raw_g;
        const std::vector<double> enc = unwrap_encoder(s, 0, s.size());
        const float step_duty = static_cast<float>(plan_.ident.step_duty);
        // phases from the recorded duty: the first run at the step duty is the step, the later
        // runs at it the pulses, then the ramp below it
        std::vector<std::pair<size_t, size_t>> runs;
        for (size_t i = 0; i < s.size();) {
            if (std::fabs(s[i].duty - step_duty) < 1e-3f) {
                size_t j = i;
                while (j < s.size() && std::fabs(s[j].duty - step_duty) < 1e-3f) ++j;
                runs.push_back({i, j});
                i = j;
            } else {
                ++i;
            }
        }
        if (runs.size() < 2 || runs[0].first < 2)
            throw std::runtime_error("the step test's record has no step and pulses");
        Identification id;
        {
            const size_t a = runs[0].first, b = runs[0].second;
            double base = 0;
            const size_t nb = std::min(a, static_cast<size_t>(2 * hz_));
            for (size_t i = a - nb; i < a; ++i) base += mass[i];
            base /= static_cast<double>(nb);
            // A sample holds what the unit read at the start of its tick and the drive it then
            // commanded: the sample k ticks after the step's first has seen k ticks of drive (the
            // harness's plant samples are taken after their tick: t = k + 1 there).
            std::vector<double> t, m, e;
            for (size_t i = a + 1; i <= b && i < s.size(); ++i) {
                t.push_back(static_cast<double>(i - a) / hz_);
                m.push_back(mass[i] - base);
                e.push_back(enc[i]);
            }
            fit_step(t, m, e, plan_.ident.step_duty, hz_, id);
            // the belt's own lag: counts from rest over the step's first 10 s
            std::vector<double> tl, cl;
            for (size_t i = a + 1; i <= std::min(b, a + static_cast<size_t>(10 * hz_)); ++i) {
                tl.push_back(static_cast<double>(i - a) / hz_);
                cl.push_back(enc[i] - enc[a]);
            }
            id.motor_tau_s = fit_motor_lag(tl, cl);
            std::vector<double> fitted;
            for (double ti : t)
                fitted.push_back(calib::step_response_g(ti, id.fit.k_g_s, id.fit.t_s, plan_.ident.step_duty) +
                                 id.fit.offset_g);
            rec_.plot["step"] = decimate_plot(t, m, fitted, 300);
        }
        {
            // pulses: from each pulse's start to the next one's (the last to the ramp)
            std::vector<double> tp, mp, cp;
            std::vector<int> starts;
            const size_t first = runs[1].first;
            size_t end = s.size();
            for (size_t i = runs.back().second; i < s.size(); ++i)
                if (s[i].duty > 0 && s[i].duty < step_duty - 1e-3f) {
                    end = i;
                    break;
                }
            for (size_t r = 1; r < runs.size(); ++r) starts.push_back(static_cast<int>(runs[r].first - first));
            for (size_t i = first; i < end; ++i) {
                tp.push_back(static_cast<double>(i - first + 1) / hz_);
                mp.push_back(mass[i]);
                cp.push_back(enc[i]);
            }
            starts.push_back(static_cast<int>(end - first));
            id.transport_s = fit_transport_delay(tp, mp, cp, starts, 1.5);
            // the ramp: duty and encoder from its start
            // to the end of the recording: the tick that saw the belt move ends the profile (duty 0)
            std::vector<double> dr{0.0}, er{enc[end - 1]};
            for (size_t i = end; i < s.size(); ++i) {
                dr.push_back(s[i].duty);
                er.push_back(enc[i]);
            }
            id.deadzone_duty = deadzone_from_ramp(dr, er);
        }
        rec_.identification_json = id.to_json();
        rec_.identification_json["samples"] = s.size();
        const Verdict v = op_.review("identification", rec_.identification_json);
        if (v == Verdict::kAbort) throw Aborted("the operator aborted at the step test's review");
        if (v == Verdict::kAccept) return id;
    }
}

void Commissioner::fill_hopper(const std::string& why, const std::function<void()>& meanwhile) {
    op_.fill_hopper(why, meanwhile);
    link_.hopper_refilled();
    fed_g_ = 0;
}

void Commissioner::ensure_hopper(double target_g, const std::function<void()>& meanwhile) {
    const LiveView lv = link_.live();
    const double left_g = lv.hopper_g >= 0 ? lv.hopper_g : plan_.hopper_capacity_g - fed_g_;
    if (left_g < 1.2 * target_g + 50.0)
        fill_hopper("Fill the hopper: the next dose is " + std::to_string(static_cast<int>(target_g)) +
                        " g and about " + std::to_string(static_cast<int>(std::max(0.0, left_g))) + " g are left",
                    meanwhile);
}

TrialData Commissioner::trials(const AppConfig& cfg) {
    rec_.step = "trial_doses";
    TrialData td;
    std::vector<RecordedSample> s;
    // the trial doses are the paper's full-storage doses: from a full hopper, filled again
    // before one that could run it low (a dose that runs dry teaches the wrong after-flow)
    const std::vector<double> targets = plan_.effective_trial_targets_g();
    link_.start_recording();
    fill_hopper("Fill the hopper to the brim: the trial doses follow (" +
                    std::to_string(static_cast<int>(std::accumulate(targets.begin(), targets.end(), 0.0))) +
                    " g in all)",
                [&] { pull(s); });
    for (size_t i = 0; i < targets.size(); ++i) {
        const double target = targets[i];
        ensure_hopper(target, [&] { pull(s); });
        op_.progress("trial_doses", static_cast<double>(i) / static_cast<double>(targets.size()),
                     "trial dose " + std::to_string(i + 1) + " of " + std::to_string(targets.size()) + ": " +
                         std::to_string(static_cast<int>(target)) + " g with the P controller");
        const size_t before = s.size();
        const DoseOutcomeOnLink r = link_.dose(target, ControllerKind::kP, 1200.0, [&] { pull(s); });
        pull(s);
        if (!r.delivered)
            throw std::runtime_error("trial dose " + std::to_string(i + 1) + " ended " + r.outcome + ": " + r.reason);
        check_contiguous(std::vector<RecordedSample>(s.begin() + static_cast<long>(before), s.end()), "trial dose");
        // the controller's output from the drive it made: the best pipeline's drive lifts the
        // output over the dead zone (DoseCycle::drive); at the dribble floor the output was at
        // most the dribble, and is taken as it
        const float dz = cfg.pipeline == Pipeline::kBest ? cfg.dose.deadzone_duty : 0.0f;
        for (size_t k = before; k < s.size(); ++k) {
            if (!s[k].filling) continue;
            const double u = s[k].duty <= 0 ? 0.0
                             : dz < 0.99f   ? std::clamp((s[k].duty - dz) / (1.0 - dz), 0.0, 1.0)
                                            : s[k].duty;
            td.fill_points.push_back({s[k].error_g, u});
        }
        td.target_g.push_back(target);
        td.reported_g.push_back(r.reported_g);
        fed_g_ += r.reported_g;
    }
    link_.stop_recording();
    td.learned = link_.read_learned(td.after_s, td.after_n, td.after_var_s2);
    return td;
}

void Commissioner::controller_trials(AppConfig& cfg, json& report) {
    rec_.step = "controller_trials";
    const std::vector<double> targets = plan_.effective_trial_targets_g();
    for (const ControllerKind k : {ControllerKind::kFuzzy, ControllerKind::kStr}) {
        const char* name = k == ControllerKind::kFuzzy ? "Fuzzy-P" : "the STR";
        std::vector<double> reported;
        for (size_t i = 0; i < targets.size(); ++i) {
            const double target = targets[i];
            ensure_hopper(target, [&] { check_cancel(); });
            op_.progress("controller_trials", static_cast<double>(i) / static_cast<double>(targets.size()),
                         std::string("offset trial dose ") + std::to_string(i + 1) + " of " +
                             std::to_string(targets.size()) + ": " + std::to_string(static_cast<int>(target)) +
                             " g with " + name);
            const DoseOutcomeOnLink r = link_.dose(target, k, 1200.0, [&] { check_cancel(); });
            if (!r.delivered)
                throw std::runtime_error(std::string("offset trial dose ") + std::to_string(i + 1) + " with " + name +
                                         " ended " + r.outcome + ": " + r.reason);
            reported.push_back(r.reported_g);
            fed_g_ += r.reported_g;
        }
        apply_controller_trials(cfg, k, targets, reported, &report);
    }
}

json Commissioner::verify() {
    rec_.step = "verification";
    json out = json::array();
    for (size_t i = 0; i < plan_.verify_targets_g.size(); ++i) {
        const double target = plan_.verify_targets_g[i];
        op_.progress(
            "verification", static_cast<double>(i) / static_cast<double>(plan_.verify_targets_g.size()),
            "verification dose " + std::to_string(i + 1) + ": " + std::to_string(static_cast<int>(target)) + " g");
        ensure_hopper(target, [&] { check_cancel(); });
        const DoseOutcomeOnLink r = link_.dose(target, ControllerKind::kFuzzy, 1200.0, [&] { check_cancel(); });
        if (!r.delivered)
            throw std::runtime_error("verification dose " + std::to_string(i + 1) + " ended " + r.outcome + ": " +
                                     r.reason);
        fed_g_ += r.reported_g;
        out.push_back({{"target_g", target}, {"reported_g", r.reported_g}, {"error_g", r.reported_g - target}});
    }
    return out;
}

AppConfig Commissioner::run() {
    t0_ = link_.now_s();
    hz_ = link_.tick_hz();
    rec_.step = "prepare";
    const LiveView lv = link_.live();
    if (!lv.online) throw LinkError("the unit does not answer");
    if (lv.busy) throw std::runtime_error("the unit is busy (" + lv.mode + "): let it finish or stop it first");
    rec_.previous_image = link_.read_configuration(rec_.previous_generation);
    rec_.was_blank = !lv.configured;
    double mark = link_.now_s();
    const auto lap = [&](const char* step) {
        const double now = link_.now_s();
        rec_.step_seconds[step] = rec_.step_seconds.value(step, 0.0) + (now - mark);
        mark = now;
    };
    try {
        const CalibrationFit cal = calibrate();
        lap("calibration");
        // the calibration alone first: the unit's step test guards the tray with its own estimate
        // (the rest as the unit had it: a blank unit's factory values are valid but for the scale)
        AppConfig interim;
        if (!decode_image(rec_.previous_image, interim))
            throw std::runtime_error("the unit's configuration image has " +
                                     std::to_string(rec_.previous_image.size()) + " words, this gateway's schema " +
                                     std::to_string(proto::kConfigImageWords));
        interim.pipeline = plan_.pipeline;
        interim.estimator = cal.config;
        interim.dose.tick_hz = hz_;
        interim.dose.pipeline = plan_.pipeline;
        interim.dose.tray_capacity_g = plan_.tray_capacity_g;
        commit(interim, "calibration", ControllerKind::kP);
        lap("commits");
        const Identification id = identify(cal.config);
        lap("identification");
        AppConfig cfg = initial_config(cal.config, id, plan_.pipeline, hz_, plan_.tray_capacity_g);
        commit(cfg, "identified", ControllerKind::kP);
        lap("commits");
        const TrialData td = trials(cfg);
        lap("trial_doses");
        json rep;
        apply_trials(cfg, td, plan_.seed, &rep);
        if (controller_trials_needed(cfg, OffsetRule::kPerController)) {
            // the trained sets on the unit, every offset 0, before Fuzzy-P's and the STR's own trials
            commit(cfg, "trained", ControllerKind::kP);
            lap("commits");
            controller_trials(cfg, rep);
            lap("controller_trials");
        }
        rec_.trials_json = rep;
        commit(cfg, "final", ControllerKind::kFuzzy);
        lap("commits");
        rec_.verification_json = verify();
        lap("verification");
        rec_.step = "done";
        rec_.seconds = link_.now_s() - t0_;
        op_.progress("done", 1.0, "commissioned");
        return cfg;
    } catch (...) {
        rec_.seconds = link_.now_s() - t0_;
        restore_previous();
        throw;
    }
}

}  // namespace feeder::commission
