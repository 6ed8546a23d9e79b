// Modbus RTU slave: CRC vectors, every function and exception path, broadcast, framer timing, DE control.
#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <vector>

#include "feeder/modbus_rtu.hpp"

using namespace feeder;
using Bytes = std::vector<uint8_t>;

namespace {

// Holding 0..99 (register 50 accepts only <= 1000, register 60 is a failing device),
// input 0..49 reading 0x1000 + address. Every call is recorded.
class FakeBank final : public RegisterBank {
public:
    uint16_t holding[100] = {};
    struct Call {
        char kind;
        uint16_t addr, count;
        bool broadcast;
    };
    std::vector<Call> calls;
    uint8_t forced = 0;  // returned instead of doing anything, when non-zero

    uint8_t read_input(uint16_t addr, uint16_t count, uint16_t* out) override {
        calls.push_back({'i', addr, count, false});
        if (forced) return forced;
        if (addr + count > 50) return kMbIllegalDataAddress;
        for (uint16_t i = 0; i < count; ++i) out[i] = static_cast<uint16_t>(0x1000 + addr + i);
        return kMbOk;
    }
    uint8_t read_holding(uint16_t addr, uint16_t count, uint16_t* out) override {
        calls.push_back({'h', addr, count, false});
        if (forced) return forced;
        if (addr + count > 100) return kMbIllegalDataAddress;
        for (uint16_t i = 0; i < count; ++i) out[i] = holding[addr + i];
        return kMbOk;
    }
    uint8_t write_holding(uint16_t addr, uint16_t count, const uint16_t* v, bool broadcast) override {
        calls.push_back({'w', addr, count, broadcast});
        if (forced) return forced;
        if (addr + count > 100) return kMbIllegalDataAddress;
        for (uint16_t i = 0; i < count; ++i) {
            if (addr + i == 50 && v[i] > 1000) return kMbIllegalDataValue;
            if (addr + i == 60) return kMbServerDeviceFailure;
        }
        for (uint16_t i = 0; i < count; ++i) holding[addr + i] = v[i];
        return kMbOk;
    }
};

uint16_t crc_bitwise(const Bytes& d) {
    uint16_t c = 0xFFFF;
    for (uint8_t b : d) {
        c ^= b;
        for (int i = 0; i < 8; ++i)
            c = (c & 1) ? static_cast<uint16_t>((c >> 1) ^ 0xA001) : static_cast<uint16_t>(c >> 1);
    }
    return c;
}

Bytes with_crc(Bytes f) {
    const uint16_t c = modbus_crc16(f.data(), f.size());
    f.push_back(static_cast<uint8_t>(c & 0xFF));
    f.push_back(static_cast<uint8_t>(c >> 8));
    return f;
}

Bytes pdu(FakeBank& bank, const Bytes& req, bool broadcast = false) {
    uint8_t resp[kMbMaxPduBytes];
    const size_t n = modbus_handle_pdu(req.data(), req.size(), broadcast, bank, resp, sizeof resp);
    return Bytes(resp, resp + n);
}

Bytes ex(uint8_t fn, uint8_t code) { return Bytes{static_cast<uint8_t>(fn | 0x80), code}; }

// A slave at address 7 on a line, with a clock, the DE line state and its switching history.
struct Line {
    FakeBank bank;
    RtuSlave slave;
    uint32_t now_us = 0;
    bool de = false;
    std::vector<bool> de_log;

    explicit Line(uint32_t baud = 115200, uint32_t start_us = 1000) : now_us(start_us) {
        EXPECT_TRUE(slave.configure(7, baud, &bank));
        slave.set_tx_enable_hook(
            [](bool on, void* ctx) {
                auto* l = static_cast<Line*>(ctx);
                l->de = on;
                l->de_log.push_back(on);
            },
            this);
        // Leave the spec's initial state: t3.5 of silence seen.
        slave.poll(now_us);
        now_us += slave.t35_us();
        slave.poll(now_us);
    }
    // Bytes gap_us apart (arrival times), the first one gap_us from now.
    void send(const Bytes& f, uint32_t gap_us = 100) {
        for (uint8_t b : f) {
            now_us += gap_us;
            slave.on_byte(b, now_us);
        }
    }
    void silence(uint32_t us) {
        now_us += us;
        slave.poll(now_us);
    }
    // Sends a frame, waits t3.5, returns the reply (empty if none) and completes the transmission.
    Bytes transact(const Bytes& f) {
        send(f);
        silence(slave.t35_us());
        return take();
    }
    Bytes take() {
        const uint8_t* data = nullptr;
        size_t len = 0;
        if (!slave.take_response(data, len)) return {};
        Bytes r(data, data + len);
        slave.on_tx_complete();
        return r;
    }
};

}  // namespace

