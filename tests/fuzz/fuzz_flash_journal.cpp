// libFuzzer target: flash contents built from the input are mounted by FlashJournal; reads, a write and a remount are checked.
//
// Input: operations, one opcode byte each (low 2 bits: kind, bits 2-3: page of 4) plus their data:
//   0 page header: seq (3 bytes) -> seq, format, magic at the page start (bit 4 set: magic left out, a page
//     whose opening a power cut interrupted, as open_page writes the magic last); the page's cursor goes to 8
//   1 record: type, seq (3 bytes), length, payload -> a record with a correct CRC at the page's cursor
//   2 raw: offset (2 bytes), n, bytes -> written over the page's record area as is (corruption, torn cells);
//     headers come only from op 0, as the journal writes them
//   3 torn record: as 1, with the CRC wrong
// Correct CRCs are made here so the fuzzer reaches the scan and compaction logic instead of guessing CRCs.
// Record and page sequences are kept below 2^24: a journal cannot write 2^32 records (or turn 2^32 pages: 10k
// erases of 32 pages) in a unit's life, so wrap-around is out of scope. Then: mount; every read within limits; one write
// (from two pieces when the fill byte is odd); the written value and every other type's value as before, also after
// the deferred erase (maintain()) and after a remount (the journal keeps the newest record of each type; type 3, the
// retired whole dose journal, is never read or written).
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <vector>

#include "feeder/board/flash_journal.hpp"
#include "feeder/board/ram_flash.hpp"

