// Host calibration solvers for the mass models (paper GA, Ceres LM), all minimising Eq. (6).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "feeder/mass_model.hpp"

namespace feeder::calib {

// One recorded sample with the calibration mass that was on the tray when it was taken.
struct CalibRecord {
    feeder::PaperFeatures paper;
    feeder::BestFeatures best;
    double known_mass_g = 0.0;
};

struct FitResult {
    std::vector<double> coeffs;
    double cost = 0.0;     // Eq. (6): mean squared error of the model mass, g^2
    double seconds = 0.0;  // wall time of the solver itself (not of building the data)
    int iterations = 0;    // GA generations or LM iterations
    bool converged = false;
    std::string message;
};

struct GaOptions {
    int population = 800;
    int max_generations = 10000;
    // Converged when the best cost improved by less than this fraction over the last
    // `stall_generations` generations.
    double tolerance = 1e-6;
    int stall_generations = 50;
    uint64_t seed = 1;
    double time_limit_s = 120;
};

// Eq. (6) with the exact model templates of mass_model.hpp (double).
double paper_cost(const std::vector<CalibRecord>& data, const std::vector<double>& c);
double best_cost(const std::vector<CalibRecord>& data, const std::vector<double>& p);

// Paper model (kPaperCoeffs). Real-coded GA as in the paper's Section 2.3: tournament
// selection, BLX-alpha crossover, Gaussian mutation whose scale follows the population's
// spread, elitism; no bounds. The initial population is `initial` plus Gaussian noise with a
// per-parameter spread (see fit.cpp, paper_ga_spread). Deterministic for a given seed.
FitResult fit_paper_ga(const std::vector<CalibRecord>& data, const std::vector<double>& initial,
                       const GaOptions& opt = {});

// Paper model by Ceres Levenberg-Marquardt with automatic derivatives.
FitResult fit_paper_lm(const std::vector<CalibRecord>& data, const std::vector<double>& initial);

// Best model (kBestCoeffs) by Ceres Levenberg-Marquardt. Indices in `fixed` (BestCoeff values)
// stay at their initial value; kSpare is always fixed. Internally the parameters are scaled
// around `initial` (and cd is log-parametrised so it stays positive).
// With `average` > 1 the residuals are means over blocks of that many consecutive records of
// one known mass (see fit.cpp); FitResult::cost stays the per-sample Eq. (6) value.
FitResult fit_best_lm(const std::vector<CalibRecord>& data, const std::vector<double>& initial,
                      const std::vector<int>& fixed = {}, int average = 1);

// Starting points computed from the data (linear least squares; see fit.cpp).
std::vector<double> paper_initial_guess(const std::vector<CalibRecord>& data);
std::vector<double> best_initial_guess(const std::vector<CalibRecord>& data);

}  // namespace feeder::calib