// ---------------------------------------------------------------- CRC
TEST(ModbusCrc, KnownVectors) {
    const uint8_t a[] = {0x01, 0x03, 0x00, 0x00, 0x00, 0x0A};
    EXPECT_EQ(modbus_crc16(a, sizeof a), 0xCDC5);  // on the wire: C5 CD
    // Serial line spec / application protocol example: read holding 108..110 of slave 17.
    const uint8_t b[] = {0x11, 0x03, 0x00, 0x6B, 0x00, 0x03};
    EXPECT_EQ(modbus_crc16(b, sizeof b), 0x8776);  // 76 87
    const uint8_t check[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
    EXPECT_EQ(modbus_crc16(check, sizeof check), 0x4B37);  // CRC catalogue check value
    EXPECT_EQ(modbus_crc16(nullptr, 0), 0xFFFF);
    // The CRC of a frame with its CRC appended (low byte first) is 0.
    const Bytes f = with_crc({0x01, 0x03, 0x00, 0x00, 0x00, 0x0A});
    EXPECT_EQ(f[6], 0xC5);
    EXPECT_EQ(f[7], 0xCD);
    EXPECT_EQ(modbus_crc16(f.data(), f.size()), 0);
}

TEST(ModbusCrc, MatchesBitwiseReference) {
    std::mt19937 rng(3);
    for (int n = 0; n < 300; ++n) {
        Bytes d(n);
        for (auto& b : d) b = static_cast<uint8_t>(rng());
        ASSERT_EQ(modbus_crc16(d.data(), d.size()), crc_bitwise(d)) << n;
    }
}

// ---------------------------------------------------------------- PDU
TEST(ModbusPdu, ReadHolding) {
    FakeBank bank;
    bank.holding[0x6B - 60] = 0x022B;  // any values: the spec example's, shifted into range
    bank.holding[0x6C - 60] = 0x0000;
    bank.holding[0x6D - 60] = 0x0064;
    EXPECT_EQ(pdu(bank, {0x03, 0x00, 0x6B - 60, 0x00, 0x03}), (Bytes{0x03, 0x06, 0x02, 0x2B, 0x00, 0x00, 0x00, 0x64}));
    ASSERT_EQ(bank.calls.size(), 1u);
    EXPECT_EQ(bank.calls[0].kind, 'h');
    EXPECT_EQ(bank.calls[0].addr, 0x6B - 60);
    EXPECT_EQ(bank.calls[0].count, 3);
}

TEST(ModbusPdu, ReadInput) {
    FakeBank bank;
    EXPECT_EQ(pdu(bank, {0x04, 0x00, 0x08, 0x00, 0x01}), (Bytes{0x04, 0x02, 0x10, 0x08}));
    EXPECT_EQ(bank.calls.at(0).kind, 'i');
}

TEST(ModbusPdu, ReadCountLimits) {
    FakeBank bank;
    for (uint8_t fn : {uint8_t{0x03}, uint8_t{0x04}}) {
        EXPECT_EQ(pdu(bank, {fn, 0, 0, 0, 0}), ex(fn, 3)) << "count 0";
        EXPECT_EQ(pdu(bank, {fn, 0, 0, 0, 126}), ex(fn, 3)) << "count 126";
        EXPECT_EQ(pdu(bank, {fn, 0, 0, 0xFF, 0xFF}), ex(fn, 3));
        EXPECT_TRUE(bank.calls.empty()) << "bank not asked for a bad quantity";
        // Address range passes 0xFFFF: exception 2 without asking the bank.
        EXPECT_EQ(pdu(bank, {fn, 0xFF, 0xFF, 0, 2}), ex(fn, 2));
        EXPECT_TRUE(bank.calls.empty());
        // Unknown to the bank: its exception 2 goes through.
        EXPECT_EQ(pdu(bank, {fn, 0x01, 0x00, 0, 1}), ex(fn, 2));
        bank.calls.clear();
    }
    FakeBank big;
    EXPECT_EQ(pdu(big, {0x03, 0, 0, 0, 125}), ex(0x03, 2));  // legal quantity, the fake has only 100
    const Bytes r2 = pdu(big, {0x04, 0, 0, 0, 50});
    ASSERT_EQ(r2.size(), 102u);
    EXPECT_EQ(r2[1], 100);
}

TEST(ModbusPdu, ReadOf125Registers) {
    struct Wide final : RegisterBank {
        uint8_t read_input(uint16_t, uint16_t, uint16_t*) override { return kMbIllegalFunction; }
        uint8_t read_holding(uint16_t a, uint16_t n, uint16_t* out) override {
            for (uint16_t i = 0; i < n; ++i) out[i] = static_cast<uint16_t>(a + i);
            return kMbOk;
        }
        uint8_t write_holding(uint16_t, uint16_t, const uint16_t*, bool) override { return kMbOk; }
    } wide;
    uint8_t resp[kMbMaxPduBytes];
    const uint8_t req[] = {0x03, 0xFF, 0x83, 0x00, 125};  // 0xFF83 + 125 = 0x10000: last legal range
    ASSERT_EQ(modbus_handle_pdu(req, sizeof req, false, wide, resp, sizeof resp), 252u);
    EXPECT_EQ(resp[1], 250);
    EXPECT_EQ(resp[250], 0xFF);  // register 0xFFFF is the last one
    EXPECT_EQ(resp[251], 0xFF);
    // A too small response buffer is refused outright.
    EXPECT_EQ(modbus_handle_pdu(req, sizeof req, false, wide, resp, 100), 0u);
}

TEST(ModbusPdu, BankExceptionsPassThroughAndUnknownCodesBecomeDeviceFailure) {
    FakeBank bank;
    for (uint8_t code : {uint8_t{1}, uint8_t{2}, uint8_t{3}, uint8_t{4}, uint8_t{6}}) {
        bank.forced = code;
        EXPECT_EQ(pdu(bank, {0x03, 0, 0, 0, 1}), ex(0x03, code));
        EXPECT_EQ(pdu(bank, {0x04, 0, 0, 0, 1}), ex(0x04, code));
        EXPECT_EQ(pdu(bank, {0x06, 0, 0, 0, 1}), ex(0x06, code));
        EXPECT_EQ(pdu(bank, {0x10, 0, 0, 0, 1, 2, 0, 1}), ex(0x10, code));
    }
    bank.forced = 0x42;
    EXPECT_EQ(pdu(bank, {0x03, 0, 0, 0, 1}), ex(0x03, 4));
}

TEST(ModbusPdu, WrongLengthIsIllegalDataValue) {
    FakeBank bank;
    EXPECT_EQ(pdu(bank, {0x03, 0, 0, 0}), ex(0x03, 3));
    EXPECT_EQ(pdu(bank, {0x04, 0, 0, 0, 1, 0}), ex(0x04, 3));
    EXPECT_EQ(pdu(bank, {0x06, 0, 1}), ex(0x06, 3));
    EXPECT_EQ(pdu(bank, {0x06, 0, 1, 0, 1, 0}), ex(0x06, 3));
    EXPECT_EQ(pdu(bank, {0x10, 0, 1, 0, 1}), ex(0x10, 3));
    EXPECT_EQ(pdu(bank, {0x08, 0}), ex(0x08, 3));
    EXPECT_TRUE(bank.calls.empty());
}

TEST(ModbusPdu, WriteSingle) {
    FakeBank bank;
    EXPECT_EQ(pdu(bank, {0x06, 0x00, 0x05, 0xAB, 0xCD}), (Bytes{0x06, 0x00, 0x05, 0xAB, 0xCD}));
    EXPECT_EQ(bank.holding[5], 0xABCD);
    ASSERT_EQ(bank.calls.size(), 1u);
    EXPECT_EQ(bank.calls[0].count, 1);
    EXPECT_FALSE(bank.calls[0].broadcast);
    EXPECT_EQ(pdu(bank, {0x06, 0x00, 50, 0x03, 0xE9}), ex(0x06, 3));  // 1001 refused by the bank
    EXPECT_EQ(pdu(bank, {0x06, 0x00, 60, 0, 1}), ex(0x06, 4));
    EXPECT_EQ(pdu(bank, {0x06, 0x01, 0x00, 0, 1}), ex(0x06, 2));
    EXPECT_EQ(pdu(bank, {0x06, 0xFF, 0xFF, 0, 1}), ex(0x06, 2));
}

TEST(ModbusPdu, WriteMultiple) {
    FakeBank bank;
    EXPECT_EQ(pdu(bank, {0x10, 0x00, 0x01, 0x00, 0x02, 0x04, 0x00, 0x0A, 0x01, 0x02}),
              (Bytes{0x10, 0x00, 0x01, 0x00, 0x02}));
    EXPECT_EQ(bank.holding[1], 0x000A);
    EXPECT_EQ(bank.holding[2], 0x0102);
    // All-or-nothing in the fake: 49..50 with 50 out of range changes neither.
    EXPECT_EQ(pdu(bank, {0x10, 0, 49, 0, 2, 4, 0, 7, 0xFF, 0xFF}), ex(0x10, 3));
    EXPECT_EQ(bank.holding[49], 0);
}

TEST(ModbusPdu, WriteMultipleQuantityAndByteCount) {
    FakeBank bank;
    EXPECT_EQ(pdu(bank, {0x10, 0, 0, 0, 0, 0}), ex(0x10, 3));  // count 0
    Bytes r124{0x10, 0, 0, 0, 124, 248};
    r124.resize(6 + 248, 0);
    EXPECT_EQ(pdu(bank, r124), ex(0x10, 3));                            // count 124
    EXPECT_EQ(pdu(bank, {0x10, 0, 0, 0, 2, 3, 0, 1, 0}), ex(0x10, 3));  // byte count != 2 * count
    EXPECT_EQ(pdu(bank, {0x10, 0, 0, 0, 2, 4, 0, 1, 0}), ex(0x10, 3));  // data shorter than byte count
    EXPECT_EQ(pdu(bank, {0x10, 0, 0, 0, 1, 2, 0, 1, 0}), ex(0x10, 3));  // trailing byte
    EXPECT_TRUE(bank.calls.empty());
    EXPECT_EQ(pdu(bank, {0x10, 0xFF, 0xFF, 0, 2, 4, 0, 1, 0, 2}), ex(0x10, 2));  // passes 0xFFFF
    EXPECT_TRUE(bank.calls.empty());
    // 123 registers: the largest write.
    Bytes r123{0x10, 0, 0, 0, 123, 246};
    r123.resize(6 + 246, 0);
    EXPECT_EQ(pdu(bank, r123), ex(0x10, 2));  // only 100 in the fake, but it reached the bank
    ASSERT_EQ(bank.calls.size(), 1u);
    EXPECT_EQ(bank.calls[0].count, 123);
}

TEST(ModbusPdu, DiagnosticsEcho) {
    FakeBank bank;
    EXPECT_EQ(pdu(bank, {0x08, 0x00, 0x00, 0xA5, 0x37}), (Bytes{0x08, 0x00, 0x00, 0xA5, 0x37}));
    EXPECT_EQ(pdu(bank, {0x08, 0x00, 0x00}), (Bytes{0x08, 0x00, 0x00}));
    EXPECT_EQ(pdu(bank, {0x08, 0x00, 0x01, 0x00, 0x00}), ex(0x08, 1));  // restart: not supported
    EXPECT_EQ(pdu(bank, {0x08, 0x00, 0x00}, true), Bytes{});
    EXPECT_TRUE(bank.calls.empty());
}

TEST(ModbusPdu, UnknownFunctions) {
    FakeBank bank;
    for (uint8_t fn : {uint8_t{0x00}, uint8_t{0x01}, uint8_t{0x02}, uint8_t{0x05}, uint8_t{0x0F}, uint8_t{0x17},
                       uint8_t{0x2B}, uint8_t{0x7F}, uint8_t{0x83}}) {
        EXPECT_EQ(pdu(bank, {fn, 0, 0, 0, 1}), ex(fn, 1)) << int(fn);
    }
    EXPECT_TRUE(bank.calls.empty());
    EXPECT_EQ(pdu(bank, {}), Bytes{});  // nothing at all: nothing to answer
}

TEST(ModbusPdu, BroadcastWritesExecuteSilently) {
    FakeBank bank;
    EXPECT_EQ(pdu(bank, {0x06, 0, 3, 0, 9}, true), Bytes{});
    EXPECT_EQ(bank.holding[3], 9);
    EXPECT_TRUE(bank.calls.at(0).broadcast);
    EXPECT_EQ(pdu(bank, {0x10, 0, 4, 0, 1, 2, 0, 8}, true), Bytes{});
    EXPECT_EQ(bank.holding[4], 8);
    EXPECT_TRUE(bank.calls.at(1).broadcast);
    // Errors are not answered either.
    EXPECT_EQ(pdu(bank, {0x06, 0, 50, 0xFF, 0xFF}, true), Bytes{});
    EXPECT_EQ(pdu(bank, {0x2B, 0x0E}, true), Bytes{});
    // Reads are not executed at all.
    bank.calls.clear();
    EXPECT_EQ(pdu(bank, {0x03, 0, 0, 0, 1}, true), Bytes{});
    EXPECT_EQ(pdu(bank, {0x04, 0, 0, 0, 1}, true), Bytes{});
    EXPECT_TRUE(bank.calls.empty());
}

// ---------------------------------------------------------------- RtuSlave
TEST(ModbusRtu, TimingConstants) {
    FakeBank bank;
    RtuSlave s;
    ASSERT_TRUE(s.configure(1, 9600, &bank));
    EXPECT_EQ(s.t35_us(), 4010u);  // 3.5 * 11 / 9600 = 4010.4 us
    EXPECT_EQ(s.t15_us(), 1719u);  // 1718.75
    EXPECT_EQ(s.char_us(), 1146u);
    ASSERT_TRUE(s.configure(1, 19200, &bank));
    EXPECT_EQ(s.t35_us(), 2005u);
    EXPECT_EQ(s.t15_us(), 859u);
    for (uint32_t baud : {38400u, 57600u, 115200u}) {
        ASSERT_TRUE(s.configure(1, baud, &bank));
        EXPECT_EQ(s.t35_us(), 1750u);
        EXPECT_EQ(s.t15_us(), 750u);
    }
    EXPECT_EQ(s.char_us(), 95u);
}

TEST(ModbusRtu, ConfigureRejectsBadArguments) {
    FakeBank bank;
    RtuSlave s;
    EXPECT_FALSE(s.configure(0, 9600, &bank));
    EXPECT_FALSE(s.configure(248, 9600, &bank));
    EXPECT_FALSE(s.configure(1, 0, &bank));
    EXPECT_FALSE(s.configure(1, 9600, nullptr));
    // A slave left unconfigured is deaf.
    const Bytes f = with_crc({0x00, 0x06, 0, 1, 0, 1});
    uint32_t t = 0;
    for (int i = 0; i < 3; ++i) s.poll(t += 5000);
    for (uint8_t b : f) s.on_byte(b, t += 100);
    s.poll(t += 5000);
    EXPECT_TRUE(bank.calls.empty());
    EXPECT_EQ(s.counters().frames_ok, 0u);
}

TEST(ModbusRtu, ReadHoldingRoundTrip) {
    Line l;
    l.bank.holding[0] = 0x1234;
    l.bank.holding[1] = 0xBEEF;
    const Bytes r = l.transact(with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x02}));
    EXPECT_EQ(r, with_crc({0x07, 0x03, 0x04, 0x12, 0x34, 0xBE, 0xEF}));
    EXPECT_EQ(l.slave.counters().frames_ok, 1u);
    EXPECT_EQ(l.slave.counters().responses_sent, 1u);
    EXPECT_EQ(l.slave.counters().exceptions_sent, 0u);
}

