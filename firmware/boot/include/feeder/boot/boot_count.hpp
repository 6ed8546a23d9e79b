// Boot confirmation: the bootloader counts each start of the application in the update record's page, the application confirms it.
#pragma once
#include <stdint.h>

#include "feeder/board/flash_journal.hpp"  // FlashDevice

namespace feeder::boot {

using board::FlashDevice;

// A valid application that never gets as far as answering (it hangs or resets before its first
// reply: a bad build, a driver that stalls on this unit's hardware) would be started at every
// reset, and the gateway could never reach the unit again to replace it. So the bootloader
// records each start and the application confirms it once it has answered its first Modbus
// request (the one thing that proves the gateway can reach it, and so can hand it over to update
// mode); after kMaxUnconfirmedBoots starts in a row without a confirmation the bootloader stays
// in update mode. A time of healthy running would confirm a unit the gateway cannot talk to.
//
// Layout (docs/firmware-update.md): from kBootSlotsOffset in the state page (page 8, after the
// update record and its page marks), one 4 B slot per start: half-word 0 the start, programmed
// 0x0000 by the bootloader just before it jumps; half-word 1 the confirmation, programmed 0x0000
// by the application. Only programs of 0x0000, so a half-word a power cut left torn can always be
// completed: a torn start reads as a start (anything but erased), a torn confirmation as none
// (only 0x0000 confirms), both on the safe side. A begin erases the page, so a new image starts
// with no starts counted.
constexpr uint32_t kBootSlotsOffset = 256;
constexpr uint32_t kBootSlotBytes = 4;
constexpr uint16_t kBootSlots = (FlashDevice::kPageBytes - kBootSlotsOffset) / kBootSlotBytes;  // 192
constexpr uint16_t kMaxUnconfirmedBoots = 3;
constexpr uint16_t kStatePageNumber = 8;  // kStatePage of update.hpp (this header stands alone)
constexpr uint32_t kBootSlotsAddr = kStatePageNumber * FlashDevice::kPageBytes + kBootSlotsOffset;

struct BootCount {
    uint16_t starts = 0;       // slots used since the page was last erased
    uint16_t unconfirmed = 0;  // the latest starts in a row the application did not confirm
};

// The count from `read_slot(i, slot)`, which reads slot i's two half-words: the flash device's
// reads in the bootloader, plain memory-mapped reads in the application (no device object).
template <class ReadSlot>
BootCount count_slots(ReadSlot read_slot) {
    BootCount c;
    uint16_t run = 0;
    for (uint16_t i = 0; i < kBootSlots; ++i) {
        uint16_t slot[2] = {0xFFFF, 0xFFFF};
        read_slot(i, slot);
        if (slot[0] == 0xFFFF) break;  // slots are used in order: the first erased one is the next
        c.starts = static_cast<uint16_t>(i + 1);
        run = slot[1] == 0x0000 ? 0 : static_cast<uint16_t>(run + 1);
    }
    c.unconfirmed = run;
    return c;
}

inline BootCount boot_count(const FlashDevice& dev) {
    return count_slots([&dev](uint16_t i, uint16_t* slot) { dev.read(kBootSlotsAddr + i * kBootSlotBytes, slot, 4); });
}

// The address (from the start of flash) of the confirmation half-word the application programs
// 0x0000 once it has answered a request, or 0 when there is nothing to confirm (no start was
// counted: a bare image, a flash that cannot be programmed; or it is confirmed already).
inline uint32_t confirmation_addr(const BootCount& c) {
    if (c.starts == 0 || c.unconfirmed == 0) return 0;
    return kBootSlotsAddr + (c.starts - 1u) * kBootSlotBytes + 2u;
}

inline bool confirm_boot(FlashDevice& dev) {
    const uint32_t a = confirmation_addr(boot_count(dev));
    return a == 0 || dev.program_halfword(a, 0x0000);
}

}  // namespace feeder::boot
