// The farm clock (manual, simulated) and the JSON views of a dispenser and a zone built from typed snapshots.
#include <gtest/gtest.h>

#include <thread>

#include "feeder/farm/config.hpp"
#include "feeder/service/farm_clock.hpp"
#include "feeder/service/views.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using api::json;
using namespace feeder::service::testing;

TEST(FarmClock, AManualClockMovesOnlyWhenToldAndCopiesShareIt) {
    const auto c = FarmClock::manual(1'000);
    const FarmClock copy = c;  // NOLINT(performance-unnecessary-copy-initialization): the copy is the test
    EXPECT_EQ(c.now_ms(), 1'000);
    c.set_ms(5'000);
    EXPECT_EQ(copy.now_ms(), 5'000);
    EXPECT_NE(c.scale(), 1.0) << "behaves as a fast clock";
}

TEST(FarmClock, ASimulatedDayRunsScaleTimesFaster) {
    const FarmClock c(local("2026-12-14T05:00"), 600.0);
    const TimeMs t0 = c.now_ms();
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    const TimeMs dt_ms = c.now_ms() - t0;
    EXPECT_GE(dt_ms, 50 * 600 - 1);
    EXPECT_LT(dt_ms, 5'000 * 600) << "not wildly off";
    const FarmClock real;
    EXPECT_NEAR(static_cast<double>(real.now_ms()), static_cast<double>(system_ms()), 1'000.0);
}

class ViewsTest : public ::testing::Test {
protected:
    ViewsTest() {
        auto r = farm::load_farm_file(dir.config());
        if (!r.ok()) throw std::runtime_error("farm-example.json does not load");
        model = *r.farm;
    }
    FarmDir dir;
    farm::Farm model;
};

TEST_F(ViewsTest, AnUnseenDispenserHasAnUnknownState) {
    const json j = dispenser_json(*model.find_dispenser("d-a-inlet"), nullptr);
    EXPECT_EQ(j["id"], "d-a-inlet");
    EXPECT_EQ(j["bus"], "line-a");
    EXPECT_EQ(j["state"]["seen"], false);
    EXPECT_EQ(j["state"]["mode"], "unknown");
    EXPECT_TRUE(j["state"]["hopper_g"].is_null());
}

TEST_F(ViewsTest, ASeenDispenserShowsItsLastReport) {
    UnitView u;
    u.seen = true;
    u.online = true;
    u.last = ready_unit("line-a", 1, proto::fault_bits::kMotorStall);
    u.last.live.mass_filtered_mg = 12'500;
    u.hopper_g = 900;
    u.updated_ms = local("2026-12-14T06:00");
    u.dose_id = 7;
    u.progress_pct = 40;
    u.dose_status = "running";
    const json s = dispenser_json(*model.find_dispenser("d-a-inlet"), &u)["state"];
    EXPECT_EQ(s["online"], true);
    EXPECT_EQ(s["mode"], "ready");
    EXPECT_EQ(s["faults"], json::array({"motor_stall"}));
    EXPECT_DOUBLE_EQ(s["mass_g"].get<double>(), 12.5);
    EXPECT_EQ(s["dose_id"], 7);
    EXPECT_EQ(s["dose_status"], "running");
    EXPECT_EQ(s["updated_at"], "2026-12-13T23:00:00.000Z");
}

TEST_F(ViewsTest, AZoneShowsItsOverride) {
    const farm::Pond& pond = *model.find_pond("pond-a");
    auto est = planner::ZoneEstimator::for_pond(pond, model.policies.zone_model);
    const TimeMs now = local("2026-12-14T06:00");
    EXPECT_EQ(zone_json(model, pond, *pond.find_zone("a-centre"), nullptr, now)["weight_source"], "estimate");
    planner::ZoneOverride o;
    o.weight = 0.9;
    o.by = "op";
    est.set_override("a-centre", o);
    const json z = zone_json(model, pond, *pond.find_zone("a-centre"), &est, now);
    EXPECT_EQ(z["weight_source"], "override");
    EXPECT_EQ(z["override"]["by"], "op");
    EXPECT_GT(z["weight"].get<double>(), 0.5);
}

}  // namespace
}  // namespace feeder::service