#define CHECK(c)                                                                                   \
    do {                                                                                           \
        if (!(c)) {                                                                                \
            fprintf(stderr, "fuzz_flash_journal: invariant failed: %s (line %d)\n", #c, __LINE__); \
            abort();                                                                               \
        }                                                                                          \
    } while (0)

namespace {

using namespace feeder::board;
constexpr uint16_t kPages = 4;
using Flash = RamFlash<kPages>;

struct Input {
    const uint8_t* p;
    size_t n;
    bool take(uint8_t& b) {
        if (n == 0) return false;
        b = *p++;
        --n;
        return true;
    }
    uint32_t u24() {
        uint8_t a = 0, b = 0, c = 0;
        take(a), take(b), take(c);
        return static_cast<uint32_t>(a) | (static_cast<uint32_t>(b) << 8) | (static_cast<uint32_t>(c) << 16);
    }
};

void put16(uint8_t* m, uint32_t at, uint16_t v) {
    if (at + 2 > FlashDevice::kPageBytes * kPages) return;
    m[at] = static_cast<uint8_t>(v & 0xFF);
    m[at + 1] = static_cast<uint8_t>(v >> 8);
}

void put_record(uint8_t* mem, uint32_t page_base, uint32_t& cursor, Input& in, bool torn) {
    uint8_t type = 0, len = 0;
    in.take(type);
    const uint32_t seq = in.u24();
    in.take(len);
    type = static_cast<uint8_t>(type & 0x1F);
    uint8_t payload[256];
    for (uint8_t i = 0; i < len; ++i) {
        payload[i] = 0;
        in.take(payload[i]);
    }
    const uint32_t size = FlashJournal::kRecordOverheadBytes + ((len + 1u) & ~1u);
    if (cursor + size > FlashDevice::kPageBytes) return;
    const uint16_t h0 = static_cast<uint16_t>((type << 10) | len);
    const uint8_t head[6] = {static_cast<uint8_t>(h0 & 0xFF),          static_cast<uint8_t>(h0 >> 8),
                             static_cast<uint8_t>(seq & 0xFF),         static_cast<uint8_t>((seq >> 8) & 0xFF),
                             static_cast<uint8_t>((seq >> 16) & 0xFF), 0};
    uint32_t crc = crc32_update(0, head, sizeof head);
    crc = crc32_update(crc, payload, len);
    if (torn) crc ^= 0x1u;
    uint8_t* at = mem + page_base + cursor;
    memcpy(at, head, sizeof head);
    memcpy(at + 6, payload, len);
    const uint32_t c = 6 + ((len + 1u) & ~1u);
    for (int i = 0; i < 4; ++i) at[c + i] = static_cast<uint8_t>(crc >> (8 * i));
    cursor += size;
}

struct Value {
    int32_t len = -1;
    std::vector<uint8_t> bytes;
    bool operator==(const Value& o) const { return len == o.len && bytes == o.bytes; }
};

Value read_value(const FlashJournal& j, uint8_t type) {
    Value v;
    uint8_t buf[FlashJournal::kMaxPayloadBytes];
    v.len = j.read(type, buf, sizeof buf);
    CHECK(v.len >= -1 && v.len <= FlashJournal::kMaxPayloadBytes);
    if (v.len > 0) v.bytes.assign(buf, buf + v.len);
    return v;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    static Flash* flash = new Flash;  // 4 KB, reused: reset below
    memset(flash->raw(), 0xFF, Flash::kBytes);
    flash->restore_power();
    uint8_t* mem = flash->raw();
    uint32_t cursor[kPages] = {8, 8, 8, 8};
    Input in{data, size};
    // The last 3 bytes choose the write: type, length, fill.
    uint8_t w_type = 1, w_len = 8, w_fill = 0xA5;
    if (in.n >= 3) {
        w_type = in.p[in.n - 3];
        w_len = in.p[in.n - 2];
        w_fill = in.p[in.n - 1];
        in.n -= 3;
    }
    uint8_t op = 0;
    while (in.take(op)) {
        const uint16_t page = static_cast<uint16_t>((op >> 2) & 3);
        const uint32_t base = page * FlashDevice::kPageBytes;
        switch (op & 3) {
            case 0: {
                const uint32_t seq = in.u24();
                put16(mem, base + 4, static_cast<uint16_t>(seq & 0xFFFF));
                put16(mem, base + 6, static_cast<uint16_t>(seq >> 16));
                put16(mem, base + 2, FlashJournal::kFormat);
                if ((op & 0x10) == 0) put16(mem, base + 0, FlashJournal::kPageMagic);
                cursor[page] = 8;
                break;
            }
            case 1: put_record(mem, base, cursor[page], in, false); break;
            case 2: {
                uint8_t lo = 0, hi = 0, n = 0, b = 0;
                in.take(lo), in.take(hi), in.take(n);
                const uint32_t off =
                    FlashJournal::kPageHeaderBytes +
                    (static_cast<uint32_t>(hi) << 8 | lo) % (FlashDevice::kPageBytes - FlashJournal::kPageHeaderBytes);
                for (uint32_t i = 0; i < n && off + i < FlashDevice::kPageBytes && in.take(b); ++i)
                    mem[base + off + i] = b;
                break;
            }
            case 3: put_record(mem, base, cursor[page], in, true); break;
        }
    }

    FlashJournal j;
    if (j.mount(*flash) != FlashJournal::Status::kOk) return 0;
    CHECK(j.mounted());
    Value before[FlashJournal::kMaxTypes + 1];
    for (uint8_t t = 1; t <= FlashJournal::kMaxTypes; ++t) {
        before[t] = read_value(j, t);
        CHECK(j.has(t) == (before[t].len >= 0));
    }
    // Types outside 1..kMaxTypes are refused, never read.
    CHECK(read_value(j, 0).len == -1);
    CHECK(read_value(j, FlashJournal::kMaxTypes + 1).len == -1);

    const uint8_t type = static_cast<uint8_t>(1 + w_type % FlashJournal::kMaxTypes);
    const uint16_t len = static_cast<uint16_t>(w_len % 65);
    uint8_t payload[64];
    memset(payload, w_fill, sizeof payload);
    const uint16_t split = (w_fill & 1) != 0 ? static_cast<uint16_t>(len / 2) : len;
    const FlashJournal::Status st = j.write(type, payload, split, payload + split, static_cast<uint16_t>(len - split));
    Value want[FlashJournal::kMaxTypes + 1];
    for (uint8_t t = 1; t <= FlashJournal::kMaxTypes; ++t) want[t] = before[t];
    if (st == FlashJournal::Status::kOk) {
        want[type].len = len;
        want[type].bytes.assign(payload, payload + len);
    } else if (st == FlashJournal::Status::kFlashError) {
        return 0;  // flash refused a program over cells the input left written: no promise beyond this
    }
    for (uint8_t t = 1; t <= FlashJournal::kMaxTypes; ++t) CHECK(read_value(j, t) == want[t]);
    if (type == static_cast<uint8_t>(RecordType::kDoseJournal)) CHECK(st == FlashJournal::Status::kBadType);
    const FlashJournal::Status mst = j.maintain();
    CHECK(mst != FlashJournal::Status::kNotMounted);
    for (uint8_t t = 1; t <= FlashJournal::kMaxTypes; ++t) CHECK(read_value(j, t) == want[t]);
    FlashJournal again;
    CHECK(again.mount(*flash) == FlashJournal::Status::kOk);
    for (uint8_t t = 1; t <= FlashJournal::kMaxTypes; ++t) CHECK(read_value(again, t) == want[t]);
    return 0;
}
