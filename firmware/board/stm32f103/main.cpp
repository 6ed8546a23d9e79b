// Entry point of the dispenser image: bring up the board, boot the firmware, run its loop.
#include <stdint.h>

#include <new>

#include "feeder/board/firmware.hpp"
#include "feeder/board/hal.hpp"

namespace {
// Raw .bss storage, constructed in main(): as a plain global the object's non-zero member
// initialisers would put all 6 KB of it in .data (copied from flash). Placement new allocates
// nothing.
alignas(feeder::board::Firmware) uint8_t g_fw_storage[sizeof(feeder::board::Firmware)];
}  // namespace

int main() {
    const feeder::hal::ResetCause cause = feeder::hal::init();
    feeder::board::Firmware& fw = *new (g_fw_storage) feeder::board::Firmware();
    fw.boot(cause, feeder::board::kImageVersion);
    feeder::hal::booted(fw.configured(), static_cast<uint8_t>(fw.mount_status()));
    for (;;) fw.poll();
}
