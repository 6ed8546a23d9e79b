// Fuzzy C-Means on synthetic clusters, FuzzySystem construction from P-controller data, JSON round trip.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "feeder/calib/fuzzy_train.hpp"
#include "feeder/control.hpp"

using feeder::FuzzySystem;
using feeder::calib::Point2;

namespace {

const Point2 kTrue[5] = {{0.0, 0.0}, {10.0, 2.0}, {20.0, -1.0}, {5.0, 12.0}, {18.0, 10.0}};

std::vector<Point2> blobs(unsigned seed, double sigma, int per_cluster) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> n(0.0, sigma);
    std::vector<Point2> pts;
    for (int i = 0; i < per_cluster; ++i)
        for (const auto& c : kTrue) pts.push_back({c[0] + n(rng), c[1] + n(rng)});
    return pts;
}

// (error, duty) samples of P-controlled doses on K/(s(Ts+1)), as the paper collected them.
std::vector<Point2> p_controller_data() {
    std::vector<Point2> pts;
    const double k = 20.0, t = 0.4, dt = 0.1, kp = 0.02;
    for (double target : {100.0, 250.0, 500.0}) {
        double m = 0.0, r = 0.0;
        const double p = std::exp(-dt / t);
        for (int i = 0; i < 400; ++i) {
            const double e = target - m;
            const double u = std::clamp(kp * e, 0.0, 1.0);
            pts.push_back({e, u});
            const double ss = k * u;
            m += ss * dt + (r - ss) * t * (1.0 - p);
            r = p * r + (1.0 - p) * ss;
        }
    }
    return pts;
}

}  // namespace

TEST(Fcm, FindsKnownCentres) {
    const auto pts = blobs(3, 0.5, 100);
    feeder::calib::FcmOptions o;
    o.clusters = 5;
    o.seed = 42;
    const auto r = feeder::calib::fcm(pts, o);
    ASSERT_TRUE(r.converged);
    ASSERT_EQ(r.centers.size(), 5u);
    for (const auto& c : kTrue) {
        double best = 1e9;
        for (const auto& f : r.centers) best = std::min(best, std::hypot(f[0] - c[0], f[1] - c[1]));
        EXPECT_LT(best, 0.15) << c[0] << "," << c[1];
    }
    // Memberships of every point sum to one.
    const std::size_t n = pts.size();
    for (std::size_t j = 0; j < n; j += 37) {
        double s = 0.0;
        for (int i = 0; i < 5; ++i) s += r.membership[i * n + j];
        EXPECT_NEAR(s, 1.0, 1e-12);
    }
}

TEST(Fcm, DeterministicForASeedAndRobustToSeed) {
    const auto pts = blobs(5, 0.8, 60);
    feeder::calib::FcmOptions o;
    const auto a = feeder::calib::fcm(pts, o);
    const auto b = feeder::calib::fcm(pts, o);
    ASSERT_EQ(a.centers.size(), b.centers.size());
    for (std::size_t i = 0; i < a.centers.size(); ++i) {
        EXPECT_EQ(a.centers[i][0], b.centers[i][0]);
        EXPECT_EQ(a.centers[i][1], b.centers[i][1]);
    }
    // Other seeds reach the same partition (same objective) on well-separated groups.
    for (std::uint64_t seed : {2u, 3u, 99u}) {
        o.seed = seed;
        EXPECT_NEAR(feeder::calib::fcm(pts, o).objective, a.objective, 1e-6 * a.objective) << seed;
    }
}

TEST(Fcm, PointOnCentreAndBadArguments) {
    // Exactly 5 distinct points and 5 clusters: each centre is a point, memberships crisp.
    std::vector<Point2> pts(std::begin(kTrue), std::end(kTrue));
    const auto r = feeder::calib::fcm(pts, {});
    EXPECT_TRUE(r.converged);
    EXPECT_NEAR(r.objective, 0.0, 1e-9);
    feeder::calib::FcmOptions o;
    o.m = 1.0;
    EXPECT_THROW(feeder::calib::fcm(pts, o), std::invalid_argument);
    o = {};
    o.clusters = 6;
    EXPECT_THROW(feeder::calib::fcm(pts, o), std::invalid_argument);
}

