// Fuzzy C-Means clustering, FuzzySystem construction from cluster centres, JSON and FLL export.
#include "feeder/calib/fuzzy_train.hpp"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <numeric>
#include <random>
#include <sstream>
#include <stdexcept>

namespace feeder::calib {

namespace {

double dist2(const Point2& a, const Point2& b) {
    const double dx = a[0] - b[0], dy = a[1] - b[1];
    return dx * dx + dy * dy;
}

// Uniform [0, 1) from raw engine bits: std::uniform_real_distribution is not the same across
// standard libraries, and the seed is meant to reproduce a training run anywhere.
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

void update_membership(const std::vector<Point2>& x, const std::vector<Point2>& c, double m, std::vector<double>& u) {
    const std::size_t n = x.size(), k = c.size();
    const double p = 1.0 / (m - 1.0);
    std::vector<double> d2(k);
    for (std::size_t j = 0; j < n; ++j) {
        std::size_t zeros = 0;
        for (std::size_t i = 0; i < k; ++i) {
            d2[i] = dist2(x[j], c[i]);
            if (d2[i] <= 0.0) ++zeros;
        }
        for (std::size_t i = 0; i < k; ++i) {
            double v;
            if (zeros > 0) {
                // The point sits on a centre: all of its membership goes there.
                v = (d2[i] <= 0.0) ? 1.0 / static_cast<double>(zeros) : 0.0;
            } else {
                double s = 0.0;
                for (std::size_t l = 0; l < k; ++l) s += std::pow(d2[i] / d2[l], p);
                v = 1.0 / s;
            }
            u[i * n + j] = v;
        }
    }
}

void update_centers(const std::vector<Point2>& x, const std::vector<double>& u, double m, std::vector<Point2>& c) {
    const std::size_t n = x.size(), k = c.size();
    for (std::size_t i = 0; i < k; ++i) {
        double w = 0.0, sx = 0.0, sy = 0.0;
        for (std::size_t j = 0; j < n; ++j) {
            const double um = std::pow(u[i * n + j], m);
            w += um;
            sx += um * x[j][0];
            sy += um * x[j][1];
        }
        if (w > 0.0) c[i] = {sx / w, sy / w};
    }
}

std::string num(float v) {
    // Every float is exactly a double: 17 digits hand fuzzylite the very same value.
    std::ostringstream os;
    os << std::setprecision(17) << static_cast<double>(v);
    return os.str();
}

}  // namespace

FcmResult fcm(const std::vector<Point2>& points, const FcmOptions& opt) {
    if (opt.clusters < 1) throw std::invalid_argument("fcm: clusters must be >= 1");
    if (!(opt.m > 1.0)) throw std::invalid_argument("fcm: fuzzifier m must be > 1");
    if (points.size() < static_cast<std::size_t>(opt.clusters))
        throw std::invalid_argument("fcm: fewer points than clusters");
    for (const auto& p : points)
        if (!std::isfinite(p[0]) || !std::isfinite(p[1])) throw std::invalid_argument("fcm: non-finite point");

    const std::size_t n = points.size(), k = static_cast<std::size_t>(opt.clusters);
    // k-means++ seeding: spread-out starting centres make FCM land on the same optimum
    // for well-separated groups instead of merging two of them.
    std::mt19937_64 rng(opt.seed);
    FcmResult r;
    r.centers.reserve(k);
    r.centers.push_back(points[std::min(n - 1, static_cast<std::size_t>(uniform01(rng) * static_cast<double>(n)))]);
    std::vector<double> dmin(n, std::numeric_limits<double>::infinity());
    while (r.centers.size() < k) {
        double total = 0.0;
        for (std::size_t j = 0; j < n; ++j) {
            dmin[j] = std::min(dmin[j], dist2(points[j], r.centers.back()));
            total += dmin[j];
        }
        std::size_t pick = 0;
        if (total > 0.0) {
            double target = uniform01(rng) * total;
            for (pick = 0; pick + 1 < n; ++pick) {
                target -= dmin[pick];
                if (target < 0.0) break;
            }
        } else {
            pick = static_cast<std::size_t>(uniform01(rng) * static_cast<double>(n)) % n;
        }
        r.centers.push_back(points[pick]);
    }

    r.membership.assign(k * n, 0.0);
    std::vector<double> u_prev(k * n, 0.0);
    update_membership(points, r.centers, opt.m, r.membership);
    for (r.iterations = 1; r.iterations <= opt.max_iter; ++r.iterations) {
        u_prev = r.membership;
        update_centers(points, r.membership, opt.m, r.centers);
        update_membership(points, r.centers, opt.m, r.membership);
        double change = 0.0;
        for (std::size_t q = 0; q < k * n; ++q) change = std::max(change, std::fabs(r.membership[q] - u_prev[q]));
        if (change < opt.tol) {
            r.converged = true;
            break;
        }
    }
    r.iterations = std::min(r.iterations, opt.max_iter);
    double obj = 0.0;
    for (std::size_t i = 0; i < k; ++i)
        for (std::size_t j = 0; j < n; ++j)
            obj += std::pow(r.membership[i * n + j], opt.m) * dist2(points[j], r.centers[i]);
    r.objective = obj;
    return r;
}

FuzzySystem build_fuzzy_system(std::vector<Point2> centers, double e_min_g, double e_max_g, int resolution,
                               double min_half_width_duty) {
    if (centers.size() != static_cast<std::size_t>(kFuzzySets))
        throw std::invalid_argument("build_fuzzy_system: need exactly 5 centres");
    if (!(e_min_g < e_max_g)) throw std::invalid_argument("build_fuzzy_system: empty error range");
    if (resolution < 10 || resolution > 10000)
        throw std::invalid_argument("build_fuzzy_system: resolution out of [10, 10000]");
    if (!(min_half_width_duty > 0.0))
        throw std::invalid_argument("build_fuzzy_system: min_half_width_duty must be > 0");
    std::sort(centers.begin(), centers.end(), [](const Point2& a, const Point2& b) { return a[0] < b[0]; });

    FuzzySystem fs;
    fs.e_min_g = static_cast<float>(e_min_g);
    fs.e_max_g = static_cast<float>(e_max_g);
    fs.resolution = static_cast<int16_t>(resolution);
    for (int i = 0; i < kFuzzySets; ++i) {
        fs.in_center_g[i] = static_cast<float>(centers[i][0]);
        fs.out_center_duty[i] = static_cast<float>(centers[i][1]);
        if (i > 0 && !(fs.in_center_g[i - 1] < fs.in_center_g[i]))
            throw std::invalid_argument("build_fuzzy_system: two clusters share an error centre");
    }

    // Output sets: symmetric triangles, so that a lone firing rule gives exactly its centre.
    // Half-width: half the distance between the two neighbouring output centres (in the order
    // of the output values; the single neighbour at the ends), so evenly spaced centres give
    // the usual partition. A floor keeps sets that FCM stacked on the saturated duty from
    // collapsing under the centroid's grid spacing (a set missed by every point has no area).
    std::array<int, kFuzzySets> order{};
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(),
                     [&](int a, int b) { return fs.out_center_duty[a] < fs.out_center_duty[b]; });
    std::array<double, kFuzzySets> half{};
    for (int r = 0; r < kFuzzySets; ++r) {
        const double c = fs.out_center_duty[order[r]];
        const double prev = (r > 0) ? fs.out_center_duty[order[r - 1]] : c;
        const double next = (r + 1 < kFuzzySets) ? fs.out_center_duty[order[r + 1]] : c;
        const bool end = (r == 0 || r + 1 == kFuzzySets);
        half[order[r]] = end ? (next - prev) : 0.5 * (next - prev);
    }
    double floor_w = min_half_width_duty;
    for (int pass = 0; pass < 2; ++pass) {
        double lo = 1e300, hi = -1e300;
        for (int i = 0; i < kFuzzySets; ++i) {
            const double w = std::max(half[i], floor_w);
            lo = std::min(lo, fs.out_center_duty[i] - w);
            hi = std::max(hi, fs.out_center_duty[i] + w);
        }
        // Every set at least three grid steps wide each side.
        floor_w = std::max(min_half_width_duty, 3.0 * (hi - lo) / resolution);
    }
    for (int i = 0; i < kFuzzySets; ++i) {
        const float w = static_cast<float>(std::max(half[i], floor_w));
        fs.out_left_duty[i] = fs.out_center_duty[i] - w;
        fs.out_right_duty[i] = fs.out_center_duty[i] + w;
    }
    fs.out_min_duty = *std::min_element(std::begin(fs.out_left_duty), std::end(fs.out_left_duty));
    fs.out_max_duty = *std::max_element(std::begin(fs.out_right_duty), std::end(fs.out_right_duty));
    if (!fuzzy_valid(fs)) throw std::invalid_argument("build_fuzzy_system: the resulting system is not valid");
    return fs;
}

