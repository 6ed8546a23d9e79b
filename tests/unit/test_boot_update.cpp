// Bootloader logic on the RAM flash model: boot decision, boot confirmation, transfer, bad inputs, a power cut at every flash operation.
#include <gtest/gtest.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include <cstdint>
#include <vector>

#include "boot_image.hpp"
#include "feeder/board/ram_flash.hpp"
#include "feeder/boot/boot_count.hpp"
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

// ---------------------------------------------------------------- boot confirmation

enum class Reset : uint8_t { kAppRan, kUpdateMode, kPowerLost };

// One reset: the bootloader's counted decision, then, if it jumped with the power still on, the
// application, which confirms its start once it has answered (`answers`) or never does.
Reset reset_once(Flash& f, bool answers) {
    const BootDecision d = decide_boot_counted(f, false);
    if (!f.powered()) return Reset::kPowerLost;  // the cut came during the bootloader's writes
    if (d.action != BootAction::kJumpToApp) return Reset::kUpdateMode;
    if (answers) {
        confirm_boot(f);
        if (!f.powered()) return Reset::kPowerLost;
    }
    return Reset::kAppRan;
}

// `n` starts the application confirmed, as if it had run that often (written straight into the
// model: the slots as the bootloader and the application leave them).
void prefill_confirmed_starts(Flash& f, uint16_t n) { memset(f.raw() + kBootSlotsAddr, 0x00, n * kBootSlotBytes); }

TEST(BootConfirm, AnApplicationThatNeverAnswersIsStartedThreeTimesThenStaysInUpdateMode) {
    const auto app = make_image(2000, 31);
    Flash f;
    factory(f, &app);
    for (uint16_t i = 0; i < kMaxUnconfirmedBoots; ++i) {
        EXPECT_EQ(reset_once(f, false), Reset::kAppRan) << i;
        EXPECT_EQ(boot_count(f).unconfirmed, i + 1);
    }
    const BootDecision d = decide_boot_counted(f, false);
    EXPECT_EQ(d.action, BootAction::kStayInUpdate);
    EXPECT_EQ(d.app, AppCheck::kOk);  // valid, only unconfirmed: the gateway may run it again or reflash
    EXPECT_EQ(d.unconfirmed_boots, kMaxUnconfirmedBoots);
    EXPECT_EQ(reset_once(f, false), Reset::kUpdateMode);  // and so at every reset
    EXPECT_EQ(decide_boot(f, false).action, BootAction::kJumpToApp) << "decide_boot itself does not count";
    // run_application from update mode starts the count over: three more tries
    ASSERT_TRUE(allow_another_boot(f));
    EXPECT_EQ(boot_count(f).unconfirmed, 0);
    for (uint16_t i = 0; i < kMaxUnconfirmedBoots; ++i) EXPECT_EQ(reset_once(f, false), Reset::kAppRan) << i;
    EXPECT_EQ(reset_once(f, false), Reset::kUpdateMode);
    // an application that answers on one of them is back to normal
    ASSERT_TRUE(allow_another_boot(f));
    EXPECT_EQ(reset_once(f, true), Reset::kAppRan);
    EXPECT_EQ(boot_count(f).unconfirmed, 0);
    for (uint16_t i = 0; i < kMaxUnconfirmedBoots; ++i) EXPECT_EQ(reset_once(f, false), Reset::kAppRan);
    EXPECT_EQ(reset_once(f, false), Reset::kUpdateMode);
    EXPECT_TRUE(boot_pages_intact(f));
    EXPECT_EQ(f.violations(), 0u);
}

TEST(BootConfirm, AnApplicationThatAnswersIsStartedAtEveryResetAndThePageWearsSlowly) {
    const auto app = make_image(1500, 32);
    Flash f;
    factory(f, &app);
    constexpr uint32_t kResets = 1000;
    for (uint32_t i = 0; i < kResets; ++i) ASSERT_EQ(reset_once(f, true), Reset::kAppRan) << i;
    // one erase of the state page per 192 starts: 10k cycles are 1.9 million resets
    EXPECT_EQ(f.erase_count(kStatePage), (kResets - 1) / kBootSlots);
    EXPECT_TRUE(boot_pages_intact(f));
    EXPECT_EQ(f.violations(), 0u);
    printf("{\"resets\": %u, \"state_page_erases\": %u, \"starts_per_erase\": %u}\n", kResets,
           f.erase_count(kStatePage), static_cast<unsigned>(kBootSlots));
}

