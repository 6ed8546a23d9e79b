// The paper pipeline's per-controller reference offsets, its Fuzzy-P training data and the surface figures.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "feeder/commission/analysis.hpp"
#include "feeder/sim/dose_bench.hpp"
#include "feeder/sim/sim_dispenser.hpp"
#include "sil_support.hpp"

namespace feeder {
namespace {

AppConfig paper_cfg() {
    AppConfig cfg;
    cfg.pipeline = Pipeline::kPaper;
    cfg.dose.pipeline = Pipeline::kPaper;
    return cfg;
}

commission::TrialData p_trials() {
    commission::TrialData td;
    td.target_g = {210, 90, 390};
    td.reported_g = {223, 103, 404};  // 13.33 g over on average
    // a P response: saturated far out, a linear approach, then the settle at duty 0
    for (int i = 0; i < 300; ++i) {
        const double e = 300.0 - i;
        td.fill_points.push_back({e, std::min(1.0, 0.1 * e)});
    }
    for (int i = 0; i < 40; ++i) td.fill_points.push_back({-0.25 * i, 0.0});
    return td;
}

TEST(PaperOffsets, EachControllerGetsTheMeanOvershootOfItsOwnTrials) {
    AppConfig cfg = paper_cfg();
    nlohmann::json rep;
    commission::apply_trials(cfg, p_trials(), 1, &rep, commission::OffsetRule::kPerController);
    EXPECT_NEAR(cfg.dose.reference_offset_g, 13.333f, 1e-3);
    // Fuzzy-P and the STR have not dosed yet: theirs come from their own trials
    EXPECT_EQ(cfg.dose.reference_offset_fuzzy_g, 0.0f);
    EXPECT_EQ(cfg.dose.reference_offset_str_g, 0.0f);
    EXPECT_TRUE(commission::controller_trials_needed(cfg, commission::OffsetRule::kPerController));
    commission::apply_controller_trials(cfg, ControllerKind::kFuzzy, {100, 200}, {101.0, 201.0}, &rep);
    EXPECT_NEAR(cfg.dose.reference_offset_fuzzy_g, 1.0f, 1e-6);
    EXPECT_NEAR(cfg.dose.reference_offset_g, 13.333f, 1e-3) << "P's own offset is not touched";
    EXPECT_EQ(cfg.dose.reference_offset_for(ControllerKind::kFuzzy), cfg.dose.reference_offset_fuzzy_g);
    // a controller that ends short has no overshoot to counteract: 0, the mean reported
    commission::apply_controller_trials(cfg, ControllerKind::kStr, {100, 200}, {90.0, 196.0}, &rep);
    EXPECT_EQ(cfg.dose.reference_offset_str_g, 0.0f);
    EXPECT_NEAR(rep["controller_trials"]["str"]["mean_overshoot_g"].get<double>(), -7.0, 1e-9);
    EXPECT_THROW(commission::apply_controller_trials(cfg, ControllerKind::kStr, {100}, {}, nullptr),
                 std::invalid_argument);
}

TEST(PaperOffsets, TheSharedReadingGivesAllThreeThePTrialsOffset) {
    AppConfig cfg = paper_cfg();
    commission::apply_trials(cfg, p_trials(), 1, nullptr, commission::OffsetRule::kShared);
    EXPECT_NEAR(cfg.dose.reference_offset_fuzzy_g, cfg.dose.reference_offset_g, 1e-6);
    EXPECT_NEAR(cfg.dose.reference_offset_str_g, cfg.dose.reference_offset_g, 1e-6);
    EXPECT_GT(cfg.dose.reference_offset_g, 13.0f);
    EXPECT_FALSE(commission::controller_trials_needed(cfg, commission::OffsetRule::kShared));
    AppConfig best;
    EXPECT_FALSE(commission::controller_trials_needed(best, commission::OffsetRule::kPerController));
}

TEST(PaperOffsets, TrainingOnTheWholeResponseReachesZeroDuty) {
    // the settle points (duty 0 at and past the reference) give the surface its 0 % end
    AppConfig cfg = paper_cfg();
    nlohmann::json rep;
    commission::apply_trials(cfg, p_trials(), 1, &rep);
    const auto& s = rep["fuzzy_surface"];
    EXPECT_LT(s["e_min_g"].get<double>(), 0.0);
    EXPECT_LT(fuzzy_infer(cfg.dose.controllers[1].fuzzy, cfg.dose.controllers[1].fuzzy.e_min_g), 0.05f);
    EXPECT_GT(fuzzy_infer(cfg.dose.controllers[1].fuzzy, cfg.dose.controllers[1].fuzzy.e_max_g), 0.95f);
}

TEST(PaperOffsets, SurfaceFiguresOfAKnownLinearSystem) {
    // centres on duty = 0.25 + 0.025 e: a lone firing set defuzzifies to its own centre
    const FuzzySystem fs =
        calib::build_fuzzy_system({{-10, 0.0}, {0, 0.25}, {10, 0.5}, {20, 0.75}, {30, 1.0}}, -10, 30, 400);
    const nlohmann::json s = commission::fuzzy_surface(fs, 0.025f, "test");
    EXPECT_NEAR(s["duty_at_zero_error"].get<double>(), 0.25, 0.01);
    EXPECT_NEAR(s["mid_slope_over_kp"].get<double>(), 1.0, 0.15);
    ASSERT_FALSE(s["error_at_duty_0_95_g"].is_null());
    EXPECT_GT(s["error_at_duty_0_95_g"].get<double>(), 20.0);
    EXPECT_LT(s["error_at_duty_0_95_g"].get<double>(), 30.0);
    // a surface that never reaches 0.95 says so
    const FuzzySystem low =
        calib::build_fuzzy_system({{-10, 0.0}, {0, 0.1}, {10, 0.2}, {20, 0.3}, {30, 0.4}}, -10, 30, 400);
    EXPECT_TRUE(commission::fuzzy_surface(low, 0.025f, "test")["error_at_duty_0_95_g"].is_null());
}

TEST(PaperOffsets, ThePaperCycleReportsItsControllerWhileSettling) {
    // the P controller's time response goes on after the cut: error past the reference, duty 0
    sim::CommissionOptions o;
    o.seed = 3;
    o.trial_doses = 1;
    AppConfig cfg = sim::commission_by_harness(test::lab(), Pipeline::kPaper, o, nullptr);
    sim::SimDispenser d(test::lab(), sim::PlantOptions{}, cfg);
    for (int k = 0; k < 100; ++k) d.tick();
    DoseCommand c;
    c.dose_id = 1;
    c.target_mg = 60000;
    c.controller = ControllerKind::kP;
    c.auto_release = false;
    ASSERT_EQ(d.app().start_dose(c), StartResult::kAccepted);
    int settle_ran = 0, fill_ran = 0;
    for (int k = 0; k < 3000 && d.app().dose().busy(); ++k) {
        d.tick();
        if (!d.app().dose().controller_ran()) continue;
        if (d.app().dose().state() == DoseState::kSettle) {
            ++settle_ran;
            EXPECT_EQ(d.app().dose().controller_output(), 0.0f);
            EXPECT_LT(d.app().dose().controller_error_g(), 2.0f);
        } else {
            ++fill_ran;
        }
    }
    EXPECT_GT(fill_ran, 10);
    EXPECT_GT(settle_ran, 50) << "the paper's settle is 8.6 s at 10 Hz";
}

}  // namespace
}  // namespace feeder
