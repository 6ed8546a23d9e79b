// Bootloader logic over a flash device: flash layout, application header, boot decision, update transfer.
#pragma once
#include <stdint.h>

#include "feeder/board/flash_journal.hpp"  // FlashDevice: the journal's flash interface (1 KB pages)
#include "feeder/boot/boot_count.hpp"

namespace feeder::boot {

using board::FlashDevice;

// ---------------------------------------------------------------- flash layout (docs/firmware-update.md)
// Page numbers of the F103C8's 1 KB pages from 0x08000000. The device this library is given
// covers pages 0 .. kJournalFirstPage - 1 (everything but the journal), addresses are byte
// offsets from 0x08000000.
constexpr uint32_t kFlashBase = 0x08000000u;
constexpr uint32_t kPageBytes = FlashDevice::kPageBytes;
// 0..7: the bootloader, 8 KB: two write-protection groups of the F103's option bytes (WRP bits
// 0 and 1, 4 pages each), so the boot code can be locked in hardware. It measures 5.9 KB with
// the core's RTU slave; 4 KB would need a second, smaller Modbus slave. Nothing here erases or
// programs these pages (checked by every host test).
constexpr uint16_t kBootPages = 8;
// 8: the update record (the open transfer and its finished pages), kept out of the boot
// pages so those stay lockable, and out of the application slot so a transfer survives the
// slot's erases.
constexpr uint16_t kStatePage = 8;
// 9..47: the application slot, 39 KB; its image begins with an AppHeader.
constexpr uint16_t kAppFirstPage = 9;
constexpr uint16_t kJournalFirstPage = 48;  // 0x0800C000: the flash journal, never touched here
constexpr uint16_t kAppPages = kJournalFirstPage - kAppFirstPage;
constexpr uint16_t kDevicePages = kJournalFirstPage;
constexpr uint32_t kAppSlotAddr = kAppFirstPage * kPageBytes;  // offset of the slot
constexpr uint32_t kAppSlotBytes = kAppPages * kPageBytes;
// The header takes the first 256 B of the image so that the vector table after it sits on
// the 256 B boundary VTOR needs for the F103's 59 vectors.
constexpr uint32_t kHeaderBytes = 256;
constexpr uint32_t kAppVectorsAddr = kAppSlotAddr + kHeaderBytes;
// One block per Modbus write: 32 data registers (64 B; the register map's arrays stop at 32), so
// that a page holds exactly 16 blocks and a power cut costs at most the 15 blocks of one page.
constexpr uint32_t kBlockBytes = 64;
constexpr uint16_t kBlocksPerPage = kPageBytes / kBlockBytes;
constexpr uint16_t kMaxBlocks = kAppSlotBytes / kBlockBytes;

// ---------------------------------------------------------------- application header
constexpr uint32_t kAppMagic = 0x50414446u;  // "FDAP" little-endian
constexpr uint16_t kHeaderFormat = 1;
// Written by scripts/fw_image.py into the first bytes of the linked application (the .bin has
// the fields zero until then). CRC-32 (IEEE, the journal's) rather than SHA-256: the faults to
// catch are a torn flash write and a wrong or partial transfer, which a CRC-32 finds with
// certainty for bursts under 33 bits and otherwise misses 1 in 4e9; the bus is the farm's own
// and a hash without a signature stops no attacker who can write to it anyway. It costs no
// table and ~60 B of code in an 8 KB bootloader where SHA-256 would take ~1.5 KB.
struct AppHeader {
    uint32_t magic = 0;         // kAppMagic; programmed last by the bootloader (the commit)
    uint16_t format = 0;        // kHeaderFormat
    uint16_t header_bytes = 0;  // kHeaderBytes
    uint32_t image_bytes = 0;   // header included
    uint32_t body_crc32 = 0;    // over bytes [header_bytes, image_bytes)
    uint32_t schema_hash = 0;   // kSchemaHash of the register map the application was built for
    uint8_t fw_major = 0, fw_minor = 0, fw_patch = 0, hw_revision = 0;
    uint32_t header_crc32 = 0;  // over the fields above
};
static_assert(sizeof(AppHeader) == 28, "no padding in the header");

uint32_t crc32(uint32_t crc, const uint8_t* data, uint32_t n_bytes);  // IEEE 802.3, continues `crc`
uint32_t header_crc(const AppHeader& h);

// Why an application is (not) started.
enum class AppCheck : uint8_t { kOk = 0, kNoMagic, kBadHeaderCrc, kBadFormat, kBadLength, kBadBodyCrc };
// Reads and checks the header and the body's CRC in the slot; `out` gets the header as read.
AppCheck check_app(const FlashDevice& dev, AppHeader* out = nullptr);

enum class BootAction : uint8_t { kJumpToApp, kStayInUpdate };
struct BootDecision {
    BootAction action = BootAction::kStayInUpdate;
    AppCheck app = AppCheck::kNoMagic;
    // decide_boot_counted: the starts in a row the application did not confirm (feeder/boot/
    // boot_count.hpp); kMaxUnconfirmedBoots of them keep a valid application (app kOk) from being
    // started again
    uint16_t unconfirmed_boots = 0;
};
// At reset: a valid application is started unless the application itself asked for update
// mode (the RAM mailbox it leaves before its reset); anything else stays in update mode.
BootDecision decide_boot(const FlashDevice& dev, bool update_requested);
static_assert(kStatePageNumber == kStatePage, "boot_count.hpp's state page");
// decide_boot with the boot confirmation: a valid application is also kept in update mode after
// kMaxUnconfirmedBoots unconfirmed starts in a row; otherwise the start is recorded before the
// jump (the bootloader's reset path). When the 192 slots are used up the state page is erased
// first and the unconfirmed starts are written again (a cut between the erase and those writes
// forgets up to kMaxUnconfirmedBoots - 1 of them, once per 192 starts). A start that cannot be
// recorded (the page does not program: a worn page, or QEMU, which has no F103 flash controller)
// still starts the application: a unit whose record page fails could not be updated either, and
// the count exists to keep units reachable, not to strand them.
BootDecision decide_boot_counted(FlashDevice& dev, bool update_requested);
// The bootloader in update mode told to run the application (run_application): the count starts
// over for an application that used up its unconfirmed starts (the last one is marked confirmed),
// so it gets kMaxUnconfirmedBoots more.
bool allow_another_boot(FlashDevice& dev);

// ---------------------------------------------------------------- transfer
// Status of a transfer step, reported in upd_status (and as the Modbus exception the bank
// maps it to: see UpdateRegisters). Values are part of the register map.
enum class Status : uint8_t {
    kOk = 0,
    kNoTransfer = 1,        // a block or commit without an open begin
    kBadSize = 2,           // begin: image size 0, under header + vectors or over the slot
    kOutOfOrder = 3,        // block ahead of the next expected one (upd_next_block says which)
    kPastEnd = 4,           // block number at or past the image's end
    kBadLength = 5,         // block shorter than 128 B that is not the image's last
    kBadHeader = 6,         // block 0 is no application header (magic, format, header CRC, size)
    kSchemaMismatch = 7,    // the header's schema hash is not the one begin announced
    kIncomplete = 8,        // commit before the last block
    kHashMismatch = 9,      // commit hash differs from begin's, or the image in flash has another CRC
    kBlockMismatch = 10,    // a re-sent block differs from the one already taken
    kFlashError = 11,       // erase/program/verify failed (power loss, worn page): resend from upd_next_block
    kDoseRunning = 12,      // (application side) enter_update refused while a dose runs
    kNotInUpdateMode = 13,  // (application side) begin, block or commit sent to the application
};
// The Modbus exception a refusal is answered with (the status register says which refusal):
// 04 for a flash that failed, 06 busy for a dose, 02 for the registers the application does not
// serve, 03 illegal data value for every other request that was wrong.
uint8_t exception_for(Status s);

struct BeginRequest {
    uint32_t image_bytes = 0;
    uint32_t image_crc32 = 0;  // over the whole image as sent (header included)
    uint32_t schema_hash = 0;  // of the register map the image was built for
    // Not from the wire: the address the bootloader answers on, kept in the update record so
    // that after a power cut in the middle it answers there again (not on the default 247).
    uint8_t unit_address = 0;
};

// The bootloader's side of a transfer. Blocks arrive one Modbus write each, numbered from 0;
// a page's 16 blocks gather in RAM and go to flash together (erase, program, read back), then
// the page's mark in the update record is programmed. So after a lost frame, a gateway
// restart or a power cut, next_block() (a multiple of 16 after a reset) is where to resume.
//
// Power cuts: begin erases the slot's first page before anything else (the old application
// stops being bootable; before that erase it still is), then writes the update record. The
// header's magic is programmed only by commit, after the image's CRC was checked in flash, so
// until then no boot can take a half-written slot for an application.
class Updater {
public:
    explicit Updater(FlashDevice& dev) : dev_(dev) {}

