// Farm config loading: the example loads, and every kind of mistake is reported at its field with a fix.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "farm_fixture.hpp"

namespace feeder::farm::test {
namespace {

// Loads `doc` expecting failure, and returns the error at `pointer` (failing the test when absent).
ConfigError expect_error(const json& doc, const std::string& pointer) {
    LoadResult r = load_farm(doc);
    EXPECT_FALSE(r.ok());
    const ConfigError* e = error_at(r.errors, pointer);
    EXPECT_NE(e, nullptr) << "no error at " << pointer << "; got:\n" << dump(r.errors);
    return e ? *e : ConfigError{};
}

TEST(FarmConfig, ExampleFileLoads) {
    LoadResult r = load_farm_file(std::filesystem::path(FEEDER_CONFIG_DIR) / "farm-example.json");
    ASSERT_TRUE(r.ok()) << dump(r.errors);
    const Farm& f = *r.farm;
    EXPECT_EQ(f.timezone, "Asia/Ho_Chi_Minh");
    ASSERT_EQ(f.ponds.size(), 2u);
    EXPECT_EQ(f.ponds[0].id, "pond-a");
    EXPECT_EQ(f.ponds[1].id, "pond-b");
    ASSERT_EQ(f.dispensers.size(), 6u);
    for (const auto& p : f.ponds) {
        EXPECT_EQ(p.zones.size(), 3u);
        ASSERT_EQ(p.meals.size(), 4u);
        const char* times[] = {"06:00", "11:30", "17:30", "22:00"};
        const double shares[] = {0.3, 0.2, 0.3, 0.2};
        for (int i = 0; i < 4; ++i) {
            EXPECT_EQ(to_string(p.meals[i].time), times[i]);
            EXPECT_DOUBLE_EQ(p.meals[i].share, shares[i]);
        }
        // one dispenser per zone, units 1-3 on the pond's own line
        const std::string line = p.id == "pond-a" ? "line-a" : "line-b";
        std::vector<int> units;
        for (const auto* d : f.dispensers_in_pond(p.id)) {
            EXPECT_EQ(d->bus, line);
            units.push_back(d->unit_id);
        }
        std::sort(units.begin(), units.end());
        EXPECT_EQ(units, (std::vector<int>{1, 2, 3}));
        for (const auto& z : p.zones) EXPECT_EQ(f.dispensers_in_zone(z.id).size(), 1u);
    }
    // four users, one per role, each with a distinct 64-hex token hash
    ASSERT_EQ(f.users.size(), 4u);
    for (Role role : {Role::kAdmin, Role::kOperator, Role::kViewer, Role::kIntegration}) {
        const User* u = f.find_user(to_string(role));
        ASSERT_NE(u, nullptr);
        EXPECT_EQ(u->role, role);
        ASSERT_TRUE(u->token_hash);
        EXPECT_EQ(f.find_user_by_token_hash(*u->token_hash), u);
    }
}

TEST(FarmConfig, ExampleStockMakesMealsOfTensOfGrams) {
    // 2,000 shrimp at 5 g = 10 kg; at ~6 %/day that is ~600 g/day: a 30 % meal over 3 dispensers ~60 g.
    LoadResult r = load_farm_file(std::filesystem::path(FEEDER_CONFIG_DIR) / "farm-example.json");
    ASSERT_TRUE(r.ok());
    const Pond& a = *r.farm->find_pond("pond-a");
    const double biomass_g = static_cast<double>(a.stock.count) * a.stock.abw_g;
    const double per_dispenser_g = biomass_g * 0.07 * a.meals[0].share / 3.0;  // 7 %: the table's bound at 3 g
    EXPECT_GT(per_dispenser_g, 10.0);
    EXPECT_LT(per_dispenser_g, 100.0);
}

TEST(FarmConfig, SmallDocLoadsWithDefaults) {
    const Farm f = load_ok(small_doc());
    EXPECT_EQ(f.feeding_table, default_feeding_table());  // omitted: the shipped table
    EXPECT_EQ(f.policies, default_policies());
    const Dispenser* d = f.find_dispenser("d1");
    ASSERT_NE(d, nullptr);
    EXPECT_EQ(d->hopper_capacity_g, 1000.0);
    EXPECT_EQ(d->controller, Controller::kFuzzy);
    EXPECT_TRUE(d->enabled);
    EXPECT_EQ(f.ponds[0].zones[0].prior_weight, 1.0);
    EXPECT_EQ(f.ponds[0].stock.daily_mortality_pct, 0.0);
    EXPECT_EQ(f.pond_of_zone("z2"), &f.ponds[0]);
    EXPECT_EQ(f.find_pond("nope"), nullptr);
}

// Issue 14: the make-up policy is read, written back, and a wrong value named at its field.
TEST(FarmConfig, MakeUpPolicyIsReadAndChecked) {
    json doc = small_doc();
    doc["policies"]["make_up"] = "window";
    doc["policies"]["make_up_window_min"] = 240;
    doc["policies"]["make_up_max_pct"] = 30;
    const Farm f = load_ok(doc);
    EXPECT_EQ(f.policies.make_up, MakeUp::kWindow);
    EXPECT_EQ(f.policies.make_up_window_min, 240);
    EXPECT_EQ(f.policies.make_up_max_pct, 30.0);
    EXPECT_EQ(load_ok(to_json(f)).policies, f.policies) << "round trip";
    doc["policies"]["make_up"] = "always";
    EXPECT_NE(expect_error(doc, "/policies/make_up").message.find("next_meal"), std::string::npos);
    doc["policies"]["make_up"] = "none";
    doc["policies"]["make_up_max_pct"] = 150;
    expect_error(doc, "/policies/make_up_max_pct");
}

TEST(FarmConfig, NegativeAreaNamesTheField) {
    json doc = small_doc();
    doc["ponds"][0]["area_m2"] = -3;
    const ConfigError e = expect_error(doc, "/ponds/0/area_m2");
    EXPECT_NE(e.message.find("must be > 0"), std::string::npos) << e.message;
    EXPECT_NE(e.message.find("got -3"), std::string::npos) << e.message;
}

TEST(FarmConfig, NegativeZoneWidthNamesTheField) {
    json doc = small_doc();
    doc["ponds"][0]["zones"][0]["rect_m"]["w"] = -3;
    const ConfigError e = expect_error(doc, "/ponds/0/zones/0/rect_m/w");
    EXPECT_EQ(e.message, "must be > 0 m, got -3");
    // and only that: d1's position is not checked against a rect that did not load
    EXPECT_EQ(load_farm(doc).errors.size(), 1u) << dump(load_farm(doc).errors);
}

TEST(FarmConfig, UnknownKeyIsAnErrorWithASuggestion) {
    json doc = small_doc();
    doc["ponds"][0]["aera_m2"] = 400;
    const ConfigError e = expect_error(doc, "/ponds/0/aera_m2");
    EXPECT_NE(e.message.find("unknown key"), std::string::npos);
    EXPECT_NE(e.message.find("did you mean \"area_m2\""), std::string::npos) << e.message;
}

TEST(FarmConfig, UnknownKeyFarFromAnyListsTheAllowedOnes) {
    json doc = small_doc();
    doc["policies"] = {{"colour", "blue"}};
    const ConfigError e = expect_error(doc, "/policies/colour");
    EXPECT_NE(e.message.find("allowed:"), std::string::npos) << e.message;
    EXPECT_NE(e.message.find("max_dose_g"), std::string::npos) << e.message;
}

TEST(FarmConfig, DuplicateUnitAddressOnABus) {
    json doc = small_doc();
    doc["dispensers"][1]["unit_id"] = 1;
    const ConfigError e = expect_error(doc, "/dispensers/1/unit_id");
    EXPECT_NE(e.message.find("already dispenser \"d1\""), std::string::npos) << e.message;
}

TEST(FarmConfig, SameUnitIdOnAnotherBusIsFine) {
    json doc = small_doc();
    doc["buses"].push_back({{"name", "line-2"}, {"device", "/dev/ttyUSB1"}, {"baud", 115200}});
    doc["dispensers"][1]["unit_id"] = 1;
    doc["dispensers"][1]["bus"] = "line-2";
    load_ok(doc);
}

TEST(FarmConfig, PositionOutsideItsZone) {
    json doc = small_doc();
    doc["dispensers"][0]["position_m"] = {{"x", 12}, {"y", 10}};  // in z2's rect, not z1's
    const ConfigError e = expect_error(doc, "/dispensers/0/position_m");
    EXPECT_NE(e.message.find("outside zone \"z1\""), std::string::npos) << e.message;
    EXPECT_NE(e.message.find("x 0..10 m"), std::string::npos) << e.message;
}

TEST(FarmConfig, SharesNotSummingToOne) {
    json doc = small_doc();
    doc["ponds"][0]["meals"][1]["share"] = 0.3;  // 0.6 + 0.3
    const ConfigError e = expect_error(doc, "/ponds/0/meals");
    EXPECT_NE(e.message.find("sum to 1"), std::string::npos);
    EXPECT_NE(e.message.find("got 0.9"), std::string::npos) << e.message;
}

TEST(FarmConfig, SharesWithinToleranceAreAccepted) {
    json doc = small_doc();
    doc["ponds"][0]["meals"][0]["share"] = 0.6 + 5e-7;
    load_ok(doc);
}

TEST(FarmConfig, OmittedSharesAreEqualButMixedIsAnError) {
    json doc = small_doc();
    for (auto& m : doc["ponds"][0]["meals"]) m.erase("share");
    const Farm f = load_ok(doc);
    EXPECT_DOUBLE_EQ(f.ponds[0].meals[0].share, 0.5);
    EXPECT_DOUBLE_EQ(f.ponds[0].meals[1].share, 0.5);

    json mixed = small_doc();
    mixed["ponds"][0]["meals"][1].erase("share");
    const ConfigError e = expect_error(mixed, "/ponds/0/meals");
    EXPECT_NE(e.message.find("on every meal or on none"), std::string::npos) << e.message;
}

TEST(FarmConfig, BadMealTime) {
    json doc = small_doc();
    doc["ponds"][0]["meals"][1]["time"] = "25:00";
    const ConfigError e = expect_error(doc, "/ponds/0/meals/1/time");
    EXPECT_NE(e.message.find("HH:MM between 00:00 and 23:59"), std::string::npos);
    EXPECT_NE(e.message.find("\"25:00\""), std::string::npos) << e.message;
}

TEST(FarmConfig, MealsOutOfOrder) {
    json doc = small_doc();
    doc["ponds"][0]["meals"][1]["time"] = "05:00";
    const ConfigError e = expect_error(doc, "/ponds/0/meals/1/time");
    EXPECT_NE(e.message.find("time order"), std::string::npos) << e.message;
}

TEST(FarmConfig, CollectsAllErrorsNotOnlyTheFirst) {
    json doc = small_doc();
    doc["ponds"][0]["area_m2"] = -3;
    doc["ponds"][0]["meals"][0]["time"] = "6 am";
    doc["ponds"][0]["zones"][1]["rect_m"]["h"] = 0;
    doc["dispensers"][1]["unit_id"] = 300;
    doc["users"][0]["role"] = "root";
    doc["farm"]["timezone"] = "GMT +7";
    LoadResult r = load_farm(doc);
    ASSERT_FALSE(r.ok());
    for (const char* p : {"/ponds/0/area_m2", "/ponds/0/meals/0/time", "/ponds/0/zones/1/rect_m/h",
                          "/dispensers/1/unit_id", "/users/0/role", "/farm/timezone"})
        EXPECT_NE(error_at(r.errors, p), nullptr) << p << " missing in:\n" << dump(r.errors);
}

TEST(FarmConfig, MissingRequiredFieldsAndWrongTypes) {
    json doc = small_doc();
    doc["ponds"][0]["stock"].erase("abw_g");
    doc["ponds"][0]["stock"]["count"] = 10.5;
    doc["dispensers"][0]["enabled"] = "yes";
    LoadResult r = load_farm(doc);
    ASSERT_FALSE(r.ok());
    ASSERT_NE(error_at(r.errors, "/ponds/0/stock/abw_g"), nullptr);
    EXPECT_EQ(error_at(r.errors, "/ponds/0/stock/abw_g")->message, "is required");
    ASSERT_NE(error_at(r.errors, "/ponds/0/stock/count"), nullptr);
    EXPECT_NE(error_at(r.errors, "/ponds/0/stock/count")->message.find("whole number"), std::string::npos);
    ASSERT_NE(error_at(r.errors, "/dispensers/0/enabled"), nullptr);
}

TEST(FarmConfig, FormatTag) {
    json doc = small_doc();
    doc["format"] = "feeder-farm/2";
    EXPECT_NE(expect_error(doc, "/format").message.find("feeder-farm/1"), std::string::npos);
    doc.erase("format");
    EXPECT_EQ(expect_error(doc, "/format").message, "is required");
}

TEST(FarmConfig, ZoneLinks) {
    json doc = small_doc();
    doc["ponds"][0]["zones"][0]["neighbours"] = {"z1", "z9"};
    LoadResult r = load_farm(doc);
    ASSERT_FALSE(r.ok());
    ASSERT_NE(error_at(r.errors, "/ponds/0/zones/0/neighbours/0"), nullptr);
    ASSERT_NE(error_at(r.errors, "/ponds/0/zones/0/neighbours/1"), nullptr);
    EXPECT_NE(error_at(r.errors, "/ponds/0/zones/0/neighbours/1")->message.find("no zone \"z9\""), std::string::npos);
}

TEST(FarmConfig, NeighbourInAnotherPondAndZoneIdsFarmWide) {
    json doc = small_doc();
    json p2 = doc["ponds"][0];
    p2["id"] = "p2";
    p2["zones"][0]["id"] = "z3";
    p2["zones"][0]["neighbours"] = {"z1"};  // z1 is in p1
    p2["zones"][1]["neighbours"] = json::array();
    // p2's second zone keeps the id "z2", already used in p1
    doc["ponds"].push_back(p2);
    LoadResult r = load_farm(doc);
    ASSERT_FALSE(r.ok());
    const ConfigError* nb = error_at(r.errors, "/ponds/1/zones/0/neighbours/0");
    ASSERT_NE(nb, nullptr) << dump(r.errors);
    EXPECT_NE(nb->message.find("same pond"), std::string::npos);
    ASSERT_NE(error_at(r.errors, "/ponds/1/zones/1/id"), nullptr) << dump(r.errors);
}

TEST(FarmConfig, DispenserReferences) {
    json doc = small_doc();
    doc["dispensers"][0]["pond"] = "p9";
    doc["dispensers"][1]["bus"] = "line-9";
    LoadResult r = load_farm(doc);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(error_at(r.errors, "/dispensers/0/pond"), nullptr);
    ASSERT_NE(error_at(r.errors, "/dispensers/1/bus"), nullptr);
    EXPECT_NE(error_at(r.errors, "/dispensers/1/bus")->message.find("not listed in /buses"), std::string::npos);

    // Without a bus list any bus name (<= 31 chars) is taken as is.
    json no_buses = small_doc();
    no_buses.erase("buses");
    no_buses["dispensers"][1]["bus"] = "line-9";
    load_ok(no_buses);
    no_buses["dispensers"][1]["bus"] = std::string(32, 'x');
    expect_error(no_buses, "/dispensers/1/bus");
}

TEST(FarmConfig, DuplicateIds) {
    json doc = small_doc();
    doc["dispensers"][1]["id"] = "d1";
    doc["ponds"][0]["meals"][1]["id"] = "m1";
    LoadResult r = load_farm(doc);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(error_at(r.errors, "/dispensers/1/id"), nullptr);
    EXPECT_NE(error_at(r.errors, "/ponds/0/meals/1/id"), nullptr);
}

TEST(FarmConfig, SlugsAndTokenHash) {
    json doc = small_doc();
    doc["ponds"][0]["id"] = "Pond 1";
    doc["users"][0]["token_hash"] = "4EC6A9890C7C7F829E0A40507D40C9B3DD6056D052CEFE5D4DAFB2FA20F11CE4";  // uppercase
    LoadResult r = load_farm(doc);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(error_at(r.errors, "/ponds/0/id"), nullptr);
    ASSERT_NE(error_at(r.errors, "/users/0/token_hash"), nullptr);
    EXPECT_NE(error_at(r.errors, "/users/0/token_hash")->message.find("64 lowercase hex"), std::string::npos);
}

// Issue 17, defect 6: user names follow the one rule of openapi.json UserCreate (^[a-z0-9_.-]{1,64}$),
// so a user the config makes is one the API could have made too.
TEST(FarmConfig, UserNamesAreLowerCaseAsInTheApi) {
    for (const char* bad : {"Bob", "ADMIN", "bob smith", "", "b\u00f6b"}) {
        SCOPED_TRACE(bad);
        json doc = small_doc();
        doc["users"][0]["name"] = bad;
        const auto& e = expect_error(doc, "/users/0/name");
        EXPECT_NE(e.message.find("a-z"), std::string::npos) << e.message;
        EXPECT_EQ(e.message.find("A-Z"), std::string::npos) << e.message;
    }
    for (const char* good : {"bob", "b.o-b_2", "x"}) {
        json doc = small_doc();
        doc["users"][0]["name"] = good;
        EXPECT_TRUE(load_farm(doc).ok()) << good;
    }
    json doc = small_doc();
    doc["users"][0]["name"] = std::string(65, 'a');
    expect_error(doc, "/users/0/name");
}

TEST(FarmConfig, FeedingTableRules) {
    json doc = small_doc();
    doc["feeding_table"] = {{{"abw_g", 3}, {"rate_pct_bw_day", 7}}, {{"abw_g", 1}, {"rate_pct_bw_day", 11}}};
    EXPECT_NE(expect_error(doc, "/feeding_table/1/abw_g").message.find("strictly increasing"), std::string::npos);
    doc["feeding_table"] = {{{"abw_g", 3}, {"rate_pct_bw_day", 7}}};
    EXPECT_NE(expect_error(doc, "/feeding_table").message.find("at least 2 rows"), std::string::npos);
    doc["feeding_table"] = {{{"abw_g", 1}, {"rate_pct_bw_day", 0}}, {{"abw_g", 3}, {"rate_pct_bw_day", 7}}};
    expect_error(doc, "/feeding_table/0/rate_pct_bw_day");
}

TEST(FarmConfig, TemperatureFactorAboveOptimumMustNotRaise) {
    json doc = small_doc();
    doc["policies"]["temperature"]["table"] = {{{"temperature_c", 30}, {"factor", 1}},
                                               {{"temperature_c", 33}, {"factor", 1.2}}};
    const ConfigError e = expect_error(doc, "/policies/temperature/table/1/factor");
    EXPECT_NE(e.message.find("<= 1 above the optimum"), std::string::npos) << e.message;
}

TEST(FarmConfig, TrayRulesMustCoverEveryLeftover) {
    json doc = small_doc();
    doc["policies"]["tray"]["rules"] = {{{"up_to_pct", 10}, {"adjust_pct", 0}},
                                        {{"up_to_pct", 50}, {"adjust_pct", -30}}};
    expect_error(doc, "/policies/tray/rules/1/up_to_pct");
}

TEST(FarmConfig, PolicyRelations) {
    json doc = small_doc();
    doc["policies"]["do_hold_below_mg_l"] = 4;
    doc["policies"]["do_reduce_below_mg_l"] = 3;
    doc["policies"]["min_dose_g"] = 300;  // max_dose_g 500 < 2 x 300
    doc["policies"]["do_reduce_factor"] = 1.5;
    LoadResult r = load_farm(doc);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(error_at(r.errors, "/policies/do_reduce_below_mg_l"), nullptr);
    EXPECT_NE(error_at(r.errors, "/policies/max_dose_g"), nullptr);
    EXPECT_NE(error_at(r.errors, "/policies/do_reduce_factor"), nullptr);
}

TEST(FarmConfig, HopperMustExceedTheRefillMargin) {
    json doc = small_doc();
    doc["dispensers"][0]["hopper_capacity_g"] = 15;  // refill margin 20 g by default
    EXPECT_NE(expect_error(doc, "/dispensers/0/hopper_capacity_g").message.find("refill_margin_g"), std::string::npos);
}

TEST(FarmConfig, ImpossibleDate) {
    json doc = small_doc();
    doc["ponds"][0]["stock"]["sampled_on"] = "2026-02-29";
    expect_error(doc, "/ponds/0/stock/sampled_on");
}

TEST(FarmConfig, FileErrors) {
    LoadResult missing = load_farm_file("/nonexistent/farm.json");
    ASSERT_EQ(missing.errors.size(), 1u);
    EXPECT_EQ(missing.errors[0].pointer, "");

    const auto path = std::filesystem::temp_directory_path() / "feeder-farm-test-bad.json";
    std::ofstream(path) << "{\"format\": \"feeder-farm/1\",";
    LoadResult bad = load_farm_file(path);
    std::filesystem::remove(path);
    ASSERT_EQ(bad.errors.size(), 1u);
    EXPECT_NE(bad.errors[0].message.find("not valid JSON"), std::string::npos);
}

TEST(FarmConfig, NotAnObject) {
    LoadResult r = load_farm(json::array());
    ASSERT_EQ(r.errors.size(), 1u);
    EXPECT_EQ(r.errors[0].pointer, "");
}

}  // namespace
}  // namespace feeder::farm::test
