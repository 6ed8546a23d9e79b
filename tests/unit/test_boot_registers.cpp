// The bootloader's register bank through Modbus PDUs: identify, update status, a whole transfer, each refusal's exception and status.
#include <gtest/gtest.h>
#include <string.h>

#include <cstdint>
#include <vector>

#include "boot_image.hpp"
#include "feeder/board/ram_flash.hpp"
#include "feeder/boot/boot_registers.hpp"
#include "feeder/boot/update.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/proto/registers.hpp"

namespace {

using namespace feeder;
using namespace feeder::boot;
namespace pr = feeder::proto;
using Flash = board::RamFlash<kDevicePages>;
using Bytes = std::vector<uint8_t>;
using Words = std::vector<uint16_t>;

std::vector<uint8_t> make_image(uint32_t bytes, uint32_t seed, uint32_t schema) {
    return test::make_image_from(bytes, seed, schema, 3);
}

struct Reply {
    uint8_t exception = 0;
    Words words;
};

// A bootloader in update mode on the RAM flash, spoken to with request PDUs.
struct Boot {
    Flash flash;
    Updater updater{flash};
    BootRegisters bank;

    static BootIdentity identity() {
        BootIdentity id;
        id.unit_id = 9;
        id.serial = 0xB007B007u;
        id.fw_major = 1;
        id.fw_minor = 0;
        return id;
    }
    Boot() : bank(updater, identity(), check_app(flash)) { updater.mount(); }