TEST(FuzzyTrain, BuildsSortedSystemWithSymmetricOutputSets) {
    const std::vector<Point2> centers = {{30, 0.9}, {0, 0.0}, {10, 0.3}, {60, 1.0}, {20, 0.6}};
    const FuzzySystem fs = feeder::calib::build_fuzzy_system(centers, -2.0, 80.0, 300);
    ASSERT_TRUE(feeder::fuzzy_valid(fs));
    const float in[5] = {0, 10, 20, 30, 60};
    const float out[5] = {0.0f, 0.3f, 0.6f, 0.9f, 1.0f};
    for (int i = 0; i < 5; ++i) {
        EXPECT_FLOAT_EQ(fs.in_center_g[i], in[i]);
        EXPECT_FLOAT_EQ(fs.out_center_duty[i], out[i]);
    }
    // Half-widths: ends the one gap (.3, .1), inside half the gap between neighbours.
    const float left[5] = {-0.3f, 0.0f, 0.3f, 0.7f, 0.9f};
    const float right[5] = {0.3f, 0.6f, 0.9f, 1.1f, 1.1f};
    for (int i = 0; i < 5; ++i) {
        EXPECT_NEAR(fs.out_left_duty[i], left[i], 1e-6f) << i;
        EXPECT_NEAR(fs.out_right_duty[i], right[i], 1e-6f) << i;
    }
    EXPECT_NEAR(fs.out_min_duty, -0.3f, 1e-6f);
    EXPECT_NEAR(fs.out_max_duty, 1.1f, 1e-6f);
    EXPECT_FLOAT_EQ(fs.e_min_g, -2.0f);
    EXPECT_EQ(fs.resolution, 300);
    // A lone firing set returns its centre.
    for (int i = 0; i < 5; ++i) EXPECT_NEAR(feeder::fuzzy_infer(fs, in[i]), out[i], 1e-4f) << i;
    // Stacked output centres get the floor width instead of a sliver.
    const FuzzySystem st =
        feeder::calib::build_fuzzy_system({{0, 0.0}, {10, 0.5}, {20, 0.99}, {30, 0.995}, {40, 1.0}}, 0, 40, 1000);
    EXPECT_NEAR(st.out_right_duty[3] - st.out_center_duty[3], 0.02f, 1e-6f);

    std::vector<Point2> dup = centers;
    dup[0][0] = 10.0;
    EXPECT_THROW(feeder::calib::build_fuzzy_system(dup, -2.0, 80.0, 300), std::invalid_argument);
}

TEST(FuzzyTrain, FromPControllerDataGivesMonotoneCurve) {
    const auto pts = p_controller_data();
    const FuzzySystem fs = feeder::calib::train_fuzzy(pts);
    ASSERT_TRUE(feeder::fuzzy_valid(fs));
    double lo = 1e9, hi = -1e9;
    for (const auto& p : pts) {
        lo = std::min(lo, p[0]);
        hi = std::max(hi, p[0]);
    }
    EXPECT_FLOAT_EQ(fs.e_min_g, static_cast<float>(lo));
    EXPECT_FLOAT_EQ(fs.e_max_g, static_cast<float>(hi));
    for (int i = 1; i < 5; ++i) EXPECT_LE(fs.out_center_duty[i - 1], fs.out_center_duty[i] + 1e-6f);
    // The large-error cluster sits on the saturated duty, the small-error one near zero.
    EXPECT_GT(fs.out_center_duty[4], 0.95f);
    EXPECT_LT(fs.out_center_duty[0], 0.1f);
    float prev = -1.0f;
    for (float e = fs.e_min_g; e <= fs.e_max_g; e += 1.0f) {
        const float u = feeder::fuzzy_infer(fs, e);
        EXPECT_GE(u, prev - 1e-3f) << e;
        prev = u;
    }
}

TEST(FuzzyTrain, JsonRoundTrip) {
    const FuzzySystem fs = feeder::calib::train_fuzzy(p_controller_data());
    const nlohmann::json j = fs;
    const FuzzySystem back = nlohmann::json::parse(j.dump()).get<FuzzySystem>();
    for (int i = 0; i < 5; ++i) {
        EXPECT_EQ(back.in_center_g[i], fs.in_center_g[i]);
        EXPECT_EQ(back.out_center_duty[i], fs.out_center_duty[i]);
        EXPECT_EQ(back.out_left_duty[i], fs.out_left_duty[i]);
        EXPECT_EQ(back.out_right_duty[i], fs.out_right_duty[i]);
    }
    EXPECT_EQ(back.e_min_g, fs.e_min_g);
    EXPECT_EQ(back.e_max_g, fs.e_max_g);
    EXPECT_EQ(back.out_min_duty, fs.out_min_duty);
    EXPECT_EQ(back.out_max_duty, fs.out_max_duty);
    EXPECT_EQ(back.resolution, fs.resolution);

    nlohmann::json bad = j;
    bad["in_center_g"] = {1, 2, 3};
    EXPECT_THROW(bad.get<FuzzySystem>(), std::invalid_argument);
    bad = j;
    bad.erase("resolution");
    EXPECT_THROW(bad.get<FuzzySystem>(), nlohmann::json::exception);
}