TEST(ModbusRtu, EachFunctionThroughTheFramer) {
    Line l;
    EXPECT_EQ(l.transact(with_crc({0x07, 0x04, 0x00, 0x02, 0x00, 0x01})), with_crc({0x07, 0x04, 0x02, 0x10, 0x02}));
    EXPECT_EQ(l.transact(with_crc({0x07, 0x06, 0x00, 0x09, 0x00, 0x2A})),
              with_crc({0x07, 0x06, 0x00, 0x09, 0x00, 0x2A}));
    EXPECT_EQ(l.bank.holding[9], 42);
    EXPECT_EQ(l.transact(with_crc({0x07, 0x10, 0x00, 0x0A, 0x00, 0x01, 0x02, 0x00, 0x2B})),
              with_crc({0x07, 0x10, 0x00, 0x0A, 0x00, 0x01}));
    EXPECT_EQ(l.bank.holding[10], 43);
    EXPECT_EQ(l.transact(with_crc({0x07, 0x08, 0x00, 0x00, 0x12, 0x34})),
              with_crc({0x07, 0x08, 0x00, 0x00, 0x12, 0x34}));
    EXPECT_EQ(l.transact(with_crc({0x07, 0x01, 0x00, 0x00, 0x00, 0x01})), with_crc({0x07, 0x81, 0x01}));
    EXPECT_EQ(l.transact(with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x00})), with_crc({0x07, 0x83, 0x03}));
    EXPECT_EQ(l.transact(with_crc({0x07, 0x03, 0x00, 0x64, 0x00, 0x01})), with_crc({0x07, 0x83, 0x02}));
    EXPECT_EQ(l.slave.counters().frames_ok, 7u);
    EXPECT_EQ(l.slave.counters().exceptions_sent, 3u);
    EXPECT_EQ(l.slave.counters().responses_sent, 7u);
}

