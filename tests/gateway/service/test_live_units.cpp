// LiveUnits: the units' reports into live state, offline and fault alarms, what the planner counts on, unit_state throttling.
#include <gtest/gtest.h>

#include <variant>

#include "feeder/farm/config.hpp"
#include "feeder/service/live_units.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using namespace feeder::service::testing;

class LiveUnitsTest : public ::testing::Test {
protected:
    LiveUnitsTest() {
        auto r = farm::load_farm_file(dir.config());
        if (!r.ok()) throw std::runtime_error("farm-example.json does not load");
        model = *r.farm;
    }
    // The kinds of the events in an outbox, in order, and how many unit_state messages it holds.
    static std::vector<std::string> event_kinds(Outbox& out, int* unit_states = nullptr) {
        std::vector<std::string> kinds;
        int n = 0;
        for (const auto& m : out.take()) {
            if (const auto* e = std::get_if<EventMessage>(&m)) kinds.push_back(e->event.kind);
            n += std::holds_alternative<UnitStateMessage>(m);
        }
        if (unit_states) *unit_states = n;
        return kinds;
    }

    FarmDir dir;
    farm::Farm model;
    std::unique_ptr<store::Store> store = store::Store::open(dir.db().string());
    FarmClock clock = FarmClock::manual(local("2026-12-14T05:50"));
    LiveUnits units{*store, clock};
};

TEST_F(LiveUnitsTest, AReportOfAnotherAddressIsDropped) {
    Outbox out;
    units.on_state(model, ready_unit("line-z", 1), out);
    EXPECT_TRUE(out.empty());
    EXPECT_TRUE(units.views().empty());
    EXPECT_EQ(units.reports(), 1u) << "counted all the same";
}

TEST_F(LiveUnitsTest, AUnitThatStopsAnsweringRaisesOneAlarmClearedWhenItIsBack) {
    Outbox out;
    units.on_state(model, ready_unit("line-a", 1), out);
    int streamed = 0;
    EXPECT_TRUE(event_kinds(out, &streamed).empty());
    EXPECT_EQ(streamed, 1) << "the first report is shown at once";
    EXPECT_TRUE(units.view("d-a-inlet").online);
    EXPECT_EQ(units.online_count(), 1);
    auto gone = ready_unit("line-a", 1);
    gone.online = false;
    units.on_state(model, gone, out);
    units.on_state(model, gone, out);
    EXPECT_EQ(event_kinds(out), (std::vector<std::string>{"unit_offline"})) << "one alarm, not one per poll";
    EXPECT_EQ(units.online_count(), 0);
    units.on_state(model, ready_unit("line-a", 1), out);
    EXPECT_EQ(event_kinds(out), (std::vector<std::string>{"unit_offline", "unit_online"}))
        << "the alarm again (cleared), then the notice";
    store::EventFilter f;
    f.active = true;
    EXPECT_TRUE(store->list_events(f, 10).items.empty()) << "nothing left active";
}

// Issue 17's week run: the alarm ids lived only in the process, so an offline or fault alarm raised before a gateway
// restart stayed active for good once the unit was back. The restarted gateway (a new LiveUnits on the same store)
// takes them over at the unit's first report and clears them as usual.
TEST_F(LiveUnitsTest, AlarmsRaisedBeforeARestartAreClearedWhenTheUnitIsBackAfterIt) {
    Outbox out;
    units.on_state(model, ready_unit("line-a", 1), out);
    auto gone = ready_unit("line-a", 1);
    gone.online = false;
    units.on_state(model, gone, out);
    units.on_state(model, ready_unit("line-a", 2, proto::fault_bits::kMotorStall), out);
    EXPECT_EQ(event_kinds(out), (std::vector<std::string>{"unit_offline", "unit_fault"}));
    store::EventFilter active;
    active.active = true;
    ASSERT_EQ(store->list_events(active, 10).items.size(), 2u);

    LiveUnits restarted{*store, clock};
    restarted.on_state(model, gone, out);
    EXPECT_TRUE(event_kinds(out).empty()) << "still away: its alarm stays, no second one";
    EXPECT_EQ(store->list_events(active, 10).items.size(), 2u);
    restarted.on_state(model, ready_unit("line-a", 1), out);
    EXPECT_EQ(event_kinds(out), (std::vector<std::string>{"unit_offline", "unit_online"}))
        << "the old alarm (cleared), then the notice";
    restarted.on_state(model, ready_unit("line-a", 2), out);
    EXPECT_EQ(event_kinds(out), (std::vector<std::string>{"unit_fault"})) << "the old fault alarm, cleared";
    EXPECT_TRUE(store->list_events(active, 10).items.empty()) << "nothing left active";
}

