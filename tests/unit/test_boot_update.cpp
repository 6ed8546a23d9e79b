// Bootloader logic on the RAM flash model: boot decision, transfer, bad inputs, a power cut at every flash operation.
#include <gtest/gtest.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include <cstdint>
#include <vector>

#include "boot_image.hpp"
#include "feeder/board/ram_flash.hpp"
#include "feeder/boot/mailbox.hpp"
#include "feeder/boot/update.hpp"

namespace {

using feeder::board::RamFlash;
using namespace feeder::boot;
using Flash = RamFlash<kDevicePages>;

constexpr uint32_t kSchemaA = 0x1234ABCDu;
constexpr uint8_t kBootFill = 0x5A;

// An application image as scripts/fw_image.py writes it: header, then a body of `bytes` -
// 256 pseudo-random bytes (seeded, so two seeds give two different applications).
std::vector<uint8_t> make_image(uint32_t bytes, uint32_t seed, uint32_t schema = kSchemaA, uint8_t minor = 1) {
    return feeder::boot::test::make_image_from(bytes, seed * 2654435761u + 1, schema, minor);
}

uint32_t image_crc(const std::vector<uint8_t>& img) { return crc32(0, img.data(), static_cast<uint32_t>(img.size())); }

BeginRequest request_for(const std::vector<uint8_t>& img, uint32_t schema = kSchemaA) {
    return BeginRequest{static_cast<uint32_t>(img.size()), image_crc(img), schema};
}

// A chip as the factory leaves it: the bootloader's pages (a fill pattern here) and, if given,
// an application flashed by the debugger.
void factory(Flash& f, const std::vector<uint8_t>* app) {
    memset(f.raw(), kBootFill, kBootPages * kPageBytes);
    if (app != nullptr) memcpy(f.raw() + kAppSlotAddr, app->data(), app->size());
}

bool boot_pages_intact(Flash& f) {
    for (uint16_t p = 0; p < kBootPages; ++p) {
        if (f.erase_count(p) != 0) return false;
    }
    for (uint32_t i = 0; i < kBootPages * kPageBytes; ++i) {
        if (f.raw()[i] != kBootFill) return false;
    }
    return true;
}

bool slot_holds(Flash& f, const std::vector<uint8_t>& img) {
    return memcmp(f.raw() + kAppSlotAddr, img.data(), img.size()) == 0;
}

uint16_t blocks_of(const std::vector<uint8_t>& img) {
    return static_cast<uint16_t>((img.size() + kBlockBytes - 1) / kBlockBytes);
}

Status send_block(Updater& u, const std::vector<uint8_t>& img, uint16_t n) {
    const uint32_t off = n * kBlockBytes;
    const uint32_t len = img.size() - off < kBlockBytes ? static_cast<uint32_t>(img.size() - off) : kBlockBytes;
    return u.block(n, img.data() + off, static_cast<uint16_t>(len));
}

// What the gateway does: begin (repeated after a restart it keeps the progress), the blocks
// from the unit's next expected one, commit. Stops at the first refusal.
Status push(Updater& u, const std::vector<uint8_t>& img) {
    Status s = u.begin(request_for(img));
    if (s != Status::kOk) return s;
    for (uint16_t n = u.next_block(); n < blocks_of(img); ++n) {
        s = send_block(u, img, n);
        if (s != Status::kOk) return s;
    }
    return u.commit(image_crc(img));
}

TEST(BootUpdate, Crc32IsTheIeeeOne) {
    const uint8_t check[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
    EXPECT_EQ(crc32(0, check, sizeof check), 0xCBF43926u);  // the catalogue's check value
    // continued in pieces it is the same CRC
    EXPECT_EQ(crc32(crc32(0, check, 4), check + 4, 5), 0xCBF43926u);
}

TEST(BootUpdate, TheMailboxCarriesOneRequestAcrossAReset) {
    volatile BootMailbox m{0x12345678u, 7u, 0x9ABCDEF0u, 0u};  // SRAM as it powers up
    EXPECT_EQ(mailbox_take(m), 0);
    mailbox_request(m, 42);
    EXPECT_EQ(mailbox_take(m), 42);
    EXPECT_EQ(mailbox_take(m), 0);  // taken: the reset after the update starts the application
    mailbox_request(m, 42);
    m.unit_address = 43;  // a bit flipped
    EXPECT_EQ(mailbox_take(m), 0);
}

TEST(BootUpdate, BlankChipStaysInUpdateModeAValidAppIsStarted) {
    Flash f;
    factory(f, nullptr);
    BootDecision d = decide_boot(f, false);
    EXPECT_EQ(d.action, BootAction::kStayInUpdate);
    EXPECT_EQ(d.app, AppCheck::kNoMagic);

    const auto app = make_image(9000, 1);
    factory(f, &app);
    d = decide_boot(f, false);
    EXPECT_EQ(d.action, BootAction::kJumpToApp);
    EXPECT_EQ(d.app, AppCheck::kOk);
    // the application asked for update mode (RAM mailbox): it is not started
    EXPECT_EQ(decide_boot(f, true).action, BootAction::kStayInUpdate);
}

TEST(BootUpdate, ACorruptApplicationIsNotStarted) {
    const auto app = make_image(9000, 1);
    {
        Flash f;
        factory(f, &app);
        f.raw()[kAppSlotAddr + 5000] ^= 0x01;  // one bit of the body
        EXPECT_EQ(decide_boot(f, false).app, AppCheck::kBadBodyCrc);
        EXPECT_EQ(decide_boot(f, false).action, BootAction::kStayInUpdate);
    }
    {
        Flash f;
        factory(f, &app);
        f.raw()[kAppSlotAddr + offsetof(AppHeader, image_bytes)] ^= 0x10;  // the length
        EXPECT_EQ(decide_boot(f, false).app, AppCheck::kBadHeaderCrc);
    }
    {
        Flash f;
        factory(f, &app);
        f.raw()[kAppSlotAddr + app.size() - 1] = 0xFF;  // the last byte erased: a truncated image
        f.raw()[kAppSlotAddr + app.size() - 2] = 0xFF;
        EXPECT_EQ(decide_boot(f, false).app, AppCheck::kBadBodyCrc);
    }
}

TEST(BootUpdate, AnUpdateReplacesTheApplication) {
    const auto old_app = make_image(20000, 1, kSchemaA, 1);
    const auto new_app = make_image(23456, 2, kSchemaA, 2);  // not a whole number of blocks
    Flash f;
    factory(f, &old_app);
    Updater u(f);
    u.mount();
    EXPECT_FALSE(u.open());
    ASSERT_EQ(push(u, new_app), Status::kOk);
    EXPECT_TRUE(u.committed());
    AppHeader h;
    EXPECT_EQ(check_app(f, &h), AppCheck::kOk);
    EXPECT_EQ(h.fw_minor, 2);
    EXPECT_TRUE(slot_holds(f, new_app));
    EXPECT_EQ(decide_boot(f, false).action, BootAction::kJumpToApp);
    EXPECT_TRUE(boot_pages_intact(f));
    EXPECT_EQ(f.violations(), 0u);
    // the journal's pages are not part of the device at all; the state page is erased once
    EXPECT_EQ(f.erase_count(kStatePage), 1u);
    // a repeated commit (its reply lost) is acknowledged again
    EXPECT_EQ(u.commit(image_crc(new_app)), Status::kOk);
}

TEST(BootUpdate, ResumesAfterALostFrameAndAGatewayRestart) {
    const auto img = make_image(6000, 3);
    Flash f;
    factory(f, nullptr);
    Updater u(f);
    u.mount();
    ASSERT_EQ(u.begin(request_for(img)), Status::kOk);
    for (uint16_t n = 0; n < 21; ++n) ASSERT_EQ(send_block(u, img, n), Status::kOk);
    // block 21 lost on the wire: 22 arrives, is refused, and the unit says where it is
    EXPECT_EQ(send_block(u, img, 22), Status::kOutOfOrder);
    EXPECT_EQ(u.next_block(), 21);
    // block 20's reply was lost: its re-send is taken again, changing nothing
    EXPECT_EQ(send_block(u, img, 20), Status::kOk);  // still in RAM
    EXPECT_EQ(send_block(u, img, 3), Status::kOk);   // already in flash
    EXPECT_EQ(send_block(u, img, 0), Status::kOk);   // the header, its magic not yet in flash
    EXPECT_EQ(u.next_block(), 21);
    // the gateway restarts and repeats begin: the progress is kept
    ASSERT_EQ(u.begin(request_for(img)), Status::kOk);
    EXPECT_EQ(u.next_block(), 21);
    for (uint16_t n = u.next_block(); n < blocks_of(img); ++n) ASSERT_EQ(send_block(u, img, n), Status::kOk);
    ASSERT_EQ(u.commit(image_crc(img)), Status::kOk);
    EXPECT_TRUE(slot_holds(f, img));
}

TEST(BootUpdate, AResetKeepsTheFinishedPages) {
    const auto img = make_image(6000, 3);
    Flash f;
    factory(f, nullptr);
    {
        Updater u(f);
        u.mount();
        ASSERT_EQ(u.begin(request_for(img)), Status::kOk);
        for (uint16_t n = 0; n < 21; ++n) ASSERT_EQ(send_block(u, img, n), Status::kOk);
    }
    Updater u(f);  // the reset: RAM gone, flash kept
    u.mount();
    EXPECT_TRUE(u.open());
    EXPECT_EQ(u.next_block(), 16);  // page 0 in flash; page 1's 5 blocks were in RAM
    EXPECT_EQ(decide_boot(f, false).action, BootAction::kStayInUpdate);
    ASSERT_EQ(push(u, img), Status::kOk);
    EXPECT_TRUE(slot_holds(f, img));
}

TEST(BootUpdate, BadInputsGetTheirOwnStatus) {
    const auto img = make_image(6000, 4);
    Flash f;
    factory(f, nullptr);
    Updater u(f);
    u.mount();
    EXPECT_EQ(send_block(u, img, 0), Status::kNoTransfer);
    EXPECT_EQ(u.commit(image_crc(img)), Status::kNoTransfer);
    EXPECT_EQ(u.begin(BeginRequest{0, 1, kSchemaA}), Status::kBadSize);
    EXPECT_EQ(u.begin(BeginRequest{kAppSlotBytes + 2, 1, kSchemaA}), Status::kBadSize);
    EXPECT_EQ(u.begin(BeginRequest{100, 1, kSchemaA}), Status::kBadSize);  // smaller than the header
    EXPECT_FALSE(u.open());

    // the image was built for another register map than begin announced
    ASSERT_EQ(u.begin(request_for(img, 0x0BADBEEFu)), Status::kOk);
    EXPECT_EQ(send_block(u, img, 0), Status::kSchemaMismatch);
    EXPECT_EQ(u.next_block(), 0);

    ASSERT_EQ(u.begin(request_for(img)), Status::kOk);
    std::vector<uint8_t> no_header = img;
    no_header[0] ^= 0xFF;
    EXPECT_EQ(u.block(0, no_header.data(), kBlockBytes), Status::kBadHeader);
    ASSERT_EQ(send_block(u, img, 0), Status::kOk);
    EXPECT_EQ(send_block(u, img, 2), Status::kOutOfOrder);
    EXPECT_EQ(send_block(u, img, blocks_of(img)), Status::kPastEnd);
    EXPECT_EQ(u.block(1, img.data() + kBlockBytes, kBlockBytes / 2), Status::kBadLength);
    std::vector<uint8_t> other = img;
    other[10] ^= 0x01;
    EXPECT_EQ(u.block(0, other.data(), kBlockBytes), Status::kBlockMismatch);  // not the block taken
    EXPECT_EQ(u.commit(image_crc(img)), Status::kIncomplete);
    for (uint16_t n = 1; n < blocks_of(img); ++n) ASSERT_EQ(send_block(u, img, n), Status::kOk);
    EXPECT_EQ(u.commit(image_crc(img) ^ 1u), Status::kHashMismatch);
    EXPECT_EQ(decide_boot(f, false).action, BootAction::kStayInUpdate);  // nothing half-applied
    EXPECT_EQ(u.commit(image_crc(img)), Status::kOk);
    EXPECT_EQ(decide_boot(f, false).action, BootAction::kJumpToApp);
}

TEST(BootUpdate, ABeginWithAWrongHashNeverCommits) {
    const auto img = make_image(3000, 5);
    Flash f;
    factory(f, nullptr);
    Updater u(f);
    u.mount();
    BeginRequest r = request_for(img);
    r.image_crc32 ^= 0x80000000u;  // the gateway hashed something else
    ASSERT_EQ(u.begin(r), Status::kOk);
    for (uint16_t n = 0; n < blocks_of(img); ++n) ASSERT_EQ(send_block(u, img, n), Status::kOk);
    EXPECT_EQ(u.commit(r.image_crc32), Status::kHashMismatch);  // the flash holds another CRC
    EXPECT_EQ(decide_boot(f, false).action, BootAction::kStayInUpdate);
    // begin with the right hash starts over and succeeds
    ASSERT_EQ(push(u, img), Status::kOk);
    EXPECT_EQ(decide_boot(f, false).action, BootAction::kJumpToApp);
}

// The update from an old to a new application with the power cut after each flash operation
// in turn (erase or half-word program, counted by the model), cleanly or tearing the half-word
// in flight: every boot after the cut starts the old or the new application, whole, or stays
// in update mode; the update then completes on a resend, and the boot pages are never touched.
void cut_everywhere(uint16_t tear_mask) {
    const auto old_app = make_image(5200, 11, kSchemaA, 1);
    const auto new_app = make_image(4700, 12, kSchemaA, 2);
    uint32_t full_ops = 0;
    {
        Flash f;
        factory(f, &old_app);
        Updater u(f);
        u.mount();
        ASSERT_EQ(push(u, new_app), Status::kOk);
        full_ops = f.ops();
    }
    ASSERT_GT(full_ops, 2000u);  // ~2.4k half-words and 7 erases
    uint32_t old_boots = 0, new_boots = 0, update_mode = 0;
    for (uint32_t cut = 0; cut < full_ops; ++cut) {
        SCOPED_TRACE(cut);
        Flash f;
        factory(f, &old_app);
        f.tear_with(tear_mask);
        {
            Updater u(f);
            u.mount();
            f.power_cut_after(cut);
            EXPECT_NE(push(u, new_app), Status::kOk);
            ASSERT_FALSE(f.powered());
        }
        f.restore_power();
        // Boot twice (a reset in update mode changes nothing either)
        for (int boot = 0; boot < 2; ++boot) {
            const BootDecision d = decide_boot(f, false);
            if (d.action == BootAction::kJumpToApp) {
                const bool is_old = slot_holds(f, old_app), is_new = slot_holds(f, new_app);
                ASSERT_TRUE(is_old || is_new) << "a valid header over a mix of images";
                if (boot == 0) (is_old ? old_boots : new_boots)++;
            } else if (boot == 0) {
                ++update_mode;
            }
        }
        // The gateway tries again (an old application would first reboot into update mode).
        Updater u(f);
        u.mount();
        if (u.open()) {
            // resumes at a page boundary (or at the end, waiting for commit)
            EXPECT_TRUE(u.next_block() % kBlocksPerPage == 0 || u.next_block() == blocks_of(new_app));
        }
        ASSERT_EQ(push(u, new_app), Status::kOk);
        EXPECT_EQ(decide_boot(f, false).action, BootAction::kJumpToApp);
        EXPECT_TRUE(slot_holds(f, new_app));
        ASSERT_TRUE(boot_pages_intact(f));
        EXPECT_EQ(f.violations(), 0u) << "programmed a half-word that was not erased";
    }
    // each outcome happened: the cut before the first erase keeps the old application, one
    // after the commit's magic starts the new one, everything between waits in update mode
    EXPECT_GT(old_boots, 0u);
    EXPECT_GT(new_boots, 0u);
    EXPECT_GT(update_mode, full_ops / 2);
    printf(
        "{\"flash_ops_per_update\": %u, \"cuts\": %u, \"old_app_boots\": %u, \"new_app_boots\": %u, "
        "\"update_mode_boots\": %u}\n",
        full_ops, full_ops, old_boots, new_boots, update_mode);
}

TEST(BootUpdate, PowerCutAtEveryFlashOperation) { cut_everywhere(0); }
TEST(BootUpdate, PowerCutAtEveryFlashOperationTearingTheHalfWord) { cut_everywhere(0x0F0F); }

// A second cut during the recovery of the first: still one of the three outcomes, and the
// third attempt completes.
TEST(BootUpdate, TwoPowerCutsInARow) {
    const auto old_app = make_image(3100, 21, kSchemaA, 1);
    const auto new_app = make_image(3900, 22, kSchemaA, 2);
    uint32_t x = 7;
    for (int trial = 0; trial < 300; ++trial) {
        SCOPED_TRACE(trial);
        x = x * 1103515245u + 12345u;
        const uint32_t first = (x >> 8) % 2200, second = (x >> 20) % 2200;
        Flash f;
        factory(f, &old_app);
        f.tear_with(static_cast<uint16_t>(x));
        for (uint32_t cut : {first, second}) {
            Updater u(f);
            u.mount();
            f.power_cut_after(cut);
            push(u, new_app);
            f.restore_power();
            const BootDecision d = decide_boot(f, false);
            if (d.action == BootAction::kJumpToApp) {
                ASSERT_TRUE(slot_holds(f, old_app) || slot_holds(f, new_app));
            }
        }
        Updater u(f);
        u.mount();
        ASSERT_EQ(push(u, new_app), Status::kOk);
        EXPECT_TRUE(slot_holds(f, new_app));
        ASSERT_TRUE(boot_pages_intact(f));
        EXPECT_EQ(f.violations(), 0u);
    }
}

}  // namespace
