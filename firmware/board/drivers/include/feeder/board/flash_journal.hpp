// Wear-levelled, checksummed record log over F103 flash pages; survives a power cut at any point.
#pragma once
#include <stdint.h>

#include "feeder/dose.hpp"

namespace feeder::board {

// The flash region the journal owns, as the chip sees it: 1 KB pages (F103 medium density),
// programmed one half-word at a time, erased to 0xFFFF. Addresses are byte offsets from the
// start of the region, so the same logic runs over a RAM fake and over 0x0800xxxx.
class FlashDevice {
public:
    static constexpr uint32_t kPageBytes = 1024;
    virtual uint16_t page_count() const = 0;
    virtual bool erase_page(uint16_t page) = 0;
    // addr even; the half-word must be erased (the F103 flags PGERR otherwise).
    virtual bool program_halfword(uint32_t addr, uint16_t value) = 0;
    virtual void read(uint32_t addr, void* buf, uint32_t n_bytes) const = 0;

protected:
    ~FlashDevice() = default;
};

// Record types kept by the journal; the newest valid record of each type is its value.
enum class RecordType : uint8_t {
    kCalibration = 1,
    kConfiguration = 2,
    // Retired: the whole dose journal as one 520 B record (the format before one record per
    // entry). Never indexed, copied forward or written: it dies with the page that holds it.
    kDoseJournal = 3,
    kBootCount = 4,
    kLearned = 5,  // what the dose cycle learned dose by dose (board::LearnedRecord)
    // 16..31: entry i of the dose journal's ring (DoseEntryRecord), one small record per event
    kDoseEntry0 = 16,
};

// Page layout: an 8-byte header (magic, format, page sequence) written magic-last, then
// records packed from offset 8. Record: h0 = type << 10 | payload bytes (bit 15 clear, so a
// written h0 is never 0xFFFF and a record torn after its first half-word still has a known
// extent and can be skipped), sequence (2 half-words), payload padded to a half-word, CRC-32
// over h0, sequence and payload (2 half-words, written last: the commit).
//
// The pages form a ring and the page after the head is kept erased. Records are appended to
// the head page. When a record does not fit, the erased page after the head is opened as the
// new head, the records of the page after that one (the oldest) that are still the newest of
// their type are copied forward into it (programs only), and then the record is written. The
// oldest page, now holding nothing live, is erased later: by maintain(), which the caller runs
// at a moment when the CPU stall of an erase (20-40 ms on the F103, no interrupt served from
// flash) costs nothing, or by the next page switch if maintain() did not come first. mount()
// finishes copies a power cut interrupted but erases only pages left half-opened. Every page
// is erased once per trip around the ring, so wear is even.
//
// Limit: the newest records that one page holds must fit a fresh page together with the
// record being written (always true while the newest record of every type fits one page,
// 1016 bytes minus 10 bytes of overhead per record); otherwise write() answers kNoSpace and
// keeps everything it had.
class FlashJournal {
public:
    static constexpr uint32_t kPageHeaderBytes = 8;
    static constexpr uint32_t kRecordOverheadBytes = 10;
    static constexpr uint16_t kMaxPayloadBytes =
        static_cast<uint16_t>(FlashDevice::kPageBytes - kPageHeaderBytes - kRecordOverheadBytes);
    static constexpr uint16_t kMaxPages = 32;
    static constexpr uint8_t kMaxTypes = 31;        // types 1..kMaxTypes (5 bits of h0)
    static constexpr uint16_t kPageMagic = 0x464A;  // "JF"
    static constexpr uint16_t kFormat = 1;

    enum class Status : uint8_t { kOk = 0, kNotMounted, kBadType, kTooLarge, kNoSpace, kFlashError };

