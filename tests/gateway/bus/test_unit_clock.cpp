// The unit-clock check of the bridge and the gateway's dispenser state: ok within the tolerance, wrong beyond, never synced at 0.
#include <gtest/gtest.h>

#include <cstdint>

#include "feeder/bus/unit_clock.hpp"

namespace {

using feeder::bus::check_unit_clock;
using feeder::bus::kUnitClockToleranceS;
using feeder::bus::UnitClockState;

constexpr std::int64_t kBridgeMs = 1'797'000'000'400;  // 2026-12-12, 400 ms into a second

TEST(UnitClock, NeverSyncedIsTimeZero) {
    const auto c = check_unit_clock(0, kBridgeMs);
    EXPECT_EQ(c.state, UnitClockState::kNeverSynced);
    EXPECT_EQ(c.offset_s, 0);
}

TEST(UnitClock, WithinTheToleranceBothWaysIsOk) {
    const auto s = static_cast<std::uint32_t>(kBridgeMs / 1000);  // the bridge's second, rounded to nearest
    for (std::int64_t d = -kUnitClockToleranceS; d <= kUnitClockToleranceS; ++d) {
        const auto c = check_unit_clock(static_cast<std::uint32_t>(s + d), kBridgeMs);
        EXPECT_EQ(c.state, UnitClockState::kOk) << d;
        EXPECT_EQ(c.offset_s, d);
    }
}

TEST(UnitClock, BeyondTheToleranceIsWrongWithItsSignedOffset) {
    const auto s = static_cast<std::uint32_t>(kBridgeMs / 1000);
    auto ahead = check_unit_clock(static_cast<std::uint32_t>(s + kUnitClockToleranceS + 1), kBridgeMs);
    EXPECT_EQ(ahead.state, UnitClockState::kWrong);
    EXPECT_EQ(ahead.offset_s, kUnitClockToleranceS + 1);
    auto behind = check_unit_clock(static_cast<std::uint32_t>(s - 3600), kBridgeMs);
    EXPECT_EQ(behind.state, UnitClockState::kWrong);
    EXPECT_EQ(behind.offset_s, -3600);
    // a unit that counts from its boot (uptime only, never set) but reports it as time: far off
    EXPECT_EQ(check_unit_clock(86'400, kBridgeMs).state, UnitClockState::kWrong);
}

}  // namespace