TEST(BootConfirm, ANewImageStartsWithNoStartsCountedAndABlankSlotIsNotCounted) {
    const auto old_app = make_image(2500, 33, kSchemaA, 1);
    const auto new_app = make_image(2700, 34, kSchemaA, 2);
    Flash f;
    factory(f, &old_app);
    for (uint16_t i = 0; i < kMaxUnconfirmedBoots; ++i) ASSERT_EQ(reset_once(f, false), Reset::kAppRan);
    ASSERT_EQ(reset_once(f, false), Reset::kUpdateMode);
    Updater u(f);
    u.mount();
    ASSERT_EQ(push(u, new_app), Status::kOk);  // begin erased the state page, the count with it
    EXPECT_EQ(boot_count(f).starts, 0);
    EXPECT_EQ(reset_once(f, false), Reset::kAppRan);
    EXPECT_TRUE(slot_holds(f, new_app));
    // update mode for want of an application writes nothing
    Flash blank;
    factory(blank, nullptr);
    const uint32_t ops = blank.ops();
    EXPECT_EQ(reset_once(blank, false), Reset::kUpdateMode);
    EXPECT_EQ(blank.ops(), ops);
    EXPECT_EQ(boot_count(blank).starts, 0);
}

// The power cut after each flash operation of the count in turn (the start, the confirmation,
// the state page's erase when its 192 slots are used up and the unconfirmed starts written
// again), cleanly or tearing the half-word in flight, starting 190 starts into the page so that
// the erase comes up. Every reset afterwards starts the application or stays in update mode, the
// boot pages are never touched and no half-word is programmed twice; an application that answers
// is never kept from starting; one that never answers is started at most 2K - 1 times (K without
// a cut: a cut between the erase and the rewrite of the unconfirmed starts forgets up to K - 1 of
// them), then update mode.
void cut_every_count_write(uint16_t tear_mask) {
    const auto app = make_image(1800, 35);
    for (const bool answers : {true, false}) {
        SCOPED_TRACE(answers ? "answers" : "never answers");
        uint32_t ops_in_run = 0;
        {
            Flash f;
            factory(f, &app);
            prefill_confirmed_starts(f, kBootSlots - 2);
            const uint32_t before = f.ops();
            uint32_t ran = 0;
            for (int i = 0; i < 8; ++i) ran += reset_once(f, answers) == Reset::kAppRan ? 1u : 0u;
            ops_in_run = f.ops() - before;
            EXPECT_EQ(f.erase_count(kStatePage), 1u);
            EXPECT_EQ(ran, answers ? 8u : kMaxUnconfirmedBoots);
        }
        uint32_t most_starts = 0;  // of the application that never answers, over all the cuts
        for (uint32_t cut = 0; cut < ops_in_run; ++cut) {
            SCOPED_TRACE(cut);
            Flash f;
            factory(f, &app);
            prefill_confirmed_starts(f, kBootSlots - 2);
            f.tear_with(tear_mask);
            f.power_cut_after(cut);
            uint32_t ran = 0;
            for (int i = 0; i < 8 && f.powered(); ++i) ran += reset_once(f, answers) == Reset::kAppRan ? 1u : 0u;
            ASSERT_FALSE(f.powered());
            f.restore_power();
            bool stayed = false;
            for (int i = 0; i < 12; ++i) {
                const Reset r = reset_once(f, answers);
                ASSERT_NE(r, Reset::kPowerLost);
                if (answers) {
                    ASSERT_EQ(r, Reset::kAppRan) << "an application that answers was kept from starting";
                } else if (r == Reset::kAppRan) {
                    ASSERT_FALSE(stayed) << "started again after update mode";
                    ++ran;
                } else {
                    stayed = true;
                }
            }
            if (!answers) {
                EXPECT_TRUE(stayed);
                EXPECT_LE(ran, 2u * kMaxUnconfirmedBoots - 1u);
                most_starts = ran > most_starts ? ran : most_starts;
            }
            ASSERT_TRUE(boot_pages_intact(f));
            EXPECT_EQ(f.violations(), 0u) << "programmed a half-word that was not erased";
        }
        // the bound is reached: a clean cut right after the erase forgets both unconfirmed
        // starts (a torn rewrite of the first still reads as a start)
        if (!answers && tear_mask == 0) {
            EXPECT_EQ(most_starts, 2u * kMaxUnconfirmedBoots - 1u);
        }
        printf("{\"answers\": %s, \"count_flash_ops\": %u, \"most_starts_unconfirmed\": %u}\n",
               answers ? "true" : "false", ops_in_run, most_starts);
    }
}

TEST(BootConfirm, PowerCutAtEveryFlashOperationOfTheCount) { cut_every_count_write(0); }
TEST(BootConfirm, PowerCutAtEveryFlashOperationOfTheCountTearingTheHalfWord) { cut_every_count_write(0x0F0F); }

}  // namespace