FuzzySystem train_fuzzy(const std::vector<Point2>& pts, const FuzzyTrainOptions& opt) {
    if (opt.fcm.clusters != kFuzzySets) throw std::invalid_argument("train_fuzzy: the controller has 5 sets");
    if (pts.empty()) throw std::invalid_argument("train_fuzzy: no data");
    double lo[2] = {pts[0][0], pts[0][1]}, hi[2] = {pts[0][0], pts[0][1]};
    for (const auto& p : pts)
        for (int a = 0; a < 2; ++a) {
            lo[a] = std::min(lo[a], p[a]);
            hi[a] = std::max(hi[a], p[a]);
        }
    double scale[2] = {1.0, 1.0};
    std::vector<Point2> x = pts;
    if (opt.normalize) {
        for (int a = 0; a < 2; ++a) scale[a] = (hi[a] > lo[a]) ? hi[a] - lo[a] : 1.0;
        for (auto& p : x)
            for (int a = 0; a < 2; ++a) p[a] = (p[a] - lo[a]) / scale[a];
    }
    FcmResult r = fcm(x, opt.fcm);
    if (opt.normalize)
        for (auto& c : r.centers)
            for (int a = 0; a < 2; ++a) c[a] = lo[a] + c[a] * scale[a];
    return build_fuzzy_system(r.centers, lo[0], hi[0], opt.resolution, opt.min_half_width_duty);
}

