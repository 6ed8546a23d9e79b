// PacedWire: a frame's characters arrive at their wire times, with the t3.5 silence and the turnaround between talkers.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "feeder/sim/paced_wire.hpp"

using feeder::sim::PacedWire;
using feeder::sim::WireTiming;

TEST(PacedWire, TimingAt115200) {
    WireTiming t;
    EXPECT_EQ(t.char_us(), 87u);                  // 10 bits at 115200 baud: 86.8 us
    EXPECT_EQ(t.t35_us(), 1750u);                 // fixed above 19200 baud
    EXPECT_EQ(WireTiming::t35_for(9600), 4010u);  // 3.5 characters of 11 bits
    t.interframe_us = 500;
    EXPECT_EQ(t.t35_us(), 500u);
}

TEST(PacedWire, RequestCharactersArriveOneCharacterTimeApart) {
    PacedWire w(WireTiming{});
    const uint8_t req[8] = {1, 4, 0, 0, 0, 45, 0xAA, 0xBB};
    w.put(PacedWire::From::kMaster, req, sizeof req, 1000);
    EXPECT_TRUE(w.take_for_units(1000 + 10 + 86).empty()) << "nothing before the first stop bit";
    const auto first = w.take_for_units(1000 + 10 + 87);
    ASSERT_EQ(first.size(), 1u);
    EXPECT_EQ(first[0].byte, 1);
    EXPECT_EQ(first[0].at_us, 1000u + 10 + 87);
    const auto rest = w.take_for_units(100000);
    ASSERT_EQ(rest.size(), 7u);
    for (std::size_t i = 0; i < rest.size(); ++i) EXPECT_EQ(rest[i].at_us, 1000u + 10 + 87 * (i + 2));
    EXPECT_EQ(w.free_at_us(), 1000u + 10 + 8 * 87);
    EXPECT_TRUE(w.take_for_master(100000).empty());
    EXPECT_TRUE(w.idle());
}

TEST(PacedWire, AReplyWaitsForTheSilenceAndTheTurnaround) {
    PacedWire w(WireTiming{});
    const uint8_t req[8] = {};
    w.put(PacedWire::From::kMaster, req, sizeof req, 0);
    const uint32_t req_end = w.free_at_us();
    (void)w.take_for_units(req_end);
    // a unit that answers too soon (before t3.5) still goes out only after it
    const std::vector<uint8_t> reply(95, 0x55);
    w.put(PacedWire::From::kUnit, reply.data(), reply.size(), req_end + 100);
    const uint32_t first_due = req_end + 1750 + 10 + 87;
    EXPECT_TRUE(w.take_for_master(first_due + 94 * 87 - 1).empty()) << "the frame is whole only at its end";
    EXPECT_EQ(w.take_for_master(first_due + 94 * 87).size(), 95u);
    // the master's next request, written at once, also keeps the silence after the reply
    const uint32_t reply_end = w.free_at_us();
    EXPECT_EQ(reply_end, first_due + 94 * 87);
    w.put(PacedWire::From::kMaster, req, sizeof req, reply_end);
    EXPECT_TRUE(w.take_for_units(reply_end + 1750 + 10 + 86).empty());
    EXPECT_EQ(w.take_for_units(reply_end + 1750 + 10 + 87).size(), 1u);
}

TEST(PacedWire, BytesThatContinueAFrameFollowWithoutAGap) {
    PacedWire w(WireTiming{});
    const uint8_t a[4] = {1, 2, 3, 4};
    w.put(PacedWire::From::kMaster, a, 4, 0);
    // the rest of the same frame read while its start is still on the wire
    w.put(PacedWire::From::kMaster, a, 4, 100);
    const auto all = w.take_for_units(100000);
    ASSERT_EQ(all.size(), 8u);
    EXPECT_EQ(all[7].at_us, 10u + 8 * 87);
}

TEST(PacedWire, TheMasterGetsWholeFrames) {
    PacedWire w(WireTiming{});
    const std::vector<uint8_t> reply(20, 0);
    w.put(PacedWire::From::kUnit, reply.data(), reply.size(), 0);
    EXPECT_EQ(w.next_due_us(), 10u + 20 * 87) << "the frame's last character";
    EXPECT_TRUE(w.take_for_master(10 + 19 * 87).empty()) << "no part of a frame";
    EXPECT_EQ(w.take_for_master(10 + 20 * 87).size(), 20u);
    EXPECT_TRUE(w.idle());
}

TEST(PacedWire, TheClockMayWrap) {
    PacedWire w(WireTiming{});
    const uint8_t a[2] = {7, 8};
    const uint32_t near_end = 0xFFFFFFFFu - 50;
    w.put(PacedWire::From::kMaster, a, 2, near_end);
    EXPECT_TRUE(w.take_for_units(near_end + 10).empty());
    const auto got = w.take_for_units(near_end + 10 + 2 * 87);
    ASSERT_EQ(got.size(), 2u);
    EXPECT_EQ(got[1].at_us, near_end + 10 + 2 * 87);
}