TEST(ModbusRtu, BroadcastWriteHandledWithoutReply) {
    Line l;
    EXPECT_EQ(l.transact(with_crc({0x00, 0x06, 0x00, 0x03, 0x00, 0x05})), Bytes{});
    EXPECT_EQ(l.bank.holding[3], 5);
    EXPECT_TRUE(l.bank.calls.at(0).broadcast);
    EXPECT_EQ(l.transact(with_crc({0x00, 0x03, 0x00, 0x00, 0x00, 0x01})), Bytes{});
    EXPECT_EQ(l.bank.calls.size(), 1u);  // the broadcast read did nothing
    EXPECT_EQ(l.slave.counters().broadcasts, 2u);
    EXPECT_EQ(l.slave.counters().frames_ok, 2u);
    EXPECT_EQ(l.slave.counters().responses_sent, 0u);
    EXPECT_TRUE(l.de_log.empty());
}

TEST(ModbusRtu, OtherAddressIgnored) {
    Line l;
    EXPECT_EQ(l.transact(with_crc({0x08, 0x06, 0x00, 0x03, 0x00, 0x05})), Bytes{});
    EXPECT_EQ(l.transact(with_crc({0xF8, 0x06, 0x00, 0x03, 0x00, 0x05})), Bytes{});  // reserved range
    EXPECT_TRUE(l.bank.calls.empty());
    EXPECT_EQ(l.slave.counters().frames_other, 2u);
    EXPECT_EQ(l.slave.counters().frames_ok, 0u);
    EXPECT_TRUE(l.de_log.empty());
}

