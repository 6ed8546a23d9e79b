// Farm round trip through JSON and merge-patch edits: new farm or pointed errors, the input never changed.
#include <gtest/gtest.h>

#include <filesystem>

#include "farm_fixture.hpp"

namespace feeder::farm::test {
namespace {

Farm example() {
    LoadResult r = load_farm_file(std::filesystem::path(FEEDER_CONFIG_DIR) / "farm-example.json");
    EXPECT_TRUE(r.ok()) << dump(r.errors);
    return r.farm ? *r.farm : Farm{};
}

TEST(FarmRoundTrip, ExampleLoadsBackEqual) {
    const Farm f = example();
    LoadResult again = load_farm(to_json(f));
    ASSERT_TRUE(again.ok()) << dump(again.errors);
    EXPECT_EQ(*again.farm, f);
    // through text too, as the service stores it
    LoadResult text = load_farm(json::parse(to_json(f).dump(2)));
    ASSERT_TRUE(text.ok());
    EXPECT_EQ(*text.farm, f);
}

TEST(FarmRoundTrip, EqualShareThirdsSurviveTheTrip) {
    json doc = small_doc();
    doc["ponds"][0]["meals"].push_back({{"id", "m3"}, {"time", "21:00"}});
    for (auto& m : doc["ponds"][0]["meals"]) m.erase("share");
    const Farm f = load_ok(doc);
    EXPECT_DOUBLE_EQ(f.ponds[0].meals[2].share, 1.0 / 3.0);
    EXPECT_EQ(load_ok(json::parse(to_json(f).dump())), f);
}

TEST(FarmRoundTrip, EqualityNoticesAChange) {
    const Farm f = example();
    Farm g = f;
    EXPECT_EQ(f, g);
    g.ponds[1].zones[2].neighbours.push_back("b-inlet");
    EXPECT_NE(f, g);
    g = f;
    g.policies.tray.rules[3].adjust_pct = -20;
    EXPECT_NE(f, g);
}

TEST(FarmPatch, PondStockChangeLeavesTheInputAlone) {
    const Farm f = example();
    const Farm before = f;  // NOLINT(performance-unnecessary-copy-initialization): the input as it was, to compare
    EditResult r = apply_merge_patch(f, PatchScope::kPond, "pond-b", json::parse(R"({"stock": {"abw_g": 9.5}})"));
    ASSERT_TRUE(r.ok()) << dump(r.errors);
    EXPECT_EQ(r.farm->find_pond("pond-b")->stock.abw_g, 9.5);
    EXPECT_EQ(r.farm->find_pond("pond-b")->stock.count, f.find_pond("pond-b")->stock.count);  // merged, not replaced
    EXPECT_EQ(f, before);
}

TEST(FarmPatch, ErrorPointsIntoThePatchedPondAndChangesNothing) {
    const Farm f = example();
    const Farm before = f;  // NOLINT(performance-unnecessary-copy-initialization): the input as it was, to compare
    EditResult r =
        apply_merge_patch(f, PatchScope::kPond, "pond-b", json::parse(R"({"area_m2": -3, "stock": {"abw_g": 9.5},
                                                     "meals": [{"id": "m", "time": "25:00"}]})"));
    ASSERT_FALSE(r.ok());
    EXPECT_FALSE(r.farm.has_value());
    ASSERT_NE(error_at(r.errors, "/area_m2"), nullptr) << dump(r.errors);
    EXPECT_NE(error_at(r.errors, "/meals/0/time"), nullptr) << dump(r.errors);
    EXPECT_EQ(f, before);  // the valid part (abw_g) was not half-applied anywhere
}

TEST(FarmPatch, IdCannotBePatched) {
    const Farm f = example();
    EditResult r = apply_merge_patch(f, PatchScope::kPond, "pond-a", json::parse(R"({"id": "pond-z"})"));
    ASSERT_FALSE(r.ok());
    ASSERT_NE(error_at(r.errors, "/id"), nullptr);
    EXPECT_NE(error_at(r.errors, "/id")->message.find("cannot be changed"), std::string::npos);
}

TEST(FarmPatch, ShrinkingAZoneThatStrandsADispenserIsRefused) {
    const Farm f = example();
    // a-inlet is x 0..10 m with d-a-inlet at x 5; a 4 m wide zone leaves it outside.
    json zones = to_json(f)["ponds"][0]["zones"];
    zones[0]["rect_m"]["w"] = 4;
    EditResult r = apply_merge_patch(f, PatchScope::kPond, "pond-a", {{"zones", zones}});
    ASSERT_FALSE(r.ok());
    ASSERT_EQ(r.errors.size(), 1u) << dump(r.errors);
    EXPECT_EQ(r.errors[0].pointer, "");  // outside the pond: reported with its farm pointer in the text
    EXPECT_EQ(r.errors[0].message.rfind("/dispensers/0/position_m: ", 0), 0u) << r.errors[0].message;
}

TEST(FarmPatch, FarmPoliciesMergeAndNullRestoresTheDefault) {
    const Farm f = example();
    EditResult r = apply_merge_patch(f, PatchScope::kFarm, "", json::parse(R"({"policies": {"max_dose_g": 300}})"));
    ASSERT_TRUE(r.ok()) << dump(r.errors);
    EXPECT_EQ(r.farm->policies.max_dose_g, 300.0);
    EXPECT_EQ(r.farm->policies.min_dose_g, f.policies.min_dose_g);

    EditResult back =
        apply_merge_patch(*r.farm, PatchScope::kFarm, "", json::parse(R"({"policies": {"max_dose_g": null}})"));
    ASSERT_TRUE(back.ok());
    EXPECT_EQ(back.farm->policies.max_dose_g, Policies{}.max_dose_g);
}

TEST(FarmPatch, FarmNameErrorIsRelative) {
    const Farm f = example();
    EditResult r =
        apply_merge_patch(f, PatchScope::kFarm, "", json::parse(R"({"name": "", "timezone": "Asia/Bangkok"})"));
    ASSERT_FALSE(r.ok());
    ASSERT_NE(error_at(r.errors, "/name"), nullptr) << dump(r.errors);
    EditResult tz = apply_merge_patch(f, PatchScope::kFarm, "", json::parse(R"({"timezone": "Asia/Bangkok"})"));
    ASSERT_TRUE(tz.ok());
    EXPECT_EQ(tz.farm->timezone, "Asia/Bangkok");
    EXPECT_EQ(f.timezone, "Asia/Ho_Chi_Minh");
}

TEST(FarmPatch, DispenserMoveAndBadPosition) {
    const Farm f = example();
    EditResult ok =
        apply_merge_patch(f, PatchScope::kDispenser, "d-a-inlet",
                          json::parse(R"({"zone": "a-centre", "position_m": {"x": 12}, "enabled": false})"));
    ASSERT_TRUE(ok.ok()) << dump(ok.errors);
    const Dispenser* d = ok.farm->find_dispenser("d-a-inlet");
    EXPECT_EQ(d->zone, "a-centre");
    EXPECT_EQ(d->position_m.x, 12.0);
    EXPECT_EQ(d->position_m.y, 10.0);  // merged into position_m
    EXPECT_FALSE(d->enabled);

    EditResult bad = apply_merge_patch(f, PatchScope::kDispenser, "d-a-inlet", json::parse(R"({"zone": "a-centre"})"));
    ASSERT_FALSE(bad.ok());
    EXPECT_NE(error_at(bad.errors, "/position_m"), nullptr) << dump(bad.errors);  // x 5 is not in a-centre
    EXPECT_EQ(f.find_dispenser("d-a-inlet")->zone, "a-inlet");
}

TEST(FarmPatch, UnknownTargets) {
    const Farm f = example();
    EditResult p = apply_merge_patch(f, PatchScope::kPond, "pond-x", json::object());
    ASSERT_EQ(p.errors.size(), 1u);
    EXPECT_EQ(p.errors[0].pointer, "");
    EXPECT_NE(p.errors[0].message.find("no pond"), std::string::npos);
    EXPECT_FALSE(apply_merge_patch(f, PatchScope::kDispenser, "d-x", json::object()).ok());
    EXPECT_FALSE(apply_merge_patch(f, PatchScope::kFarm, "", json::array()).ok());
}

TEST(FarmEdit, AddAndRemoveDispenser) {
    const Farm f = example();
    const Farm before = f;
    json nd = {{"id", "d-a-extra"}, {"pond", "pond-a"}, {"zone", "a-drain"},
               {"bus", "line-a"},   {"unit_id", 4},     {"position_m", {{"x", 22}, {"y", 5}}}};
    EditResult added = add_dispenser(f, nd);
    ASSERT_TRUE(added.ok()) << dump(added.errors);
    EXPECT_EQ(added.farm->dispensers.size(), f.dispensers.size() + 1);
    EXPECT_EQ(added.farm->dispensers_in_zone("a-drain").size(), 2u);

    nd["unit_id"] = 3;  // d-a-drain's address
    EditResult dup = add_dispenser(f, nd);
    ASSERT_FALSE(dup.ok());
    EXPECT_NE(error_at(dup.errors, "/unit_id"), nullptr) << dump(dup.errors);

    EditResult removed = remove_dispenser(*added.farm, "d-a-extra");
    ASSERT_TRUE(removed.ok());
    EXPECT_EQ(*removed.farm, f);
    EXPECT_FALSE(remove_dispenser(f, "d-a-extra").ok());
    EXPECT_EQ(f, before);
}

}  // namespace
}  // namespace feeder::farm::test
