// Wear-levelled, checksummed record log over F103 flash pages: scan, append, compaction, recovery.
#include "feeder/board/flash_journal.hpp"

#include <string.h>

#include <type_traits>

namespace feeder::board {

namespace {
constexpr uint32_t kPage = FlashDevice::kPageBytes;

uint32_t padded(uint32_t n_bytes) { return (n_bytes + 1u) & ~1u; }
uint32_t record_bytes(uint32_t n_bytes) { return FlashJournal::kRecordOverheadBytes + padded(n_bytes); }

// Nibble table: 64 bytes of flash instead of 1 KB, fast enough for a few hundred bytes a dose.
constexpr uint32_t kCrcNibble[16] = {
    0x00000000u, 0x1DB71064u, 0x3B6E20C8u, 0x26D930ACu, 0x76DC4190u, 0x6B6B51F4u, 0x4DB26158u, 0x5005713Cu,
    0xEDB88320u, 0xF00F9344u, 0xD6D6A3E8u, 0xCB61B38Cu, 0x9B64C2B0u, 0x86D3D2D4u, 0xA00AE278u, 0xBDBDF21Cu,
};
}  // namespace

// zlib convention: start from 0, chain by passing the previous result.
uint32_t crc32_update(uint32_t crc, const uint8_t* data, uint32_t n_bytes) {
    crc = ~crc;
    for (uint32_t i = 0; i < n_bytes; ++i) {
        crc ^= data[i];
        crc = (crc >> 4) ^ kCrcNibble[crc & 0x0Fu];
        crc = (crc >> 4) ^ kCrcNibble[crc & 0x0Fu];
    }
    return ~crc;
}

uint16_t FlashJournal::read16(uint32_t addr) const {
    uint8_t b[2];
    dev_->read(addr, b, 2);
    return static_cast<uint16_t>(b[0] | (b[1] << 8));
}

bool FlashJournal::page_erased(uint16_t page) const { return range_erased(page_addr(page), kPage); }

bool FlashJournal::range_erased(uint32_t addr, uint32_t n_bytes) const {
    uint8_t buf[32];
    for (uint32_t done = 0; done < n_bytes;) {
        const uint32_t n = (n_bytes - done < sizeof buf) ? n_bytes - done : static_cast<uint32_t>(sizeof buf);
        dev_->read(addr + done, buf, n);
        for (uint32_t i = 0; i < n; ++i) {
            if (buf[i] != 0xFF) return false;
        }
        done += n;
    }
    return true;
}

bool FlashJournal::record_ok(uint32_t addr, uint16_t h0, uint32_t* seq) const {
    const uint16_t len = static_cast<uint16_t>(h0 & 0x3FFu);
    uint8_t head[6];
    dev_->read(addr, head, sizeof head);
    uint32_t crc = crc32_update(0, head, sizeof head);
    uint8_t buf[32];
    for (uint32_t done = 0; done < len;) {
        const uint32_t n = (len - done < sizeof buf) ? len - done : static_cast<uint32_t>(sizeof buf);
        dev_->read(addr + 6 + done, buf, n);
        crc = crc32_update(crc, buf, n);
        done += n;
    }
    uint8_t stored[4];
    dev_->read(addr + 6 + padded(len), stored, sizeof stored);
    const uint32_t want = static_cast<uint32_t>(stored[0]) | (static_cast<uint32_t>(stored[1]) << 8) |
                          (static_cast<uint32_t>(stored[2]) << 16) | (static_cast<uint32_t>(stored[3]) << 24);
    *seq = static_cast<uint32_t>(head[2]) | (static_cast<uint32_t>(head[3]) << 8) |
           (static_cast<uint32_t>(head[4]) << 16) | (static_cast<uint32_t>(head[5]) << 24);
    return crc == want;
}

// Walks one page's records. A torn record (bad CRC) is skipped by its extent; an h0 that
// cannot be a record header closes the rest of the page, since nothing after it can be trusted
// to be erased.
void FlashJournal::scan_page(uint16_t page, bool is_head) {
    uint32_t off = kPageHeaderBytes;
    while (off + 2 <= kPage) {
        const uint32_t addr = page_addr(page) + off;
        const uint16_t h0 = read16(addr);
        if (h0 == 0xFFFF) break;
        const uint32_t size = record_bytes(h0 & 0x3FFu);
        if ((h0 & 0x8000u) != 0 || off + size > kPage) {
            off = kPage;
            break;
        }
        uint32_t seq = 0;
        if (record_ok(addr, h0, &seq)) {
            const uint8_t type = static_cast<uint8_t>((h0 >> 10) & 0x1Fu);
            if (type >= 1 && type <= kMaxTypes && (!slots_[type].valid || seq > slots_[type].seq)) {
                slots_[type] = Slot{seq, page, static_cast<uint16_t>(off), static_cast<uint16_t>(h0 & 0x3FFu), true};
            }
            if (seq > seq_) seq_ = seq;
        }
        off += size;
    }
    if (is_head) head_free_ = static_cast<uint16_t>(off);
}

FlashJournal::Status FlashJournal::mount(FlashDevice& dev) {
    dev_ = nullptr;
    if (dev.page_count() < 2 || dev.page_count() > kMaxPages) return Status::kNoSpace;
    dev_ = &dev;
    pages_ = dev.page_count();
    head_ = -1;
    head_free_ = 0;
    page_seq_ = 0;
    seq_ = 0;
    for (Slot& s : slots_) s = Slot{};
    for (uint16_t p = 0; p < pages_; ++p) {
        uint8_t h[8];
        dev_->read(page_addr(p), h, sizeof h);
        const uint16_t magic = static_cast<uint16_t>(h[0] | (h[1] << 8));
        const uint16_t format = static_cast<uint16_t>(h[2] | (h[3] << 8));
        const uint32_t pseq = static_cast<uint32_t>(h[4]) | (static_cast<uint32_t>(h[5]) << 8) |
                              (static_cast<uint32_t>(h[6]) << 16) | (static_cast<uint32_t>(h[7]) << 24);
        if (magic == kPageMagic && format == kFormat) {
            state_[p] = PageState::kValid;
            if (head_ < 0 || pseq > page_seq_) {
                head_ = static_cast<int16_t>(p);
                page_seq_ = pseq;
            }
        } else {
            state_[p] = page_erased(p) ? PageState::kErased : PageState::kDirty;
        }
    }
    // A page whose header never got its magic holds no committed record: a power cut hit
    // while it was being opened.
    for (uint16_t p = 0; p < pages_; ++p) {
        if (state_[p] != PageState::kDirty) continue;
        if (!dev_->erase_page(p)) return Status::kFlashError;
        state_[p] = PageState::kErased;
    }
    for (uint16_t p = 0; p < pages_; ++p) {
        if (state_[p] == PageState::kValid) scan_page(p, static_cast<int16_t>(p) == head_);
    }
    // The page after the head must be erased; if not, a compaction was cut short.
    return head_ >= 0 ? reclaim_after_head() : Status::kOk;
}

FlashJournal::Status FlashJournal::open_page(uint16_t page) {
    const uint32_t pseq = page_seq_ + 1;
    const uint32_t a = page_addr(page);
    state_[page] = PageState::kDirty;  // until the magic is in
    // Magic last: a page is in use only once its whole header is.
    if (!dev_->program_halfword(a + 4, static_cast<uint16_t>(pseq & 0xFFFFu)) ||
        !dev_->program_halfword(a + 6, static_cast<uint16_t>(pseq >> 16)) || !dev_->program_halfword(a + 2, kFormat) ||
        !dev_->program_halfword(a + 0, kPageMagic)) {
        return Status::kFlashError;
    }
    state_[page] = PageState::kValid;
    head_ = static_cast<int16_t>(page);
    head_free_ = static_cast<uint16_t>(kPageHeaderBytes);
    page_seq_ = pseq;
    return Status::kOk;
}

FlashJournal::Status FlashJournal::append(uint8_t type, const uint8_t* src, uint32_t src_addr, uint16_t n_bytes) {
    const uint32_t size = record_bytes(n_bytes);
    if (head_ < 0 || head_free_ + size > kPage) return Status::kNoSpace;
    const uint16_t off = head_free_;
    const uint32_t a = page_addr(static_cast<uint16_t>(head_)) + off;
    // A half-programmed h0 only overstates a torn record's extent (its bits stay erased), but
    // an h0 read wrong for any other reason could make written cells look free, and the F103
    // refuses to program over them. Such a page is closed instead.
    if (!range_erased(a, size)) {
        head_free_ = static_cast<uint16_t>(kPage);
        return Status::kNoSpace;
    }
    const uint32_t seq = seq_ + 1;
    // The space is spent from the first half-word on, whether the record commits or not.
    head_free_ = static_cast<uint16_t>(head_free_ + size);
    seq_ = seq;
    const uint16_t h0 = static_cast<uint16_t>((static_cast<uint32_t>(type) << 10) | n_bytes);
    const uint8_t head[6] = {static_cast<uint8_t>(h0 & 0xFF),          static_cast<uint8_t>(h0 >> 8),
                             static_cast<uint8_t>(seq & 0xFF),         static_cast<uint8_t>((seq >> 8) & 0xFF),
                             static_cast<uint8_t>((seq >> 16) & 0xFF), static_cast<uint8_t>(seq >> 24)};
    uint32_t crc = crc32_update(0, head, sizeof head);
    for (uint32_t i = 0; i < sizeof head; i += 2) {
        if (!dev_->program_halfword(a + i, static_cast<uint16_t>(head[i] | (head[i + 1] << 8)))) {
            return Status::kFlashError;
        }
    }
    for (uint32_t i = 0; i < n_bytes; i += 2) {
        uint8_t b[2] = {0xFF, 0xFF};  // the pad byte stays erased
        const uint32_t n = (n_bytes - i >= 2) ? 2u : 1u;
        if (src != nullptr) {
            memcpy(b, src + i, n);
        } else {
            dev_->read(src_addr + i, b, n);
        }
        crc = crc32_update(crc, b, n);
        if (!dev_->program_halfword(a + 6 + i, static_cast<uint16_t>(b[0] | (b[1] << 8)))) {
            return Status::kFlashError;
        }
    }
    // The CRC is the commit: until both halves are in, the record does not count.
    const uint32_t c = a + 6 + padded(n_bytes);
    if (!dev_->program_halfword(c, static_cast<uint16_t>(crc & 0xFFFFu)) ||
        !dev_->program_halfword(c + 2, static_cast<uint16_t>(crc >> 16))) {
        return Status::kFlashError;
    }
    slots_[type] = Slot{seq, static_cast<uint16_t>(head_), off, n_bytes, true};
    return Status::kOk;
}

// Copies forward what the page after the head still holds as newest, then erases it.
FlashJournal::Status FlashJournal::reclaim_after_head() {
    const uint16_t t = static_cast<uint16_t>((head_ + 1) % pages_);
    if (state_[t] == PageState::kErased) return Status::kOk;
    if (state_[t] == PageState::kValid) {
        for (uint8_t type = 1; type <= kMaxTypes; ++type) {
            Slot& s = slots_[type];
            if (!s.valid || s.page != t) continue;
            const uint32_t a = page_addr(t) + s.offset;
            uint32_t seq = 0;
            if (!record_ok(a, read16(a), &seq)) {  // rotted since the scan: nothing left to keep
                s.valid = false;
                continue;
            }
            const Status st = append(type, nullptr, a + 6, s.len);
            if (st != Status::kOk) return st;  // the old page stays: nothing is lost
        }
    }
    if (!dev_->erase_page(t)) return Status::kFlashError;
    state_[t] = PageState::kErased;
    return Status::kOk;
}

FlashJournal::Status FlashJournal::write(uint8_t type, const void* data, uint16_t n_bytes) {
    if (dev_ == nullptr) return Status::kNotMounted;
    if (type < 1 || type > kMaxTypes) return Status::kBadType;
    if (n_bytes > kMaxPayloadBytes) return Status::kTooLarge;
    const uint8_t* src = static_cast<const uint8_t*>(data);
    if (head_ >= 0 && head_free_ + record_bytes(n_bytes) <= kPage) {
        const Status st = append(type, src, 0, n_bytes);
        if (st != Status::kNoSpace) return st;  // kNoSpace: the head was closed, go on to the next page
    }
    const uint16_t next = head_ < 0 ? 0 : static_cast<uint16_t>((head_ + 1) % pages_);
    if (state_[next] != PageState::kErased) return Status::kNoSpace;  // an earlier compaction failed
    Status st = open_page(next);
    if (st != Status::kOk) return st;
    // The new record first: the oldest page's copy of this type is then no longer live.
    st = append(type, src, 0, n_bytes);
    if (st != Status::kOk) return st;
    // The record is committed: it is what a reset reads back, so the write happened, whatever
    // the compaction after it does. A failed compaction leaves the next page not erased: the
    // write that needs it then answers kNoSpace (mount() finishes an interrupted one).
    (void)reclaim_after_head();
    return Status::kOk;
}

bool FlashJournal::has(uint8_t type) const {
    return dev_ != nullptr && type >= 1 && type <= kMaxTypes && slots_[type].valid;
}

int32_t FlashJournal::read(uint8_t type, void* buf, uint16_t cap_bytes) const {
    if (!has(type)) return -1;
    const Slot& s = slots_[type];
    if (s.len > cap_bytes) return -1;
    const uint32_t a = page_addr(s.page) + s.offset;
    uint32_t seq = 0;
    if (!record_ok(a, read16(a), &seq) || seq != s.seq) return -1;
    dev_->read(a + 6, buf, s.len);
    return s.len;
}

// ---------------------------------------------------------------- FlashJournalStore
static_assert(std::is_trivially_copyable<Journal>::value, "the journal is stored as its bytes");
static_assert(sizeof(Journal) <= FlashJournal::kMaxPayloadBytes, "the journal must fit one record");

bool FlashJournalStore::load(Journal& out) {
    Journal j{};
    const int32_t n = j_.read(RecordType::kDoseJournal, &j, static_cast<uint16_t>(sizeof j));
    // Another size is another firmware's layout: start empty rather than misread it.
    if (n != static_cast<int32_t>(sizeof j) || j.head >= Journal::kCapacity || j.count > Journal::kCapacity) {
        return false;
    }
    out = j;
    return true;
}

bool FlashJournalStore::save(const Journal& j) {
    return j_.write(RecordType::kDoseJournal, &j, static_cast<uint16_t>(sizeof j)) == FlashJournal::Status::kOk;
}

}  // namespace feeder::board
