// Plant identification from the paper's step test: K/(s(Ts+1)) fitted by least squares, P gain by Eq. 11.
#pragma once
#include <vector>

namespace feeder::calib {

// k_g_s: feed rate at full duty (g/s per unit duty); t_s: motor lag time constant;
// kp_duty_per_g: P gain for the requested damping ratio.
struct StepFit {
    double k_g_s = 0.0;
    double t_s = 0.0;
    double rmse_g = 0.0;
    double kp_duty_per_g = 0.0;
    double dead_time_s = 0.0;  // 0 unless StepFitOptions::fit_dead_time
    double offset_g = 0.0;     // 0 unless StepFitOptions::fit_offset
};

struct StepFitOptions {
    double zeta = 1.0;             // damping ratio for the P gain (>= 1: no overshoot)
    bool fit_dead_time = false;    // also fit a transport delay before the response starts
    double max_dead_time_s = 2.0;  // search range of the delay
    bool fit_offset = false;       // also fit a constant mass offset (scale not tared)
};

// Step response of K/(s(Ts+1)) to a duty step `duty` at t = dead_time:
// mass(t) = K u (tau - T (1 - exp(-tau/T))), tau = t - dead_time, 0 before the step.
double step_response_g(double t_s, double k_g_s, double t_const_s, double duty, double dead_time_s = 0.0);

// Eq. 11: closed loop T s^2 + s + K Kp = 0, damping zeta = 1 / (2 sqrt(K Kp T)), so
// Kp = 1 / (4 K T zeta^2).
double p_gain_for_damping(double k_g_s, double t_const_s, double zeta);

// The zero-order-hold discretisation of K/(s(Ts+1)) at the sampling period dt, in the STR's ARX
// form y_k = -a1 y_{k-1} - a2 y_{k-2} + b1 u_{k-1} + b2 u_{k-2}: poles at 1 and p = exp(-dt/T),
// a1 = -(1 + p), a2 = p, b1 = K (dt - T (1 - p)), b2 = K (T (1 - p) - p dt). Throws
// std::invalid_argument unless K, T and dt are finite and > 0.
struct ArxModel {
    double a1 = 0, a2 = 0, b1 = 0, b2 = 0;
};
ArxModel zoh_arx(double k_g_s, double t_const_s, double dt_s);

// Least squares on the step response (t = 0 is the step). K (and the offset) are solved in
// closed form for each T (and dead time), T by a log-spaced scan refined by golden section.
// Throws std::invalid_argument for mismatched or too few samples, duty <= 0 or zeta <= 0.
StepFit fit_step_response(const std::vector<double>& t_s, const std::vector<double>& mass_g, double duty,
                          double zeta = 1.0);
StepFit fit_step_response(const std::vector<double>& t_s, const std::vector<double>& mass_g, double duty,
                          const StepFitOptions& options);

}  // namespace feeder::calib
