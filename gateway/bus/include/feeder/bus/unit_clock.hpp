// A unit's clock (time_s, register 0x0124) against the bridge's: ok, never synced, or wrong by more than the tolerance.
#pragma once
#include <cstdint>

namespace feeder::bus {

// How far a unit's time_s may be from the bridge's clock at the poll. The register counts whole
// seconds and the broadcast sets it to the bridge's whole second (up to 1 s each), the poll's stamp
// is taken after the read (a poll round, well under 1 s), and a unit re-synced every 60 s on an
// oscillator within 1 % (the STM32F103's internal RC, the worst it may run on) gains or loses at most
// 0.6 s before the next sync: under 3 s in all. 5 s leaves margin for a late broadcast and is still
// far finer than anything the time serves (a dose's start in the unit's journal, the farm's day).
inline constexpr std::int64_t kUnitClockToleranceS = 5;

enum class UnitClockState { kOk, kNeverSynced, kWrong };

struct UnitClockCheck {
    UnitClockState state = UnitClockState::kNeverSynced;
    std::int64_t offset_s = 0;  // unit - bridge; 0 when never synced
};

// unit_time_s: the unit's time_s (0 = never synced); bridge_unix_ms: the bridge's clock at the poll.
inline UnitClockCheck check_unit_clock(std::uint32_t unit_time_s, std::int64_t bridge_unix_ms) {
    UnitClockCheck c;
    if (unit_time_s == 0) return c;
    // to the nearest second: the unit's register is whole seconds
    const std::int64_t bridge_s = (bridge_unix_ms + 500) / 1000;
    c.offset_s = static_cast<std::int64_t>(unit_time_s) - bridge_s;
    c.state = (c.offset_s > kUnitClockToleranceS || c.offset_s < -kUnitClockToleranceS) ? UnitClockState::kWrong
                                                                                        : UnitClockState::kOk;
    return c;
}

inline const char* to_string(UnitClockState s) {
    switch (s) {
        case UnitClockState::kOk: return "ok";
        case UnitClockState::kNeverSynced: return "never_synced";
        case UnitClockState::kWrong: return "wrong";
    }
    return "?";
}

}  // namespace feeder::bus
