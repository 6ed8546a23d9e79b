// Fuzzy-P training (paper Section 2.4): Fuzzy C-Means on P-controller (error, duty) data, JSON and FLL export.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/control.hpp"

namespace feeder::calib {

using Point2 = std::array<double, 2>;  // (error_g, duty)

struct FcmOptions {
    int clusters = kFuzzySets;
    double m = 2.0;     // fuzzifier
    double tol = 1e-6;  // stop when no membership changes by more than this
    int max_iter = 1000;
    std::uint64_t seed = 1;  // initial centres: k-means++ style draw from the data
};

struct FcmResult {
    std::vector<Point2> centers;
    std::vector<double> membership;  // clusters x points, row-major: u[i * n + j]
    int iterations = 0;
    bool converged = false;
    double objective = 0.0;  // sum_ij u_ij^m |x_j - c_i|^2
};

// Fuzzy C-Means (Bezdek). Deterministic for a given seed. Throws std::invalid_argument for
// fewer points than clusters, clusters < 1 or m <= 1.
FcmResult fcm(const std::vector<Point2>& points, const FcmOptions& options = FcmOptions{});

struct FuzzyTrainOptions {
    FcmOptions fcm{};
    bool normalize = true;              // cluster on min-max scaled axes: grams would swamp duty otherwise
    int resolution = 200;               // centroid points (also written to the FLL)
    double min_half_width_duty = 0.02;  // output triangles never narrower than this each side
};

// FuzzySystem from five (error_g, duty) cluster centres: sorted by error, input range
// [e_min, e_max], symmetric output triangles with half-width = half the gap between the
// neighbouring output centres (the one gap at the ends), at least min_half_width_duty and
// three centroid grid steps.
// Throws std::invalid_argument when two input centres coincide or the range is empty.
FuzzySystem build_fuzzy_system(std::vector<Point2> centers, double e_min_g, double e_max_g, int resolution,
                               double min_half_width_duty = 0.02);

// FCM on P-controller data, then build_fuzzy_system with the data's error range.
FuzzySystem train_fuzzy(const std::vector<Point2>& points_error_duty, const FuzzyTrainOptions& options = {});

// fuzzylite FLL text of the same system: Ramp shoulders and Triangles on the input,
// Triangles on the output, Mamdani min/max, Centroid with fs.resolution; the input has
// lock-range on, which is the saturation of the error to the training range.
std::string to_fll(const FuzzySystem& fs, const std::string& engine_name = "feeder_fuzzy_p");

}  // namespace feeder::calib

namespace feeder {
// nlohmann ADL hooks (FuzzySystem lives in feeder). from_json throws nlohmann's exceptions for
// missing keys and std::invalid_argument for wrong array sizes or a system fuzzy_valid rejects.
void to_json(nlohmann::json& j, const FuzzySystem& fs);
void from_json(const nlohmann::json& j, FuzzySystem& fs);
}  // namespace feeder