    // After a reset: reads the update record (an open transfer resumes at its first page
    // not marked done).
    void mount();
    // A begin equal to the open one keeps the progress (a gateway that restarted repeats it);
    // any other starts over.
    Status begin(const BeginRequest& r);
    Status block(uint16_t number, const uint8_t* data, uint16_t n_bytes);
    // hash: the image's CRC-32 again; on kOk the slot holds a valid application (reset to run it).
    Status commit(uint32_t image_crc32);

    bool open() const { return open_; }
    bool committed() const { return committed_; }
    uint16_t next_block() const { return next_; }
    uint16_t total_blocks() const { return static_cast<uint16_t>((req_.image_bytes + kBlockBytes - 1) / kBlockBytes); }
    const BeginRequest& request() const { return req_; }
    Status last_status() const { return last_; }
    const FlashDevice& device() const { return dev_; }

private:
    // The update record at the start of the state page (magic last), then one half-word per
    // slot page (0x0000 = that page is in flash and verified) and the commit mark.
    struct Record {
        uint32_t magic;
        uint32_t image_bytes, image_crc32, schema_hash, unit_address;
        uint32_t crc;  // over the four fields before it
    };
    static constexpr uint32_t kRecordMagic = 0x31445055u;  // "UPD1"
    static constexpr uint32_t kMarksOffset = 64;
    static constexpr uint32_t kCommitMarkOffset = kMarksOffset + 2 * kAppPages;

    Status done(Status s) { return last_ = s; }
    Status flush_page();
    bool erase(uint16_t page);  // refuses the boot pages and the journal
    bool program(uint32_t addr, const uint8_t* data, uint32_t n_bytes);
    bool mark_page_done(uint16_t slot_page);
    uint16_t pages_done() const;
    uint32_t image_crc_in_flash() const;

    FlashDevice& dev_;
    BeginRequest req_{};
    Status last_ = Status::kOk;
    uint16_t next_ = 0;
    bool open_ = false;
    bool committed_ = false;
    uint8_t page_[kPageBytes] = {};  // the page being gathered
};

}  // namespace feeder::boot
