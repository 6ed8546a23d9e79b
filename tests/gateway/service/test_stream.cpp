// Stream: typed messages become {type, data} in one place, in the order they were queued, and events are kept first.
#include <gtest/gtest.h>

#include "feeder/farm/config.hpp"
#include "feeder/service/stream.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using api::json;
using namespace feeder::service::testing;

TEST(Stream, EachMessageHasItsTypeAndItsDocumentedFields) {
    DoseProgressMessage p;
    p.dose_id = 9;
    p.dispenser = "d-a-inlet";
    p.pond = "pond-a";
    p.zone = "a-inlet";
    p.target_g = 20;
    p.delivered_g = 12.5;
    p.progress_pct = 62.5;
    p.dose_state = "fill";
    p.elapsed_s = 3.1;
    p.at_ms = local("2026-12-14T06:00");
    const json j = to_json(p);
    EXPECT_EQ(j["type"], "dose_progress");
    EXPECT_EQ(j["data"]["dose_id"], 9);
    EXPECT_EQ(j["data"]["delivered_g"], 12.5);
    EXPECT_EQ(j["data"]["dose_state"], "fill");
    EXPECT_EQ(j["data"]["at"], "2026-12-13T23:00:00.000Z");
    EXPECT_EQ(j["data"].size(), 10u) << j.dump();

    EXPECT_EQ(to_json(PondMessage{{{"id", "pond-a"}}})["type"], "pond");
    EXPECT_EQ(to_json(ZoneMessage{{{"id", "a-inlet"}}})["data"]["id"], "a-inlet");
    store::DoseRecord d;
    d.id = 4;
    d.dispenser = "d-a-inlet";
    EXPECT_EQ(to_json(DoseMessage{d})["type"], "dose");
    EXPECT_EQ(to_json(DoseMessage{d})["data"]["id"], 4);
    store::MealRunRecord m;
    m.id = 3;
    EXPECT_EQ(to_json(MealMessage{m})["type"], "meal");
    farm::Dispenser disp;
    disp.id = "d-x";
    const json u = to_json(UnitStateMessage{disp, UnitView{}});
    EXPECT_EQ(u["type"], "unit_state");
    EXPECT_EQ(u["data"]["id"], "d-x");
    EXPECT_EQ(u["data"]["state"]["seen"], false) << "an unseen unit: its state is unknown";
}

TEST(Stream, TheOutboxGoesOutInOrderAndIsEmptiedWithOrWithoutASubscriber) {
    Stream s;
    Outbox out;
    out.push(PondMessage{{{"id", "a"}}});
    out.push(ZoneMessage{{{"id", "b"}}});
    s.emit(out);  // nobody listens yet
    EXPECT_TRUE(out.empty());
    std::vector<json> got;
    s.set([&](const json& m) { got.push_back(m); });
    out.push(PondMessage{{{"id", "a"}}});
    out.push(ZoneMessage{{{"id", "b"}}});
    s.emit(out);
    ASSERT_EQ(got.size(), 2u);
    EXPECT_EQ(got[0]["type"], "pond");
    EXPECT_EQ(got[1]["type"], "zone");
    EXPECT_TRUE(out.empty());
}

TEST(Stream, AnEventIsInTheStoreBeforeItsMessage) {
    FarmDir dir;
    auto store = store::Store::open(dir.db().string());
    Outbox out;
    const auto id = raise_event(*store, local("2026-12-14T06:00"), store::Severity::kWarning, "meal_short", "short",
                                std::string("pond-a"), std::nullopt, std::nullopt, out);
    const auto rec = store->get_event(id);
    ASSERT_TRUE(rec);
    EXPECT_EQ(rec->kind, "meal_short");
    const auto msgs = out.take();
    ASSERT_EQ(msgs.size(), 1u);
    const json j = to_json(msgs[0]);
    EXPECT_EQ(j["type"], "event");
    EXPECT_EQ(j["data"]["id"], id);
    EXPECT_EQ(j["data"]["severity"], "warning");
}

}  // namespace
}  // namespace feeder::service
