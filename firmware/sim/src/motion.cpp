// Platform motion: slider-crank kinematics in closed form, random sea by spectral synthesis.
#include "feeder/sim/motion.hpp"

#include <algorithm>
#include <cmath>
#include <complex>

namespace feeder::sim {

namespace {
constexpr double kPi = 3.14159265358979323846;
}

MotionState slider_crank(double r, double d, double w, double psi) {
    MotionState m;
    const double s = std::sin(psi), c = std::cos(psi);
    const double den = r * r + d * d + 2.0 * r * d * c;  // (d + r cos)^2 + (r sin)^2
    m.pitch = std::atan2(r * s, d + r * c);
    m.pitch_rate = r * w * (r + d * c) / den;
    m.pitch_acc = r * d * w * w * s * (r * r - d * d) / (den * den);
    return m;
}

double jonswap(double omega, double hs, double tp, double gamma) {
    if (omega <= 0.0) return 0.0;
    const double wp = 2.0 * kPi / tp;
    const double sigma = omega <= wp ? 0.07 : 0.09;
    const double rr = std::exp(-(omega - wp) * (omega - wp) / (2.0 * sigma * sigma * wp * wp));
    const double pm =
        (5.0 / 16.0) * hs * hs * std::pow(wp, 4) / std::pow(omega, 5) * std::exp(-1.25 * std::pow(wp / omega, 4));
    return pm * std::pow(gamma, rr);
}

void SpectralProcess::build(const Platform& p, const DofSpectrum& dof, std::mt19937_64& rng, double dt) {
    const int n = std::max(1, p.components);
    const double wp = 2.0 * kPi / p.peak_period_s;
    const double wn = 2.0 * kPi / dof.natural_period_s;
    auto density = [&](double w) {
        const double r = w / wn;
        const double h2 = 1.0 / ((1.0 - r * r) * (1.0 - r * r) + (2.0 * dof.damping * r) * (2.0 * dof.damping * r));
        return jonswap(w, p.significant_wave_height_m, p.peak_period_s, p.gamma) * h2;
    };
    // Band that holds the response's energy: scan widely, keep where density > 1e-4 of its peak.
    const double w_lo = 0.05 * std::min(wp, wn), w_hi = 6.0 * std::max(wp, wn);
    const int scan = 4000;
    double peak = 0;
    for (int i = 0; i <= scan; ++i) peak = std::max(peak, density(w_lo + (w_hi - w_lo) * i / scan));
    double a = w_hi, b = w_lo;
    for (int i = 0; i <= scan; ++i) {
        const double w = w_lo + (w_hi - w_lo) * i / scan;
        if (density(w) > 1e-4 * peak) {
            a = std::min(a, w);
            b = std::max(b, w);
        }
    }
    if (!(b > a)) {
        a = w_lo;
        b = w_hi;
    }
    const double dw = (b - a) / n;
    std::uniform_real_distribution<double> u01(0.0, 1.0);
    amp_.assign(n, 0);
    omega_.assign(n, 0);
    re_.assign(n, 0);
    im_.assign(n, 0);
    rot_re_.assign(n, 0);
    rot_im_.assign(n, 0);
    double var = 0;
    for (int i = 0; i < n; ++i) {
        // jittered frequencies: the sum never repeats within a run
        const double w = a + dw * (i + u01(rng));
        const double ph = 2.0 * kPi * u01(rng);
        omega_[i] = w;
        amp_[i] = std::sqrt(2.0 * density(w) * dw);
        var += 0.5 * amp_[i] * amp_[i];
        re_[i] = std::cos(ph);
        im_[i] = std::sin(ph);
        rot_re_[i] = std::cos(w * dt);
        rot_im_[i] = std::sin(w * dt);
    }
    const double scale = var > 0 ? dof.rms / std::sqrt(var) : 0.0;
    for (double& x : amp_) x *= scale;
    rms_ = dof.rms;
    steps_ = 0;
}

void SpectralProcess::sample(double& x, double& v, double& a) const {
    x = v = a = 0;
    for (size_t i = 0; i < amp_.size(); ++i) {
        // A cos(phi), -A w sin(phi), -A w^2 cos(phi)
        const double c = amp_[i] * re_[i], s = amp_[i] * im_[i];
        x += c;
        v -= omega_[i] * s;
        a -= omega_[i] * omega_[i] * c;
    }
}

void SpectralProcess::advance() {
    for (size_t i = 0; i < amp_.size(); ++i) {
        const double r = re_[i] * rot_re_[i] - im_[i] * rot_im_[i];
        const double m = re_[i] * rot_im_[i] + im_[i] * rot_re_[i];
        re_[i] = r;
        im_[i] = m;
    }
    // renormalise now and then: repeated rotation slowly changes the phasor's length
    if (++steps_ % 1000 == 0) {
        for (size_t i = 0; i < amp_.size(); ++i) {
            const double n = std::hypot(re_[i], im_[i]);
            re_[i] /= n;
            im_[i] /= n;
        }
    }
}

MotionModel::MotionModel(const Scenario& s, uint64_t seed, bool random_phase) : p_(s.platform) {
    dt_ = 1.0 / s.physics_rate_hz;
    std::mt19937_64 rng(seed ^ 0x6d6f74696f6eULL);
    phase_ = p_.crank_phase_rad;
    if (p_.motion == Motion::kSliderCrank && random_phase) {
        std::uniform_real_distribution<double> u(0.0, 2.0 * kPi);
        phase_ = u(rng);
    }
    if (p_.motion == Motion::kRandomSea) {
        pitch_.build(p_, p_.pitch, rng, dt_);
        roll_.build(p_, p_.roll, rng, dt_);
        heave_.build(p_, p_.heave, rng, dt_);
    }
}

MotionState MotionModel::at_step() const {
    switch (p_.motion) {
        case Motion::kStill: return MotionState{};
        case Motion::kSliderCrank: {
            const double w = 2.0 * kPi * p_.crank_rpm / 60.0;
            return slider_crank(p_.crank_radius_m, p_.pivot_distance_m, w, w * t_ + phase_);
        }
        case Motion::kRandomSea: {
            MotionState m;
            pitch_.sample(m.pitch, m.pitch_rate, m.pitch_acc);
            roll_.sample(m.roll, m.roll_rate, m.roll_acc);
            heave_.sample(m.heave, m.heave_rate, m.heave_acc);
            return m;
        }
    }
    return MotionState{};
}

void MotionModel::advance() {
    t_ += dt_;
    if (p_.motion == Motion::kRandomSea) {
        pitch_.advance();
        roll_.advance();
        heave_.advance();
    }
}

}  // namespace feeder::sim