    // Scans the pages, indexes the newest valid record of each type, erases pages left
    // half-opened and completes the copies forward of an interrupted page switch (the erase
    // that follows them stays pending). Needs 2 to kMaxPages pages.
    Status mount(FlashDevice& dev);
    Status write(uint8_t type, const void* data, uint16_t n_bytes) { return write(type, data, n_bytes, nullptr, 0); }
    // One record from two pieces (a header and a body kept elsewhere): no buffer to join them.
    Status write(uint8_t type, const void* head, uint16_t head_bytes, const void* body, uint16_t body_bytes);
    Status write(RecordType t, const void* data, uint16_t n_bytes) {
        return write(static_cast<uint8_t>(t), data, n_bytes);
    }
    // Copies the newest valid record of `type` (re-checked against its CRC); returns its
    // length in bytes, or -1 when there is none, it is longer than `cap_bytes` or it fails.
    int32_t read(uint8_t type, void* buf, uint16_t cap_bytes) const;
    int32_t read(RecordType t, void* buf, uint16_t cap_bytes) const {
        return read(static_cast<uint8_t>(t), buf, cap_bytes);
    }
    bool has(uint8_t type) const;
    // True while the page after the head still waits for its erase (its live records are in
    // the head): the next page switch would erase it inline, in the middle of whatever write.
    bool erase_pending() const;
    // Erases that page now. Call where a 20-40 ms stall loses nothing (see Firmware::pump_bus).
    Status maintain();
    uint32_t last_sequence() const { return seq_; }
    int16_t head_page() const { return head_; }
    bool mounted() const { return dev_ != nullptr; }

private:
    enum class PageState : uint8_t { kErased, kValid, kDirty };
    // Where the newest record of a type is: page << 9 | offset / 2 (offsets are even), 2 bytes
    // a type instead of 12 (its length and sequence are read back from flash when needed).
    static constexpr uint16_t kNoSlot = 0xFFFF;
    void scan_page(uint16_t page, bool is_head);
    bool range_erased(uint32_t addr, uint32_t n_bytes) const;
    Status open_page(uint16_t page);
    struct Source;
    // Appends one record to the head page from RAM or from flash.
    Status append(uint8_t type, const Source& src, uint16_t n_bytes);
    Status copy_live(uint16_t page);  // the newest records `page` holds, into the head
    Status reclaim(uint16_t page);    // copy_live, then erase
    uint16_t next_page(int16_t p) const { return p < 0 ? 0 : static_cast<uint16_t>((p + 1) % pages_); }
    uint32_t page_addr(uint16_t page) const { return static_cast<uint32_t>(page) * FlashDevice::kPageBytes; }
    uint32_t slot_addr(uint16_t slot) const { return page_addr(slot >> 9) + ((slot & 0x1FFu) << 1); }
    uint16_t read16(uint32_t addr) const;
    uint32_t read32(uint32_t addr) const;
    bool record_ok(uint32_t addr, uint16_t h0) const;

    FlashDevice* dev_ = nullptr;
    uint16_t pages_ = 0;
    int16_t head_ = -1;
    uint16_t head_free_ = 0;  // offset of the first free byte in the head page
    uint32_t page_seq_ = 0;   // of the head page
    uint32_t seq_ = 0;        // newest record sequence seen or written
    PageState state_[kMaxPages] = {};
    uint16_t slots_[kMaxTypes + 1] = {};
};

// One entry of the dose journal's ring as its own record (type kDoseEntry0 + its index): a
// dose start, a cycle's checkpoint and its end each write the one entry that changed (46 B on
// flash) instead of the whole 520 B journal. `number` is the journal's sequence when the entry
// was appended (1 = the first dose ever), from which load() rebuilds head, count and sequence.
struct DoseEntryRecord {
    JournalEntry entry{};
    uint32_t number = 0;
};
static_assert(sizeof(DoseEntryRecord) == sizeof(JournalEntry) + 4, "no padding in the record");

// The dose journal kept in a FlashJournal, the store DoseCycle uses on the chip.
class FlashJournalStore final : public JournalStore {
public:
    explicit FlashJournalStore(FlashJournal& j) : j_(j) {}
    bool load(Journal& out) override;
    bool save(const Journal& j, int changed) override;

private:
    FlashJournal& j_;
};

uint32_t crc32_update(uint32_t crc, const uint8_t* data, uint32_t n_bytes);

}  // namespace feeder::board
