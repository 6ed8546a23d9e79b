// Zone estimator: the model's equations checked by hand, overrides, serving sets, persistence.
#include <gtest/gtest.h>

#include "planner_fixture.hpp"

namespace feeder::planner::test {
namespace {

constexpr double kTol = 1e-9;

double weight_of(const std::vector<ZoneWeight>& ws, const std::string& zone) {
    for (const auto& w : ws)
        if (w.zone == zone) return w.weight;
    return -1;
}

class ZoneEstimatorTest : public ::testing::Test {
protected:
    farm::Farm f = fixture_farm();  // z1, z2, z3 of 10 x 20 m, priors 1 : 1 : 1; alpha 0.3, half-life 48 h
    ZoneEstimator est = ZoneEstimator::for_pond(f.ponds[0], f.policies.zone_model);
    farm::UtcTime t0 = morning();
};

TEST_F(ZoneEstimatorTest, StartsAtThePriors) {
    for (const auto& w : est.weights(t0)) EXPECT_NEAR(w.weight, 1.0 / 3, kTol);
    farm::Pond p = f.ponds[0];
    p.zones[0].prior_weight = 2;  // 2 : 1 : 1 => 0.5, 0.25, 0.25
    const auto ws = ZoneEstimator::for_pond(p, f.policies.zone_model).weights(t0);
    EXPECT_NEAR(weight_of(ws, "z1"), 0.5, kTol);
    EXPECT_NEAR(weight_of(ws, "z2"), 0.25, kTol);
    EXPECT_NEAR(ws[0].density_index, 1.0, kTol);
}

TEST_F(ZoneEstimatorTest, LowTrayLeftoverGainsWeight) {
    // z1 0 % left, z2 80 % left, z3 not observed. d = 1/3 each.
    // s1 = 1/3 x 1 = 0.3333, s2 = 1/3 x 0.2 = 0.0667; M = 2/3; q1 = 2/3 x 0.3333/0.4 = 0.5556, q2 = 0.1111
    // d1 = 0.7/3 + 0.3 x 0.5556 = 0.4; d2 = 0.7/3 + 0.3 x 0.1111 = 0.2667; d3 = 1/3
    EXPECT_EQ(est.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 0}, {"z2", 80}}), "");
    const auto ws = est.weights(t0);
    EXPECT_NEAR(weight_of(ws, "z1"), 0.4, kTol);
    EXPECT_NEAR(weight_of(ws, "z2"), 0.8 / 3, kTol);
    EXPECT_NEAR(weight_of(ws, "z3"), 1.0 / 3, kTol);
    EXPECT_NEAR(ws[0].density_index, 1.2, kTol);  // 0.4 / (1/3)
    EXPECT_GT(weight_of(ws, "z1"), weight_of(ws, "z2"));
}

TEST_F(ZoneEstimatorTest, RepeatedObservationsConvergeAndDecayReturnsToThePrior) {
    for (int i = 0; i < 20; ++i) est.observe(ObservationKind::kTrayLeftoverPct, t0 + i * 60, {{"z1", 0}, {"z2", 80}});
    const double z1 = weight_of(est.weights(t0 + 19 * 60), "z1");
    EXPECT_GT(z1, 0.5);
    // one half-life (48 h) later the gap to the prior halves: e = p + (d - p) / 2
    const double later = weight_of(est.weights(t0 + 19 * 60 + 48 * 3600), "z1");
    EXPECT_NEAR(later, 1.0 / 3 + (z1 - 1.0 / 3) / 2, 1e-6);
}

TEST_F(ZoneEstimatorTest, DecayAfterOneHalfLife) {
    est.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 0}, {"z2", 80}});
    // 48 h later: z1 = 1/3 + (0.4 - 1/3)/2 = 0.36667; z2 = 1/3 + (0.26667 - 1/3)/2 = 0.3; z3 = 1/3
    const auto ws = est.weights(t0 + 48 * 3600);
    EXPECT_NEAR(weight_of(ws, "z1"), 1.1 / 3, kTol);
    EXPECT_NEAR(weight_of(ws, "z2"), 0.3, kTol);
    EXPECT_NEAR(weight_of(ws, "z3"), 1.0 / 3, kTol);
}

TEST_F(ZoneEstimatorTest, EqualLeftoversKeepAnUnequalSplit) {
    // Priors 2 : 1 : 1 (d = 0.5, 0.25, 0.25). Trays in z1 and z2 both 20 % left: each zone ate the same fraction
    // of what it was fed, so feed already matches appetite. s = d x 0.8 => q = M x d / sum d = d: no change.
    // (A model of appetite alone, q ~ 1 - leftover, would wrongly pull z1 and z2 to 0.375 each.)
    farm::Pond p = f.ponds[0];
    p.zones[0].prior_weight = 2;
    ZoneEstimator e = ZoneEstimator::for_pond(p, f.policies.zone_model);
    e.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 20}, {"z2", 20}});
    const auto ws = e.weights(t0);
    EXPECT_NEAR(weight_of(ws, "z1"), 0.5, kTol);
    EXPECT_NEAR(weight_of(ws, "z2"), 0.25, kTol);
}

