// Calibration solvers: the paper's real-coded GA and Ceres LM fits of the mass models (Eq. 6).
#include "feeder/calib/fit.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <sstream>
#include <stdexcept>

#include <ceres/ceres.h>
#include <Eigen/Dense>

namespace feeder::calib {
namespace {

using Clock = std::chrono::steady_clock;
constexpr double kPi = 3.14159265358979323846;

// exp for double and for Ceres jets alike (std::exp, or ceres::exp found by ADL)
template <typename T>
T exp_any(const T& x) {
    using std::exp;
    return exp(x);
}

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

void check_inputs(const std::vector<CalibRecord>& data, const std::vector<double>& c, size_t n, const char* who) {
    if (data.empty()) throw std::invalid_argument(std::string(who) + ": no calibration records");
    if (c.size() != n) {
        std::ostringstream os;
        os << who << ": expected " << n << " coefficients, got " << c.size();
        throw std::invalid_argument(os.str());
    }
}

// ---------------------------------------------------------------------------------------
// Deterministic random numbers. The standard distributions are implementation-defined, so
// the GA draws its uniforms and normals itself from the raw mt19937_64 stream: the same seed
// gives the same fit on every compiler.
// ---------------------------------------------------------------------------------------
class Rng {
public:
    explicit Rng(uint64_t seed) : eng_(seed) {}
    double uniform() { return static_cast<double>(eng_() >> 11) * 0x1.0p-53; }  // [0, 1)
    int index(int n) { return static_cast<int>(uniform() * n); }
    double normal() {  // Box-Muller, second value cached
        if (has_spare_) {
            has_spare_ = false;
            return spare_;
        }
        double u1 = uniform();
        while (u1 <= 0.0) u1 = uniform();
        const double u2 = uniform();
        const double r = std::sqrt(-2.0 * std::log(u1));
        spare_ = r * std::sin(2.0 * kPi * u2);
        has_spare_ = true;
        return r * std::cos(2.0 * kPi * u2);
    }

private:
    std::mt19937_64 eng_;
    bool has_spare_ = false;
    double spare_ = 0.0;
};

// ---------------------------------------------------------------------------------------
// The paper model's cost over structure-of-arrays data. Everything that does not depend on
// the coefficients (1/cos(theta), theta_dot^2, the clamped load) is computed once, so one
// cost evaluation is a multiply-add loop with one exp per record: this is what makes a GA of
// 800 x thousands of generations practical, and it is the same arithmetic as paper_mass().
// ---------------------------------------------------------------------------------------
struct PaperSoA {
    std::vector<double> y, inv_cos, th, w2, w, a, load, m;

    explicit PaperSoA(const std::vector<CalibRecord>& data) {
        const size_t n = data.size();
        for (auto* v : {&y, &inv_cos, &th, &w2, &w, &a, &load, &m}) v->resize(n);
        for (size_t i = 0; i < n; ++i) {
            const PaperFeatures& f = data[i].paper;
            y[i] = f.y_g;
            th[i] = f.theta_rad;
            inv_cos[i] = 1.0 / std::cos(th[i]);
            w[i] = f.rate_rad_s;
            w2[i] = w[i] * w[i];
            a[i] = f.accel_rad_s2;
            load[i] = f.y_g > 0.0f ? y[i] : 0.0;
            m[i] = data[i].known_mass_g;
        }
    }

