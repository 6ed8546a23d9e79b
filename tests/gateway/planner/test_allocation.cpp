// One meal's split: failover inside a zone and to neighbours, hoppers and refills, doses, merging, exact sums.
#include <gtest/gtest.h>

#include "planner_fixture.hpp"

namespace feeder::planner::test {
namespace {

// Equal zone weights (the priors) for the fixture pond.
std::vector<ZoneWeight> equal_weights(const farm::Farm& f) {
    return ZoneEstimator::for_pond(f.ponds[0], f.policies.zone_model).weights(morning());
}

TEST(Allocation, OfflineDispenserShareGoesToItsZoneMate) {
    // 12,000 g over 3 zones = 4,000 g each; z1 normally 2,000 g on d1a and d1b.
    const farm::Farm f = fixture_farm();
    Availability a = all_online(f);
    a["d1b"].online = false;
    const MealAllocation m = allocate_meal(f, "p1", "m1", 12000, equal_weights(f), a);
    EXPECT_DOUBLE_EQ(mass_of(m, "d1b"), 0.0);
    EXPECT_DOUBLE_EQ(mass_of(m, "d1a"), 4000.0);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z1"), 4000.0);  // the zone keeps its share
    EXPECT_DOUBLE_EQ(zone_mass(m, "z2"), 4000.0);
    EXPECT_EQ(dispensed_dg(m), 120000);
    EXPECT_TRUE(has_note(m.notes, "d1b is offline: gets nothing; its share goes to the other dispensers of zone z1"));
}

TEST(Allocation, WholeZoneOfflineGoesToTheNeighbourZone) {
    const farm::Farm f = fixture_farm();
    Availability a = all_online(f);
    a["d3"].faulted = true;  // z3's only dispenser; z3's neighbour is z2
    const MealAllocation m = allocate_meal(f, "p1", "m1", 12000, equal_weights(f), a);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z3"), 0.0);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z2"), 8000.0);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z1"), 4000.0);
    EXPECT_EQ(dispensed_dg(m), 120000);
    EXPECT_TRUE(has_note(m.notes, "d3 is faulted"));
    EXPECT_TRUE(has_note(m.notes, "zone z3 cannot be served: the rest goes to neighbour zone z2"));
}

TEST(Allocation, NeighboursAreTriedInTheirListedOrder) {
    // z2's neighbours are [z1, z3]: with d2 down its 4,000 g all go to z1 (first, with room), none to z3.
    const farm::Farm f = fixture_farm();
    Availability a = all_online(f);
    a["d2"].enabled = false;
    const MealAllocation m = allocate_meal(f, "p1", "m1", 12000, equal_weights(f), a);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z1"), 8000.0);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z3"), 4000.0);
    EXPECT_DOUBLE_EQ(mass_of(m, "d1a"), 4000.0);
    EXPECT_DOUBLE_EQ(mass_of(m, "d1b"), 4000.0);
}

TEST(Allocation, FirstNeighbourFullSpillsToTheNext) {
    // d2 down, and z1's hoppers hold only 1,000 g each above the margin, so z1 keeps 2,000 g of its 4,000 g.
    // z2's 4,000 g try its neighbours in order: z1 (full), then z3. z1's extra 2,000 g find no room in its only
    // neighbour z2 and spill over the pond, to z3. d3: 4,000 + 4,000 + 2,000 = 10,000 g.
    const farm::Farm f = fixture_farm();
    Availability a = all_online(f);
    a["d2"].online = false;
    a["d1a"].hopper_g = 1020;
    a["d1b"].hopper_g = 1020;
    const MealAllocation m = allocate_meal(f, "p1", "m1", 12000, equal_weights(f), a);
    EXPECT_DOUBLE_EQ(mass_of(m, "d1a"), 1000.0);
    EXPECT_DOUBLE_EQ(mass_of(m, "d1b"), 1000.0);
    EXPECT_DOUBLE_EQ(mass_of(m, "d3"), 10000.0);
    EXPECT_EQ(dispensed_dg(m), 120000);
    EXPECT_EQ(m.unserved_g, 0.0);
    EXPECT_TRUE(has_note(m.notes, "spread over the pond"));
}

TEST(Allocation, NothingOnlineLeavesTheMealUnservedWithTheReason) {
    const farm::Farm f = fixture_farm();
    Availability a;  // no state reported at all
    const MealAllocation m = allocate_meal(f, "p1", "m1", 12000, equal_weights(f), a);
    EXPECT_TRUE(m.dispensers.empty());
    EXPECT_DOUBLE_EQ(m.unserved_g, 12000.0);
    EXPECT_EQ(m.unserved_reason, "no dispenser of the pond can serve");
    EXPECT_TRUE(has_note(m.notes, "d1a has no state reported"));
}