TEST(ModbusRtu, BadCrcIgnoredAndCounted) {
    Line l;
    Bytes f = with_crc({0x07, 0x06, 0x00, 0x03, 0x00, 0x05});
    f.back() ^= 0x01;
    EXPECT_EQ(l.transact(f), Bytes{});
    f = with_crc({0x07, 0x06, 0x00, 0x03, 0x00, 0x05});
    f[3] ^= 0x10;  // payload corrupted
    EXPECT_EQ(l.transact(f), Bytes{});
    EXPECT_TRUE(l.bank.calls.empty());
    EXPECT_EQ(l.slave.counters().crc_errors, 2u);
    EXPECT_EQ(l.slave.counters().frames_ok, 0u);
    // The line recovers at once.
    EXPECT_FALSE(l.transact(with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x01})).empty());
}

TEST(ModbusRtu, ShortFramesAreFramingErrors) {
    Line l;
    EXPECT_EQ(l.transact({0x07, 0x03, 0x00}), Bytes{});
    EXPECT_EQ(l.transact({0x07}), Bytes{});
    EXPECT_EQ(l.slave.counters().framing_errors, 2u);
    EXPECT_EQ(l.slave.counters().crc_errors, 0u);
}

TEST(ModbusRtu, BytesAt100usFormOneFrameAt115200) {
    Line l(115200);
    l.send(with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x01}), 100);
    l.silence(1750);
    EXPECT_EQ(l.take().size(), 7u);
    EXPECT_EQ(l.slave.counters().frames_ok, 1u);
    EXPECT_EQ(l.slave.counters().framing_errors, 0u);
}

