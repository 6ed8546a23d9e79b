// libFuzzer target: arbitrary register words into every generated codec decoder and UnitClient's parsing (fake RtuLine).
//
// Input: [selector] [mode] then big-endian register words (or raw struct bytes).
//   selector % 26 <  23: decode block #sel from `mode` (0..127) words (exactly that many, heap-
//                        allocated, so ASan sees any read past n), or with mode bit 7 from a valid
//                        block's words patched by (index, word) pairs; accepted values must
//                        re-encode to the same words and decode again to the same encoding.
//   selector % 26 == 23: encode block #(length % 23) from raw struct bytes (NaN, huge doubles, ...);
//                        accepted structs must decode back and re-encode to the same words.
//   selector % 26 == 24: the four config blocks decoded, then config_crc over them.
//   selector % 26 == 25: a script of UnitClient calls over a fake RtuLine whose answers are the
//                        input's words (gateway/bus/src/unit_client.cpp compiled unchanged).
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <type_traits>
#include <vector>

#include "feeder/bus/rtu_line.hpp"
#include "feeder/bus/unit_client.hpp"
#include "feeder/proto/codec.hpp"

#define CHECK(c)                                                                                   \
    do {                                                                                           \
        if (!(c)) {                                                                                \
            fprintf(stderr, "fuzz_master_decode: invariant failed: %s (line %d)\n", #c, __LINE__); \
            abort();                                                                               \
        }                                                                                          \
    } while (0)

namespace p = feeder::proto;
namespace bus = feeder::bus;

namespace {

struct Reader {
    const uint8_t* d;
    size_t n;
    size_t pos = 0;
    size_t left() const { return n - pos; }
    uint8_t next() { return pos < n ? d[pos++] : 0; }
    uint16_t word() {
        const uint16_t hi = next();
        return static_cast<uint16_t>((hi << 8) | next());
    }
    uint32_t u32() {
        const uint32_t hi = word();
        return (hi << 16) | word();
    }
};

// Every block of the generated codec: name, struct, address and size constants.
#define FEEDER_BLOCKS(X)                                                                         \
    X(identify, Identify, kIdentifyAddress, kIdentifyWords)                                      \
    X(live_state, LiveState, kLiveStateAddress, kLiveStateWords)                                 \
    X(config_status, ConfigStatus, kConfigStatusAddress, kConfigStatusWords)                     \
    X(config_commit, ConfigCommit, kConfigCommitAddress, kConfigCommitWords)                     \
    X(config_unit, ConfigUnit, kConfigUnitAddress, kConfigUnitWords)                             \
    X(config_dose, ConfigDose, kConfigDoseAddress, kConfigDoseWords)                             \
    X(config_controller, ConfigController, kConfigControllerAddress, kConfigControllerWords)     \
    X(config_calibration, ConfigCalibration, kConfigCalibrationAddress, kConfigCalibrationWords) \
    X(dose_command, DoseCommand, kDoseCommandAddress, kDoseCommandWords)                         \
    X(dose_result, DoseResult, kDoseResultAddress, kDoseResultWords)                             \
    X(unit_control, UnitControl, kUnitControlAddress, kUnitControlWords)                         \
    X(journal_select, JournalSelect, kJournalSelectAddress, kJournalSelectWords)                 \
    X(journal_status, JournalStatus, kJournalStatusAddress, kJournalStatusWords)                 \
    X(journal_entry, JournalEntry, kJournalEntryAddress, kJournalEntryWords)                     \
    X(sample_control, SampleControl, kSampleControlAddress, kSampleControlWords)                 \
    X(sample_select, SampleSelect, kSampleSelectAddress, kSampleSelectWords)                     \
    X(sample_status, SampleStatus, kSampleStatusAddress, kSampleStatusWords)                     \
    X(sample_batch, SampleBatch, kSampleBatchAddress, kSampleBatchWords)                         \
    X(ident_profile, IdentProfile, kIdentProfileAddress, kIdentProfileWords)                     \
    X(ident_status, IdentStatus, kIdentStatusAddress, kIdentStatusWords)                         \
    X(learned, Learned, kLearnedAddress, kLearnedWords)                                          \
    X(broadcast_stop, BroadcastStop, kBroadcastStopAddress, kBroadcastStopWords)                 \
    X(broadcast_time, BroadcastTime, kBroadcastTimeAddress, kBroadcastTimeWords)

constexpr size_t kBlocks = 0
#define COUNT_BLOCK(name, T, A, N) +1
    FEEDER_BLOCKS(COUNT_BLOCK)
#undef COUNT_BLOCK
    ;
static_assert(kBlocks == 23, "a block was added to the schema: extend the selector comment");
constexpr size_t kTargets = kBlocks + 3;

// A refusal names a register of the block (or the block itself, for a short buffer).
void check_refusal(const p::CodecResult& r, uint16_t addr, size_t words, size_t n) {
    CHECK(r.field != nullptr);
    if (r.error == p::CodecError::kShort) {
        CHECK(n < words);
        CHECK(r.address == addr && r.field[0] == '\0');
    } else {
        CHECK(r.error == p::CodecError::kRange);
        CHECK(r.address >= addr && r.address < addr + words);
        CHECK(r.field[0] != '\0');
    }
}

// A valid struct per block, so patches on its encoding reach past the magic keys and the
// first range check (the generated defaults where they encode, else the fields fixed up).
template <class T>
T valid_block() {
    return T{};
}
template <>
p::Identify valid_block<p::Identify>() {
    p::Identify id;
    id.vendor = p::kVendorId;
    id.model = p::kModelId;
    id.protocol_version = p::kSchemaVersion;
    id.schema_hash = p::kSchemaHash;
    id.unit_id = 1;
    id.journal_capacity = 16;
    return id;
}
template <>
p::ConfigCommit valid_block<p::ConfigCommit>() {
    p::ConfigCommit c;
    c.command = p::config_command::kCommit;
    return c;
}
template <>
p::DoseCommand valid_block<p::DoseCommand>() {
    p::DoseCommand c;
    c.dose_id = 1;
    c.target_mg = 1000;
    return c;
}
template <>
p::UnitControl valid_block<p::UnitControl>() {
    p::UnitControl c;
    c.command = p::unit_command::kStop;
    return c;
}
template <>
p::SampleControl valid_block<p::SampleControl>() {
    p::SampleControl c;
    c.command = p::sample_command::kStart;
    return c;
}
template <>
p::BroadcastTime valid_block<p::BroadcastTime>() {
    p::BroadcastTime t;
    t.time_s = 1700000000u;
    return t;
}

template <class T>
using Dec = p::CodecResult (*)(const uint16_t*, size_t, T&);
template <class T>
using Enc = p::CodecResult (*)(const T&, uint16_t*, size_t);

// Decode n words; where accepted, the values are in range (encode applies the schema's checks
// and accepts them) and encode(decode(x)) == x word for word.
template <class T>
void fuzz_decode(Reader& r, Dec<T> dec, Enc<T> enc, uint16_t addr, size_t words) {
    const uint8_t mode = r.next();
    size_t n;
    std::vector<uint16_t> w;  // exactly n: a read past n is an ASan report
    if (mode & 0x80u) {
        // a valid block's words, then (index, word) patches: the accepting paths of every block
        n = words;
        w.assign(words, 0);
        CHECK(enc(valid_block<T>(), w.data(), words));
        while (r.left() >= 3) {
            const size_t at = r.next() % words;
            w[at] = r.word();
        }
    } else {
        n = mode;  // 0..127 words: below, at and past the block's size
        w.resize(n);
        for (size_t i = 0; i < n; ++i) w[i] = r.word();
    }
    T s;
    const p::CodecResult d = dec(w.data(), n, s);
    if (n < words) CHECK(!d && d.error == p::CodecError::kShort);
    if (!d) {
        check_refusal(d, addr, words, n);
        return;
    }
    std::vector<uint16_t> y(words, 0xDEADu);
    const p::CodecResult e = enc(s, y.data(), words);
    CHECK(e);  // decoded values are within the ranges encode enforces
    for (size_t i = 0; i < words; ++i) {
        if (y[i] != w[i]) {
            fprintf(stderr, "fuzz_master_decode: word %zu of block at 0x%04X: in 0x%04X, re-encoded 0x%04X\n", i, addr,
                    w[i], y[i]);
            CHECK(!"encode(decode(x)) != x");
        }
    }
    T s2;
    CHECK(dec(y.data(), words, s2));
    std::vector<uint16_t> z(words, 0xBEEFu);
    CHECK(enc(s2, z.data(), words));
    CHECK(z == y);
    // a short output buffer is refused, never written past (exactly-sized heap buffer)
    if (words > 1) {
        std::vector<uint16_t> shortbuf(words - 1);
        const p::CodecResult es = enc(s, shortbuf.data(), shortbuf.size());
        CHECK(!es && es.error == p::CodecError::kShort);
    }
}

// Struct from raw bytes (any double, float, integer): where encode accepts, decode accepts the
// words and re-encodes them identically.
template <class T>
void fuzz_encode(Reader& r, Dec<T> dec, Enc<T> enc, uint16_t addr, size_t words) {
    static_assert(std::is_trivially_copyable<T>::value, "raw-byte fill");
    T s;
    unsigned char raw[sizeof(T)] = {};
    for (size_t i = 0; i < sizeof raw; ++i) raw[i] = r.next();
    memcpy(&s, raw, sizeof s);
    std::vector<uint16_t> y(words, 0xDEADu);
    const p::CodecResult e = enc(s, y.data(), words);
    if (!e) {
        check_refusal(e, addr, words, words);
        return;
    }
    T s2;
    const p::CodecResult d = dec(y.data(), words, s2);
    CHECK(d);
    std::vector<uint16_t> z(words, 0xBEEFu);
    CHECK(enc(s2, z.data(), words));
    CHECK(z == y);
}

void fuzz_config_crc(Reader& r) {
    p::ConfigUnit u;
    p::ConfigDose d;
    p::ConfigController c;
    p::ConfigCalibration k;
    uint16_t w[p::kConfigControllerWords];
    auto fill = [&](size_t n) {
        for (size_t i = 0; i < n; ++i) w[i] = r.word();
    };
    const uint8_t defaults = r.next();  // bit i: keep block i's defaults instead of decoding
    if (!(defaults & 1u)) {
        fill(p::kConfigUnitWords);
        if (!p::decode_config_unit(w, p::kConfigUnitWords, u)) return;
    }
    if (!(defaults & 2u)) {
        fill(p::kConfigDoseWords);
        if (!p::decode_config_dose(w, p::kConfigDoseWords, d)) return;
    }
    if (!(defaults & 4u)) {
        fill(p::kConfigControllerWords);
        if (!p::decode_config_controller(w, p::kConfigControllerWords, c)) return;
    }
    if (!(defaults & 8u)) {
        fill(p::kConfigCalibrationWords);
        if (!p::decode_config_calibration(w, p::kConfigCalibrationWords, k)) return;
    }
    uint16_t crc1 = 0, crc2 = 0;
    const p::CodecResult res = p::config_crc(u, d, c, k, crc1);
    // the generated defaults and anything decoded are encodable: the CRC is always computable
    CHECK(res);
    CHECK(p::config_crc(u, d, c, k, crc2));
    CHECK(crc1 == crc2);
}

// ---- UnitClient over a fake line ----

struct FakeLine {
    Reader* r = nullptr;
    bool echo_select = false;    // answer the journal select with what was written (reaches deeper)
    bool good_identify = false;  // answer identify with a matching unit (reaches send_dose)
    uint16_t last_select = 0;
    uint32_t reads = 0;
    uint32_t writes = 0;
};
FakeLine g_fake;

void serve(int unit, uint16_t n, uint16_t* out) {
    CHECK(unit >= 1 && unit <= 247);
    CHECK(n >= 1 && n <= 125);  // what one FC 0x03 / 0x04 may ask for
    CHECK(out != nullptr);
    ++g_fake.reads;
    Reader& r = *g_fake.r;
    const uint8_t fate = r.next();
    if (r.left() < 2u * n || fate == 0xFFu) {
        if (fate == 0xFEu) throw bus::BusError(bus::BusErrorKind::kException, unit, 2, "fake: exception");
        throw bus::BusError(bus::BusErrorKind::kTimeout, unit, 0, "fake: timeout");
    }
    for (uint16_t i = 0; i < n; ++i) out[i] = r.word();
}

void check_encodes(const p::LiveState& s) {
    uint16_t w[p::kLiveStateWords];
    CHECK(p::encode_live_state(s, w, p::kLiveStateWords));
}
void check_encodes(const p::DoseResult& s) {
    uint16_t w[p::kDoseResultWords];
    CHECK(p::encode_dose_result(s, w, p::kDoseResultWords));
}
void check_encodes(const p::JournalStatus& s) {
    uint16_t w[p::kJournalStatusWords];
    CHECK(p::encode_journal_status(s, w, p::kJournalStatusWords));
}
void check_encodes(const p::JournalEntry& s) {
    uint16_t w[p::kJournalEntryWords];
    CHECK(p::encode_journal_entry(s, w, p::kJournalEntryWords));
}

void fuzz_unit_client(Reader& r) {
    bus::RtuLine line(bus::RtuLineOptions{});
    const uint8_t hdr = r.next();
    const int address = 1 + hdr % 247;
    g_fake = FakeLine{};
    g_fake.r = &r;
    const uint8_t fake_flags = r.next();
    g_fake.echo_select = (fake_flags & 1u) != 0;
    g_fake.good_identify = (fake_flags & 2u) != 0;
    bus::UnitClient unit(line, address);
    for (int ops = 0; r.left() > 0 && ops < 64; ++ops) {
        const uint8_t op = r.next();
        try {
            switch (op % 8u) {
                case 0: {
                    const p::Identify id = unit.read_identify();  // never DecodeError: refusal = incompatible
                    if (unit.compat() == bus::UnitClient::Compat::kCompatible) {
                        CHECK(p::check_identify(id, static_cast<uint16_t>(address)) == p::IdentifyCheck::kOk);
                        uint16_t w[p::kIdentifyWords];
                        CHECK(p::encode_identify(id, w, p::kIdentifyWords));
                        CHECK(unit.protocol_matches());
                    } else {
                        CHECK(unit.compat() == bus::UnitClient::Compat::kIncompatible);
                        CHECK(unit.identify_check() != p::IdentifyCheck::kOk);
                    }
                    if (unit.protocol_matches())
                        CHECK(id.vendor == p::kVendorId && id.protocol_version == p::kSchemaVersion);
                    CHECK(bus::to_string(unit.identify_check())[0] != '?');
                    break;
                }
                case 1: check_encodes(unit.read_live_state()); break;
                case 2: {
                    const p::DoseResult d = unit.read_dose_result();
                    check_encodes(d);
                    CHECK(bus::start_result_name(d.result)[0] != '?');
                    break;
                }
                case 3: {
                    const bus::JournalRead j = unit.read_journal(r.next());
                    check_encodes(j.status);
                    check_encodes(j.entry);
                    CHECK(bus::dose_status_name(j.entry.status)[0] != '?');
                    break;
                }
                case 4: {
                    const uint32_t dose_id = r.u32();
                    const uint32_t after = r.u32();
                    const uint32_t reads = g_fake.reads;
                    const bus::JournalLookup l = unit.find_in_journal(dose_id, after);
                    check_encodes(l.status);
                    // at most three passes over a journal of at most 64 entries
                    CHECK(g_fake.reads - reads <= 3u * 64u);
                    if (l.entry) {
                        CHECK(l.entry->dose_id == dose_id);
                        CHECK(!l.complete);
                        check_encodes(*l.entry);
                    } else if (l.complete) {
                        // proven absent: every sequence after `after` up to the newest was looked at
                        const uint64_t newest = l.status.newest_sequence;
                        if (l.status.count == 0) {
                            CHECK(after == 0);
                        } else {
                            CHECK(newest >= after);
                            CHECK(newest - after <= l.status.count);
                        }
                    }
                    break;
                }
                case 5: {
                    const bool compatible = unit.compat() == bus::UnitClient::Compat::kCompatible;
                    const uint32_t writes = g_fake.writes;
                    try {
                        const p::DoseResult d =
                            unit.send_dose(r.u32(), static_cast<int32_t>(r.u32()), r.next(), r.next());
                        CHECK(compatible);
                        check_encodes(d);
                    } catch (const bus::IncompatibleUnit&) {
                        CHECK(!compatible);
                        CHECK(g_fake.writes == writes);  // nothing was sent to it
                    }
                    break;
                }
                case 6: unit.stop(); break;
                case 7:
                    if (op & 8u)
                        bus::broadcast_stop_all(line);
                    else
                        bus::broadcast_time(line, r.u32());
                    break;
            }
        } catch (const bus::DecodeError& e) {
            CHECK(op % 8u != 0);  // identify handles a refusal itself
            CHECK(strstr(e.what(), "refused by the codec") != nullptr);
        } catch (const bus::BusError& e) {
            CHECK(e.kind() == bus::BusErrorKind::kTimeout || e.kind() == bus::BusErrorKind::kException ||
                  e.kind() == bus::BusErrorKind::kBadFrame);
        }
    }
}

}  // namespace

// The fake line: RtuLine's members, defined here instead of by rtu_line.cpp (libmodbus is not linked).
namespace feeder::bus {
RtuLine::RtuLine(RtuLineOptions opt) : opt_(std::move(opt)) {}
RtuLine::~RtuLine() = default;
void RtuLine::read_input(int unit, uint16_t addr, uint16_t n, uint16_t* out, int) {
    if (g_fake.good_identify && addr == p::kIdentifyAddress && n == p::kIdentifyWords) {
        p::Identify id = valid_block<p::Identify>();
        id.unit_id = static_cast<uint16_t>(unit);
        CHECK(p::encode_identify(id, out, n));
        ++g_fake.reads;
        return;
    }
    serve(unit, n, out);
}
void RtuLine::read_holding(int unit, uint16_t addr, uint16_t n, uint16_t* out, int) {
    serve(unit, n, out);
    if (g_fake.echo_select && addr == p::kJournalSelectAddress) out[0] = g_fake.last_select;
}
void RtuLine::write_multiple(int unit, uint16_t, uint16_t n, const uint16_t* values, int) {
    CHECK(unit >= 1 && unit <= 247 && n >= 1 && n <= 123 && values != nullptr);
    ++g_fake.writes;
}
void RtuLine::write_single(int unit, uint16_t addr, uint16_t value, int) {
    CHECK(unit >= 1 && unit <= 247);
    ++g_fake.writes;
    if (addr == p::kJournalSelectAddress) g_fake.last_select = value;
}
void RtuLine::broadcast_single(uint16_t addr, uint16_t value) {
    CHECK(addr == p::kBroadcastStopAddress && value == p::stop_all::kStop);
}
void RtuLine::broadcast_multiple(uint16_t addr, uint16_t n, const uint16_t* values) {
    CHECK(addr == p::kBroadcastTimeAddress && n == p::kBroadcastTimeWords && values != nullptr);
    CHECK(p::join32(values[0], values[1]) >= 1600000000u);
}
}  // namespace feeder::bus

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    Reader r{data, size};
    if (size == 0) return 0;
    const size_t sel = r.next() % kTargets;
    size_t i = 0;
    if (sel < kBlocks) {
#define DECODE_BLOCK(name, T, A, N) \
    if (i++ == sel) fuzz_decode<p::T>(r, p::decode_##name, p::encode_##name, p::A, p::N);
        FEEDER_BLOCKS(DECODE_BLOCK)
#undef DECODE_BLOCK
    } else if (sel == kBlocks) {
        const size_t which = r.next() % kBlocks;
#define ENCODE_BLOCK(name, T, A, N) \
    if (i++ == which) fuzz_encode<p::T>(r, p::decode_##name, p::encode_##name, p::A, p::N);
        FEEDER_BLOCKS(ENCODE_BLOCK)
#undef ENCODE_BLOCK
    } else if (sel == kBlocks + 1) {
        fuzz_config_crc(r);
    } else {
        fuzz_unit_client(r);
    }
    return 0;
}
