// Per-sample mass models: the paper's physics model (Eqs. 2-3), its basis-function model
// (Eq. 5), and this project's rigid-body model. Templates so that the firmware (float) and
// the host calibration (double, Ceres jets) evaluate exactly the same expression.
#pragma once
#include <stdint.h>
#include <cmath>

#include "feeder/trig.hpp"

namespace feeder {

// ---------------------------------------------------------------------------------------
// Paper pipeline. The published text lost its equations; the model below is rebuilt from
// the description of Section 2.3 and Figure 10: a static cos(theta) term on the total load,
// then a linear theta term, theta_dot^2, theta_dot and theta_ddot, all modulated by an
// exponential that decays with the load on the tray.
//
//   y      = (counts - a) / b                    raw grams from the scale's linear calibration
//   m_hat  = c1 * (y + c0) / cos(theta) - c0
//          + exp(-c6 * max(y, 0)) * (c2*theta + c3*theta_dot^2 + c4*theta_dot + c5*theta_ddot)
// ---------------------------------------------------------------------------------------
// The models' trigonometry: the host fits evaluate them in double or in Ceres' Jets (found by
// ADL), the firmware in float through feeder/trig.hpp, which spares the image newlib's
// large-argument reduction (the angles here are platform tilts, below pi).
template <typename T>
T cos_of(const T& x) {
    using std::cos;
    return cos(x);
}
template <typename T>
T sin_of(const T& x) {
    using std::sin;
    return sin(x);
}
inline float cos_of(const float& x) { return cos_rad(x); }
inline float sin_of(const float& x) { return sin_rad(x); }

constexpr int kPaperCoeffs = 7;

struct PaperFeatures {
    float y_g = 0.0f;           // (counts - a) / b
    float theta_rad = 0.0f;     // fused pitch
    float rate_rad_s = 0.0f;    // pitch rate (gyro)
    float accel_rad_s2 = 0.0f;  // pitch angular acceleration (gyro difference)
};

template <typename T>
T paper_mass(const PaperFeatures& f, const T* c) {
    using std::exp;
    const T y = T(f.y_g);
    const T th = T(f.theta_rad);
    const T w = T(f.rate_rad_s);
    const T a = T(f.accel_rad_s2);
    const T load = f.y_g > 0.0f ? y : T(0);
    const T stat = c[1] * (y + c[0]) / cos_of(th) - c[0];
    const T dyn = c[2] * th + c[3] * w * w + c[4] * w + c[5] * a;
    return stat + exp(-c[6] * load) * dyn;
}

// Physics model, Eq. (3): the cell reads (M + m) * (g cos(theta) - R theta_dot^2); solve for m.
// `total_g` is the reading in grams including the balance mass M (tare).
template <typename T>
T physics_mass(T total_g, T theta_rad, T rate_rad_s, T radius_m, T tare_g, T gravity_m_s2) {
    const T axial = cos_of(theta_rad) - radius_m * rate_rad_s * rate_rad_s / gravity_m_s2;
    return total_g / axial - tare_g;
}

// ---------------------------------------------------------------------------------------
// Best pipeline: rigid-body specific force along the cell axis and across it, averaged over
// the converter's window, with the heave the accelerometer sees.
//
// The HX711 averages the force over the tick that ends at the sample, while the IMU gives an
// instantaneous value at the tick; the window mean is reconstructed from the last three IMU
// samples, A(x)_k = (5 x_k + 8 x_{k-1} - x_{k-2}) / 12 (exact for a quadratic in time).
//
//   reading   Y = (counts - o) / s                      grams of force, tare included
//   axial     a = cos(th) cos(ph) - (R/g)(wx^2 + wy^2) + heave / g
//   across    t = cx * (-sin(th) + (R/g)(al_y + wx wz)) + cy * (cos(th) sin(ph) + (R/g)(-al_x + wy wz))
//   coupling  k(m) = 1 + cl * exp(-m / cd)              stronger when the tray is light
//   model     Y = (M + m) * (A(a) + k(m) * A(t))
// th, ph are the fused angles advanced by `lag` times the rates (the fusion filter's lag).
// heave is the accelerometer's axial residual after the rotation terms, washed out (high-passed)
// so that the accelerometer's bias never reaches the mass; its four regressors are linear in
// the IMU position, so they arrive here already averaged and the fit only weights them.
// ---------------------------------------------------------------------------------------
constexpr int kBestCoeffs = 14;
enum BestCoeff : int {
    kOffsetCounts = 0,  // o
    kCountsPerG,        // s
    kTareG,             // M
    kRadiusM,           // R
    kLagS,              // lag
    kCx,
    kCy,
    kCl,
    kCdG,
    kW0,
    kW1,
    kW2,
    kW3,     // heave regressor weights
    kSpare,  // reserved, kept zero
};

struct BestFeatures {
    float counts = 0.0f;
    // index 0 = this tick, 1 = previous, 2 = the one before
    float theta_rad[3] = {};
    float phi_rad[3] = {};
    float wx[3] = {}, wy[3] = {}, wz[3] = {};
    // window means of the angular acceleration: exactly (w_k - w_{k-1}) / dt
    float alx_mean = 0.0f, aly_mean = 0.0f;
    float heave[4] = {};  // window-averaged, washed-out heave regressors [m/s^2]
    float gravity_m_s2 = 9.80665f;
};

template <typename T>
inline T window_mean(const T& x0, const T& x1, const T& x2) {
    return (T(5) * x0 + T(8) * x1 - x2) / T(12);
}

template <typename T>
void best_factors(const BestFeatures& f, const T* p, T& axial, T& across) {
    const T g = T(f.gravity_m_s2);
    const T r_g = p[kRadiusM] / g;
    T ax[3], sx[3], sy[3], px[3], py[3];
    for (int i = 0; i < 3; ++i) {
        const T wx = T(f.wx[i]), wy = T(f.wy[i]), wz = T(f.wz[i]);
        const T th = T(f.theta_rad[i]) + p[kLagS] * wy;
        const T ph = T(f.phi_rad[i]) + p[kLagS] * wx;
        const T ct = cos_of(th);
        ax[i] = ct * cos_of(ph) - r_g * (wx * wx + wy * wy);
        sx[i] = -sin_of(th);
        sy[i] = ct * sin_of(ph);
        px[i] = wx * wz;
        py[i] = wy * wz;
    }
    const T tx = window_mean(sx[0], sx[1], sx[2]) + r_g * (T(f.aly_mean) + window_mean(px[0], px[1], px[2]));
    const T ty = window_mean(sy[0], sy[1], sy[2]) + r_g * (-T(f.alx_mean) + window_mean(py[0], py[1], py[2]));
    const T heave = p[kW0] * T(f.heave[0]) + p[kW1] * T(f.heave[1]) + p[kW2] * T(f.heave[2]) + p[kW3] * T(f.heave[3]);
    axial = window_mean(ax[0], ax[1], ax[2]) + heave / g;
    across = p[kCx] * tx + p[kCy] * ty;
}

// Inverts the model for m; the coupling depends on m itself, so iterate from the
// uncoupled solution (two passes: the coupling is a few percent of the axial term).
template <typename T>
T best_mass(const BestFeatures& f, const T* p) {
    using std::exp;
    T axial, across;
    best_factors(f, p, axial, across);
    const T total = (T(f.counts) - p[kOffsetCounts]) / p[kCountsPerG];
    T m = total / (axial + across) - p[kTareG];
    for (int it = 0; it < 2; ++it) {
        const T load = m > T(0) ? m : T(0);
        const T k = T(1) + p[kCl] * exp(-load / p[kCdG]);
        m = total / (axial + k * across) - p[kTareG];
    }
    return m;
}

}  // namespace feeder