    double cost(const double* c) const {
        const size_t n = y.size();
        double sum = 0.0;
        for (size_t i = 0; i < n; ++i) {
            const double stat = c[1] * (y[i] + c[0]) * inv_cos[i] - c[0];
            const double dyn = c[2] * th[i] + c[3] * w2[i] + c[4] * w[i] + c[5] * a[i];
            const double r = stat + std::exp(-c[6] * load[i]) * dyn - m[i];
            sum += r * r;
        }
        const double mse = sum / static_cast<double>(n);
        // Unbounded genes can overflow exp(); such an individual is simply the worst.
        return std::isfinite(mse) ? mse : std::numeric_limits<double>::max();
    }
};

// Per-parameter standard deviation of the GA's initial population around `initial`. The paper
// puts no bounds on the genes, so the spread only sets where the search starts: half the
// initial magnitude, but at least a floor sized so that each term can move the mass by
// roughly the data's residual error (a gene at 0 must still be explored).
std::vector<double> paper_ga_spread(const PaperSoA& d, const std::vector<double>& init) {
    const size_t n = d.y.size();
    // rms of each dynamic regressor and of the initial residual
    double th2 = 0, w4 = 0, w2 = 0, a2 = 0, r2 = 0;
    for (size_t i = 0; i < n; ++i) {
        th2 += d.th[i] * d.th[i];
        w4 += d.w2[i] * d.w2[i];
        w2 += d.w2[i];
        a2 += d.a[i] * d.a[i];
    }
    r2 = d.cost(init.data());
    const double inv_n = 1.0 / static_cast<double>(n);
    const double rms_r = std::max(std::sqrt(std::min(r2, 1e12)), 1.0);  // g
    auto per = [&](double ms) { return rms_r / std::max(std::sqrt(ms * inv_n), 1e-6); };
    std::vector<double> floor = {
        100.0,     // c0, tare [g]
        0.05,      // c1, gain
        per(th2),  // c2 * theta
        per(w4),   // c3 * theta_dot^2
        per(w2),   // c4 * theta_dot
        per(a2),   // c5 * theta_ddot
        0.002,     // c6 [1/g]: exp(-c6 * 500 g) spans 0.37 .. 1
    };
    std::vector<double> s(kPaperCoeffs);
    for (int j = 0; j < kPaperCoeffs; ++j) s[j] = std::max(0.5 * std::abs(init[j]), floor[j]);
    return s;
}

// ---------------------------------------------------------------------------------------
// Ceres residuals: the model mass minus the known mass for each record, so that Ceres' cost
// 0.5 * sum(r^2) is N/2 times Eq. (6). Records go to Ceres in chunks of kChunk residuals per
// block: one block per record would spend most of the solve in per-block bookkeeping.
// ---------------------------------------------------------------------------------------
constexpr size_t kChunk = 64;

struct PaperResidual {
    const CalibRecord* rec;
    size_t n;
    template <typename T>
    bool operator()(const T* c, T* r) const {
        for (size_t i = 0; i < n; ++i) r[i] = paper_mass(rec[i].paper, c) - T(rec[i].known_mass_g);
        return true;
    }
};

// Internal coordinates of the best model. The reading's zero o and the tare M are almost
// interchangeable (only the few-percent swing of the axial factor tells them apart), while
// z = o + s*M, the counts of the empty tray at rest, is sharply determined; fitting z instead
// of o removes that near-degeneracy. Every coordinate is scaled to a typical step (1 g of
// counts, 1e-3 of s, 1 g, 1 cm, 1 ms, ...) so the trust region is roughly isotropic, and cd is
// log-parametrised because exp(-m/cd) is meaningless for cd <= 0.
struct BestMap {
    double p0[kBestCoeffs];
    double scale[kBestCoeffs];
    bool use_z;  // false when o itself is held fixed

