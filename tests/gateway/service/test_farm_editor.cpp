// FarmEditor: immutable snapshots, whole-or-nothing edits kept in the store, the zone model and the users.
#include <gtest/gtest.h>

#include "feeder/service/farm_editor.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using api::json;
using namespace feeder::service::testing;

class FarmEditorTest : public ::testing::Test {
protected:
    std::unique_ptr<FarmEditor> make(bool reset = false) {
        return std::make_unique<FarmEditor>(*store, clock, farm.config(), reset);
    }
    FarmDir farm;
    std::unique_ptr<store::Store> store = store::Store::open(farm.db().string());
    FarmClock clock = FarmClock::manual(local("2026-12-14T05:50"));
};

TEST_F(FarmEditorTest, ASnapshotStaysAsItWasWhileTheModelIsEdited) {
    auto ed = make();
    const auto before = ed->snapshot();
    ASSERT_TRUE(before.farm && before.calendar);
    const std::string name = before.farm->name;
    ed->patch(farm::PatchScope::kFarm, "", {{"name", "Renamed farm"}});
    EXPECT_EQ(before.farm->name, name) << "a reader's snapshot does not move under it";
    EXPECT_EQ(ed->farm()->name, "Renamed farm");
    EXPECT_NE(ed->farm().get(), before.farm.get());
}

TEST_F(FarmEditorTest, AFailedEditChangesNothing) {
    auto ed = make();
    const auto before = ed->farm();
    try {
        ed->patch(farm::PatchScope::kFarm, "", {{"timezone", "Mars/Olympus"}});
        ADD_FAILURE() << "an unknown time zone is refused";
    } catch (const api::ApiError& e) {
        EXPECT_EQ(e.status(), 400);
    }
    EXPECT_EQ(ed->farm().get(), before.get());
    EXPECT_THROW(ed->remove_dispenser("nope"), api::ApiError);
    EXPECT_EQ(ed->farm().get(), before.get());
}

TEST_F(FarmEditorTest, EditsAreKeptAcrossRestartsUntilTheConfigIsReloaded) {
    make()->patch(farm::PatchScope::kDispenser, "d-a-inlet", {{"enabled", false}});
    EXPECT_FALSE(make()->farm()->find_dispenser("d-a-inlet")->enabled) << "the kept model";
    EXPECT_TRUE(make(true)->farm()->find_dispenser("d-a-inlet")->enabled) << "--reset-farm: the config file";
}

TEST_F(FarmEditorTest, AddAndRemoveADispenser) {
    auto ed = make();
    ed->add_dispenser({{"id", "d-a-extra"},
                       {"pond", "pond-a"},
                       {"zone", "a-inlet"},
                       {"bus", "line-a"},
                       {"unit_id", 9},
                       {"position_m", {{"x", 5}, {"y", 5}}}});
    ASSERT_NE(ed->farm()->find_dispenser("d-a-extra"), nullptr);
    ed->remove_dispenser("d-a-extra");
    EXPECT_EQ(ed->farm()->find_dispenser("d-a-extra"), nullptr);
}

TEST_F(FarmEditorTest, ASamplingMovesTheStock) {
    auto ed = make();
    ed->set_stock("pond-a", 12'345, 7.5, *farm::parse_date("2026-12-13"));
    const auto* p = ed->farm()->find_pond("pond-a");
    EXPECT_EQ(p->stock.count, 12'345);
    EXPECT_DOUBLE_EQ(p->stock.abw_g, 7.5);
    EXPECT_EQ(make()->farm()->find_pond("pond-a")->stock.count, 12'345) << "kept";
}

TEST_F(FarmEditorTest, ZoneOverridesAreKeptAndCleared) {
    {
        auto ed = make();
        planner::ZoneOverride o;
        o.weight = 0.8;
        o.by = "op";
        ed->set_zone_override("pond-a", "a-centre", o);
    }
    auto ed = make();
    auto est = ed->estimator("pond-a");
    ASSERT_TRUE(est);
    bool overridden = false;
    for (const auto& zw : est->weights(farm::UtcTime{clock.now_ms() / 1000}))
        overridden = overridden || (zw.zone == "a-centre" && zw.overridden);
    EXPECT_TRUE(overridden) << "the override survives a restart";
    ed->clear_zone_override("pond-a", "a-centre");
    for (const auto& zw : ed->estimator("pond-a")->weights(farm::UtcTime{clock.now_ms() / 1000}))
        EXPECT_FALSE(zw.overridden) << zw.zone;
    EXPECT_FALSE(ed->estimator("no-pond"));
}

TEST_F(FarmEditorTest, UsersAreMadeAndRevoked) {
    auto ed = make();
    const std::string token = ed->create_user("tester", "operator");
    const auto who = ed->authenticate(token);
    ASSERT_TRUE(who);
    EXPECT_EQ(who->user, "tester");
    EXPECT_EQ(who->role, api::Role::kOperator);
    EXPECT_THROW(ed->create_user("tester", "viewer"), api::ApiError) << "the name is taken";
    ed->remove_user("tester");
    EXPECT_FALSE(ed->authenticate(token));
    EXPECT_THROW(ed->remove_user("nobody"), api::ApiError);
    EXPECT_FALSE(ed->authenticate(""));
}

}  // namespace
}  // namespace feeder::service
