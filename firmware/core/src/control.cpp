// Dose controllers: P, Mamdani Fuzzy-P with centroid defuzzification, RLS self-tuning regulator.
#include "feeder/control.hpp"

#include <math.h>

namespace feeder {

namespace {

bool finite(float x) { return (x - x) == 0.0f; }  // false for NaN and +-inf

float clampf(float x, float lo, float hi) {
    if (!(x == x)) return lo;  // NaN: the safe side is the motor stopped
    return x < lo ? lo : (x > hi ? hi : x);
}

// fuzzylite's Triangle: 0 outside [l, r], linear up to 1 at c and back down.
float triangle(float x, float l, float c, float r) {
    if (x < l || x > r) return 0.0f;
    if (x == c) return 1.0f;
    if (x < c) return (x - l) / (c - l);
    return (r - x) / (r - c);
}

}  // namespace

bool fuzzy_valid(const FuzzySystem& fs) {
    if (!finite(fs.e_min_g) || !finite(fs.e_max_g) || !(fs.e_min_g < fs.e_max_g)) return false;
    if (!finite(fs.out_min_duty) || !finite(fs.out_max_duty) || !(fs.out_min_duty < fs.out_max_duty)) return false;
    if (fs.resolution < 10 || fs.resolution > 10000) return false;
    for (int i = 0; i < kFuzzySets; ++i) {
        if (!finite(fs.in_center_g[i])) return false;
        if (i > 0 && !(fs.in_center_g[i - 1] < fs.in_center_g[i])) return false;
        const float l = fs.out_left_duty[i], c = fs.out_center_duty[i], r = fs.out_right_duty[i];
        if (!finite(l) || !finite(c) || !finite(r) || !(l < c) || !(c < r)) return false;
        // Each consequent needs some area inside the integration range, or a lone firing
        // set would leave the centroid undefined.
        if (!(r > fs.out_min_duty) || !(l < fs.out_max_duty)) return false;
    }
    return true;
}

float fuzzy_input_degree(const FuzzySystem& fs, int set, float error_g) {
    const float* c = fs.in_center_g;
    const float x = clampf(error_g, fs.e_min_g, fs.e_max_g);
    if (set <= 0) {
        if (x <= c[0]) return 1.0f;
        if (x >= c[1]) return 0.0f;
        return (c[1] - x) / (c[1] - c[0]);
    }
    if (set >= kFuzzySets - 1) {
        const int n = kFuzzySets - 1;
        if (x >= c[n]) return 1.0f;
        if (x <= c[n - 1]) return 0.0f;
        return (x - c[n - 1]) / (c[n] - c[n - 1]);
    }
    return triangle(x, c[set - 1], c[set], c[set + 1]);
}

namespace {

// x_j of the centroid's midpoint rule, computed one way everywhere so that index bounds found
// by comparing x_j agree exactly with the per-point comparisons they replace.
inline float sample_x(float lo, float dx, int j) { return lo + (static_cast<float>(j) + 0.5f) * dx; }

// First j in [j_lo, j_hi] with x_j >= v (strict: x_j > v), j_hi + 1 when none. x_j is
// non-decreasing in j (rounding is monotonic), so the answer is a boundary; a guess from the
// arithmetic, then single steps with the real comparisons.
int first_at_or_above(float lo, float dx, float v, int j_lo, int j_hi, bool strict) {
    auto hit = [&](int j) { return strict ? sample_x(lo, dx, j) > v : sample_x(lo, dx, j) >= v; };
    const float g = (v - lo) / dx - 0.5f;  // NaN-safe: a NaN guess starts at j_lo
    int j = j_lo;
    if (g > static_cast<float>(j_lo)) j = g < static_cast<float>(j_hi) ? static_cast<int>(g) : j_hi + 1;
    while (j > j_lo && hit(j - 1)) --j;
    while (j <= j_hi && !hit(j)) ++j;
    return j;
}

// Where a fired consequent triangle (l, c, r) is which piece, in sample indices: 0 before
// `rise`, (x - l) / (c - l) before `peak`, 1 before `fall` (x == c), (r - x) / (r - c) before
// `end`, 0 from there. The same pieces triangle() picks by comparing x.
struct Piece {
    int rise, peak, fall, end;
};

}  // namespace

float fuzzy_infer(const FuzzySystem& fs, float error_g) {
    // Rule firing degrees; only the (at most two) firing rules are looked at per point.
    float w[kFuzzySets];
    int active[kFuzzySets];
    int n_active = 0;
    int best = 0;
    for (int i = 0; i < kFuzzySets; ++i) {
        w[i] = fuzzy_input_degree(fs, i, error_g);
        if (w[i] > 0.0f) active[n_active++] = i;
        if (w[i] > w[best]) best = i;
    }
    // Midpoint rule as fuzzylite's Centroid: x_j = min + (j + 0.5) dx.
    const int n = fs.resolution;
    const float lo = fs.out_min_duty;
    const float dx = (fs.out_max_duty - lo) / static_cast<float>(n);
    // Each fired set's pieces as index ranges, found once: the loop below then compares no x
    // against l, c or r (four soft-float comparisons per set and point on the chip), and points
    // outside every fired set, which add exactly 0 to both sums, are not visited. The sums are
    // the same to the bit as sampling every point with triangle() (test_control.cpp).
    Piece pc[kFuzzySets];
    int j0 = n, j1 = 0;
    for (int a = 0; a < n_active; ++a) {
        const int i = active[a];
        const float l = fs.out_left_duty[i], c = fs.out_center_duty[i], r = fs.out_right_duty[i];
        Piece& p = pc[a];
        p.rise = first_at_or_above(lo, dx, l, 0, n - 1, false);       // x >= l
        p.peak = first_at_or_above(lo, dx, c, p.rise, n - 1, false);  // x >= c
        p.fall = first_at_or_above(lo, dx, c, p.peak, n - 1, true);   // x > c
        p.end = first_at_or_above(lo, dx, r, p.fall, n - 1, true);    // x > r
        if (p.rise < j0) j0 = p.rise;
        if (p.end > j1) j1 = p.end;
    }
    float area = 0.0f, moment = 0.0f;
    for (int j = j0; j < j1; ++j) {
        const float x = sample_x(lo, dx, j);
        float mu = 0.0f;
        for (int a = 0; a < n_active; ++a) {
            const Piece& p = pc[a];
            if (j < p.rise || j >= p.end) continue;
            const int i = active[a];
            float m;
            if (j < p.peak)
                m = (x - fs.out_left_duty[i]) / (fs.out_center_duty[i] - fs.out_left_duty[i]);
            else if (j < p.fall)
                m = 1.0f;
            else
                m = (fs.out_right_duty[i] - x) / (fs.out_right_duty[i] - fs.out_center_duty[i]);
            if (m > w[i]) m = w[i];  // min implication
            if (m > mu) mu = m;      // max aggregation
        }
        area += mu;
        moment += mu * x;
    }
    // A consequent narrower than dx can be missed by every point: fall back to the
    // strongest rule's centre rather than 0/0.
    if (!(area > 0.0f)) return fs.out_center_duty[best];
    return moment / area;
}

float str_gain(float a1, float a2, float b1, float b2) {
    // D(K) = (a1 + K b1)^2 - 4 (a2 + K b2) = A K^2 + B K + C.
    const float A = b1 * b1;
    const float B = 2.0f * a1 * b1 - 4.0f * b2;
    const float C = a1 * a1 - 4.0f * a2;
    if (!finite(A) || !finite(B) || !finite(C)) return NAN;
    if (C < 0.0f) return NAN;  // complex poles already at K = 0: no interval starts there
    const float disc = B * B - 4.0f * A * C;
    if (disc < 0.0f) return INFINITY;  // D > 0 for every K
    // Smaller root written as 2C / (-B + sqrt(disc)): no cancellation when 4AC << B^2, and
    // it is also the root of the linear case A = 0.
    const float den = -B + sqrtf(disc);
    if (!(den > 0.0f)) return INFINITY;  // both roots negative: no upper end for K >= 0
    return 2.0f * C / den;
}

void ArxRls::configure(float lambda, float p0, float trace_max, const float theta0[kN]) {
    lambda_ = lambda;
    p0_ = p0;
    trace_max_ = trace_max > 0.0f ? trace_max : 4.0f * p0;
    for (int i = 0; i < kN; ++i) theta0_[i] = theta0 ? theta0[i] : 0.0f;
    reset();
}

void ArxRls::reset() {
    for (int i = 0; i < kN; ++i) {
        theta_[i] = theta0_[i];
        for (int j = 0; j < kN; ++j) p_[i][j] = (i == j) ? p0_ : 0.0f;
    }
}

float ArxRls::update(const float phi[kN], float y) {
    float pphi[kN];
    float denom = lambda_;
    float pred = 0.0f;
    for (int i = 0; i < kN; ++i) {
        float s = 0.0f;
        for (int j = 0; j < kN; ++j) s += p_[i][j] * phi[j];
        pphi[i] = s;
        pred += phi[i] * theta_[i];
    }
    for (int i = 0; i < kN; ++i) denom += phi[i] * pphi[i];
    const float err = y - pred;
    if (!(denom > 0.0f) || !finite(err)) return err;
    float trace = 0.0f;
    for (int i = 0; i < kN; ++i) trace += p_[i][i];
    // Without excitation (motor stopped) forgetting inflates P without bound; stop forgetting
    // once P is back at its initial uncertainty.
    const float lam = (trace > trace_max_) ? 1.0f : lambda_;
    float gain[kN];
    for (int i = 0; i < kN; ++i) {
        gain[i] = pphi[i] / denom;
        theta_[i] += gain[i] * err;
    }
    for (int i = 0; i < kN; ++i) {
        for (int j = i; j < kN; ++j) {
            // Kept symmetric by construction: float round-off otherwise drifts P indefinite.
            const float v = (p_[i][j] - gain[i] * pphi[j]) / lam;
            p_[i][j] = v;
            p_[j][i] = v;
        }
    }
    return err;
}

void StrEstimator::configure(float lambda, float p0, float trace_max, const float theta0_a1a2b1b2[4]) {
    float t[ArxRls::kN] = {0.0f, 0.0f, 0.0f, 0.0f};
    if (theta0_a1a2b1b2) {
        const float* q = theta0_a1a2b1b2;
        t[0] = q[0];
        t[1] = 1.0f + q[0] + q[1];
        t[2] = q[2];
        t[3] = q[3];
    }
    rls_.configure(lambda, p0, trace_max, t);
    reset();
}

void StrEstimator::reset() {
    rls_.reset();
    y_[0] = y_[1] = 0.0f;
    u_[0] = u_[1] = 0.0f;
    seen_ = 0;
    updates_ = 0;
}

void StrEstimator::update(float y, float u_prev) {
    u_[1] = u_[0];
    u_[0] = u_prev;
    if (seen_ >= 2) {
        const float phi[ArxRls::kN] = {-(y_[0] - y_[1]), -y_[1], u_[0], u_[1]};
        rls_.update(phi, y - y_[1]);
        ++updates_;
    }
    y_[1] = y_[0];
    y_[0] = y;
    ++seen_;
}

bool DoseController::configure(const ControllerConfig& cfg) {
    configured_ = false;
    cfg_ = cfg;
    if (!finite(cfg.tick_hz) || !(cfg.tick_hz > 0.0f)) return false;
    if (!finite(cfg.duty_min) || !finite(cfg.duty_max)) return false;
    if (!(cfg.duty_min >= 0.0f) || !(cfg.duty_max <= 1.0f) || !(cfg.duty_min < cfg.duty_max)) return false;
    switch (cfg.kind) {
        case ControllerKind::kP:
            if (!finite(cfg.kp_duty_per_g) || !(cfg.kp_duty_per_g > 0.0f)) return false;
            break;
        case ControllerKind::kFuzzy:
            if (!fuzzy_valid(cfg.fuzzy)) return false;
            break;
        case ControllerKind::kStr: {
            const StrParams& s = cfg.str;
            if (!(s.lambda > 0.0f) || !(s.lambda <= 1.0f)) return false;
            if (!finite(s.p0) || !(s.p0 > 0.0f)) return false;
            if (!(s.init_duty >= cfg.duty_min) || !(s.init_duty <= cfg.duty_max)) return false;
            if (s.min_ticks < 2) return false;  // two ticks of history before the first update
            if (!finite(s.constraint_tol) || !(s.constraint_tol > 0.0f)) return false;
            if (!finite(s.kmax) || !(s.kmax > 0.0f)) return false;
            if (!finite(s.trace_max) || s.trace_max < 0.0f) return false;
            if (!finite(s.dither_duty) || s.dither_duty < 0.0f) return false;
            for (float t : s.theta0)
                if (!finite(t)) return false;
            est_.configure(s.lambda, s.p0, s.trace_max, s.theta0);
            break;
        }
        default: return false;
    }
    configured_ = true;
    start();
    return true;
}

void DoseController::start() {
    est_.reset();
    y0_g_ = 0.0f;
    k_ = 0.0f;
    tuned_ = false;
    law_running_ = false;
    k_valid_ = false;
    if (cfg_.kind == ControllerKind::kStr) {
        // the prior's K: what the law holds until the estimates give a valid one of their own
        const float* t = cfg_.str.theta0;
        const float k0 = str_gain(t[0], t[1], t[2], t[3]);
        if (fabsf(1.0f + t[0] + t[1]) <= cfg_.str.constraint_tol && finite(k0) && k0 > 0.0f && k0 <= cfg_.str.kmax) {
            k_ = k0;
            k_valid_ = true;
        }
    }
    estimate_valid_ = false;
    last_error_g_ = 0.0f;
    last_duty_ = cfg_.duty_min;
    ticks_ = 0;
    prbs_ = 0x5Au;
}

float DoseController::str_law(float error_g) {
    const StrParams& s = cfg_.str;
    const float k = str_gain(est_.a1(), est_.a2(), est_.b1(), est_.b2());
    estimate_valid_ = ticks_ >= static_cast<uint32_t>(s.min_ticks) && fabsf(est_.constraint()) <= s.constraint_tol &&
                      finite(k) && k > 0.0f && k <= s.kmax;
    if (estimate_valid_) {
        k_ = k;
        tuned_ = true;
        k_valid_ = true;
    }
    // After the constant effort, a tick of bad estimates keeps the last valid gain instead of
    // falling back.
    law_running_ = k_valid_ && ticks_ >= static_cast<uint32_t>(s.min_ticks);
    if (law_running_) return k_ * error_g;
    if (!(error_g > 0.0f)) return cfg_.duty_min;
    if (s.dither_duty > 0.0f) {
        // 7-bit maximal-length LFSR (x^7 + x^6 + 1): deterministic, period 127 ticks.
        const uint8_t bit = static_cast<uint8_t>(((prbs_ >> 6) ^ (prbs_ >> 5)) & 1u);
        prbs_ = static_cast<uint8_t>(((prbs_ << 1) | bit) & 0x7Fu);
        return bit ? s.init_duty + s.dither_duty : s.init_duty - s.dither_duty;
    }
    return s.init_duty;
}

float DoseController::step(float target_g, float mass_g) {
    if (!configured_) return cfg_.duty_min;
    const float e = target_g - mass_g;
    float u = cfg_.duty_min;
    switch (cfg_.kind) {
        case ControllerKind::kP: u = cfg_.kp_duty_per_g * e; break;
        case ControllerKind::kFuzzy: u = fuzzy_infer(cfg_.fuzzy, e); break;
        case ControllerKind::kStr: {
            // Mass since the segment started: the integrating model does not care about the
            // offset, and float RLS keeps more digits on small numbers.
            if (ticks_ == 0) y0_g_ = mass_g;
            // The regression sees the duty actually applied, after saturation.
            est_.update(mass_g - y0_g_, last_duty_);
            u = str_law(e);
            break;
        }
    }
    u = clampf(u, cfg_.duty_min, cfg_.duty_max);
    last_error_g_ = e;
    last_duty_ = u;
    ++ticks_;
    return u;
}

float DoseController::gain() const {
    switch (cfg_.kind) {
        case ControllerKind::kP: return cfg_.kp_duty_per_g;
        case ControllerKind::kFuzzy: return (last_error_g_ != 0.0f) ? last_duty_ / last_error_g_ : 0.0f;
        case ControllerKind::kStr: return k_valid_ ? k_ : 0.0f;
    }
    return 0.0f;
}

}  // namespace feeder