    Reply pdu(const Bytes& req) {
        uint8_t resp[kMbMaxPduBytes];
        const size_t n = modbus_handle_pdu(req.data(), req.size(), false, bank, resp, sizeof resp);
        Reply r;
        EXPECT_GT(n, 0u);
        if (n == 0) return r;
        if (resp[0] & 0x80) {
            r.exception = resp[1];
            return r;
        }
        if (resp[0] == kMbReadHolding || resp[0] == kMbReadInput) {
            for (size_t i = 0; i < resp[1] / 2u; ++i) {
                r.words.push_back(static_cast<uint16_t>((resp[2 + 2 * i] << 8) | resp[3 + 2 * i]));
            }
        }
        return r;
    }
    static void put16(Bytes& b, uint16_t v) {
        b.push_back(static_cast<uint8_t>(v >> 8));
        b.push_back(static_cast<uint8_t>(v & 0xFF));
    }
    Reply read(uint8_t fn, uint16_t addr, uint16_t n) {
        Bytes f{fn};
        put16(f, addr);
        put16(f, n);
        return pdu(f);
    }
    Reply write(uint16_t addr, const Words& w) {
        Bytes f{kMbWriteMultiple};
        put16(f, addr);
        put16(f, static_cast<uint16_t>(w.size()));
        f.push_back(static_cast<uint8_t>(2 * w.size()));
        for (uint16_t v : w) put16(f, v);
        return pdu(f);
    }
    Reply write1(uint16_t addr, uint16_t v) {
        Bytes f{kMbWriteSingle};
        put16(f, addr);
        put16(f, v);
        return pdu(f);
    }
    Reply begin(uint32_t bytes, uint32_t crc, uint32_t schema) {
        return write(pr::kRegUpbImageBytes,
                     {static_cast<uint16_t>(bytes >> 16), static_cast<uint16_t>(bytes),
                      static_cast<uint16_t>(crc >> 16), static_cast<uint16_t>(crc), static_cast<uint16_t>(schema >> 16),
                      static_cast<uint16_t>(schema), pr::update_begin_key::kBegin});
    }
    Reply block(const std::vector<uint8_t>& img, uint16_t n) {
        Words w{n};
        for (uint32_t i = 0; i < kBlockBytes; i += 2) {
            const uint32_t at = n * kBlockBytes + i;
            const uint8_t hi = at < img.size() ? img[at] : 0xFF, lo = at + 1 < img.size() ? img[at + 1] : 0xFF;
            w.push_back(static_cast<uint16_t>(hi << 8 | lo));
        }
        return write(pr::kRegUpkNumber, w);
    }
    Reply commit(uint32_t crc) {
        return write(pr::kRegUpmImageCrc32,
                     {static_cast<uint16_t>(crc >> 16), static_cast<uint16_t>(crc), pr::update_commit_key::kCommit});
    }
    uint16_t status() { return read(kMbReadHolding, pr::kRegUpsStatus, 1).words.at(0); }
    uint16_t next_block() { return read(kMbReadHolding, pr::kRegUpsNextBlock, 1).words.at(0); }
};

TEST(BootRegisters, IdentifyAndUpdateStatusAnswerTheApplicationsRegistersDoNot) {
    Boot b;
    const Reply id = b.read(kMbReadInput, 0, 14);
    ASSERT_EQ(id.exception, 0);
    EXPECT_EQ(id.words[pr::kRegIdVendor], pr::kVendorId);
    EXPECT_EQ(id.words[pr::kRegIdFwMajor], 1);  // the bootloader's version
    EXPECT_EQ(id.words[pr::kRegIdUnitId], 9);
    EXPECT_EQ(pr::join32(id.words[pr::kRegIdSchemaHash], id.words[pr::kRegIdSchemaHash + 1]), pr::kSchemaHash);
    const Reply st = b.read(kMbReadHolding, pr::kRegUpsMode, 7);
    ASSERT_EQ(st.exception, 0);
    EXPECT_EQ(st.words[0], pr::update_mode::kBootloader);
    EXPECT_EQ(st.words[pr::kRegUpsAppCheck - pr::kRegUpsMode], pr::app_check::kNoMagic);  // blank slot
    // no dose can reach a unit in update mode
    EXPECT_EQ(b.read(kMbReadInput, pr::kBlocks[pr::kBlockLiveState].first, 4).exception, kMbIllegalDataAddress);
    EXPECT_EQ(b.write(pr::kRegCmdDoseId, {0, 1, 0, 1000, 0, 0, pr::dose_commit::kStart}).exception,
              kMbIllegalDataAddress);
}

TEST(BootRegisters, AWholeTransferAndEveryRefusal) {
    Boot b;
    const auto img = make_image(3333, 5, pr::kSchemaHash);  // odd size: the last block is padded
    const uint32_t crc = crc32(0, img.data(), static_cast<uint32_t>(img.size()));
    const uint16_t total = static_cast<uint16_t>((img.size() + kBlockBytes - 1) / kBlockBytes);

    EXPECT_EQ(b.block(img, 0).exception, kMbIllegalDataValue);
    EXPECT_EQ(b.status(), pr::update_status::kNoTransfer);
    EXPECT_EQ(b.begin(50000, crc, pr::kSchemaHash).exception, kMbIllegalDataValue);  // over the slot: range
    EXPECT_EQ(b.begin(200, crc, pr::kSchemaHash).exception, kMbIllegalDataValue);    // under the header
    // begin is atomic: part of it, or a wrong key, is refused before the Updater sees it
    EXPECT_EQ(b.write(pr::kRegUpbImageBytes, {0, 3333}).exception, kMbIllegalDataAddress);
    EXPECT_EQ(b.write(pr::kRegUpbImageBytes, {0, 3333, 0, 1, 0, 1, 0x1234}).exception, kMbIllegalDataValue);

    ASSERT_EQ(b.begin(static_cast<uint32_t>(img.size()), crc, pr::kSchemaHash ^ 1u).exception, 0);
    EXPECT_EQ(b.block(img, 0).exception, kMbIllegalDataValue);
    EXPECT_EQ(b.status(), pr::update_status::kSchemaMismatch);

    ASSERT_EQ(b.begin(static_cast<uint32_t>(img.size()), crc, pr::kSchemaHash).exception, 0);
    EXPECT_EQ(b.read(kMbReadHolding, pr::kRegUpsTotalBlocks, 1).words.at(0), total);
    ASSERT_EQ(b.block(img, 0).exception, 0);
    EXPECT_EQ(b.block(img, 2).exception, kMbIllegalDataValue);
    EXPECT_EQ(b.status(), pr::update_status::kOutOfOrder);
    EXPECT_EQ(b.next_block(), 1);
    EXPECT_EQ(b.block(img, total).exception, kMbIllegalDataValue);
    EXPECT_EQ(b.status(), pr::update_status::kPastEnd);
    for (uint16_t n = 1; n + 1 < total; ++n) ASSERT_EQ(b.block(img, n).exception, 0) << n;
    EXPECT_EQ(b.commit(crc).exception, kMbIllegalDataValue);
    EXPECT_EQ(b.status(), pr::update_status::kIncomplete);
    // the last block with its padding not 0xFF
    auto bad_pad = img;
    bad_pad.push_back(0x00);
    EXPECT_EQ(b.block(bad_pad, static_cast<uint16_t>(total - 1)).exception, kMbIllegalDataValue);
    EXPECT_EQ(b.status(), pr::update_status::kBadLength);
    ASSERT_EQ(b.block(img, static_cast<uint16_t>(total - 1)).exception, 0);
    EXPECT_EQ(b.commit(crc ^ 4u).exception, kMbIllegalDataValue);
    EXPECT_EQ(b.status(), pr::update_status::kHashMismatch);
    ASSERT_EQ(b.commit(crc).exception, 0);
    EXPECT_EQ(b.read(kMbReadHolding, pr::kRegUpsAppCheck, 1).words.at(0), pr::app_check::kOk);
    EXPECT_EQ(memcmp(b.flash.raw() + kAppSlotAddr, img.data(), img.size()), 0);
    EXPECT_FALSE(b.bank.reset_requested());
    ASSERT_EQ(b.write1(pr::kRegUpcCommand, pr::update_command::kRunApplication).exception, 0);
    EXPECT_TRUE(b.bank.reset_requested());
    EXPECT_EQ(decide_boot(b.flash, false).action, BootAction::kJumpToApp);
}

TEST(BootRegisters, AFlashThatFailsIsExceptionFourAndTheBlockIsResent) {
    Boot b;
    const auto img = make_image(2000, 6, pr::kSchemaHash);
    const uint32_t crc = crc32(0, img.data(), static_cast<uint32_t>(img.size()));
    ASSERT_EQ(b.begin(static_cast<uint32_t>(img.size()), crc, pr::kSchemaHash).exception, 0);
    for (uint16_t n = 0; n < 15; ++n) ASSERT_EQ(b.block(img, n).exception, 0);
    b.flash.power_cut_after(3);  // the page's erase and two half-words, then nothing
    EXPECT_EQ(b.block(img, 15).exception, kMbServerDeviceFailure);
    EXPECT_EQ(b.status(), pr::update_status::kFlashError);
    EXPECT_EQ(b.next_block(), 0);  // the whole page again
    b.flash.restore_power();
    const auto total = static_cast<uint16_t>((img.size() + kBlockBytes - 1) / kBlockBytes);
    for (uint16_t n = b.next_block(); n < total; ++n) {
        ASSERT_EQ(b.block(img, n).exception, 0);
    }
    ASSERT_EQ(b.commit(crc).exception, 0);
    EXPECT_EQ(b.flash.violations(), 0u);
}

TEST(BootRegisters, TheAddressSurvivesAPowerCutInTheUpdateRecord) {
    Boot b;
    const auto img = make_image(2000, 7, pr::kSchemaHash);
    ASSERT_EQ(b.begin(static_cast<uint32_t>(img.size()), crc32(0, img.data(), 2000), pr::kSchemaHash).exception, 0);
    Updater after(b.flash);
    after.mount();
    ASSERT_TRUE(after.open());
    EXPECT_EQ(after.request().unit_address, 9);
}

}  // namespace