TEST(ModbusRtu, GapOverT15MidFrameDiscards) {
    Line l(115200);
    const Bytes f = with_crc({0x07, 0x06, 0x00, 0x03, 0x00, 0x05});
    l.send(Bytes(f.begin(), f.begin() + 3), 100);
    l.slave.poll(l.now_us + 500);                 // polls in the gap change nothing
    l.send(Bytes(f.begin() + 3, f.end()), 1000);  // 1000 us apart: 905 us of silence > 750
    l.silence(1750);
    EXPECT_EQ(l.take(), Bytes{});
    EXPECT_TRUE(l.bank.calls.empty());
    EXPECT_EQ(l.slave.counters().framing_errors, 1u);
    EXPECT_EQ(l.slave.counters().crc_errors, 0u);
    // The next frame is fine.
    EXPECT_EQ(l.transact(f), f);
}

TEST(ModbusRtu, FrameCompletesOnlyAfterT35OfSilence) {
    Line l(115200);
    l.send(with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x01}));
    const uint32_t last = l.now_us;
    l.slave.poll(last + 1749);
    const uint8_t* data = nullptr;
    size_t len = 0;
    EXPECT_FALSE(l.slave.take_response(data, len));
    EXPECT_EQ(l.slave.counters().frames_ok, 0u);
    l.slave.poll(last + 1750);
    ASSERT_TRUE(l.slave.take_response(data, len));
    EXPECT_EQ(len, 7u);
}

