// Dose controllers (paper Sections 2.4, 2.5): fixed P, Fuzzy-P (Mamdani) and the self-tuning regulator.
#pragma once
#include <stdint.h>

namespace feeder {

enum class ControllerKind : uint8_t { kP = 0, kFuzzy = 1, kStr = 2 };

constexpr int kFuzzySets = 5;

// Fuzzy-P system: one input (error_g = target - mass) and one output (duty), five rules
// "if error is e_i then duty is d_i", Mamdani (min implication, max aggregation), centroid.
//
// Membership functions (the same ones to_fll() writes for fuzzylite):
//  - input e_i: triangular partition of unity over the strictly ascending in_center_g:
//      e_0 = Ramp(c1 -> c0): 1 for x <= c0, falls linearly to 0 at c1 (left shoulder),
//      e_i = Triangle(c_{i-1}, c_i, c_{i+1}) for i = 1..3,
//      e_4 = Ramp(c3 -> c4): 0 for x <= c3, 1 for x >= c4 (right shoulder).
//    The error is saturated to [e_min_g, e_max_g] (the training range) before fuzzification,
//    so at most two adjacent sets fire and their degrees sum to 1.
//  - output d_i: Triangle(out_left_duty[i], out_center_duty[i], out_right_duty[i]); any
//    left < centre < right is accepted. The trainer makes them symmetric (half-width: half the
//    gap between the neighbouring output centres, at least a floor), so a lone firing set
//    defuzzifies to its own centre.
//  - centroid: midpoint rule over `resolution` points of [out_min_duty, out_max_duty]
//    (fuzzylite's Centroid::defuzzify); the points are not stored.
struct FuzzySystem {
    float in_center_g[kFuzzySets] = {};
    float out_center_duty[kFuzzySets] = {};
    float e_min_g = 0.0f, e_max_g = 0.0f;
    float out_left_duty[kFuzzySets] = {};
    float out_right_duty[kFuzzySets] = {};
    float out_min_duty = 0.0f, out_max_duty = 1.0f;
    int16_t resolution = 200;
};

// Self-tuning regulator: RLS on y_k = -a1 y_{k-1} - a2 y_{k-2} + b1 u_{k-1} + b2 u_{k-2},
// y = mass since the segment started, u = applied duty. The estimates of a tick are valid when
// ticks since start() >= min_ticks, |1 + a1 + a2| <= constraint_tol, and K = str_gain() is
// finite with 0 < K <= kmax. For min_ticks the duty is init_duty (+- dither) while the error
// is positive, duty_min otherwise (the paper's 8 s of constant effort); from then on u = K e,
// with K taken from every valid tick and held through invalid ones. The prior theta0's own K
// (when it passes the same test but the tick count) is the valid K a segment starts with: with
// a prior the law switches at min_ticks whatever the estimates then are; without one (theta0
// all 0 has no K) the constant effort lasts until the first valid tick.
struct StrParams {
    float lambda = 0.98f;                        // forgetting factor, 0 < lambda <= 1
    float p0 = 1000.0f;                          // initial covariance P = p0 * I
    float init_duty = 0.5f;                      // constant effort until the estimates are valid
    int16_t min_ticks = 80;                      // ticks of constant effort at least (paper: 8 s at 10 Hz)
    float constraint_tol = 0.02f;                // |1 + a1 + a2| allowed (Eq. 17, pole at z = 1)
    float kmax = 1.0f;                           // duty per g; a larger tuned gain means the model is not there yet
    float trace_max = 0.0f;                      // covariance trace above which forgetting stops; 0 = 4 * p0
    float theta0[4] = {0.0f, 0.0f, 0.0f, 0.0f};  // initial a1, a2, b1, b2
    // Pseudo-random +-dither on the constant effort (0 = the paper's plain constant effort).
    // A constant duty only shows b1 + b2, not b1 and b2 apart; the dither excites them.
    float dither_duty = 0.0f;
};

struct ControllerConfig {
    ControllerKind kind = ControllerKind::kP;
    float tick_hz = 10.0f;
    float kp_duty_per_g = 0.01f;
    FuzzySystem fuzzy{};
    StrParams str{};
    float duty_min = 0.0f, duty_max = 1.0f;
};

// True when the system can be inferred: finite values, ascending input centres, e_min < e_max,
// output triangles with left < centre < right that overlap [out_min, out_max], resolution in
// [10, 10000].
bool fuzzy_valid(const FuzzySystem& fs);

// Mamdani inference with centroid defuzzification; the error is saturated to the training range.
// The result is not clamped to any duty limits. The system must satisfy fuzzy_valid().
float fuzzy_infer(const FuzzySystem& fs, float error_g);

// Degree of input set i (0..4) for the (saturated) error.
float fuzzy_input_degree(const FuzzySystem& fs, int set, float error_g);

// P gain at the upper end of the overdamped interval [0, K] of the closed loop
// z^2 + (a1 + K b1) z + (a2 + K b2): the smallest K >= 0 where the discriminant
// (a1 + K b1)^2 - 4 (a2 + K b2) reaches zero. Returns +infinity when the poles stay real for
// every K >= 0 (no upper end) and NaN when they are already complex at K = 0.
float str_gain(float a1, float a2, float b1, float b2);

// Recursive least squares with exponential forgetting on a 4-parameter regression.
class ArxRls {
public:
    static constexpr int kN = 4;
    void configure(float lambda, float p0, float trace_max, const float theta0[kN]);
    void reset();
    // One update with regressor phi and measurement y; returns the a-priori prediction error.
    float update(const float phi[kN], float y);
    float theta(int i) const { return theta_[i]; }
    float covariance(int i, int j) const { return p_[i][j]; }

private:
    float lambda_ = 0.98f, p0_ = 1000.0f, trace_max_ = 4000.0f;
    float theta0_[kN] = {};
    float theta_[kN] = {};
    float p_[kN][kN] = {};
};

// ARX estimator of the STR: RLS on the model above, written as
//   y_k - y_{k-2} = -a1 (y_{k-1} - y_{k-2}) - s y_{k-2} + b1 u_{k-1} + b2 u_{k-2},  s = 1 + a1 + a2,
// which is the same least-squares problem, but the regressors (a mass increment and a mass)
// are far from collinear, where y_{k-1} and y_{k-2} nearly coincide; that is what keeps the
// float covariance update sound over a whole dose. s is Eq. 17's residual (0 at a pole z = 1).
class StrEstimator {
public:
    void configure(float lambda, float p0, float trace_max, const float theta0_a1a2b1b2[4]);
    void reset();
    // One tick: y = mass now, u_prev = duty applied during the last tick. The first two ticks
    // only fill the history.
    void update(float y, float u_prev);
    float a1() const { return rls_.theta(0); }
    float a2() const { return rls_.theta(1) - 1.0f - rls_.theta(0); }
    float b1() const { return rls_.theta(2); }
    float b2() const { return rls_.theta(3); }
    float constraint() const { return rls_.theta(1); }  // 1 + a1 + a2
    uint32_t updates() const { return updates_; }

private:
    ArxRls rls_{};
    float y_[2] = {};  // y_{k-1}, y_{k-2}
    float u_[2] = {};  // u_{k-1}, u_{k-2}
    uint32_t seen_ = 0, updates_ = 0;
};

class DoseController {
public:
    // Returns false (and outputs duty_min until a good configure) for an unusable configuration.
    bool configure(const ControllerConfig& cfg);
    // New dose segment: resets the RLS state, the histories and the tuned gain.
    void start();
    // One tick: error = target - mass; returns the duty in [duty_min, duty_max].
    float step(float target_g, float mass_g);
    // Effective gain in duty per g: kp for P; last duty / last error for fuzzy (0 at zero
    // error); for the STR the valid K it holds (tuned, else the prior's; 0 when it has none).
    float gain() const;
    // STR: true once a valid gain has been tuned in this segment from its own estimates.
    bool str_valid() const { return tuned_; }
    // STR: the P law u = K e is running (min_ticks passed and a valid K, tuned or the prior's).
    bool str_law_running() const { return law_running_; }
    // STR: the current estimates pass the validity test this tick.
    bool str_estimate_valid() const { return estimate_valid_; }
    float a1() const { return est_.a1(); }
    float a2() const { return est_.a2(); }
    float b1() const { return est_.b1(); }
    float b2() const { return est_.b2(); }
    const StrEstimator& str_estimator() const { return est_; }
    uint32_t ticks() const { return ticks_; }
    bool configured() const { return configured_; }
    const ControllerConfig& config() const { return cfg_; }

private:
    float str_law(float error_g);

    ControllerConfig cfg_{};
    bool configured_ = false;
    StrEstimator est_{};
    float y0_g_ = 0.0f;
    float k_ = 0.0f;
    bool tuned_ = false;
    bool k_valid_ = false;  // k_ is a valid K (tuned, or the prior's)
    bool law_running_ = false;
    bool estimate_valid_ = false;
    float last_error_g_ = 0.0f;
    float last_duty_ = 0.0f;
    uint32_t ticks_ = 0;
    uint8_t prbs_ = 0x5Au;
};

}  // namespace feeder
