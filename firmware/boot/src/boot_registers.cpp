// The bootloader's register bank: identify and the update registers of the generated map.
#include "feeder/boot/boot_registers.hpp"

#include <string.h>

#include "feeder/proto/registers.hpp"

namespace feeder::boot {

namespace p = feeder::proto;

// boot::Status and AppCheck are the register map's update_status and app_check: one list.
static_assert(static_cast<uint16_t>(Status::kOutOfOrder) == p::update_status::kOutOfOrder &&
                  static_cast<uint16_t>(Status::kSchemaMismatch) == p::update_status::kSchemaMismatch &&
                  static_cast<uint16_t>(Status::kFlashError) == p::update_status::kFlashError &&
                  static_cast<uint16_t>(Status::kNotInUpdateMode) == p::update_status::kNotInUpdateMode,
              "boot::Status and the register map's update_status differ");
static_assert(static_cast<uint16_t>(AppCheck::kBadBodyCrc) == p::app_check::kBadBodyCrc,
              "boot::AppCheck and the register map's app_check differ");
static_assert(p::kRegUpkDataCount * 2 == kBlockBytes, "one block is upk_data");
static_assert(kMaxBlocks == 624 && kAppSlotBytes == 39936,
              "the register map's ranges (ups_next_block, upb_image_bytes)");

namespace {

void put32(uint16_t* w, uint16_t at, uint32_t v) {
    w[at] = static_cast<uint16_t>(v >> 16);
    w[at + 1] = static_cast<uint16_t>(v & 0xFFFF);
}

}  // namespace

uint8_t exception_for(Status s) {
    switch (s) {
        case Status::kOk: return kMbOk;
        case Status::kFlashError: return kMbServerDeviceFailure;
        case Status::kDoseRunning: return kMbServerBusy;
        case Status::kNotInUpdateMode: return kMbIllegalDataAddress;
        default: return kMbIllegalDataValue;
    }
}

uint8_t BootRegisters::result(Status s) {
    status_ = s;
    return exception_for(s);
}

// The generated table (check_read/check_write/valid_value over kHoldingRegisters) is 9 KB of
// rows for the application's registers; the bootloader serves five blocks, so it checks them
// here by the generated addresses and keys, and leaves the ranges to the Updater (whose
// statuses say more than exception 03 would).
namespace {
constexpr uint16_t kIdentifyWords = p::kRegIdSampleCapacity + 1;
constexpr uint16_t kStatusWords = p::kRegUpsImageCrc32 + 2 - p::kRegUpsMode;
constexpr uint16_t kBeginWords = p::kRegUpbKey + 1 - p::kRegUpbImageBytes;
constexpr uint16_t kBlockWords = 1 + p::kRegUpkDataCount;
constexpr uint16_t kCommitWords = p::kRegUpmKey + 1 - p::kRegUpmImageCrc32;
static_assert(p::kRegUpkData == p::kRegUpkNumber + 1, "block number, then its data");

bool inside(uint16_t addr, uint16_t count, uint16_t first, uint16_t words) {
    return addr >= first && static_cast<uint32_t>(addr) + count <= static_cast<uint32_t>(first) + words;
}
bool touches(uint16_t addr, uint16_t count, uint16_t first, uint16_t words) {
    return static_cast<uint32_t>(addr)<static_cast<uint32_t>(first) + words&& static_cast<uint32_t>(addr) + count>
        first;
}
}  // namespace

uint8_t BootRegisters::read_input(uint16_t addr, uint16_t count, uint16_t* out) {
    // live state and the rest of the input table are the application's
    if (!inside(addr, count, p::kRegIdVendor, kIdentifyWords)) return kMbIllegalDataAddress;
    uint16_t w[kIdentifyWords] = {};
    w[p::kRegIdVendor] = static_cast<uint16_t>(p::kVendorId);
    w[p::kRegIdModel] = static_cast<uint16_t>(p::kModelId);
    w[p::kRegIdHwRevision] = id_.hw_revision;
    w[p::kRegIdFwMajor] = id_.fw_major;
    w[p::kRegIdFwMinor] = id_.fw_minor;
    w[p::kRegIdFwPatch] = id_.fw_patch;
    w[p::kRegIdProtocolVersion] = p::kSchemaVersion;
    put32(w, p::kRegIdSchemaHash, p::kSchemaHash);
    w[p::kRegIdUnitId] = id_.unit_id;
    put32(w, p::kRegIdSerial, id_.serial);
    w[p::kRegIdJournalCapacity] = static_cast<uint16_t>(p::kJournalCapacity);
    w[p::kRegIdSampleCapacity] = static_cast<uint16_t>(p::kSampleCapacity);
    for (uint16_t i = 0; i < count; ++i) out[i] = w[addr - p::kRegIdVendor + i];
    return kMbOk;
}

uint8_t BootRegisters::read_holding(uint16_t addr, uint16_t count, uint16_t* out) {
    if (!inside(addr, count, p::kRegUpsMode, kStatusWords)) return kMbIllegalDataAddress;
    uint16_t w[kStatusWords] = {};
    const uint16_t o = p::kRegUpsMode;
    w[p::kRegUpsMode - o] = p::update_mode::kBootloader;
    w[p::kRegUpsStatus - o] = static_cast<uint16_t>(status_);
    w[p::kRegUpsNextBlock - o] = u_.open() ? u_.next_block() : 0;
    w[p::kRegUpsTotalBlocks - o] = u_.open() ? u_.total_blocks() : 0;
    w[p::kRegUpsAppCheck - o] = static_cast<uint16_t>(app_);
    put32(w, static_cast<uint16_t>(p::kRegUpsImageCrc32 - o), u_.open() ? u_.request().image_crc32 : 0);
    for (uint16_t i = 0; i < count; ++i) out[i] = w[addr - o + i];
    return kMbOk;
}

uint8_t BootRegisters::write_holding(uint16_t addr, uint16_t count, const uint16_t* v, bool broadcast) {
    // An update goes to one unit at a time: a broadcast block (stop, time) means nothing here.
    if (broadcast) return kMbOk;
    if (addr == p::kRegUpcCommand && count == 1) {
        if (!p::update_command::valid(v[0])) return kMbIllegalDataValue;
        if (v[0] == p::update_command::kRunApplication) reset_ = true;
        return result(Status::kOk);  // enter_update: here already
    }
    // the atomic blocks: whole, in one write, or exception 02 as the register map says
    if (touches(addr, count, p::kRegUpbImageBytes, kBeginWords)) {
        if (addr != p::kRegUpbImageBytes || count != kBeginWords) return kMbIllegalDataAddress;
        if (!p::update_begin_key::valid(v[p::kRegUpbKey - addr])) return kMbIllegalDataValue;
        BeginRequest r;
        r.image_bytes = p::join32(v[0], v[1]);
        r.image_crc32 = p::join32(v[2], v[3]);
        r.schema_hash = p::join32(v[4], v[5]);
        r.unit_address = id_.unit_id;
        const Status s = u_.begin(r);
        app_ = check_app(u_.device());  // a begin that started over erased the header page
        return result(s);
    }
    if (touches(addr, count, p::kRegUpkNumber, kBlockWords)) {
        if (addr != p::kRegUpkNumber || count != kBlockWords) return kMbIllegalDataAddress;
        const uint16_t number = v[0];
        uint8_t data[kBlockBytes];
        for (uint32_t i = 0; i < kBlockBytes / 2; ++i) {
            data[2 * i] = static_cast<uint8_t>(v[1 + i] >> 8);  // file order: high byte first
            data[2 * i + 1] = static_cast<uint8_t>(v[1 + i] & 0xFF);
        }
        uint32_t n = kBlockBytes;
        if (u_.open() && number < u_.total_blocks()) {
            const uint32_t left = u_.request().image_bytes - static_cast<uint32_t>(number) * kBlockBytes;
            n = left < kBlockBytes ? left : kBlockBytes;
        }
        // the last block's padding is 0xFF: anything else is a sender that miscounted
        for (uint32_t i = n; i < kBlockBytes; ++i) {
            if (data[i] != 0xFF) return result(Status::kBadLength);
        }
        return result(u_.block(number, data, static_cast<uint16_t>(n)));
    }
    if (touches(addr, count, p::kRegUpmImageCrc32, kCommitWords)) {
        if (addr != p::kRegUpmImageCrc32 || count != kCommitWords) return kMbIllegalDataAddress;
        if (!p::update_commit_key::valid(v[p::kRegUpmKey - addr])) return kMbIllegalDataValue;
        const Status s = u_.commit(p::join32(v[0], v[1]));
        app_ = check_app(u_.device());
        return result(s);
    }
    return kMbIllegalDataAddress;  // the application's registers
}

}  // namespace feeder::boot