std::string to_fll(const FuzzySystem& fs, const std::string& engine_name) {
    if (!fuzzy_valid(fs)) throw std::invalid_argument("to_fll: invalid fuzzy system");
    const float* c = fs.in_center_g;
    const int n = kFuzzySets - 1;
    std::ostringstream os;
    os << "Engine: " << engine_name << "\n";
    os << "InputVariable: error\n  enabled: true\n";
    os << "  range: " << num(fs.e_min_g) << " " << num(fs.e_max_g) << "\n";
    os << "  lock-range: true\n";
    os << "  term: e0 Ramp " << num(c[1]) << " " << num(c[0]) << "\n";
    for (int i = 1; i < n; ++i)
        os << "  term: e" << i << " Triangle " << num(c[i - 1]) << " " << num(c[i]) << " " << num(c[i + 1]) << "\n";
    os << "  term: e" << n << " Ramp " << num(c[n - 1]) << " " << num(c[n]) << "\n";
    os << "OutputVariable: duty\n  enabled: true\n";
    os << "  range: " << num(fs.out_min_duty) << " " << num(fs.out_max_duty) << "\n";
    os << "  lock-range: false\n  aggregation: Maximum\n";
    os << "  defuzzifier: Centroid " << fs.resolution << "\n";
    os << "  default: nan\n  lock-previous: false\n";
    for (int i = 0; i < kFuzzySets; ++i)
        os << "  term: d" << i << " Triangle " << num(fs.out_left_duty[i]) << " " << num(fs.out_center_duty[i]) << " "
           << num(fs.out_right_duty[i]) << "\n";
    os << "RuleBlock: rules\n  enabled: true\n  conjunction: Minimum\n  disjunction: Maximum\n";
    os << "  implication: Minimum\n  activation: General\n";
    for (int i = 0; i < kFuzzySets; ++i) os << "  rule: if error is e" << i << " then duty is d" << i << "\n";
    return os.str();
}

}  // namespace feeder::calib

namespace feeder {

namespace {
std::array<float, kFuzzySets> arr5(const float* v) {
    std::array<float, kFuzzySets> a{};
    std::copy(v, v + kFuzzySets, a.begin());
    return a;
}
void get5(const nlohmann::json& j, const char* key, float* out) {
    const auto v = j.at(key).get<std::vector<float>>();
    if (v.size() != static_cast<std::size_t>(kFuzzySets))
        throw std::invalid_argument(std::string("FuzzySystem JSON: '") + key + "' needs 5 values");
    std::copy(v.begin(), v.end(), out);
}
}  // namespace

void to_json(nlohmann::json& j, const FuzzySystem& fs) {
    j = nlohmann::json{{"shape", "triangular-partition"},
                       {"in_center_g", arr5(fs.in_center_g)},
                       {"out_center_duty", arr5(fs.out_center_duty)},
                       {"e_min_g", fs.e_min_g},
                       {"e_max_g", fs.e_max_g},
                       {"out_left_duty", arr5(fs.out_left_duty)},
                       {"out_right_duty", arr5(fs.out_right_duty)},
                       {"out_min_duty", fs.out_min_duty},
                       {"out_max_duty", fs.out_max_duty},
                       {"resolution", fs.resolution}};
}

void from_json(const nlohmann::json& j, FuzzySystem& fs) {
    FuzzySystem f;
    get5(j, "in_center_g", f.in_center_g);
    get5(j, "out_center_duty", f.out_center_duty);
    get5(j, "out_left_duty", f.out_left_duty);
    get5(j, "out_right_duty", f.out_right_duty);
    f.e_min_g = j.at("e_min_g").get<float>();
    f.e_max_g = j.at("e_max_g").get<float>();
    f.out_min_duty = j.at("out_min_duty").get<float>();
    f.out_max_duty = j.at("out_max_duty").get<float>();
    f.resolution = j.at("resolution").get<int16_t>();
    if (!fuzzy_valid(f)) throw std::invalid_argument("FuzzySystem JSON: not a valid system");
    fs = f;
}

}  // namespace feeder
