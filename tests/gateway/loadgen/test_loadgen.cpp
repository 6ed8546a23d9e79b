// feeder-loadgen's pure parts: the send stamp through a stream message, lag quantiles, exactly-once dose ledger.
#include <gtest/gtest.h>

#include <optional>
#include <string>
#include <vector>

#include "feeder/bus/messages.hpp"
#include "feeder/loadgen/loadgen.hpp"
#include "feeder/proto/registers.hpp"

namespace lg = feeder::loadgen;
namespace p = feeder::proto;

TEST(LoadgenStamp, RoundTripsThroughTheStreamsMassAndWrapsAtTheModulus) {
    const std::int64_t sent = 1'766'620'800'123;  // a wall-clock ms
    const std::int32_t mg = lg::encode_stamp_mg(sent);
    EXPECT_EQ(mg, 800'123);
    EXPECT_EQ(lg::lag_ms(mg, sent), 0);
    EXPECT_EQ(lg::lag_ms(mg, sent + 37), 37);
    // the receiver's ms has wrapped past the modulus: still the true lag
    EXPECT_EQ(lg::lag_ms(lg::encode_stamp_mg(999'990), 1'000'005), 15);
    // the gateway writes mass_g = mg / 1000.0; nlohmann prints the shortest round trip
    const std::string msg = R"({"data":{"bus":"line-01","id":"d-001-01","state":{"dose_id":null,"mass_g":800.123,)"
                            R"("online":true}},"type":"unit_state"})";
    ASSERT_TRUE(lg::unit_state_stamp_mg(msg).has_value());
    EXPECT_EQ(*lg::unit_state_stamp_mg(msg), 800'123);
    EXPECT_EQ(lg::message_type(msg), "unit_state");
}

TEST(LoadgenStamp, OtherMessagesAndUnseenUnitsCarryNoStamp) {
    EXPECT_FALSE(lg::unit_state_stamp_mg(R"({"data":{"mass_g":1.5},"type":"dose"})").has_value());
    EXPECT_FALSE(
        lg::unit_state_stamp_mg(R"({"data":{"state":{"mass_g":null,"seen":false}},"type":"unit_state"})").has_value());
    EXPECT_FALSE(lg::unit_state_stamp_mg("not json").has_value());
    EXPECT_EQ(lg::message_type(R"({"data":{},"type":"pond"})"), "pond");
}

// Issue 16: a v2 frame is a batch of messages laid out type first; each is found and stamped, and a frame of the
// protocol before (one message) is that one message.
TEST(LoadgenStamp, ABatchFrameIsSplitIntoItsMessagesInOrder) {
    const std::string frame = R"({"type":"batch","v":2,"snapshot":false,"messages":[)"
                              R"({"type":"unit_state","data":{"id":"d-1","state":{"mass_g":12.345,"online":true}}},)"
                              R"({"type":"event","data":{"id":5,"text":"x"}},)"
                              R"({"type":"unit_state","data":{"id":"d-2","state":{"mass_g":null,"seen":false}}}]})";
    std::vector<std::string> types;
    std::vector<std::optional<std::int32_t>> stamps;
    EXPECT_FALSE(lg::for_each_message(frame, [&](std::string_view t, std::string_view m) {
        types.emplace_back(t);
        stamps.push_back(lg::batch_unit_state_stamp_mg(m));
    }));
    EXPECT_EQ(types, (std::vector<std::string>{"unit_state", "event", "unit_state"}));
    ASSERT_EQ(stamps.size(), 3u);
    EXPECT_EQ(stamps[0], std::optional<std::int32_t>(12'345));
    EXPECT_FALSE(stamps[1].has_value());
    EXPECT_FALSE(stamps[2].has_value()) << "the second unit's mass is null";

    const std::string snap = R"({"type":"batch","v":2,"snapshot":true,"messages":[{"type":"pond","data":{}}]})";
    int n = 0;
    EXPECT_TRUE(lg::for_each_message(snap, [&](std::string_view t, std::string_view) { n += t == "pond"; }));
    EXPECT_EQ(n, 1);
    const std::string old = R"({"data":{"state":{"mass_g":1.5}},"type":"unit_state"})";
    types.clear();
    EXPECT_FALSE(lg::for_each_message(old, [&](std::string_view t, std::string_view m) {
        types.emplace_back(t);
        EXPECT_EQ(m, old);
    }));
    EXPECT_EQ(types, (std::vector<std::string>{"unit_state"}));
}

TEST(LoadgenHistogram, QuantilesAreTheNearestRankOfWholeMilliseconds) {
    lg::LagHistogram h;
    EXPECT_EQ(h.quantile(0.99), -1);
    for (int i = 1; i <= 100; ++i) h.add(i);
    EXPECT_EQ(h.count(), 100u);
    EXPECT_EQ(h.quantile(0.50), 50);
    EXPECT_EQ(h.quantile(0.99), 99);
    EXPECT_EQ(h.quantile(1.0), 100);
    EXPECT_EQ(h.max(), 100);
    h.add(120'000);  // beyond the range: counted, in the last bin
    EXPECT_EQ(h.over(), 1u);
    EXPECT_EQ(h.max(), lg::LagHistogram::kMaxLag_ms);
}

TEST(LoadgenLedger, RunsEachIdOnceAndOneDoseAtATimePerUnit) {
    lg::DoseModel m;
    m.flow_g_s = 10;  // 10 mg per ms
    m.settle_ms = 1000;
    m.error_pct = 1;
    lg::DoseLedger l({1, 2}, m);
    EXPECT_EQ(l.admit(1, 7, 50'000, p::controller::kFuzzy, 0), lg::Admit::kNew);
    EXPECT_EQ(l.admit(1, 8, 20'000, p::controller::kFuzzy, 0), lg::Admit::kNew);
    EXPECT_EQ(l.admit(1, 7, 50'000, p::controller::kFuzzy, 10), lg::Admit::kRepeatHeld);
    EXPECT_EQ(l.admit(3, 9, 1'000, p::controller::kFuzzy, 10), lg::Admit::kUnknownUnit);
    EXPECT_TRUE(l.advance(0, 100).empty());  // 7 starts
    ASSERT_NE(l.running(1), nullptr);
    EXPECT_EQ(l.running(1)->dose_id, 7u);
    EXPECT_EQ(l.queued().size(), 1u);            // 8 waits for the unit
    EXPECT_TRUE(l.advance(5'999, 106).empty());  // 1000 + 50000 / 10 = 6000 ms
    const auto ended = l.advance(6'000, 106);
    ASSERT_EQ(ended.size(), 1u);
    EXPECT_EQ(ended[0].dose_id, 7u);
    EXPECT_EQ(ended[0].outcome, feeder::bus::dose_outcome::kDelivered);
    EXPECT_EQ(ended[0].status, p::dose_status::kDelivered);
    EXPECT_EQ(ended[0].journal_sequence, 1u);
    EXPECT_NEAR(ended[0].delivered_mg, 50'000, 500);
    EXPECT_EQ(l.admit(1, 7, 50'000, p::controller::kFuzzy, 6'001), lg::Admit::kRepeatFinal);
    ASSERT_TRUE(l.final_dose(1, 7).has_value());
    EXPECT_EQ(l.final_dose(1, 7)->delivered_mg, ended[0].delivered_mg);
    const auto& c = l.counts();
    EXPECT_EQ(c.doses, 2u);
    EXPECT_EQ(c.repeats_held, 1u);
    EXPECT_EQ(c.repeats_final, 1u);
    EXPECT_EQ(c.unknown_unit, 1u);
    EXPECT_EQ(c.delivered, 1u);
}

TEST(LoadgenLedger, StopAllAbortsTheRunningDoseAndCancelsTheQueued) {
    lg::DoseModel m;
    m.flow_g_s = 10;
    m.settle_ms = 0;
    lg::DoseLedger l({1}, m);
    ASSERT_EQ(l.admit(1, 1, 10'000, 0, 0), lg::Admit::kNew);  // 1000 ms
    ASSERT_EQ(l.admit(1, 2, 10'000, 0, 0), lg::Admit::kNew);
    l.advance(0, 0);
    const auto ended = l.stop_all(500);
    ASSERT_EQ(ended.size(), 2u);
    EXPECT_EQ(ended[0].outcome, feeder::bus::dose_outcome::kAborted);
    EXPECT_EQ(ended[0].fault, p::fault_code::kStopped);
    EXPECT_EQ(ended[0].delivered_mg, 5'000);
    EXPECT_EQ(ended[1].outcome, feeder::bus::dose_outcome::kCancelled);
    EXPECT_EQ(ended[1].journal_sequence, 0u);
    EXPECT_EQ(l.running(1), nullptr);
    EXPECT_TRUE(l.advance(5'000, 5).empty());  // nothing left to run
    EXPECT_EQ(l.admit(1, 2, 10'000, 0, 6'000), lg::Admit::kRepeatFinal);
}

TEST(LoadgenDoseModel, DeliveredIsNearTheTargetAndTheSameOnEveryRun) {
    lg::DoseModel m;
    m.error_pct = 2;
    for (std::uint32_t id = 1; id < 2000; id += 37) {
        const auto d = m.delivered_mg(id, 70'000);
        EXPECT_GE(d, 68'600);
        EXPECT_LE(d, 71'400);
        EXPECT_EQ(d, m.delivered_mg(id, 70'000));
    }
    EXPECT_EQ(m.duration_ms(8'000), m.settle_ms + 2'000);  // 4 g/s by default
}
