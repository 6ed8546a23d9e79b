// Wear-levelled, checksummed record log over F103 flash pages: scan, append, deferred compaction, recovery.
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

uint32_t FlashJournal::read32(uint32_t addr) const {
    return static_cast<uint32_t>(read16(addr)) | (static_cast<uint32_t>(read16(addr + 2)) << 16);
}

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

bool FlashJournal::record_ok(uint32_t addr, uint16_t h0) const {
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
    return crc == read32(addr + 6 + padded(len));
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
        if (record_ok(addr, h0)) {
            const uint32_t seq = read32(addr + 2);
            const uint8_t type = static_cast<uint8_t>((h0 >> 10) & 0x1Fu);
            const bool retired = type == static_cast<uint8_t>(RecordType::kDoseJournal);
            if (type >= 1 && !retired && (slots_[type] == kNoSlot || seq > read32(slot_addr(slots_[type]) + 2))) {
                slots_[type] = static_cast<uint16_t>((static_cast<uint32_t>(page) << 9) | (off >> 1));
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
    for (uint16_t& s : slots_) s = kNoSlot;
    for (uint16_t p = 0; p < pages_; ++p) {
        const uint16_t magic = read16(page_addr(p));
        const uint16_t format = read16(page_addr(p) + 2);
        const uint32_t pseq = read32(page_addr(p) + 4);
        if (magic == kPageMagic && format == kFormat) {
            state_[p] = PageState::kValid;
            if (head_ < 0 || pseq > page_seq_) {
                head_ = static_cast<int16_t>(p);
                page_seq_ = pseq;
            }
        } else {
            state_[p] = range_erased(page_addr(p), kPage) ? PageState::kErased : PageState::kDirty;
        }
    }
    // A page whose header never got its magic holds no committed record: a power cut hit
    // while it was being opened.
    for (uint16_t p = 0; p < pages_; ++p) {
        if (state_[p] != PageState::kDirty) continue;
        if (!dev_->erase_page(p)) return Status::kFlashError;
        state_[p] = PageState::kErased;
    }
    // Oldest page first, so that among records of equal sequence (none the journal writes)
    // the choice does not depend on where the ring starts.
    for (uint16_t i = 1; i <= pages_; ++i) {
        const uint16_t p = static_cast<uint16_t>((head_ < 0 ? 0 : head_ + i) % pages_);
        if (state_[p] == PageState::kValid) scan_page(p, static_cast<int16_t>(p) == head_);
    }
    // The page after the head holds nothing live once its records went forward: finish the
    // copies a power cut interrupted (programs only). Its erase stays pending for maintain()
    // or the next page switch, as after any switch. A page whose records do not fit stays as
    // it is: everything stays readable, writes say kNoSpace.
    if (head_ < 0) return Status::kOk;
    const Status st = copy_live(next_page(head_));
    return st == Status::kFlashError ? st : Status::kOk;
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

// What a record's payload is made of: up to two pieces in RAM, or a record already in flash.
struct FlashJournal::Source {
    const uint8_t* a = nullptr;
    uint16_t a_bytes = 0;
    const uint8_t* b = nullptr;
    uint32_t flash_addr = 0;
    bool from_flash = false;
};

FlashJournal::Status FlashJournal::append(uint8_t type, const Source& src, uint16_t n_bytes) {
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
        if (src.from_flash) {
            dev_->read(src.flash_addr + i, b, n);
        } else {
            for (uint32_t k = 0; k < n; ++k) b[k] = i + k < src.a_bytes ? src.a[i + k] : src.b[i + k - src.a_bytes];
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
    slots_[type] = static_cast<uint16_t>((static_cast<uint32_t>(head_) << 9) | (off >> 1));
    return Status::kOk;
}

// Copies forward into the head what `page` still holds as the newest of its type.
FlashJournal::Status FlashJournal::copy_live(uint16_t page) {
    if (state_[page] != PageState::kValid) return Status::kOk;
    for (uint8_t type = 1; type <= kMaxTypes; ++type) {
        uint16_t& s = slots_[type];
        if (s == kNoSlot || (s >> 9) != page) continue;
        const uint32_t a = slot_addr(s);
        const uint16_t h0 = read16(a);
        if (!record_ok(a, h0)) {  // rotted since the scan: nothing left to keep
            s = kNoSlot;
            continue;
        }
        Source src;
        src.from_flash = true;
        src.flash_addr = a + 6;
        const Status st = append(type, src, static_cast<uint16_t>(h0 & 0x3FFu));
        if (st != Status::kOk) return st;  // the old page stays: nothing is lost
    }
    return Status::kOk;
}

FlashJournal::Status FlashJournal::reclaim(uint16_t page) {
    if (state_[page] == PageState::kErased) return Status::kOk;
    const Status st = copy_live(page);
    if (st != Status::kOk) return st;
    if (!dev_->erase_page(page)) return Status::kFlashError;
    state_[page] = PageState::kErased;
    return Status::kOk;
}

bool FlashJournal::erase_pending() const {
    return dev_ != nullptr && head_ >= 0 && state_[next_page(head_)] != PageState::kErased;
}

FlashJournal::Status FlashJournal::maintain() {
    if (dev_ == nullptr) return Status::kNotMounted;
    return head_ < 0 ? Status::kOk : reclaim(next_page(head_));
}

FlashJournal::Status FlashJournal::write(uint8_t type, const void* head, uint16_t head_bytes, const void* body,
                                         uint16_t body_bytes) {
    if (dev_ == nullptr) return Status::kNotMounted;
    if (type < 1 || type > kMaxTypes || type == static_cast<uint8_t>(RecordType::kDoseJournal)) {
        return Status::kBadType;
    }
    const uint32_t n = static_cast<uint32_t>(head_bytes) + body_bytes;
    if (n > kMaxPayloadBytes) return Status::kTooLarge;
    Source src;
    src.a = static_cast<const uint8_t*>(head);
    src.a_bytes = head_bytes;
    src.b = static_cast<const uint8_t*>(body);
    const uint16_t n_bytes = static_cast<uint16_t>(n);
    Status st = append(type, src, n_bytes);
    // kNoSpace: the head is full (or was closed): switch pages, as many times as it takes
    // for the copies forward and the record to fit together, once around the ring at most.
    for (uint16_t tries = 0; st == Status::kNoSpace && tries < pages_; ++tries) {
        const uint16_t next = next_page(head_);
        // Normally erased already (maintain()); if not, its erase stalls this write.
        st = reclaim(next);
        if (st != Status::kOk) return st;
        st = open_page(next);
        if (st != Status::kOk) return st;
        // The oldest page's live records first, so they fit in the empty page; the page
        // itself waits for its erase.
        st = copy_live(next_page(head_));
        if (st != Status::kOk) return st;
        st = append(type, src, n_bytes);
    }
    return st;
}

bool FlashJournal::has(uint8_t type) const {
    return dev_ != nullptr && type >= 1 && type <= kMaxTypes && slots_[type] != kNoSlot;
}

int32_t FlashJournal::read(uint8_t type, void* buf, uint16_t cap_bytes) const {
    if (!has(type)) return -1;
    const uint32_t a = slot_addr(slots_[type]);
    const uint16_t h0 = read16(a);
    const uint16_t len = static_cast<uint16_t>(h0 & 0x3FFu);
    if (len > cap_bytes || ((h0 >> 10) & 0x1Fu) != type || !record_ok(a, h0)) return -1;
    dev_->read(a + 6, buf, len);
    return len;
}

// ---------------------------------------------------------------- FlashJournalStore
static_assert(std::is_trivially_copyable<DoseEntryRecord>::value, "the entry is stored as its bytes");
static_assert(Journal::kCapacity == 16, "one record type per ring entry: kDoseEntry0 .. 31");

bool FlashJournalStore::load(Journal& out) {
    out = Journal{};
    uint32_t newest = 0;
    for (int i = 0; i < Journal::kCapacity; ++i) {
        DoseEntryRecord r;
        const uint8_t type = static_cast<uint8_t>(static_cast<int>(RecordType::kDoseEntry0) + i);
        // Another size is another firmware's layout, another slot a corrupt one: left empty.
        if (j_.read(type, &r, sizeof r) != static_cast<int32_t>(sizeof r) || r.number == 0 ||
            static_cast<int>((r.number - 1) % Journal::kCapacity) != i) {
            continue;
        }
        out.entries[i] = r.entry;
        if (r.number > newest) newest = r.number;
    }
    if (newest == 0) return false;
    // An entry whose newer write tore holds the ring's previous occupant of its slot, which is
    // exactly what the ring holds there once that newer entry is not counted.
    out.sequence = newest;
    out.head = static_cast<uint16_t>(newest % Journal::kCapacity);
    out.count = static_cast<uint16_t>(newest < Journal::kCapacity ? newest : Journal::kCapacity);
    return true;
}

bool FlashJournalStore::save(const Journal& j, int changed) {
    if (changed < 0 || changed >= Journal::kCapacity) return true;  // nothing changed
    DoseEntryRecord r;
    r.entry = j.entries[changed];
    // how far back from the newest the entry is: its number follows from the journal's sequence
    const uint32_t back = static_cast<uint32_t>((j.head - 1 - changed + 2 * Journal::kCapacity) % Journal::kCapacity);
    r.number = j.sequence - back;
    const uint8_t type = static_cast<uint8_t>(static_cast<int>(RecordType::kDoseEntry0) + changed);
    return j_.write(type, &r, static_cast<uint16_t>(sizeof r)) == FlashJournal::Status::kOk;
}

}  // namespace feeder::board