TEST(ModbusRtu, SlowBaudTiming9600) {
    // At 9600 a character lasts 1146 us, so back-to-back bytes arrive 1146 us apart; the silence
    // between them may reach t1.5 = 1719 us.
    const Bytes f = with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x01});
    {
        Line l(9600);
        l.send(f, 1146 + 1719);
        const uint32_t last = l.now_us;
        l.slave.poll(last + 4009);
        EXPECT_EQ(l.slave.counters().frames_ok, 0u);
        l.slave.poll(last + 4010);
        EXPECT_EQ(l.slave.counters().frames_ok, 1u);
        EXPECT_EQ(l.take().size(), 7u);
    }
    {
        Line l(9600);
        l.send(Bytes(f.begin(), f.begin() + 4), 1146);
        l.send(Bytes(f.begin() + 4, f.end()), 1146 + 1720);  // one microsecond over t1.5
        l.silence(4010);
        EXPECT_EQ(l.take(), Bytes{});
        EXPECT_EQ(l.slave.counters().framing_errors, 1u);
    }
}

TEST(ModbusRtu, OverlongFrameDiscarded) {
    Line l;
    // Diagnostics echo with 250 data bytes: 256 bytes on the wire, the RTU maximum, accepted.
    Bytes f{0x07, 0x08, 0x00, 0x00};
    for (int i = 0; i < 250; ++i) f.push_back(static_cast<uint8_t>(i));
    f = with_crc(f);
    ASSERT_EQ(f.size(), 256u);
    EXPECT_EQ(l.transact(f), f);
    // One more byte: discarded, counted once.
    Bytes g{0x07, 0x08, 0x00, 0x00};
    for (int i = 0; i < 251; ++i) g.push_back(static_cast<uint8_t>(i));
    g = with_crc(g);
    Bytes longer = g;
    longer.insert(longer.end(), 40, 0x55);
    EXPECT_EQ(l.transact(g), Bytes{});
    EXPECT_EQ(l.transact(longer), Bytes{});
    EXPECT_EQ(l.slave.counters().overruns, 2u);
    EXPECT_EQ(l.slave.counters().crc_errors, 0u);
    EXPECT_EQ(l.transact(with_crc({0x07, 0x08, 0x00, 0x00})), with_crc({0x07, 0x08, 0x00, 0x00}));
}

TEST(ModbusRtu, WriteOf123RegistersFitsOneFrame) {
    Line l;
    Bytes f{0x07, 0x10, 0x00, 0x00, 0x00, 50, 100};
    for (int i = 0; i < 50; ++i) {
        f.push_back(0);
        f.push_back(static_cast<uint8_t>(i));
    }
    EXPECT_EQ(l.transact(with_crc(f)), with_crc({0x07, 0x10, 0x00, 0x00, 0x00, 50}));
    EXPECT_EQ(l.bank.holding[49], 49);
    Bytes g{0x07, 0x10, 0x00, 0x00, 0x00, 123, 246};
    g.resize(7 + 246, 0);
    g = with_crc(g);
    ASSERT_EQ(g.size(), 255u);
    EXPECT_EQ(l.transact(g), with_crc({0x07, 0x90, 0x02}));  // reached the bank (only 100 there)
    EXPECT_EQ(l.bank.calls.back().count, 123);
}

TEST(ModbusRtu, InitialStateNeedsSilenceFirst) {
    FakeBank bank;
    RtuSlave s;
    ASSERT_TRUE(s.configure(7, 115200, &bank));
    const Bytes f = with_crc({0x07, 0x06, 0x00, 0x01, 0x00, 0x01});
    uint32_t t = 50;
    // Booted in the middle of traffic: the first frame is not taken.
    for (uint8_t b : f) s.on_byte(b, t += 100);
    s.poll(t += 1750);  // now t3.5 of silence: idle
    EXPECT_TRUE(bank.calls.empty());
    for (uint8_t b : f) s.on_byte(b, t += 100);
    s.poll(t += 1750);
    EXPECT_EQ(bank.calls.size(), 1u);
}