TEST_F(LiveUnitsTest, AFaultBlocksTheUnitForThePlannerUntilCleared) {
    Outbox out;
    units.on_state(model, ready_unit("line-a", 2, proto::fault_bits::kMotorStall), out);
    EXPECT_EQ(event_kinds(out), (std::vector<std::string>{"unit_fault"}));
    auto a = units.availability(model, "pond-a");
    ASSERT_TRUE(a.count("d-a-centre"));
    EXPECT_TRUE(a["d-a-centre"].faulted);
    EXPECT_TRUE(a["d-a-centre"].online);
    EXPECT_FALSE(a["d-a-inlet"].online) << "never seen: not counted on";
    units.on_state(model, ready_unit("line-a", 2), out);
    EXPECT_EQ(event_kinds(out), (std::vector<std::string>{"unit_fault", "unit_fault_cleared"}));
    EXPECT_FALSE(units.availability(model, "pond-a")["d-a-centre"].faulted);
    // time_unsynced is a notice, not a fault
    EXPECT_EQ(blocking_faults(proto::fault_bits::kTimeUnsynced), 0u);
}

TEST_F(LiveUnitsTest, AnUnchangedUnitIsStreamedAtMostTwiceASecond) {
    Outbox out;
    int streamed = 0;
    units.on_state(model, ready_unit("line-a", 1), out);
    units.on_state(model, ready_unit("line-a", 1), out);
    units.on_state(model, ready_unit("line-a", 1), out);
    event_kinds(out, &streamed);
    EXPECT_EQ(streamed, 1);
    auto dosing = ready_unit("line-a", 1);
    dosing.live.mode = proto::unit_mode::kDosing;
    units.on_state(model, dosing, out);
    event_kinds(out, &streamed);
    EXPECT_EQ(streamed, 1) << "a change is shown at once";
}

TEST_F(LiveUnitsTest, ADoseResultAndARefillMoveTheHopper) {
    Outbox out;
    units.on_state(model, ready_unit("line-a", 1), out);  // 900 g
    out.take();
    units.note_progress("d-a-inlet", 17, 40);
    EXPECT_EQ(units.view("d-a-inlet").dose_status, "running");
    units.note_result(model.find_dispenser("d-a-inlet"), "d-a-inlet", 17, "delivered", 100.0, 100.0, out);
    const auto v = units.view("d-a-inlet");
    ASSERT_TRUE(v.hopper_g);
    EXPECT_DOUBLE_EQ(*v.hopper_g, 800.0);
    EXPECT_EQ(v.dose_id, 17u);
    EXPECT_DOUBLE_EQ(v.progress_pct, 100.0);
    int streamed = 0;
    event_kinds(out, &streamed);
    EXPECT_EQ(streamed, 1);
    const auto msg = units.refill(*model.find_dispenser("d-a-inlet"), 950);
    EXPECT_DOUBLE_EQ(*msg.unit.hopper_g, 950.0);
    EXPECT_DOUBLE_EQ(*units.view("d-a-inlet").hopper_g, 950.0);
    units.forget("d-a-inlet");
    EXPECT_FALSE(units.view("d-a-inlet").seen);
}

TEST_F(LiveUnitsTest, AnIncompatibleUnitIsNotCountedOn) {
    Outbox out;
    bus::UnitIdentityMsg id;
    id.bus = "line-a";
    id.unit = 3;
    id.compatible = false;
    units.on_identity(model, id, out);
    units.on_identity(model, id, out);
    EXPECT_EQ(event_kinds(out), (std::vector<std::string>{"unit_incompatible"}));
    units.on_state(model, ready_unit("line-a", 3), out);
    EXPECT_FALSE(units.availability(model, "pond-a")["d-a-drain"].online);
}

}  // namespace
}  // namespace feeder::service
