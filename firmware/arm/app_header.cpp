// The header an application for the bootloader's slot begins with; scripts/fw_image.py completes it.
#include "feeder/board/firmware.hpp"
#include "feeder/boot/update.hpp"
#include "feeder/proto/registers.hpp"

namespace {

// What the compiler knows: format, the schema hash and the version. The magic, the size and the
// CRCs depend on the linked image, so they stay 0 here and scripts/fw_image.py writes them into
// the .bin (the magic too: the bootloader programs it last, at commit, and checks at boot).
__attribute__((section(".app_header"), used)) const feeder::boot::AppHeader kAppHeader = {
    0,
    feeder::boot::kHeaderFormat,
    feeder::boot::kHeaderBytes,
    0,
    0,
    feeder::proto::kSchemaHash,
    feeder::board::kImageVersion.major,
    feeder::board::kImageVersion.minor,
    feeder::board::kImageVersion.patch,
    feeder::board::kImageVersion.hw_revision,
    0,
};

}  // namespace