TEST(ModbusRtu, DeHookTogglesAroundTransmission) {
    Line l;
    l.send(with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x01}));
    l.silence(1750);
    EXPECT_TRUE(l.de_log.empty()) << "DE stays off until the board takes the reply";
    const uint8_t* data = nullptr;
    size_t len = 0;
    ASSERT_TRUE(l.slave.take_response(data, len));
    EXPECT_TRUE(l.de);
    EXPECT_TRUE(l.slave.transmitting());
    EXPECT_FALSE(l.slave.take_response(data, len)) << "handed over once";
    // Our own echo while transmitting is ignored.
    for (size_t i = 0; i < len; ++i) l.slave.on_byte(data[i], l.now_us += 95);
    l.slave.on_tx_complete();
    EXPECT_FALSE(l.de);
    EXPECT_EQ(l.de_log, (std::vector<bool>{true, false}));
    l.slave.on_tx_complete();  // a spurious TC does not toggle DE again
    EXPECT_EQ(l.de_log.size(), 2u);
    l.silence(5000);
    EXPECT_EQ(l.slave.counters().crc_errors + l.slave.counters().framing_errors, 0u);
    EXPECT_EQ(l.transact(with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x01})).size(), 7u);
    EXPECT_EQ(l.de_log, (std::vector<bool>{true, false, true, false}));
}

TEST(ModbusRtu, DeWatchdogReleasesTheLine) {
    Line l;
    l.send(with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x01}));
    l.silence(1750);
    const uint8_t* data = nullptr;
    size_t len = 0;
    ASSERT_TRUE(l.slave.take_response(data, len));
    l.silence(1000);
    EXPECT_TRUE(l.de);
    l.silence(7 * 95 + 20000 + 1);  // TC interrupt lost
    EXPECT_FALSE(l.de);
    EXPECT_EQ(l.slave.counters().tx_timeouts, 1u);
    EXPECT_EQ(l.transact(with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x01})).size(), 7u);
}

TEST(ModbusRtu, StaleResponseDroppedWhenMasterMovesOn) {
    Line l;
    l.send(with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x01}));
    l.silence(1750);
    l.silence(50000);  // the board never took it; the master timed out and asks again
    const Bytes r = l.transact(with_crc({0x07, 0x03, 0x00, 0x01, 0x00, 0x01}));
    EXPECT_EQ(r, with_crc({0x07, 0x03, 0x02, 0x00, 0x00}));
    EXPECT_EQ(l.slave.counters().responses_dropped, 1u);
    EXPECT_EQ(l.slave.counters().responses_sent, 1u);
}

TEST(ModbusRtu, LatePollStillSeparatesFrames) {
    // The board missed the end of the first frame; the next byte after a long silence closes it.
    Line l;
    const Bytes w = with_crc({0x00, 0x06, 0x00, 0x02, 0x00, 0x07});  // broadcast: no reply to drop
    l.send(w);
    l.now_us += 5000;
    l.send(with_crc({0x07, 0x03, 0x00, 0x02, 0x00, 0x01}));
    l.silence(1750);
    EXPECT_EQ(l.take(), with_crc({0x07, 0x03, 0x02, 0x00, 0x07}));
    EXPECT_EQ(l.slave.counters().frames_ok, 2u);
}

TEST(ModbusRtu, UartErrorDiscardsFrame) {
    Line l;
    const Bytes f = with_crc({0x07, 0x06, 0x00, 0x01, 0x00, 0x01});
    l.send(Bytes(f.begin(), f.begin() + 4));
    l.slave.on_rx_error(l.now_us += 100);
    l.send(Bytes(f.begin() + 4, f.end()));
    l.silence(1750);
    EXPECT_EQ(l.take(), Bytes{});
    EXPECT_TRUE(l.bank.calls.empty());
    EXPECT_EQ(l.slave.counters().framing_errors, 1u);
    // A garbled first character also loses its frame.
    l.slave.on_rx_error(l.now_us += 100);
    l.send(f);
    l.silence(1750);
    EXPECT_EQ(l.take(), Bytes{});
    EXPECT_EQ(l.slave.counters().framing_errors, 2u);
    EXPECT_EQ(l.transact(f), f);
}

TEST(ModbusRtu, ClockWrapAndSlightlyNewerTimestamps) {
    Line l(115200, 0xFFFFF000u);  // the frame straddles the 32-bit microsecond wrap
    const Bytes f = with_crc({0x07, 0x03, 0x00, 0x00, 0x00, 0x01});
    l.send(Bytes(f.begin(), f.begin() + 4));
    // The main loop read the clock, then fed a byte the ISR stamped a little later: no time passed.
    l.slave.poll(l.now_us - 30);
    l.send(Bytes(f.begin() + 4, f.end()));
    l.slave.poll(l.now_us - 10);
    EXPECT_EQ(l.slave.counters().frames_ok, 0u);
    l.silence(1750);
    EXPECT_LT(l.now_us, 0x1000u);
    EXPECT_EQ(l.take().size(), 7u);
}
