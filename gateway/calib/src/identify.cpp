// Step-test identification of K/(s(Ts+1)): variable projection (K linear) with a 1-D search on T.
#include "feeder/calib/identify.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <stdexcept>

namespace feeder::calib {

namespace {

struct Profile {
    double sse = std::numeric_limits<double>::infinity();
    double k = 0.0;
    double offset = 0.0;
};

// For fixed T and dead time the model is linear in K (and the offset): solve it exactly.
Profile solve_linear(const std::vector<double>& t, const std::vector<double>& y, double duty, double tc, double td,
                     bool fit_offset) {
    const std::size_t n = t.size();
    double sf = 0, sff = 0, sy = 0, syf = 0;
    for (std::size_t i = 0; i < n; ++i) {
        const double f = step_response_g(t[i], 1.0, tc, duty, td);
        sf += f;
        sff += f * f;
        sy += y[i];
        syf += y[i] * f;
    }
    Profile p;
    if (fit_offset) {
        const double nn = static_cast<double>(n);
        const double det = nn * sff - sf * sf;
        if (!(std::fabs(det) > 0.0)) return p;
        p.k = (nn * syf - sf * sy) / det;
        p.offset = (sy - p.k * sf) / nn;
    } else {
        if (!(sff > 0.0)) return p;
        p.k = syf / sff;
    }
    double sse = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
        const double r = y[i] - p.offset - p.k * step_response_g(t[i], 1.0, tc, duty, td);
        sse += r * r;
    }
    p.sse = sse;
    return p;
}

// Minimum of f over [lo, hi]: log-spaced (or linear) scan, then golden section around the best.
double minimise_1d(const std::function<double(double)>& f, double lo, double hi, bool log_scale, int scan) {
    auto to_x = [&](double s) { return log_scale ? std::exp(s) : s; };
    const double s_lo = log_scale ? std::log(lo) : lo;
    const double s_hi = log_scale ? std::log(hi) : hi;
    const double ds = (s_hi - s_lo) / (scan - 1);
    int best = 0;
    double best_v = std::numeric_limits<double>::infinity();
    for (int i = 0; i < scan; ++i) {
        const double v = f(to_x(s_lo + ds * i));
        if (v < best_v) {
            best_v = v;
            best = i;
        }
    }
    double a = s_lo + ds * std::max(0, best - 1);
    double b = s_lo + ds * std::min(scan - 1, best + 1);
    const double g = 0.5 * (std::sqrt(5.0) - 1.0);
    double c = b - g * (b - a), d = a + g * (b - a);
    double fc = f(to_x(c)), fd = f(to_x(d));
    for (int it = 0; it < 200 && (b - a) > 1e-12 * (1.0 + std::fabs(a)); ++it) {
        if (fc < fd) {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(to_x(c));
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(to_x(d));
        }
    }
    const double s = 0.5 * (a + b);
    // The scan point can beat the bracket's interior when the optimum sits on the range end.
    return f(to_x(s)) <= best_v ? to_x(s) : to_x(s_lo + ds * best);
}

}  // namespace

double step_response_g(double t_s, double k_g_s, double t_const_s, double duty, double dead_time_s) {
    const double tau = t_s - dead_time_s;
    if (tau <= 0.0) return 0.0;
    if (t_const_s <= 0.0) return k_g_s * duty * tau;
    // -expm1 keeps the small-tau end accurate where 1 - exp() would cancel.
    return k_g_s * duty * (tau + t_const_s * std::expm1(-tau / t_const_s));
}

ArxModel zoh_arx(double k_g_s, double t_const_s, double dt_s) {
    if (!(std::isfinite(k_g_s) && std::isfinite(t_const_s) && std::isfinite(dt_s)) || !(k_g_s > 0) ||
        !(t_const_s > 0) || !(dt_s > 0))
        throw std::invalid_argument("zoh_arx: K, T and dt must be finite and > 0");
    const double p = std::exp(-dt_s / t_const_s);
    return {-(1.0 + p), p, k_g_s * (dt_s - t_const_s * (1.0 - p)), k_g_s * (t_const_s * (1.0 - p) - p * dt_s)};
}

double p_gain_for_damping(double k_g_s, double t_const_s, double zeta) {
    return 1.0 / (4.0 * k_g_s * t_const_s * zeta * zeta);
}

StepFit fit_step_response(const std::vector<double>& t_s, const std::vector<double>& mass_g, double duty, double zeta) {
    StepFitOptions o;
    o.zeta = zeta;
    return fit_step_response(t_s, mass_g, duty, o);
}

StepFit fit_step_response(const std::vector<double>& t_s, const std::vector<double>& mass_g, double duty,
                          const StepFitOptions& options) {
    if (t_s.size() != mass_g.size()) throw std::invalid_argument("fit_step_response: t and mass differ in length");
    if (t_s.size() < 5) throw std::invalid_argument("fit_step_response: need at least 5 samples");
    if (!(duty > 0.0)) throw std::invalid_argument("fit_step_response: duty must be > 0");
    if (!(options.zeta > 0.0)) throw std::invalid_argument("fit_step_response: zeta must be > 0");
    for (std::size_t i = 0; i < t_s.size(); ++i)
        if (!std::isfinite(t_s[i]) || !std::isfinite(mass_g[i]))
            throw std::invalid_argument("fit_step_response: non-finite sample");
    const double t_end = *std::max_element(t_s.begin(), t_s.end());
    if (!(t_end > 0.0)) throw std::invalid_argument("fit_step_response: no samples after the step");

    const double t_lo = std::max(1e-4, 1e-4 * t_end);
    const double t_hi = t_end;
    auto best_tc = [&](double td) {
        return minimise_1d([&](double tc) { return solve_linear(t_s, mass_g, duty, tc, td, options.fit_offset).sse; },
                           t_lo, t_hi, true, 120);
    };
    double td = 0.0;
    if (options.fit_dead_time && options.max_dead_time_s > 0.0) {
        const double td_hi = std::min(options.max_dead_time_s, 0.5 * t_end);
        td = minimise_1d(
            [&](double d) { return solve_linear(t_s, mass_g, duty, best_tc(d), d, options.fit_offset).sse; }, 0.0,
            td_hi, false, 41);
    }
    const double tc = best_tc(td);
    const Profile p = solve_linear(t_s, mass_g, duty, tc, td, options.fit_offset);
    if (!(p.k > 0.0) || !std::isfinite(p.sse))
        throw std::runtime_error("fit_step_response: the mass does not rise with the duty");

    StepFit fit;
    fit.k_g_s = p.k;
    fit.t_s = tc;
    fit.dead_time_s = td;
    fit.offset_g = p.offset;
    fit.rmse_g = std::sqrt(p.sse / static_cast<double>(t_s.size()));
    fit.kp_duty_per_g = p_gain_for_damping(fit.k_g_s, fit.t_s, options.zeta);
    return fit;
}

}  // namespace feeder::calib
