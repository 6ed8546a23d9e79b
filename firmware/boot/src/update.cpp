// Boot decision and update transfer over the flash device (see feeder/boot/update.hpp).
#include "feeder/boot/update.hpp"

#include <stddef.h>
#include <string.h>

namespace feeder::boot {

namespace {

constexpr uint32_t kMinImageBytes = kHeaderBytes + 8;  // the header, then at least SP and reset vector

uint32_t read_u32(const FlashDevice& dev, uint32_t addr) {
    uint32_t v = 0;
    dev.read(addr, &v, sizeof v);
    return v;
}

// CRC-32 of `n_bytes` of flash from `addr`, read in small pieces (no page-sized stack buffer).
uint32_t crc_flash(const FlashDevice& dev, uint32_t crc, uint32_t addr, uint32_t n_bytes) {
    uint8_t buf[64];
    while (n_bytes > 0) {
        const uint32_t n = n_bytes < sizeof buf ? n_bytes : static_cast<uint32_t>(sizeof buf);
        dev.read(addr, buf, n);
        crc = crc32(crc, buf, n);
        addr += n;
        n_bytes -= n;
    }
    return crc;
}

// The header fields that do not depend on the body: format, size, its own CRC.
AppCheck check_header(const AppHeader& h) {
    if (h.magic != kAppMagic) return AppCheck::kNoMagic;
    if (header_crc(h) != h.header_crc32) return AppCheck::kBadHeaderCrc;
    if (h.format != kHeaderFormat || h.header_bytes != kHeaderBytes) return AppCheck::kBadFormat;
    if (h.image_bytes < kMinImageBytes || h.image_bytes > kAppSlotBytes) return AppCheck::kBadLength;
    return AppCheck::kOk;
}

}  // namespace

uint32_t crc32(uint32_t crc, const uint8_t* data, uint32_t n_bytes) {
    // Bitwise, reflected polynomial 0xEDB88320: no 1 KB table in the bootloader's 8 KB.
    crc = ~crc;
    for (uint32_t i = 0; i < n_bytes; ++i) {
        crc ^= data[i];
        for (int b = 0; b < 8; ++b) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return ~crc;
}

uint32_t header_crc(const AppHeader& h) {
    return crc32(0, reinterpret_cast<const uint8_t*>(&h), offsetof(AppHeader, header_crc32));
}

AppCheck check_app(const FlashDevice& dev, AppHeader* out) {
    AppHeader h;
    dev.read(kAppSlotAddr, &h, sizeof h);
    if (out != nullptr) *out = h;
    const AppCheck c = check_header(h);
    if (c != AppCheck::kOk) return c;
    const uint32_t body = crc_flash(dev, 0, kAppSlotAddr + kHeaderBytes, h.image_bytes - kHeaderBytes);
    return body == h.body_crc32 ? AppCheck::kOk : AppCheck::kBadBodyCrc;
}

BootDecision decide_boot(const FlashDevice& dev, bool update_requested) {
    BootDecision d;
    d.app = check_app(dev);
    d.action = (d.app == AppCheck::kOk && !update_requested) ? BootAction::kJumpToApp : BootAction::kStayInUpdate;
    return d;
}

BootDecision decide_boot_counted(FlashDevice& dev, bool update_requested) {
    BootDecision d = decide_boot(dev, update_requested);
    if (d.action != BootAction::kJumpToApp) return d;
    BootCount c = boot_count(dev);
    d.unconfirmed_boots = c.unconfirmed;
    if (c.unconfirmed >= kMaxUnconfirmedBoots) {
        d.action = BootAction::kStayInUpdate;
        return d;
    }
    if (c.starts >= kBootSlots) {
        // A valid application with no open transfer: the record in this page is a committed one
        // or none, which nothing needs any more (begin writes a new one). Start over, keeping
        // the unconfirmed starts.
        if (!dev.erase_page(kStatePage)) return d;
        for (uint16_t i = 0; i < c.unconfirmed; ++i) {
            if (!dev.program_halfword(kBootSlotsAddr + i * kBootSlotBytes, 0x0000)) return d;
        }
        c.starts = c.unconfirmed;
    }
    (void)dev.program_halfword(kBootSlotsAddr + c.starts * kBootSlotBytes, 0x0000);  // see the header
    return d;
}

bool allow_another_boot(FlashDevice& dev) { return confirm_boot(dev); }

// ---------------------------------------------------------------- Updater

bool Updater::erase(uint16_t page) {
    // The boot pages and the journal are not this code's to erase, whatever a caller computes.
    if (page < kStatePage || page >= kJournalFirstPage) return false;
    return dev_.erase_page(page);
}

bool Updater::program(uint32_t addr, const uint8_t* data, uint32_t n_bytes) {
    if (addr < kStatePage * kPageBytes || addr % 2 != 0 || addr + n_bytes > kJournalFirstPage * kPageBytes) {
        return false;
    }
    for (uint32_t i = 0; i < n_bytes; i += 2) {
        const uint16_t v = static_cast<uint16_t>(data[i] | (i + 1 < n_bytes ? data[i + 1] << 8 : 0xFF00));
        if (v == 0xFFFF) continue;  // already erased: programming it would cost an operation for nothing
        if (!dev_.program_halfword(addr + i, v)) return false;
    }
    return true;
}

uint16_t Updater::pages_done() const {
    uint16_t n = 0;
    while (n < kAppPages) {
        uint16_t mark = 0xFFFF;
        dev_.read(kStatePage * kPageBytes + kMarksOffset + 2u * n, &mark, 2);
        if (mark != 0x0000) break;  // erased, or a mark the power cut left half-programmed
        ++n;
    }
    return n;
}

bool Updater::mark_page_done(uint16_t slot_page) {
    // 0x0000 may be programmed over any half-word, also one a power cut left torn.
    return dev_.program_halfword(kStatePage * kPageBytes + kMarksOffset + 2u * slot_page, 0x0000);
}

void Updater::mount() {
    open_ = committed_ = false;
    next_ = 0;
    memset(page_, 0xFF, sizeof page_);
    Record r;
    dev_.read(kStatePage * kPageBytes, &r, sizeof r);
    if (r.magic != kRecordMagic ||
        crc32(0, reinterpret_cast<const uint8_t*>(&r.image_bytes),
              offsetof(Record, crc) - offsetof(Record, image_bytes)) != r.crc ||
        r.image_bytes < kMinImageBytes || r.image_bytes > kAppSlotBytes) {
        return;
    }
    req_ = BeginRequest{r.image_bytes, r.image_crc32, r.schema_hash, static_cast<uint8_t>(r.unit_address)};
    open_ = true;
    const uint32_t done = static_cast<uint32_t>(pages_done()) * kBlocksPerPage;
    next_ = static_cast<uint16_t>(done < total_blocks() ? done : total_blocks());
    uint16_t mark = 0xFFFF;
    dev_.read(kStatePage * kPageBytes + kCommitMarkOffset, &mark, 2);
    committed_ = (mark == 0x0000) && next_ == total_blocks();
    // A cut in the middle of programming the magic leaves a half-word that can be neither
    // completed nor re-programmed without erasing the header page, whose data no longer is in
    // RAM: that transfer cannot be committed, the next begin starts it over.
    for (uint32_t i = 0; i < 2 && !committed_; ++i) {
        uint16_t have = 0;
        dev_.read(kAppSlotAddr + 2 * i, &have, 2);
        if (have != 0xFFFF && have != static_cast<uint16_t>(kAppMagic >> (16 * i))) open_ = false;
    }
}

Status Updater::begin(const BeginRequest& r) {
    if (r.image_bytes < kMinImageBytes || r.image_bytes > kAppSlotBytes) return done(Status::kBadSize);
    if (open_ && r.image_bytes == req_.image_bytes && r.image_crc32 == req_.image_crc32 &&
        r.schema_hash == req_.schema_hash) {
        return done(Status::kOk);  // the same transfer again: keep what arrived
    }
    open_ = committed_ = false;
    next_ = 0;
    memset(page_, 0xFF, sizeof page_);
    // The point of no return for the old application: its header page goes first, so that no
    // later state (record written, pages of the new image programmed) can boot a mix of both.
    if (!erase(kAppFirstPage) || !erase(kStatePage)) return done(Status::kFlashError);
    Record rec{kRecordMagic, r.image_bytes, r.image_crc32, r.schema_hash, r.unit_address, 0};
    rec.crc = crc32(0, reinterpret_cast<const uint8_t*>(&rec.image_bytes),
                    offsetof(Record, crc) - offsetof(Record, image_bytes));
    // magic last: a record cut short is no record, and the next begin starts over
    const auto* p = reinterpret_cast<const uint8_t*>(&rec);
    if (!program(kStatePage * kPageBytes + 4, p + 4, sizeof rec - 4) || !program(kStatePage * kPageBytes, p, 4)) {
        return done(Status::kFlashError);
    }
    req_ = r;
    open_ = true;
    return done(Status::kOk);
}

Status Updater::flush_page() {
    const uint16_t slot_page = static_cast<uint16_t>((next_ - 1) / kBlocksPerPage);
    const uint32_t addr = kAppSlotAddr + slot_page * kPageBytes;
    const uint32_t end = req_.image_bytes - slot_page * kPageBytes;
    const uint32_t n = end < kPageBytes ? end : kPageBytes;
    // Page 0 without its first 4 bytes: the magic waits for commit.
    const uint32_t skip = slot_page == 0 ? 4 : 0;
    if (!erase(static_cast<uint16_t>(kAppFirstPage + slot_page)) || !program(addr + skip, page_ + skip, n - skip)) {
        return Status::kFlashError;
    }
    uint8_t back[64];
    for (uint32_t off = skip; off < n; off += sizeof back) {
        const uint32_t k = n - off < sizeof back ? n - off : static_cast<uint32_t>(sizeof back);
        dev_.read(addr + off, back, k);
        if (memcmp(back, page_ + off, k) != 0) return Status::kFlashError;
    }
    if (!mark_page_done(slot_page)) return Status::kFlashError;
    memset(page_, 0xFF, sizeof page_);
    return Status::kOk;
}

Status Updater::block(uint16_t number, const uint8_t* data, uint16_t n_bytes) {
    if (!open_) return done(Status::kNoTransfer);
    const uint16_t total = total_blocks();
    if (number >= total) return done(Status::kPastEnd);
    const uint32_t left = req_.image_bytes - static_cast<uint32_t>(number) * kBlockBytes;
    const uint32_t want = left < kBlockBytes ? left : kBlockBytes;
    if (n_bytes != want) return done(Status::kBadLength);
    if (number > next_) return done(Status::kOutOfOrder);
    const uint32_t in_page = (number % kBlocksPerPage) * kBlockBytes;
    if (number < next_) {
        // A re-send (its acknowledgement was lost): taken already if it is the same block.
        const uint16_t gathering_from = static_cast<uint16_t>(next_ - next_ % kBlocksPerPage);
        if (number >= gathering_from && next_ % kBlocksPerPage != 0) {
            return done(memcmp(page_ + in_page, data, n_bytes) == 0 ? Status::kOk : Status::kBlockMismatch);
        }
        uint8_t back[kBlockBytes];
        dev_.read(kAppSlotAddr + static_cast<uint32_t>(number) * kBlockBytes, back, n_bytes);
        // block 0's magic is in flash only after commit; it was checked when the block was taken
        const uint32_t skip = number == 0 ? 4 : 0;
        const bool same =
            memcmp(back + skip, data + skip, n_bytes - skip) == 0 && (number != 0 || memcmp(data, &kAppMagic, 4) == 0);
        return done(same ? Status::kOk : Status::kBlockMismatch);
    }
    if (number == 0) {
        AppHeader h;
        memcpy(&h, data, sizeof h);
        if (check_header(h) != AppCheck::kOk || h.image_bytes != req_.image_bytes) return done(Status::kBadHeader);
        if (h.schema_hash != req_.schema_hash) return done(Status::kSchemaMismatch);
    }
    memcpy(page_ + in_page, data, n_bytes);
    ++next_;
    if (next_ % kBlocksPerPage == 0 || next_ == total) {
        if (flush_page() != Status::kOk) {
            // The page is resent whole: its erase may have happened, its mark did not.
            next_ = static_cast<uint16_t>((next_ - 1) / kBlocksPerPage * kBlocksPerPage);
            memset(page_, 0xFF, sizeof page_);
            return done(Status::kFlashError);
        }
    }
    return done(Status::kOk);
}

uint32_t Updater::image_crc_in_flash() const {
    // The first 4 bytes are the magic the file carries (block 0 was checked for it), whether
    // or not commit has programmed it yet.
    uint32_t crc = crc32(0, reinterpret_cast<const uint8_t*>(&kAppMagic), 4);
    return crc_flash(dev_, crc, kAppSlotAddr + 4, req_.image_bytes - 4);
}

Status Updater::commit(uint32_t image_crc32) {
    if (!open_) return done(Status::kNoTransfer);
    if (next_ < total_blocks()) return done(Status::kIncomplete);
    if (committed_) return done(image_crc32 == req_.image_crc32 ? Status::kOk : Status::kHashMismatch);
    if (image_crc32 != req_.image_crc32 || image_crc_in_flash() != image_crc32) return done(Status::kHashMismatch);
    // The header and body as they will boot: checked before the magic makes them bootable.
    AppHeader h;
    dev_.read(kAppSlotAddr, &h, sizeof h);
    h.magic = kAppMagic;
    if (check_header(h) != AppCheck::kOk) return done(Status::kBadHeader);
    if (crc_flash(dev_, 0, kAppSlotAddr + kHeaderBytes, h.image_bytes - kHeaderBytes) != h.body_crc32) {
        return done(Status::kBadHeader);
    }
    // The commit: low half-word, then high (a cut between them leaves no valid magic). A
    // repeated commit after a reset mid-way finds them programmed already.
    if (read_u32(dev_, kAppSlotAddr) != kAppMagic) {
        for (uint32_t i = 0; i < 2; ++i) {
            uint16_t have = 0;
            dev_.read(kAppSlotAddr + 2 * i, &have, 2);
            const auto want = static_cast<uint16_t>(kAppMagic >> (16 * i));
            if (have == want) continue;
            if (have != 0xFFFF || !dev_.program_halfword(kAppSlotAddr + 2 * i, want)) {
                // A half-word a cut left torn cannot be programmed again without erasing the
                // header page, whose data is gone from RAM: the next begin starts over.
                open_ = false;
                return done(Status::kFlashError);
            }
        }
    }
    if (!dev_.program_halfword(kStatePage * kPageBytes + kCommitMarkOffset, 0x0000)) return done(Status::kFlashError);
    committed_ = true;
    return done(Status::kOk);
}

}  // namespace feeder::boot