TEST_F(ZoneEstimatorTest, ShrimpCountsWeighByDensityTimesArea) {
    // counts 30 and 10 in equal-area zones: s = 6000 : 2000; q1 = 2/3 x 0.75 = 0.5, q2 = 0.1667
    // d1 = 0.7/3 + 0.15 = 0.38333, d2 = 0.7/3 + 0.05 = 0.28333
    est.observe(ObservationKind::kShrimpCount, t0, {{"z1", 30}, {"z2", 10}});
    const auto ws = est.weights(t0);
    EXPECT_NEAR(weight_of(ws, "z1"), 0.7 / 3 + 0.15, kTol);
    EXPECT_NEAR(weight_of(ws, "z2"), 0.7 / 3 + 0.05, kTol);
}

TEST_F(ZoneEstimatorTest, ActivityIndexAcrossAllZones) {
    // 0.9, 0.3, 0.3: q = 1 x (0.6, 0.2, 0.2); d = 0.7/3 + 0.3 q = 0.41333, 0.29333, 0.29333
    est.observe(ObservationKind::kActivityIndex, t0, {{"z1", 0.9}, {"z2", 0.3}, {"z3", 0.3}});
    const auto ws = est.weights(t0);
    EXPECT_NEAR(weight_of(ws, "z1"), 0.7 / 3 + 0.18, kTol);
    EXPECT_NEAR(weight_of(ws, "z3"), 0.7 / 3 + 0.06, kTol);
}

TEST_F(ZoneEstimatorTest, OneZoneAloneCannotMoveTheEstimate) {
    const std::string note = est.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 0}});
    EXPECT_NE(note.find("one zone only"), std::string::npos) << note;
    EXPECT_NEAR(weight_of(est.weights(t0), "z1"), 1.0 / 3, kTol);
}

TEST_F(ZoneEstimatorTest, SingleObservationsPairWithinTheWindow) {
    // z1 0 % at t0 (alone: no change), then z2 80 % an hour later: S = {z2, z1 (0 %)}.
    // q2 = 2/3 x 0.0667/0.4 = 0.1111; d2 = 0.7/3 + 0.0333 = 0.26667; renormalised over 0.93333:
    // z1 = z3 = 0.35714, z2 = 0.28571
    est.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 0}});
    EXPECT_EQ(est.observe(ObservationKind::kTrayLeftoverPct, t0 + 3600, {{"z2", 80}}), "");
    const auto ws = est.weights(t0 + 3600);
    EXPECT_NEAR(weight_of(ws, "z2"), (0.8 / 3) / (2.0 / 3 + 0.8 / 3), 1e-6);
    EXPECT_NEAR(weight_of(ws, "z1"), weight_of(ws, "z3"), 1e-6);

    // 13 h after z1's reading (window 12 h) z3 alone pairs with nothing
    ZoneEstimator fresh = ZoneEstimator::for_pond(f.ponds[0], f.policies.zone_model);
    fresh.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 0}});
    EXPECT_NE(fresh.observe(ObservationKind::kTrayLeftoverPct, t0 + 13 * 3600, {{"z3", 80}}).find("one zone only"),
              std::string::npos);
}

TEST_F(ZoneEstimatorTest, NothingEatenAnywhereTellsNothing) {
    EXPECT_NE(est.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 100}, {"z2", 100}}).find("reads zero"),
              std::string::npos);
    EXPECT_NEAR(weight_of(est.weights(t0), "z1"), 1.0 / 3, kTol);
}

TEST_F(ZoneEstimatorTest, OverrideWinsUntilItsUntilTime) {
    est.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 0}, {"z2", 80}});  // 0.4, 0.2667, 0.3333
    const farm::UtcTime until = t0 + 6 * 3600;
    est.set_override("z3", ZoneOverride{0.8, until, "operator"});
    // at t0: z3 = 0.8 / (0.4 + 0.26667 + 0.8) = 0.54545; z1 = 0.4 / 1.46667 = 0.27273
    auto ws = est.weights(t0);
    EXPECT_NEAR(weight_of(ws, "z3"), 0.8 / (0.4 + 0.8 / 3 + 0.8), kTol);
    EXPECT_NEAR(weight_of(ws, "z1"), 0.4 / (0.4 + 0.8 / 3 + 0.8), kTol);
    EXPECT_TRUE(ws[2].overridden);
    EXPECT_EQ(ws[2].operator_override->by, "operator");
    // after `until` the estimate is back (it sums to 1, so the weight is the estimate)
    ws = est.weights(until + 1);
    EXPECT_FALSE(ws[2].overridden);
    EXPECT_NEAR(ws[2].weight, ws[2].estimate, kTol);
    EXPECT_LT(ws[2].weight, 0.5);
    // an override of 0 keeps the feed out of a zone, without an until it stays
    est.set_override("z1", ZoneOverride{0.0, std::nullopt, "admin"});
    EXPECT_EQ(weight_of(est.weights(t0 + 1000 * 3600), "z1"), 0.0);
    est.clear_override("z1");
    EXPECT_GT(weight_of(est.weights(t0), "z1"), 0.0);
}

