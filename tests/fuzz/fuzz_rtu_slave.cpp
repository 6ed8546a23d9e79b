// libFuzzer target: bytes, gaps and board events from the input drive RtuSlave; its invariants are checked.
//
// Input: [flags] [unit] [clock MSB] then operations, one opcode byte each (low 3 bits: kind,
// high 5 bits: argument) plus their data. Frames with a correct CRC are built by the harness
// on request, so the PDU layer is reached without the fuzzer having to solve the CRC.
// flags bit 7 set: the rest goes straight into modbus_handle_pdu instead.
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "feeder/modbus_rtu.hpp"

#define CHECK(c)                                                                               \
    do {                                                                                       \
        if (!(c)) {                                                                            \
            fprintf(stderr, "fuzz_rtu_slave: invariant failed: %s (line %d)\n", #c, __LINE__); \
            abort();                                                                           \
        }                                                                                      \
    } while (0)

namespace {

using namespace feeder;

// A register map with every kind of answer, which also checks the contract the slave promises
// a bank: counts within the function's limits, ranges inside 0..0xFFFF, buffers given.
class CheckingBank final : public RegisterBank {
public:
    uint16_t holding[0x10000];
    uint32_t calls = 0;

    uint8_t read_input(uint16_t addr, uint16_t count, uint16_t* out) override {
        check_range(addr, count, kMbMaxReadCount);
        CHECK(out != nullptr);
        ++calls;
        if (addr >= 0x2000) return kMbIllegalDataAddress;
        for (uint16_t i = 0; i < count; ++i) out[i] = static_cast<uint16_t>((addr + i) ^ 0x5A5A);
        return kMbOk;
    }
    uint8_t read_holding(uint16_t addr, uint16_t count, uint16_t* out) override {
        check_range(addr, count, kMbMaxReadCount);
        CHECK(out != nullptr);
        ++calls;
        if (addr >= 0x4000) return kMbIllegalDataAddress;
        if (addr <= 0x300 && addr + count > 0x300) return 0x42;  // a bank bug: undefined code
        for (uint16_t i = 0; i < count; ++i) out[i] = holding[addr + i];
        return kMbOk;
    }
    uint8_t write_holding(uint16_t addr, uint16_t count, const uint16_t* v, bool) override {
        check_range(addr, count, kMbMaxWriteCount);
        CHECK(v != nullptr);
        ++calls;
        if (addr >= 0x4000) return kMbIllegalDataAddress;
        for (uint16_t i = 0; i < count; ++i) {
            const uint32_t a = addr + i;
            if (a == 0x100 && v[i] > 1000) return kMbIllegalDataValue;
            if (a >= 0x200 && a < 0x210) return kMbServerBusy;
        }
        for (uint16_t i = 0; i < count; ++i) holding[addr + i] = v[i];
        return kMbOk;
    }

private:
    static void check_range(uint16_t addr, uint16_t count, uint16_t max_count) {
        CHECK(count >= 1 && count <= max_count);
        CHECK(static_cast<uint32_t>(addr) + count <= 0x10000u);
    }
};

CheckingBank g_bank;  // static: 128 KB of registers, off the stack

bool allowed_exception(uint8_t code) { return code == 1 || code == 2 || code == 3 || code == 4 || code == 6; }

// Shape of a response PDU (function + data) for the functions the slave implements.
void check_pdu(const uint8_t* p, size_t n) {
    CHECK(n >= 2 && n <= kMbMaxPduBytes);
    const uint8_t fn = p[0];
    if (fn & 0x80u) {
        CHECK(n == 2);
        CHECK(allowed_exception(p[1]));
        return;
    }
    switch (fn) {
        case kMbReadHolding:
        case kMbReadInput: CHECK(p[1] == n - 2 && p[1] >= 2 && p[1] <= 250 && p[1] % 2 == 0); return;
        case kMbWriteSingle:
        case kMbWriteMultiple: CHECK(n == 5); return;
        case kMbDiagnostics: CHECK(n >= 3 && p[1] == 0 && p[2] == 0); return;
        default: CHECK(!"response with a function the slave does not implement");
    }
}

struct Reader {
    const uint8_t* d;
    size_t n;
    size_t pos = 0;
    bool more() const { return pos < n; }
    uint8_t next() { return pos < n ? d[pos++] : 0; }
};

struct Board {
    RtuSlave slave;
    bool de = false;
    uint32_t de_switches = 0;
    uint32_t now_us = 0;
    uint8_t unit = 0;
    bool configured = false;
};

void de_hook(bool on, void* ctx) {
    auto* b = static_cast<Board*>(ctx);
    CHECK(b->de != on);  // strictly alternating: on, off, on, off
    b->de = on;
    ++b->de_switches;
}

void take_and_check(Board& b, bool complete) {
    const uint8_t* data = nullptr;
    size_t len = 0;
    const uint32_t sent = b.slave.counters().responses_sent;
    if (!b.slave.take_response(data, len)) {
        CHECK(b.slave.counters().responses_sent == sent);
        return;
    }
    CHECK(b.configured);
    CHECK(b.de && b.slave.transmitting());
    CHECK(b.slave.counters().responses_sent == sent + 1);
    CHECK(data != nullptr);
    CHECK(len >= 5 && len <= kMbMaxAduBytes);
    CHECK(modbus_crc16(data, len) == 0);  // a good CRC leaves a zero residue
    CHECK(data[0] == b.unit && data[0] != kMbBroadcastAddress);
    check_pdu(data + 1, len - 3);
    if (complete) {
        b.slave.on_tx_complete();
        CHECK(!b.de && !b.slave.transmitting());
    }
}

void check_counters(const RtuCounters& now, const RtuCounters& before) {
    CHECK(now.frames_ok >= before.frames_ok);
    CHECK(now.frames_other >= before.frames_other);
    CHECK(now.crc_errors >= before.crc_errors);
    CHECK(now.framing_errors >= before.framing_errors);
    CHECK(now.overruns >= before.overruns);
    CHECK(now.broadcasts >= before.broadcasts);
    CHECK(now.exceptions_sent >= before.exceptions_sent);
    CHECK(now.responses_sent >= before.responses_sent);
    CHECK(now.broadcasts <= now.frames_ok);
    CHECK(now.exceptions_sent <= now.responses_sent);
    CHECK(now.responses_sent + now.responses_dropped <= now.frames_ok);
}

void fuzz_pdu(Reader& r, bool broadcast) {
    uint8_t resp[kMbMaxPduBytes];
    const size_t len = r.n - r.pos;
    const uint32_t calls = g_bank.calls;
    const size_t n = modbus_handle_pdu(r.d + r.pos, len, broadcast, g_bank, resp, sizeof resp);
    if (broadcast) {
        CHECK(n == 0);
        return;
    }
    if (len == 0) {
        CHECK(n == 0);
        return;
    }
    check_pdu(resp, n);
    CHECK(g_bank.calls - calls <= 1);
}

void fuzz_line(Reader& r, uint8_t flags) {
    static const uint32_t kBauds[4] = {9600, 19200, 38400, 115200};
    Board b;
    b.unit = r.next();
    b.now_us = static_cast<uint32_t>(r.next()) << 24;  // also reaches the 32-bit wrap
    b.configured = b.slave.configure(b.unit, kBauds[flags & 3u], &g_bank);
    CHECK(b.configured == (b.unit >= 1 && b.unit <= 247));
    b.slave.set_tx_enable_hook(de_hook, &b);
    const uint32_t char_us = b.slave.char_us();

    RtuCounters before = b.slave.counters();
    while (r.more()) {
        const uint8_t op = r.next();
        const uint32_t arg = op >> 3;
        switch (op & 7u) {
            case 0:  // one byte, arriving soon (may be impossibly soon)
                b.now_us += arg * 16u;
                b.slave.on_byte(r.next(), b.now_us);
                break;
            case 1:  // one byte after a long gap
                b.now_us += arg * 512u;
                b.slave.on_byte(r.next(), b.now_us);
                break;
            case 2: {                            // a frame with a correct CRC, bytes close together
                uint8_t frame[1 + 6 + 254 + 2];  // the longest either branch builds
                size_t n = 0;
                frame[n++] = (arg & 1u) ? b.unit : r.next();
                if (arg & 2u) {
                    // Write multiple with a consistent byte count: quantity 0..127 straddles 1..123.
                    const uint8_t count = r.next() & 0x7Fu;
                    frame[n++] = kMbWriteMultiple;
                    frame[n++] = r.next();
                    frame[n++] = r.next();
                    frame[n++] = 0;
                    frame[n++] = count;
                    frame[n++] = static_cast<uint8_t>(2u * count);
                    for (size_t i = 0; i < 2u * count; ++i) frame[n++] = r.next();
                } else {
                    const size_t body = r.next();  // function + data, up to 255 bytes: may overrun
                    for (size_t i = 0; i < body; ++i) frame[n++] = r.next();
                }
                const uint16_t crc = modbus_crc16(frame, n);
                frame[n++] = static_cast<uint8_t>(crc & 0xFFu);
                frame[n++] = static_cast<uint8_t>(crc >> 8);
                const uint32_t gap_us = char_us + (arg >> 2) * 16u;  // up to 112 us of silence
                for (size_t i = 0; i < n; ++i) {
                    b.now_us += gap_us;
                    b.slave.on_byte(frame[i], b.now_us);
                }
                break;
            }
            case 3:
                b.now_us += arg * 128u;
                b.slave.poll(b.now_us);
                break;
            case 4: take_and_check(b, (arg & 1u) == 0); break;
            case 5:
                if (arg == 31) {  // rare: reconfigure on the fly
                    b.slave.configure(b.unit, kBauds[r.next() & 3u], &g_bank);
                    CHECK(!b.slave.transmitting());
                    b.de = false;  // configure() switched DE off through the hook if it was on
                } else {
                    b.slave.on_tx_complete();
                    CHECK(!b.slave.transmitting());
                }
                break;
            case 6:
                b.now_us += arg * 16u;
                b.slave.on_rx_error(b.now_us);
                break;
            case 7:  // end of frame: silence, then the board answers at once
                b.now_us += b.slave.t35_us() + arg;
                b.slave.poll(b.now_us);
                take_and_check(b, true);
                break;
        }
        CHECK(b.de == b.slave.transmitting());
        if (!b.configured) CHECK(b.slave.counters().frames_ok == 0);
        const RtuCounters& c = b.slave.counters();
        check_counters(c, before);  // configure() keeps them: monotonic throughout
        before = c;
    }
    // Drain: whatever is still in the framer ends, DE ends off.
    b.now_us += 10000;
    b.slave.poll(b.now_us);
    take_and_check(b, true);
    b.slave.poll(b.now_us += 1000);
    b.slave.poll(b.now_us += 400000);  // the DE watchdog releases a response left active
    CHECK(!b.de && !b.slave.transmitting());
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    Reader r{data, size};
    if (!r.more()) return 0;
    const uint8_t flags = r.next();
    if (flags & 0x80u) {
        fuzz_pdu(r, (flags & 0x40u) != 0);
    } else {
        fuzz_line(r, flags);
    }
    return 0;
}