TEST(Allocation, EmptyHopperMovesTheShareAndAsksForARefill) {
    const farm::Farm f = fixture_farm();
    Availability a = all_online(f);
    a["d3"].hopper_g = 12;  // below the 20 g margin: cannot serve
    const MealAllocation m = allocate_meal(f, "p1", "m1", 12000, equal_weights(f), a);
    EXPECT_DOUBLE_EQ(mass_of(m, "d3"), 0.0);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z2"), 8000.0);
    EXPECT_TRUE(has_note(m.notes, "d3 has its hopper empty"));
    ASSERT_EQ(m.refill_requests.size(), 1u);
    const RefillRequest& r = m.refill_requests[0];
    EXPECT_EQ(r.dispenser, "d3");
    EXPECT_EQ(r.before_meal, "m1");
    EXPECT_EQ(*r.hopper_g, 12.0);
    // enough for its 4,000 g share plus the 20 g margin: 4,020 - 12 = 4,008 g
    EXPECT_DOUBLE_EQ(r.needed_g, 4008.0);
}

TEST(Allocation, PartlyFilledHopperServesWhatItCanAndTheRestFailsOver) {
    // small hoppers: capacity 1,000 g. Meal 1,200 g: 400 g per zone; d3 holds 250 g (230 usable).
    const farm::Farm f = fixture_farm(json::parse(R"({"dispensers": [
        {"id": "d1a", "pond": "p1", "zone": "z1", "bus": "l", "unit_id": 1, "position_m": {"x": 3, "y": 10}},
        {"id": "d1b", "pond": "p1", "zone": "z1", "bus": "l", "unit_id": 2, "position_m": {"x": 7, "y": 10}},
        {"id": "d2", "pond": "p1", "zone": "z2", "bus": "l", "unit_id": 3, "position_m": {"x": 15, "y": 10}},
        {"id": "d3", "pond": "p1", "zone": "z3", "bus": "l", "unit_id": 4, "position_m": {"x": 25, "y": 10}}]})"));
    Availability a = all_online(f, 1000);
    a["d3"].hopper_g = 250;
    const MealAllocation m = allocate_meal(f, "p1", "m1", 1200, equal_weights(f), a);
    EXPECT_DOUBLE_EQ(mass_of(m, "d3"), 230.0);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z2"), 570.0);  // 400 + the 170 g d3 could not hold
    ASSERT_EQ(m.refill_requests.size(), 1u);
    EXPECT_DOUBLE_EQ(m.refill_requests[0].needed_g, 170.0);  // 400 + 20 - 250
}

TEST(Allocation, RefillNeverAsksBeyondTheCapacity) {
    const farm::Farm f = fixture_farm(json::parse(R"({"dispensers": [
        {"id": "d1a", "pond": "p1", "zone": "z1", "bus": "l", "unit_id": 1, "position_m": {"x": 3, "y": 10}}]})"));
    Availability a = all_online(f, 100);
    // one 1,000 g hopper holding 100 g for a 3,000 g meal (z2's and z3's thirds fail over to z1 as well): it
    // serves 80 g above the margin; filling it to its 1,000 g capacity is all a refill can do.
    const MealAllocation m = allocate_meal(f, "p1", "m1", 3000, equal_weights(f), a);
    EXPECT_DOUBLE_EQ(mass_of(m, "d1a"), 80.0);
    EXPECT_DOUBLE_EQ(m.unserved_g, 2920.0);
    ASSERT_EQ(m.refill_requests.size(), 1u);
    EXPECT_DOUBLE_EQ(m.refill_requests[0].needed_g, 900.0);  // up to the 1,000 g capacity
}

TEST(Allocation, RoundingSumsExactlyToTheMeal) {
    const farm::Farm f = fixture_farm();
    for (double total : {100.0, 1234.5, 999.9, 7.3, 36000.1}) {
        const MealAllocation m = allocate_meal(f, "p1", "m1", total, equal_weights(f), all_online(f));
        EXPECT_EQ(dispensed_dg(m) + std::llround(m.unserved_g * 10), std::llround(total * 10)) << total;
        for (const auto& s : m.dispensers) EXPECT_DOUBLE_EQ(std::round(s.mass_g * 10) / 10, s.mass_g);
    }
    // 100.0 g in thirds: 33.4 / 33.3 / 33.3 (largest remainder, ties to the first zone)
    const MealAllocation m = allocate_meal(f, "p1", "m1", 100.0, equal_weights(f), all_online(f));
    EXPECT_DOUBLE_EQ(zone_mass(m, "z1"), 33.4);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z2"), 33.3);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z3"), 33.3);
}