TEST_F(ZoneEstimatorTest, OverrideSteersTheMeal) {
    est.set_override("z3", ZoneOverride{2.0, t0 + 3600, "operator"});
    // z3 = 2 / (1/3 + 1/3 + 2) = 0.75 of a 1,200 g meal = 900 g
    const MealAllocation m = allocate_meal(f, "p1", "m1", 1200.0, est, t0, all_online(f));
    EXPECT_DOUBLE_EQ(zone_mass(m, "z3"), 900.0);
    const MealAllocation after = allocate_meal(f, "p1", "m1", 1200.0, est, t0 + 7200, all_online(f));
    EXPECT_DOUBLE_EQ(zone_mass(after, "z3"), 400.0);
}

TEST_F(ZoneEstimatorTest, WeightsNormaliseOverServableZones) {
    est.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 0}, {"z2", 80}});
    const std::vector<std::string> servable = {"z1", "z3"};
    const auto ws = est.weights(t0, &servable);
    EXPECT_EQ(weight_of(ws, "z2"), 0.0);
    EXPECT_NEAR(weight_of(ws, "z1") + weight_of(ws, "z3"), 1.0, kTol);
    EXPECT_NEAR(weight_of(ws, "z1"), 0.4 / (0.4 + 1.0 / 3), kTol);
}

TEST_F(ZoneEstimatorTest, BadInputsThrow) {
    EXPECT_THROW(est.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 120}}), std::invalid_argument);
    EXPECT_THROW(est.observe(ObservationKind::kActivityIndex, t0, {{"z1", 1.5}}), std::invalid_argument);
    EXPECT_THROW(est.observe(ObservationKind::kShrimpCount, t0, {{"z9", 3}}), std::invalid_argument);
    EXPECT_THROW(est.observe(ObservationKind::kShrimpCount, t0, {{"z1", 3}, {"z1", 4}}), std::invalid_argument);
    EXPECT_THROW(est.set_override("z1", ZoneOverride{-1, std::nullopt, ""}), std::invalid_argument);
}

TEST_F(ZoneEstimatorTest, JsonRoundTrip) {
    est.observe(ObservationKind::kTrayLeftoverPct, t0, {{"z1", 10}, {"z2", 70}});
    est.observe(ObservationKind::kShrimpCount, t0 + 600, {{"z3", 12}, {"z2", 4}});
    est.set_override("z2", ZoneOverride{0.1, t0 + 7200, "operator"});
    const nlohmann::json j = est.to_json();
    const ZoneEstimator back = ZoneEstimator::from_json(nlohmann::json::parse(j.dump()));
    EXPECT_EQ(back, est);
    EXPECT_EQ(back.to_json(), j);

    nlohmann::json bad = j;
    bad["alpha"] = 0;
    EXPECT_THROW(ZoneEstimator::from_json(bad), std::invalid_argument);
    bad = j;
    bad["zones"][0]["latest"]["tray_leftover_pct"]["at"] = "yesterday";
    EXPECT_THROW(ZoneEstimator::from_json(bad), std::invalid_argument);
}

TEST_F(ZoneEstimatorTest, SyncFollowsZoneChanges) {
    est.set_override("z3", ZoneOverride{1.0, std::nullopt, "x"});
    farm::Pond p = f.ponds[0];
    p.zones.erase(p.zones.begin() + 2);  // z3 removed (with its override)
    farm::Zone z4 = p.zones[0];
    z4.id = "z4";
    p.zones.push_back(z4);
    est.sync(p, f.policies.zone_model);
    const auto ws = est.weights(t0);
    ASSERT_EQ(ws.size(), 3u);
    EXPECT_EQ(ws[2].zone, "z4");
    EXPECT_GT(ws[2].weight, 0.0);
    EXPECT_FALSE(ws[2].overridden);
    double sum = 0;
    for (const auto& w : ws) sum += w.weight;
    EXPECT_NEAR(sum, 1.0, kTol);
}

}  // namespace
}  // namespace feeder::planner::test