    template <typename T>
    void to_params(const T* q, T* p) const {
        for (int i = 0; i < kBestCoeffs; ++i) p[i] = T(p0[i]) + T(scale[i]) * q[i];
        p[kCdG] = T(p0[kCdG]) * exp_any(q[kCdG]);
        if (use_z) {
            const T z =
                T(p0[kOffsetCounts] + p0[kCountsPerG] * p0[kTareG]) + T(scale[kOffsetCounts]) * q[kOffsetCounts];
            p[kOffsetCounts] = z - p[kCountsPerG] * p[kTareG];
        }
    }
};

struct BestResidual {
    const CalibRecord* rec;
    size_t n;
    const BestMap* map;
    template <typename T>
    bool operator()(const T* q, T* r) const {
        T p[kBestCoeffs];
        map->to_params(q, p);
        for (size_t i = 0; i < n; ++i) r[i] = best_mass(rec[i].best, p) - T(rec[i].known_mass_g);
        return true;
    }
};

// Residual of block means: mean of best_mass over `len` consecutive records minus the known
// mass. The per-sample model error at the wave frequencies and above is zero-mean and is
// averaged away by the firmware's filter; what reaches the output is the slow error, which is
// what a fit on block means weighs (a per-sample fit lets the aliased wave terms bias it).
struct BestBlockResidual {
    const CalibRecord* rec;
    const std::vector<std::pair<size_t, size_t>>* blocks;  // (first record, length)
    size_t first_block, n_blocks;
    const BestMap* map;
    template <typename T>
    bool operator()(const T* q, T* r) const {
        T p[kBestCoeffs];
        map->to_params(q, p);
        for (size_t b = 0; b < n_blocks; ++b) {
            const auto [start, len] = (*blocks)[first_block + b];
            T sum(0);
            for (size_t i = 0; i < len; ++i) sum += best_mass(rec[start + i].best, p);
            r[b] = sum / T(static_cast<double>(len)) - T(rec[start].known_mass_g);
        }
        return true;
    }
};

void set_lm_options(ceres::Solver::Options& o) {
    o.minimizer_type = ceres::TRUST_REGION;
    o.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
    o.linear_solver_type = ceres::DENSE_QR;  // few parameters; QR for the ill-conditioned pairs
    o.max_num_iterations = 500;
    o.function_tolerance = 1e-14;
    o.gradient_tolerance = 1e-14;
    o.parameter_tolerance = 1e-12;
    o.num_threads = 1;
    o.logging_type = ceres::SILENT;
    o.minimizer_progress_to_stdout = false;
}

FitResult from_summary(const ceres::Solver::Summary& s) {
    FitResult r;
    r.iterations = s.num_successful_steps + s.num_unsuccessful_steps;
    r.converged = s.termination_type == ceres::CONVERGENCE;
    r.message = s.BriefReport();
    return r;
}

// Solves min |X b - t| for a small dense system (QR with column pivoting copes with the
// collinear columns a record set without motion produces).
Eigen::VectorXd lstsq(const Eigen::MatrixXd& X, const Eigen::VectorXd& t) { return X.colPivHouseholderQr().solve(t); }

}  // namespace

// ---------------------------------------------------------------------------------------
double paper_cost(const std::vector<CalibRecord>& data, const std::vector<double>& c) {
    check_inputs(data, c, kPaperCoeffs, "paper_cost");
    double sum = 0.0;
    for (const auto& r : data) {
        const double e = paper_mass<double>(r.paper, c.data()) - r.known_mass_g;
        sum += e * e;
    }
    return sum / static_cast<double>(data.size());
}

double best_cost(const std::vector<CalibRecord>& data, const std::vector<double>& p) {
    check_inputs(data, p, kBestCoeffs, "best_cost");
    double sum = 0.0;
    for (const auto& r : data) {
        const double e = best_mass<double>(r.best, p.data()) - r.known_mass_g;
        sum += e * e;
    }
    return sum / static_cast<double>(data.size());
}

// ---------------------------------------------------------------------------------------
// Genetic algorithm (paper, Section 2.3).
//   selection  tournament of 3 on the cost
//   crossover  BLX-0.5 per gene, probability 0.9 (otherwise the first parent is copied)
//   mutation   each gene with probability 1/n (at least one gene per child), Gaussian with
//              sigma_j = mut_scale * (std of gene j in the population); the population std
//              shrinks as the search converges, and mut_scale follows a 1/5-success rule
//   elitism    the best 2% pass unchanged
// No bounds: genes may take any value; non-finite costs rank last.
// ---------------------------------------------------------------------------------------
FitResult fit_paper_ga(const std::vector<CalibRecord>& data, const std::vector<double>& initial, const GaOptions& opt) {
    check_inputs(data, initial, kPaperCoeffs, "fit_paper_ga");
    if (opt.population < 4) throw std::invalid_argument("fit_paper_ga: population < 4");
    const auto t0 = Clock::now();
    constexpr int n = kPaperCoeffs;
    const int P = opt.population;
    const int elites = std::max(1, P / 50);
    constexpr double kCrossoverP = 0.9, kAlpha = 0.5, kMutP = 1.0 / n;

    const PaperSoA d(data);
    Rng rng(opt.seed);
    const std::vector<double> spread = paper_ga_spread(d, initial);

    std::vector<double> pop(static_cast<size_t>(P) * n), next(pop.size());
    std::vector<double> cost(P), next_cost(P);
    for (int i = 0; i < P; ++i) {
        double* x = &pop[static_cast<size_t>(i) * n];
        for (int j = 0; j < n; ++j) x[j] = initial[j] + (i == 0 ? 0.0 : spread[j] * rng.normal());
        cost[i] = d.cost(x);
    }

    std::vector<int> order(P);
    std::vector<double> history;  // best cost per generation
    double mut_scale = 1.0;
    int gen = 0;
    bool converged = false;
    std::string why = "max generations";
    auto tournament = [&]() {
        int best = rng.index(P);
        for (int k = 1; k < 3; ++k) {
            const int c = rng.index(P);
            if (cost[c] < cost[best]) best = c;
        }
        return best;
    };

    for (;; ++gen) {
        std::iota(order.begin(), order.end(), 0);
        std::partial_sort(order.begin(), order.begin() + elites, order.end(),
                          [&](int a, int b) { return cost[a] < cost[b]; });
        const double best = cost[order[0]];
        history.push_back(best);
        if (best == 0.0) {
            converged = true;
            why = "zero cost";
            break;
        }
        if (gen >= opt.stall_generations) {
            const double before = history[gen - opt.stall_generations];
            if ((before - best) <= opt.tolerance * before) {
                converged = true;
                why = "tolerance";
                break;
            }
        }
        if (gen >= opt.max_generations) break;
        if (seconds_since(t0) > opt.time_limit_s) {
            why = "time limit";
            break;
        }

        // population spread per gene, the scale of the mutation
        double sigma[n];
        for (int j = 0; j < n; ++j) {
            double mean = 0, sq = 0;
            for (int i = 0; i < P; ++i) mean += pop[static_cast<size_t>(i) * n + j];
            mean /= P;
            for (int i = 0; i < P; ++i) {
                const double e = pop[static_cast<size_t>(i) * n + j] - mean;
                sq += e * e;
            }
            // a floor keeps a collapsed gene alive at the level of double rounding
            sigma[j] = std::max(std::sqrt(sq / P), 1e-12 * (std::abs(mean) + 1e-12));
        }

        for (int e = 0; e < elites; ++e) {
            std::copy_n(&pop[static_cast<size_t>(order[e]) * n], n, &next[static_cast<size_t>(e) * n]);
            next_cost[e] = cost[order[e]];
        }
        int successes = 0;
        for (int i = elites; i < P; ++i) {
            const int a = tournament(), b = tournament();
            const double* xa = &pop[static_cast<size_t>(a) * n];
            const double* xb = &pop[static_cast<size_t>(b) * n];
            double* child = &next[static_cast<size_t>(i) * n];
            if (rng.uniform() < kCrossoverP) {
                for (int j = 0; j < n; ++j) {
                    const double lo = std::min(xa[j], xb[j]), hi = std::max(xa[j], xb[j]);
                    const double span = hi - lo;
                    child[j] = lo - kAlpha * span + (1.0 + 2.0 * kAlpha) * span * rng.uniform();
                }
            } else {
                std::copy_n(xa, n, child);
            }
            bool mutated = false;
            for (int j = 0; j < n; ++j) {
                if (rng.uniform() < kMutP) {
                    child[j] += mut_scale * sigma[j] * rng.normal();
                    mutated = true;
                }
            }
            if (!mutated) {
                const int j = rng.index(n);
                child[j] += mut_scale * sigma[j] * rng.normal();
            }
            next_cost[i] = d.cost(child);
            if (next_cost[i] < std::min(cost[a], cost[b])) ++successes;
        }
        // 1/5 rule: many children beating their parents means the steps may grow
        const double rate = static_cast<double>(successes) / (P - elites);
        mut_scale *= rate > 0.2 ? 1.1 : 0.92;
        mut_scale = std::clamp(mut_scale, 0.02, 5.0);
        pop.swap(next);
        cost.swap(next_cost);
    }

    FitResult r;
    r.coeffs.assign(&pop[static_cast<size_t>(order[0]) * n], &pop[static_cast<size_t>(order[0]) * n] + n);
    r.seconds = seconds_since(t0);
    r.cost = paper_cost(data, r.coeffs);  // reported with the exact template
    r.iterations = gen;
    r.converged = converged;
    std::ostringstream os;
    os << "GA stopped (" << why << ") after " << gen << " generations, population " << P << ", best cost " << r.cost
       << " g^2";
    r.message = os.str();
    return r;
}

// ---------------------------------------------------------------------------------------
FitResult fit_paper_lm(const std::vector<CalibRecord>& data, const std::vector<double>& initial) {
    check_inputs(data, initial, kPaperCoeffs, "fit_paper_lm");
    const auto t0 = Clock::now();
    std::vector<double> c = initial;
    ceres::Problem problem;
    for (size_t i = 0; i < data.size(); i += kChunk) {
        const size_t n = std::min(kChunk, data.size() - i);
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PaperResidual, ceres::DYNAMIC, kPaperCoeffs>(
                                     new PaperResidual{&data[i], n}, static_cast<int>(n)),
                                 nullptr, c.data());
    }
    ceres::Solver::Options options;
    set_lm_options(options);
    ceres::Solver::Summary summary;
    ceres::Solve(options, &problem, &summary);
    FitResult r = from_summary(summary);
    r.seconds = seconds_since(t0);
    r.coeffs = c;
    r.cost = paper_cost(data, c);
    return r;
}

