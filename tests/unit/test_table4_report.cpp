// What bench table4 reports beside Table 4: robustness with its bootstrap interval, the fuzzy surface, the STR's estimates, the sensitivity rows.
#include <gtest/gtest.h>

#include "feeder/sim/dose_bench.hpp"
#include "sil_support.hpp"

namespace feeder {
namespace {

TEST(Table4Report, CarriesTheRobustnessIntervalTheSurfaceTheStrEstimatesAndTheSensitivityRows) {
    sim::Table4Options o;
    o.seed = 3;
    o.runs = 2;
    o.best = false;
    o.targets_g = {60};
    const nlohmann::json j = sim::bench_table4(test::lab(), o);
    const auto& pipes = j["pipelines"];
    for (const char* row : {"paper", "paper-shared-offset", "paper-str-zero-prior"}) {
        ASSERT_TRUE(pipes.contains(row)) << row;
        for (const char* c : {"p", "fuzzy", "str"}) {
            const auto& x = pipes[row]["controllers"][c];
            const double d = x["robustness_diff_g"].get<double>();
            EXPECT_NEAR(d, x["second"]["mae_g"].get<double>() - x["first"]["mae_g"].get<double>(), 1e-12);
            ASSERT_EQ(x["robustness_diff_ci95_g"].size(), 2u);
            EXPECT_LE(x["robustness_diff_ci95_g"][0].get<double>(), x["robustness_diff_ci95_g"][1].get<double>());
        }
        const auto& s = pipes[row]["controllers"]["fuzzy"]["surface"];
        for (const char* k : {"duty_at_zero_error", "error_at_duty_0_95_g", "mid_slope_over_kp", "clustering"})
            EXPECT_TRUE(s.contains(k)) << k;
        const auto& p = pipes[row]["controllers"]["str"]["parameters"];
        for (const char* w : {"at_6_6s", "at_8s", "at_end"})
            for (const char* k : {"a1", "a2", "b1", "b2", "k"}) EXPECT_TRUE(p[w].contains(k)) << w << " " << k;
        EXPECT_EQ(p["checks"]["doses"].get<int>(), 2 * o.runs);
    }
    // the rows differ in the one detail each names
    const auto off = [&](const char* row, const char* c) {
        return pipes[row]["controllers"][c]["reference_offset_g"].get<double>();
    };
    EXPECT_EQ(off("paper-shared-offset", "fuzzy"), off("paper-shared-offset", "p"));
    EXPECT_EQ(off("paper", "p"), off("paper-shared-offset", "p"));
    EXPECT_TRUE(pipes["paper-str-zero-prior"]["controllers"]["str"]["parameters"]["prior"]["k_model"].is_null());
    EXPECT_FALSE(pipes["paper"]["controllers"]["str"]["parameters"]["prior"]["k_model"].is_null());
    // the same seed, the same interval: the bootstrap's seed is fixed
    EXPECT_EQ(sim::bench_table4(test::lab(), o)["pipelines"]["paper"]["controllers"]["p"]["robustness_diff_ci95_g"],
              pipes["paper"]["controllers"]["p"]["robustness_diff_ci95_g"]);
}

}  // namespace
}  // namespace feeder
