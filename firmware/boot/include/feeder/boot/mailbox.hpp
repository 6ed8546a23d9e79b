// The RAM words through which the application asks the bootloader for update mode across a reset.
#pragma once
#include <stdint.h>

namespace feeder::boot {

// At _boot_mailbox, the top 16 B of SRAM that no image links into (firmware/arm/*.ld), so a
// system reset keeps them (SRAM is not cleared by a reset, only lost with the power). The check
// word makes the random content SRAM powers up with read as no request.
struct BootMailbox {
    uint32_t magic;
    uint32_t unit_address;  // the application's configured address: update mode answers there
    uint32_t check;         // magic ^ unit_address ^ kMailboxCheck
    uint32_t reserved;
};
static_assert(sizeof(BootMailbox) == 16, "the linker scripts reserve 16 B");
constexpr uint32_t kMailboxMagic = 0x55504454u;  // "TDPU"
constexpr uint32_t kMailboxCheck = 0xA5C3E187u;

inline void mailbox_request(volatile BootMailbox& m, uint8_t unit_address) {
    m.magic = kMailboxMagic;
    m.unit_address = unit_address;
    m.check = kMailboxMagic ^ unit_address ^ kMailboxCheck;
}
// The request's address (1..247), or 0 when there is none; clears it either way, so the reset
// after an update starts the application.
inline uint8_t mailbox_take(volatile BootMailbox& m) {
    const uint32_t magic = m.magic, addr = m.unit_address, check = m.check;
    m.magic = 0;
    m.check = 0;
    if (magic != kMailboxMagic || check != (magic ^ addr ^ kMailboxCheck) || addr < 1 || addr > 247) return 0;
    return static_cast<uint8_t>(addr);
}

}  // namespace feeder::boot