// ---------------------------------------------------------------------------------------
FitResult fit_best_lm(const std::vector<CalibRecord>& data, const std::vector<double>& initial,
                      const std::vector<int>& fixed, int average) {
    check_inputs(data, initial, kBestCoeffs, "fit_best_lm");
    if (!(initial[kCdG] > 0.0)) throw std::invalid_argument("fit_best_lm: initial cd must be > 0");
    if (initial[kCountsPerG] == 0.0) throw std::invalid_argument("fit_best_lm: initial s must be non-zero");
    std::vector<int> constant = fixed;
    constant.push_back(kSpare);
    for (int i : constant)
        if (i < 0 || i >= kBestCoeffs) throw std::invalid_argument("fit_best_lm: bad fixed index");
    std::sort(constant.begin(), constant.end());
    constant.erase(std::unique(constant.begin(), constant.end()), constant.end());
    const bool o_fixed = std::binary_search(constant.begin(), constant.end(), int(kOffsetCounts));

    const auto t0 = Clock::now();
    BestMap map{};
    std::copy(initial.begin(), initial.end(), map.p0);
    const double s0 = std::abs(initial[kCountsPerG]);
    const double typical[kBestCoeffs] = {
        s0,                           // o (or z): 1 g worth of counts
        1e-3 * s0,                    // s
        1.0,                          // M [g]
        0.01,                         // R [m]
        1e-3,                         // lag [s]
        0.01,      0.01,              // cx, cy
        0.1,                          // cl
        1.0,                          // cd: log-parametrised, scale unused
        0.01,      0.01, 0.01, 0.01,  // heave weights
        1.0,                          // spare (fixed)
    };
    std::copy(typical, typical + kBestCoeffs, map.scale);
    map.use_z = !o_fixed;

    std::vector<double> q(kBestCoeffs, 0.0);
    ceres::Problem problem;
    std::vector<std::pair<size_t, size_t>> blocks;
    if (average <= 1) {
        for (size_t i = 0; i < data.size(); i += kChunk) {
            const size_t n = std::min(kChunk, data.size() - i);
            problem.AddResidualBlock(new ceres::AutoDiffCostFunction<BestResidual, ceres::DYNAMIC, kBestCoeffs>(
                                         new BestResidual{&data[i], n, &map}, static_cast<int>(n)),
                                     nullptr, q.data());
        }
    } else {
        // blocks of `average` consecutive records that share one known mass
        size_t i = 0;
        while (i < data.size()) {
            size_t len = 1;
            while (i + len < data.size() && len < static_cast<size_t>(average) &&
                   data[i + len].known_mass_g == data[i].known_mass_g)
                ++len;
            if (len == static_cast<size_t>(average)) blocks.emplace_back(i, len);
            i += len;
        }
        if (blocks.size() < static_cast<size_t>(kBestCoeffs))
            throw std::invalid_argument("fit_best_lm: too few records for the averaging block");
        const size_t per = 16;
        for (size_t b = 0; b < blocks.size(); b += per) {
            const size_t n = std::min(per, blocks.size() - b);
            problem.AddResidualBlock(new ceres::AutoDiffCostFunction<BestBlockResidual, ceres::DYNAMIC, kBestCoeffs>(
                                         new BestBlockResidual{data.data(), &blocks, b, n, &map}, static_cast<int>(n)),
                                     nullptr, q.data());
        }
    }
    if (static_cast<int>(constant.size()) >= kBestCoeffs)
        problem.SetParameterBlockConstant(q.data());
    else
        problem.SetManifold(q.data(), new ceres::SubsetManifold(kBestCoeffs, constant));

    ceres::Solver::Options options;
    set_lm_options(options);
    ceres::Solver::Summary summary;
    ceres::Solve(options, &problem, &summary);
    FitResult r = from_summary(summary);
    r.seconds = seconds_since(t0);
    r.coeffs.resize(kBestCoeffs);
    map.to_params(q.data(), r.coeffs.data());
    // held parameters come back bit-exact (the z map would otherwise round o)
    for (int i : constant) r.coeffs[i] = initial[i];
    r.coeffs[kSpare] = initial[kSpare];
    r.cost = best_cost(data, r.coeffs);
    return r;
}

