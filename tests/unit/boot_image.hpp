// Application images for the bootloader's tests, laid out as scripts/fw_image.py writes them.
#pragma once
#include <string.h>

#include <cstdint>
#include <vector>

#include "feeder/boot/update.hpp"

namespace feeder::boot::test {

// A header, then `bytes` - 256 pseudo-random body bytes from a linear congruential generator
// started at `state` (two states give two different applications).
inline std::vector<uint8_t> make_image_from(uint32_t bytes, uint32_t state, uint32_t schema, uint8_t minor) {
    std::vector<uint8_t> img(bytes);
    uint32_t x = state;
    for (uint32_t i = kHeaderBytes; i < bytes; ++i) {
        x = x * 1103515245u + 12345u;
        img[i] = static_cast<uint8_t>(x >> 16);
    }
    AppHeader h;
    h.magic = kAppMagic;
    h.format = kHeaderFormat;
    h.header_bytes = kHeaderBytes;
    h.image_bytes = bytes;
    h.body_crc32 = crc32(0, img.data() + kHeaderBytes, bytes - kHeaderBytes);
    h.schema_hash = schema;
    h.fw_major = 0;
    h.fw_minor = minor;
    h.header_crc32 = header_crc(h);
    memcpy(img.data(), &h, sizeof h);
    return img;
}

}  // namespace feeder::boot::test