TEST(Allocation, LargeSharesBecomeEqualDosesUnderTheMaximum) {
    const farm::Farm f = fixture_farm();
    // 3,703.5 g a zone; z2's single dispenser: ceil(3703.5 / 500) = 8 doses of 462.9-463.0 g (sum exact)
    const MealAllocation m = allocate_meal(f, "p1", "m1", 11110.5, equal_weights(f), all_online(f));
    for (const auto& s : m.dispensers) {
        if (s.dispenser != "d2") continue;
        EXPECT_DOUBLE_EQ(s.mass_g, 3703.5);
        ASSERT_EQ(s.doses_g.size(), 8u);
        std::int64_t sum = 0;
        for (double d : s.doses_g) {
            EXPECT_LE(d, 500.0);
            EXPECT_GE(d, 462.9);
            sum += std::llround(d * 10);
        }
        EXPECT_EQ(sum, 37035);
    }
}

TEST(Allocation, SharesBelowTheMinimumDoseAreMerged) {
    // 12 g meal: 4 g a zone, 2 g on each of d1a/d1b: all below 5 g. d1a merges onto d1b (same zone, 4 g),
    // still small: onto z1's neighbour z2 (d2: 8 g); d3's 4 g onto its neighbour z2 too: d2 sends 12 g.
    const farm::Farm f = fixture_farm();
    const MealAllocation m = allocate_meal(f, "p1", "m1", 12.0, equal_weights(f), all_online(f));
    ASSERT_EQ(m.dispensers.size(), 1u);
    EXPECT_EQ(m.dispensers[0].dispenser, "d2");
    EXPECT_DOUBLE_EQ(m.dispensers[0].mass_g, 12.0);
    EXPECT_EQ(m.unserved_g, 0.0);
    EXPECT_TRUE(has_note(m.notes, "d1a share below min_dose_g 5.0 g: merged onto d1b"));

    // 24 g: 8 g a zone (>= 5), z1's 4 + 4 g merge into one 8 g dose; d2 and d3 keep 8 g each
    const MealAllocation n = allocate_meal(f, "p1", "m1", 24.0, equal_weights(f), all_online(f));
    EXPECT_EQ(n.dispensers.size(), 3u);
    for (const auto& s : n.dispensers) EXPECT_GE(s.mass_g, f.policies.min_dose_g);
    EXPECT_EQ(dispensed_dg(n), 240);
}

TEST(Allocation, AMealBelowTheMinimumDoseIsNotSent) {
    const farm::Farm f = fixture_farm();
    const MealAllocation m = allocate_meal(f, "p1", "m1", 3.0, equal_weights(f), all_online(f));
    EXPECT_TRUE(m.dispensers.empty());
    EXPECT_DOUBLE_EQ(m.unserved_g, 3.0);
    EXPECT_NE(m.unserved_reason.find("below min_dose_g"), std::string::npos) << m.unserved_reason;
}

TEST(Allocation, ZonesWithoutDispensersGetNoWeight) {
    // Only z1 and z3 have dispensers: the estimator's weights over the servable zones are 1/2 each.
    const farm::Farm f = fixture_farm(json::parse(R"({"dispensers": [
        {"id": "d1a", "pond": "p1", "zone": "z1", "bus": "l", "unit_id": 1, "position_m": {"x": 3, "y": 10}, "hopper_capacity_g": 50000},
        {"id": "d3", "pond": "p1", "zone": "z3", "bus": "l", "unit_id": 4, "position_m": {"x": 25, "y": 10}, "hopper_capacity_g": 50000}]})"));
    const ZoneEstimator est = ZoneEstimator::for_pond(f.ponds[0], f.policies.zone_model);
    const MealAllocation m = allocate_meal(f, "p1", "m1", 1000.0, est, morning(), all_online(f));
    EXPECT_DOUBLE_EQ(zone_mass(m, "z1"), 500.0);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z2"), 0.0);
    EXPECT_DOUBLE_EQ(zone_mass(m, "z3"), 500.0);
    EXPECT_DOUBLE_EQ(m.zones[1].weight, 0.0);
}

TEST(Allocation, ZoneWeightsFromObservationsMoveTheFeed) {
    const farm::Farm f = fixture_farm();
    ZoneEstimator est = ZoneEstimator::for_pond(f.ponds[0], f.policies.zone_model);
    est.observe(ObservationKind::kTrayLeftoverPct, morning(), {{"z1", 0}, {"z3", 80}});
    const MealAllocation m = allocate_meal(f, "p1", "m1", 1200.0, est, morning(), all_online(f));
    EXPECT_GT(zone_mass(m, "z1"), zone_mass(m, "z3"));
    EXPECT_EQ(dispensed_dg(m), 12000);
}

}  // namespace
}  // namespace feeder::planner::test