// ---------------------------------------------------------------------------------------
// Paper initial guess. For fixed c0 and c6 the model is linear in c1..c5:
//   m + c0 = c1 * (y + c0)/cos(theta) + E*(c2 theta + c3 w^2 + c4 w + c5 a),  E = exp(-c6 y+)
// so a grid over c6 (0 .. 0.02 1/g) and c0 (-3000 .. 3000 g: without tilt c0 is barely identified and may go negative) with a linear least-squares solve
// per node finds the global minimum of Eq. (6) to the grid's resolution. The Gram matrix of
// the base columns is formed once per c6; every c0 is then a 5x5 solve.
// ---------------------------------------------------------------------------------------
std::vector<double> paper_initial_guess(const std::vector<CalibRecord>& data) {
    if (data.empty()) throw std::invalid_argument("paper_initial_guess: no calibration records");
    const PaperSoA d(data);
    const size_t N = d.y.size();
    const double c6_grid[] = {0.0, 0.0005, 0.001, 0.002, 0.003, 0.005, 0.007, 0.01, 0.015, 0.02};
    std::vector<double> best(kPaperCoeffs, 0.0);
    best[1] = 1.0;
    double best_sse = std::numeric_limits<double>::infinity();
    // base columns: 0 y/cos, 1 1/cos, 2 E th, 3 E w^2, 4 E w, 5 E a, 6 m, 7 one
    constexpr int B = 8;
    for (double c6 : c6_grid) {
        Eigen::Matrix<double, B, B> G = Eigen::Matrix<double, B, B>::Zero();
        Eigen::Matrix<double, B, 1> v;
        for (size_t i = 0; i < N; ++i) {
            const double E = std::exp(-c6 * d.load[i]);
            v << d.y[i] * d.inv_cos[i], d.inv_cos[i], E * d.th[i], E * d.w2[i], E * d.w[i], E * d.a[i], d.m[i], 1.0;
            G.noalias() += v * v.transpose();
        }
        for (double c0 = -3000.0; c0 <= 3000.0; c0 += 10.0) {  // no sign assumed: the paper bounds nothing
            // regressors X = [col0 + c0 col1, col2..col5], target t = col6 + c0 col7
            Eigen::Matrix<double, 5, B> L = Eigen::Matrix<double, 5, B>::Zero();
            L(0, 0) = 1.0;
            L(0, 1) = c0;
            for (int k = 1; k < 5; ++k) L(k, k + 1) = 1.0;
            Eigen::Matrix<double, 1, B> tt = Eigen::Matrix<double, 1, B>::Zero();
            tt(6) = 1.0;
            tt(7) = c0;
            const Eigen::Matrix<double, 5, 5> XtX = L * G * L.transpose();
            const Eigen::Matrix<double, 5, 1> Xtt = L * G * tt.transpose();
            const double ttt = (tt * G * tt.transpose())(0, 0);
            const Eigen::Matrix<double, 5, 1> b = XtX.ldlt().solve(Xtt);
            const double sse = ttt - 2.0 * b.dot(Xtt) + b.dot(XtX * b);
            if (std::isfinite(sse) && sse < best_sse && b.allFinite()) {
                best_sse = sse;
                best = {c0, b(0), b(1), b(2), b(3), b(4), c6};
            }
        }
    }
    return best;
}

