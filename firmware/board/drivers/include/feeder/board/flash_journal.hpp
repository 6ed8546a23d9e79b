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
    kDoseJournal = 3,
    kBootCount = 4,
    kLearned = 5,  // what the dose cycle learned dose by dose (board::LearnedRecord)
};

// Page layout: an 8-byte header (magic, format, page sequence) written magic-last, then
// records packed from offset 8. Record: h0 = type << 10 | payload bytes (bit 15 clear, so a
// written h0 is never 0xFFFF and a record torn after its first half-word still has a known
// extent and can be skipped), sequence (2 half-words), payload padded to a half-word, CRC-32
// over h0, sequence and payload (2 half-words, written last: the commit).
//
// The pages form a ring. Records are appended to the head page; when a record does not fit,
// the next page (always kept erased) becomes the head, the record is written there, then
// the records of the page after it (the oldest) that are still the newest of their type are
// copied forward and only then is that page erased. Every page is erased once per trip around
// the ring, so wear is even. mount() finishes a compaction a power cut interrupted.
//
// Limit: the newest record of every type together must fit in one page (1016 bytes minus
// 10 bytes of overhead per record), or a compaction cannot complete; write() then fails
// and keeps everything it had.
class FlashJournal {
public:
    static constexpr uint32_t kPageHeaderBytes = 8;
    static constexpr uint32_t kRecordOverheadBytes = 10;
    static constexpr uint16_t kMaxPayloadBytes =
        static_cast<uint16_t>(FlashDevice::kPageBytes - kPageHeaderBytes - kRecordOverheadBytes);
    static constexpr uint16_t kMaxPages = 64;
    static constexpr uint8_t kMaxTypes = 8;         // types 1..kMaxTypes
    static constexpr uint16_t kPageMagic = 0x464A;  // "JF"
    static constexpr uint16_t kFormat = 1;

    enum class Status : uint8_t { kOk = 0, kNotMounted, kBadType, kTooLarge, kNoSpace, kFlashError };

    // Scans the pages, indexes the newest valid record of each type, erases pages left
    // half-opened and completes an interrupted compaction. Needs at least 2 pages.
    Status mount(FlashDevice& dev);
    Status write(uint8_t type, const void* data, uint16_t n_bytes);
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
    uint32_t last_sequence() const { return seq_; }
    int16_t head_page() const { return head_; }
    bool mounted() const { return dev_ != nullptr; }

private:
    enum class PageState : uint8_t { kErased, kValid, kDirty };
    struct Slot {
        uint32_t seq = 0;
        uint16_t page = 0;
        uint16_t offset = 0;  // of h0 within the page
        uint16_t len = 0;
        bool valid = false;
    };
    void scan_page(uint16_t page, bool is_head);
    bool page_erased(uint16_t page) const;
    bool range_erased(uint32_t addr, uint32_t n_bytes) const;
    Status open_page(uint16_t page);
    // Appends one record to the head page from RAM (src) or from flash (src_addr).
    Status append(uint8_t type, const uint8_t* src, uint32_t src_addr, uint16_t n_bytes);
    Status reclaim_after_head();
    uint32_t page_addr(uint16_t page) const { return static_cast<uint32_t>(page) * FlashDevice::kPageBytes; }
    uint16_t read16(uint32_t addr) const;
    bool record_ok(uint32_t addr, uint16_t h0, uint32_t* seq) const;

    FlashDevice* dev_ = nullptr;
    uint16_t pages_ = 0;
    int16_t head_ = -1;
    uint16_t head_free_ = 0;  // offset of the first free byte in the head page
    uint32_t page_seq_ = 0;   // of the head page
    uint32_t seq_ = 0;        // newest record sequence seen or written
    PageState state_[kMaxPages] = {};
    Slot slots_[kMaxTypes + 1] = {};
};

// The dose journal kept in a FlashJournal (type kDoseJournal), the store DoseCycle uses on
// the chip. The blob is the Journal as laid out in RAM, tagged with its size: a firmware
// whose Journal layout changed starts with an empty journal instead of misreading it.
class FlashJournalStore final : public JournalStore {
public:
    explicit FlashJournalStore(FlashJournal& j) : j_(j) {}
    bool load(Journal& out) override;
    bool save(const Journal& j) override;

private:
    FlashJournal& j_;
};

uint32_t crc32_update(uint32_t crc, const uint8_t* data, uint32_t n_bytes);

}  // namespace feeder::board