// ---------------------------------------------------------------------------------------
// Best-model initial guess, two linear stages.
//  1. counts = o + (s M) F + s (m F), F = window mean of cos(theta) cos(phi): the motion's
//     swing of F separates o from s*M. If the data has too little motion for that (M comes
//     out implausible), M = 300 g and o follows from the static line counts = (o + s M) + s m.
//  2. with o, s, M: Y/(M+m) - F = -(R/g) w^2 + sum w_j h_j / g + cx tx + cy ty (no lag, no
//     coupling) gives R, the heave weights and cx, cy.
// lag starts at 0 (its gradient is non-zero there); cl = 0.5 and cd = 200 g, mid-range, and
// cl != 0 so that cd has a gradient.
// ---------------------------------------------------------------------------------------
std::vector<double> best_initial_guess(const std::vector<CalibRecord>& data) {
    if (data.empty()) throw std::invalid_argument("best_initial_guess: no calibration records");
    const int N = static_cast<int>(data.size());
    std::vector<double> p(kBestCoeffs, 0.0);
    Eigen::VectorXd F(N), cnt(N), mass(N);
    for (int i = 0; i < N; ++i) {
        const BestFeatures& f = data[i].best;
        double ax[3];
        for (int k = 0; k < 3; ++k) ax[k] = std::cos(f.theta_rad[k]) * std::cos(f.phi_rad[k]);
        F(i) = window_mean(ax[0], ax[1], ax[2]);
        cnt(i) = f.counts;
        mass(i) = data[i].known_mass_g;
    }
    double o, s, M;
    {
        Eigen::MatrixXd X(N, 3);
        X.col(0).setOnes();
        X.col(1) = F;
        X.col(2) = mass.cwiseProduct(F);
        const Eigen::VectorXd b = lstsq(X, cnt);
        s = b(2);
        M = s != 0.0 ? b(1) / s : 0.0;
        o = b(0);
        if (!(s > 0.0) || !(M > 0.0 && M < 5000.0)) {
            Eigen::MatrixXd X2(N, 2);
            X2.col(0).setOnes();
            X2.col(1) = mass;
            const Eigen::VectorXd b2 = lstsq(X2, cnt);
            s = b2(1);
            // Without motion only o + s M is determined, and every M gives the same still
            // estimate: M enters the model only through the motion's axial factor F, as
            // (M + m)(F - 1). 300 g is the order of a tray and its platform on a feeder of this
            // design (a tray that holds a few hundred grams of feed, 240-520 g on the rigs); a
            // wrong split costs (M_true - 300) (1 - F) grams once the platform moves, under
            // 0.1 g for 200 g off at 0.03 rad. A moving calibration determines M itself.
            M = 300.0;
            o = b2(0) - s * M;
        }
    }
    // The scale's gain comes from the unit's own records: the static line through the known
    // masses. It is (near) zero or undefined only when the records carry no change of reading
    // (a converter that repeats one value, a cell not loaded): under one count a gram no
    // converter weighs feed to the 0.35 g a dose may miss by. A fixed counts-per-gram (a
    // datasheet's 420 once stood here) would then be another cell's gain, off by its whole ratio
    // on any other unit (212 and 1050 counts/g on the check rigs), so the calibration is refused
    // instead, as CalibrationBuilder::finish refuses masses that are all equal.
    if (!std::isfinite(s) || std::fabs(s) < 1.0)
        throw std::invalid_argument("best_initial_guess: the records do not determine the scale's counts per gram");
    p[kOffsetCounts] = o;
    p[kCountsPerG] = s;
    p[kTareG] = M;

    Eigen::MatrixXd X(N, 7);
    Eigen::VectorXd t(N);
    for (int i = 0; i < N; ++i) {
        const BestFeatures& f = data[i].best;
        const double g = f.gravity_m_s2;
        double w2[3], sx[3], sy[3];
        for (int k = 0; k < 3; ++k) {
            w2[k] = f.wx[k] * f.wx[k] + f.wy[k] * f.wy[k];
            sx[k] = -std::sin(f.theta_rad[k]);
            sy[k] = std::cos(f.theta_rad[k]) * std::sin(f.phi_rad[k]);
        }
        const double Y = (f.counts - o) / s;
        t(i) = Y / (M + mass(i)) - F(i);
        X(i, 0) = -window_mean(w2[0], w2[1], w2[2]) / g;
        for (int j = 0; j < 4; ++j) X(i, 1 + j) = f.heave[j] / g;
        X(i, 5) = window_mean(sx[0], sx[1], sx[2]);
        X(i, 6) = window_mean(sy[0], sy[1], sy[2]);
    }
    const Eigen::VectorXd b = lstsq(X, t);
    auto pick = [](double v, double lo, double hi, double fallback) {
        return std::isfinite(v) && v >= lo && v <= hi ? v : fallback;
    };
    p[kRadiusM] = pick(b(0), 0.0, 2.0, 0.2);
    for (int j = 0; j < 4; ++j) p[kW0 + j] = pick(b(1 + j), -2.0, 2.0, 0.0);
    p[kCx] = pick(b(5), -0.5, 0.5, 0.0);
    p[kCy] = pick(b(6), -0.5, 0.5, 0.0);
    p[kLagS] = 0.0;
    p[kCl] = 0.5;
    p[kCdG] = 200.0;
    p[kSpare] = 0.0;
    return p;
}

}  // namespace feeder::calib
