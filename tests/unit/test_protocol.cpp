// Generated protocol code against its schema: tables, hash, request checks, codec round trips, generator errors.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "feeder/control.hpp"
#include "feeder/dose.hpp"
#include "feeder/estimator.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/proto/codec.hpp"
#include "feeder/proto/registers.hpp"

namespace proto = feeder::proto;
using nlohmann::json;

namespace {

// ---- the schema, read here independently of the generator ----
int64_t as_int(const json& v) {
    if (v.is_string()) return std::stoll(v.get<std::string>(), nullptr, 0);
    return v.get<int64_t>();
}

struct Elem {  // one register, or one element of an array register
    std::string block, name, reg, type, access, table, unit, enum_name;
    uint16_t address = 0;
    int words = 1, count = 1, index = 0;
    double scale = 1.0;
    int64_t min_i = 0, max_i = 0;     // integer types
    double min_f = 0.0, max_f = 0.0;  // f32
};

const json& schema() {
    static const json doc = [] {
        std::ifstream f(FEEDER_PROTOCOL_SCHEMA);
        EXPECT_TRUE(f.good()) << FEEDER_PROTOCOL_SCHEMA;
        return json::parse(f);
    }();
    return doc;
}

int type_words(const std::string& t) { return (t == "u16" || t == "i16") ? 1 : 2; }
uint8_t type_code(const std::string& t) {
    static const std::map<std::string, uint8_t> m{
        {"u16", proto::kU16}, {"i16", proto::kI16}, {"u32", proto::kU32}, {"i32", proto::kI32}, {"f32", proto::kF32}};
    return m.at(t);
}
uint8_t access_code(const std::string& a) {
    return a == "R" ? proto::kRead : a == "W" ? proto::kWrite : proto::kReadWrite;
}

std::vector<Elem> elements() {
    std::vector<Elem> out;
    for (const auto& b : schema()["blocks"]) {
        for (const auto& r : b["registers"]) {
            Elem e;
            e.block = b["name"];
            e.reg = r["name"];
            e.type = r["type"];
            e.access = r["access"];
            e.table = b["table"];
            e.unit = r.value("unit", "");
            e.enum_name = r.value("enum", "");
            e.scale = r.value("scale", 1.0);
            e.words = type_words(e.type);
            e.count = r.value("count", 1);
            if (e.type == "f32") {
                e.min_f = r["min"].get<double>();
                e.max_f = r["max"].get<double>();
            } else {
                e.min_i = as_int(r["min"]);
                e.max_i = as_int(r["max"]);
            }
            const auto base = static_cast<uint16_t>(as_int(r["address"]));
            for (int i = 0; i < e.count; ++i) {
                Elem x = e;
                x.index = i;
                x.address = static_cast<uint16_t>(base + i * e.words);
                x.name = e.count > 1 ? e.reg + "[" + std::to_string(i) + "]" : e.reg;
                out.push_back(x);
            }
        }
    }
    return out;
}

const json* find_enum(const std::string& name) {
    for (const auto& e : schema()["enums"])
        if (e["name"] == name) return &e;
    return nullptr;
}

// ---- SHA-256 (FIPS 180-4), for the documented schema hash ----
std::array<uint8_t, 32> sha256(const std::string& msg) {
    static const uint32_t k[64] = {
        0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
        0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
        0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
        0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
        0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
        0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
        0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
        0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};
    uint32_t h[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    std::vector<uint8_t> m(msg.begin(), msg.end());
    const uint64_t bits = static_cast<uint64_t>(m.size()) * 8;
    m.push_back(0x80);
    while (m.size() % 64 != 56) m.push_back(0);
    for (int i = 7; i >= 0; --i) m.push_back(static_cast<uint8_t>(bits >> (8 * i)));
    auto rotr = [](uint32_t x, int n) { return (x >> n) | (x << (32 - n)); };
    for (size_t off = 0; off < m.size(); off += 64) {
        uint32_t w[64];
        for (int i = 0; i < 16; ++i)
            w[i] = (uint32_t(m[off + 4 * i]) << 24) | (uint32_t(m[off + 4 * i + 1]) << 16) |
                   (uint32_t(m[off + 4 * i + 2]) << 8) | uint32_t(m[off + 4 * i + 3]);
        for (int i = 16; i < 64; ++i) {
            const uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
            const uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
            w[i] = w[i - 16] + s0 + w[i - 7] + s1;
        }
        uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], hh = h[7];
        for (int i = 0; i < 64; ++i) {
            const uint32_t t1 = hh + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) + k[i] + w[i];
            const uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
            hh = g;
            g = f;
            f = e;
            e = d + t1;
            d = c;
            c = b;
            b = a;
            a = t1 + t2;
        }
        h[0] += a;
        h[1] += b;
        h[2] += c;
        h[3] += d;
        h[4] += e;
        h[5] += f;
        h[6] += g;
        h[7] += hh;
    }
    std::array<uint8_t, 32> out{};
    for (int i = 0; i < 8; ++i)
        for (int j = 0; j < 4; ++j) out[4 * i + j] = static_cast<uint8_t>(h[i] >> (24 - 8 * j));
    return out;
}

std::string g9(double x) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.9g", x);
    return buf;
}

// The canonical text of generate.py's docstring, rebuilt from the JSON.
std::string canonical() {
    struct Line {
        int table;
        int64_t addr;
        std::string text;
    };
    std::vector<Line> lines;
    for (const auto& b : schema()["blocks"]) {
        const std::string table = b["table"];
        for (const auto& r : b["registers"]) {
            const std::string type = r["type"];
            const std::string lo = type == "f32" ? g9(r["min"].get<double>()) : std::to_string(as_int(r["min"]));
            const std::string hi = type == "f32" ? g9(r["max"].get<double>()) : std::to_string(as_int(r["max"]));
            const std::string unit = r.value("unit", "");
            char addr[8];
            std::snprintf(addr, sizeof addr, "%04llx", static_cast<long long>(as_int(r["address"])));
            std::ostringstream s;
            s << table << ' ' << addr << ' ' << r["name"].get<std::string>() << ' ' << type << ' '
              << r.value("count", 1) << ' ' << r["access"].get<std::string>() << ' ' << g9(r.value("scale", 1.0)) << ' '
              << lo << ' ' << hi << ' ' << (unit.empty() ? "-" : unit) << '\n';
            lines.push_back({table == "input" ? 0 : 1, as_int(r["address"]), s.str()});
        }
    }
    std::sort(lines.begin(), lines.end(),
              [](const Line& a, const Line& b) { return a.table != b.table ? a.table < b.table : a.addr < b.addr; });
    std::string out;
    for (const auto& l : lines) out += l.text;
    std::vector<json> enums(schema()["enums"].begin(), schema()["enums"].end());
    std::sort(enums.begin(), enums.end(), [](const json& a, const json& b) { return a["name"] < b["name"]; });
    for (const auto& e : enums) {
        std::vector<std::pair<int64_t, std::string>> vals;
        for (const auto& v : e["values"]) vals.emplace_back(as_int(v["value"]), v["name"].get<std::string>());
        std::sort(vals.begin(), vals.end());
        for (const auto& [v, n] : vals)
            out += "enum " + e["name"].get<std::string>() + " " + e.value("kind", "values") + " " + std::to_string(v) +
                   " " + n + "\n";
    }
    return out;
}

const proto::RegisterInfo* lookup(const Elem& e) {
    return e.table == "input" ? proto::find_input(e.address) : proto::find_holding(e.address);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
TEST(ProtocolSchema, EveryRegisterIsInTheGeneratedTables) {
    const auto elems = elements();
    size_t inputs = 0, holdings = 0;
    for (const auto& e : elems) {
        SCOPED_TRACE(e.name);
        (e.table == "input" ? inputs : holdings)++;
        const proto::RegisterInfo* r = lookup(e);
        ASSERT_NE(r, nullptr);
        EXPECT_EQ(r->address, e.address);
        EXPECT_STREQ(r->name, e.name.c_str());
        EXPECT_EQ(r->words, e.words);
        EXPECT_EQ(r->type, type_code(e.type));
        EXPECT_EQ(r->access, access_code(e.access));
        EXPECT_EQ(r->table, e.table == "input" ? proto::kInput : proto::kHolding);
        EXPECT_STREQ(proto::kBlocks[r->block].name, e.block.c_str());
        EXPECT_STREQ(r->unit, e.unit.c_str());
        EXPECT_FLOAT_EQ(r->scale, static_cast<float>(e.scale));
        if (e.type == "f32") {
            EXPECT_EQ(proto::min_f(*r), static_cast<float>(e.min_f));
            EXPECT_EQ(proto::max_f(*r), static_cast<float>(e.max_f));
        } else {
            EXPECT_EQ(proto::min_raw(*r), e.min_i);
            EXPECT_EQ(proto::max_raw(*r), e.max_i);
        }
        EXPECT_EQ(r->enum_kind != 0, !e.enum_name.empty());
    }
    // and nothing else: the tables hold exactly the schema's registers
    EXPECT_EQ(proto::kInputRegisterCount, inputs);
    EXPECT_EQ(proto::kHoldingRegisterCount, holdings);
    EXPECT_EQ(proto::kSchemaVersion, as_int(schema()["version"]));
    EXPECT_EQ(proto::kBlockCount, schema()["blocks"].size());
}

TEST(ProtocolSchema, NoOverlapsAndBlocksHoldTheirRegisters) {
    auto sorted_disjoint = [](const proto::RegisterInfo* t, size_t n) {
        for (size_t i = 1; i < n; ++i)
            ASSERT_LE(t[i - 1].address + t[i - 1].words, t[i].address) << t[i - 1].name << " / " << t[i].name;
    };
    sorted_disjoint(proto::kInputRegisters, proto::kInputRegisterCount);
    sorted_disjoint(proto::kHoldingRegisters, proto::kHoldingRegisterCount);
    for (size_t i = 0; i < proto::kBlockCount; ++i) {
        const auto& a = proto::kBlocks[i];
        SCOPED_TRACE(a.name);
        EXPECT_LE(a.words, a.reserved);
        EXPECT_LE(a.words, (a.access & proto::kWrite) ? proto::kMaxWriteWords : proto::kMaxReadWords);
        for (size_t j = i + 1; j < proto::kBlockCount; ++j) {
            const auto& b = proto::kBlocks[j];
            if (a.table != b.table) continue;
            EXPECT_TRUE(a.first + a.reserved <= b.first || b.first + b.reserved <= a.first) << b.name;
        }
        // one request reads a whole block: contiguous registers from first to first + words
        EXPECT_EQ(proto::check_read(a.table, a.first, a.words), proto::kExNone);
    }
    for (const auto& e : elements()) {
        const auto& b = proto::kBlocks[lookup(e)->block];
        EXPECT_GE(e.address, b.first) << e.name;
        EXPECT_LE(e.address + e.words, b.first + b.words) << e.name;
    }
}

// "remote": the blocks the bridge's register tunnel reaches are the schema's, in kBlocks' flags and in
// kRemoteBlocks; a dose never goes through the tunnel, a broadcast never does.
TEST(ProtocolSchema, RemoteBlocksAreTheSchemasAndNeverTheDoseCommand) {
    std::vector<std::string> remote;
    size_t i = 0;
    for (const auto& b : schema()["blocks"]) {
        SCOPED_TRACE(b["name"].get<std::string>());
        ASSERT_LT(i, proto::kBlockCount);
        const bool flagged = (proto::kBlocks[i].flags & proto::kRemote) != 0;
        EXPECT_EQ(flagged, b.value("remote", false));
        if (flagged) remote.push_back(proto::kBlocks[i].name);
        ++i;
    }
    ASSERT_EQ(proto::kRemoteBlockCount, remote.size());
    for (size_t k = 0; k < proto::kRemoteBlockCount; ++k)
        EXPECT_EQ(proto::kBlocks[proto::kRemoteBlocks[k]].name, remote[k]);
    EXPECT_EQ(proto::kBlocks[proto::kBlockDoseCommand].flags & proto::kRemote, 0);
    EXPECT_EQ(proto::kBlocks[proto::kBlockBroadcastStop].flags & proto::kRemote, 0);
    EXPECT_EQ(proto::kBlocks[proto::kBlockJournalEntry].flags & proto::kRemote, 0);
    // what commissioning needs: identify, the configuration with its commit, the recorder's control
    for (uint8_t b : {proto::kBlockIdentify, proto::kBlockConfigStatus, proto::kBlockConfigCommit,
                      proto::kBlockConfigCalibration, proto::kBlockSampleControl, proto::kBlockSampleSelect})
        EXPECT_NE(proto::kBlocks[b].flags & proto::kRemote, 0) << proto::kBlocks[b].name;
}

TEST(ProtocolSchema, HashIsTheDocumentedSha256OfTheCanonicalList) {
    const auto d = sha256(canonical());
    const uint32_t h = (uint32_t(d[0]) << 24) | (uint32_t(d[1]) << 16) | (uint32_t(d[2]) << 8) | d[3];
    // fails when the schema changed and the generated header did not (or the definition drifted)
    EXPECT_EQ(h, proto::kSchemaHash) << std::hex << h << " vs " << proto::kSchemaHash;
    // the SHA-256 itself, on the FIPS 180-2 "abc" vector
    const auto abc = sha256("abc");
    EXPECT_EQ(abc[0], 0xba);
    EXPECT_EQ(abc[31], 0xad);
}

TEST(ProtocolSchema, EnumerationsAndCapacitiesMatchTheFirmware) {
    using namespace feeder;
    EXPECT_EQ(proto::dose_state::kIdle, uint16_t(DoseState::kIdle));
    EXPECT_EQ(proto::dose_state::kFill, uint16_t(DoseState::kFill));
    EXPECT_EQ(proto::dose_state::kRecover, uint16_t(DoseState::kRecover));
    EXPECT_EQ(proto::dose_status::kDelivered, uint16_t(DoseStatus::kDelivered));
    EXPECT_EQ(proto::dose_status::kFailed, uint16_t(DoseStatus::kFailed));
    EXPECT_EQ(proto::fault_code::kMotorStall, uint16_t(FaultCode::kMotorStall));
    EXPECT_EQ(proto::fault_code::kReset, uint16_t(FaultCode::kReset));
    EXPECT_EQ(proto::fault_code::kOverfill, uint16_t(FaultCode::kOverfill));
    EXPECT_EQ(proto::fault_bits::kOverfill, 1u << uint16_t(FaultCode::kOverfill));
    EXPECT_EQ(proto::controller::kP, uint16_t(ControllerKind::kP));
    EXPECT_EQ(proto::controller::kFuzzy, uint16_t(ControllerKind::kFuzzy));
    EXPECT_EQ(proto::controller::kStr, uint16_t(ControllerKind::kStr));
    EXPECT_EQ(proto::pipeline::kPaper, uint16_t(Pipeline::kPaper));
    EXPECT_EQ(proto::pipeline::kBest, uint16_t(Pipeline::kBest));
    EXPECT_EQ(proto::start_result::kDuplicate, uint16_t(StartResult::kDuplicate));
    EXPECT_EQ(proto::start_result::kNotReady, uint16_t(StartResult::kNotReady));
    EXPECT_EQ(proto::kJournalCapacity, uint32_t(Journal::kCapacity));
    EXPECT_EQ(proto::kRegPaperCCount, kPaperCoeffs);
    EXPECT_EQ(proto::kRegBestPCount, kBestCoeffs);
    EXPECT_EQ(proto::kRegFuzzyInCenterGCount, kFuzzySets);
    EXPECT_EQ(proto::kExIllegalFunction, kMbIllegalFunction);
    EXPECT_EQ(proto::kExIllegalDataAddress, kMbIllegalDataAddress);
    EXPECT_EQ(proto::kExIllegalDataValue, kMbIllegalDataValue);
    EXPECT_EQ(proto::kExServerDeviceBusy, kMbServerBusy);
    EXPECT_EQ(proto::kMaxReadWords, kMbMaxReadCount);
    EXPECT_EQ(proto::kMaxWriteWords, kMbMaxWriteCount);
}

TEST(ProtocolTables, LookupsAndRequestChecks) {
    EXPECT_EQ(proto::kRegDoseId, proto::find_input(proto::kRegDoseId)->address);
    EXPECT_EQ(proto::find_input(proto::kRegMassFilteredMg + 1), nullptr);  // second word of an i32
    EXPECT_EQ(proto::covering_input(proto::kRegMassFilteredMg + 1)->address, proto::kRegMassFilteredMg);
    EXPECT_EQ(proto::find_holding(0x0FFF), nullptr);
    EXPECT_EQ(proto::find_holding(proto::kRegPaperC + 2)->address, proto::kRegPaperC + 2);
    EXPECT_STREQ(proto::find_holding(proto::kRegPaperC + 2)->name, "paper_c[1]");

    using proto::kHolding;
    using proto::kInput;
    EXPECT_EQ(proto::check_read(kInput, proto::kIdentifyAddress, proto::kIdentifyWords), proto::kExNone);
    EXPECT_EQ(proto::check_read(kInput, proto::kLiveStateAddress, proto::kLiveStateWords), proto::kExNone);
    EXPECT_EQ(proto::check_read(kInput, proto::kRegMassFilteredMg + 1, 1), proto::kExIllegalDataAddress);
    EXPECT_EQ(proto::check_read(kInput, proto::kRegMassFilteredMg, 1), proto::kExIllegalDataAddress);  // half
    EXPECT_EQ(proto::check_read(kInput, proto::kLiveStateAddress, proto::kLiveStateWords + 1),
              proto::kExIllegalDataAddress);
    EXPECT_EQ(proto::check_read(kHolding, proto::kLiveStateAddress, 1), proto::kExIllegalDataAddress);  // wrong table
    EXPECT_EQ(proto::check_read(kInput, 0, 0), proto::kExIllegalDataAddress);
    EXPECT_EQ(proto::check_read(kInput, 0, 126), proto::kExIllegalDataAddress);
    // journal window and status, entry: one read across adjacent blocks
    EXPECT_EQ(proto::check_read(kHolding, proto::kJournalSelectAddress,
                                proto::kJournalSelectWords + proto::kJournalStatusWords + proto::kJournalEntryWords),
              proto::kExNone);

    // dose command: whole block or nothing
    EXPECT_EQ(proto::check_write(proto::kDoseCommandAddress, proto::kDoseCommandWords), proto::kExNone);
    EXPECT_EQ(proto::check_write(proto::kDoseCommandAddress, proto::kDoseCommandWords - 1),
              proto::kExIllegalDataAddress);
    EXPECT_EQ(proto::check_write(proto::kRegCmdCommit, 1), proto::kExIllegalDataAddress);  // FC 0x06 of the key alone
    EXPECT_EQ(proto::check_write(proto::kRegCmdTargetMg, 5), proto::kExIllegalDataAddress);
    // 32-bit values whole; read-only refused; staged config writable in part
    EXPECT_EQ(proto::check_write(proto::kRegMaxDoseMg, 1), proto::kExIllegalDataAddress);
    EXPECT_EQ(proto::check_write(proto::kRegMaxDoseMg, 2), proto::kExNone);
    EXPECT_EQ(proto::check_write(proto::kRegCfgState, 1), proto::kExIllegalDataAddress);
    EXPECT_EQ(proto::check_write(proto::kRegJrnSequence, 2), proto::kExIllegalDataAddress);
    EXPECT_EQ(proto::check_write(proto::kRegModbusAddress, 1), proto::kExNone);
    EXPECT_EQ(proto::check_write(proto::kConfigCommitAddress, 1), proto::kExIllegalDataAddress);  // CRC alone
    EXPECT_EQ(proto::check_write(proto::kConfigCommitAddress, 2), proto::kExNone);
    EXPECT_EQ(proto::check_write(proto::kConfigCalibrationAddress, proto::kConfigCalibrationWords), proto::kExNone);
    // broadcast only to its blocks
    EXPECT_TRUE(proto::broadcast_allowed(proto::kRegBcStopAll));
    EXPECT_TRUE(proto::broadcast_allowed(proto::kRegBcTimeS));
    EXPECT_FALSE(proto::broadcast_allowed(proto::kRegCmdDoseId));
    EXPECT_FALSE(proto::broadcast_allowed(proto::kRegUnitCommand));

    // values: range, enumeration membership, NaN
    const auto* ctrl = proto::find_holding(proto::kRegCmdController);
    uint16_t w[2] = {2, 0};
    EXPECT_TRUE(proto::valid_value(*ctrl, w));
    w[0] = 3;
    EXPECT_FALSE(proto::valid_value(*ctrl, w));
    const auto* cmd = proto::find_holding(proto::kRegUnitCommand);
    w[0] = proto::unit_command::kStop;
    EXPECT_TRUE(proto::valid_value(*cmd, w));
    w[0] = proto::unit_command::kStop - 1;  // inside min..max, not a key
    EXPECT_FALSE(proto::valid_value(*cmd, w));
    const auto* lam = proto::find_holding(proto::kRegStrLambda);
    const uint32_t nan = proto::f32_to_bits(std::numeric_limits<float>::quiet_NaN());
    uint16_t f[2] = {proto::high16(nan), proto::low16(nan)};
    EXPECT_FALSE(proto::valid_value(*lam, f));
    const uint32_t ok = proto::f32_to_bits(0.98f);
    f[0] = proto::high16(ok);
    f[1] = proto::low16(ok);
    EXPECT_TRUE(proto::valid_value(*lam, f));
}

// ---- codec: every block, generically from the schema, plus targeted refusals ----
namespace {

struct BlockCodec {
    const char* name;
    // decode then encode the words; returns the decode result (encode must then reproduce them)
    std::function<proto::CodecResult(const uint16_t*, size_t, std::vector<uint16_t>&)> roundtrip;
};

template <typename T>
BlockCodec codec(const char* name, proto::CodecResult (*dec)(const uint16_t*, size_t, T&),
                 proto::CodecResult (*enc)(const T&, uint16_t*, size_t)) {
    return {name, [dec, enc](const uint16_t* w, size_t n, std::vector<uint16_t>& back) {
                T v{};
                const proto::CodecResult r = dec(w, n, v);
                if (!r) return r;
                back.assign(n, 0);
                return enc(v, back.data(), back.size());
            }};
}

#define FEEDER_BLOCK(b) codec(#b, &proto::decode_##b, &proto::encode_##b)
std::vector<BlockCodec> all_codecs() {
    return {FEEDER_BLOCK(identify),          FEEDER_BLOCK(live_state),         FEEDER_BLOCK(config_status),
            FEEDER_BLOCK(config_commit),     FEEDER_BLOCK(config_unit),        FEEDER_BLOCK(config_dose),
            FEEDER_BLOCK(config_controller), FEEDER_BLOCK(config_calibration), FEEDER_BLOCK(dose_command),
            FEEDER_BLOCK(dose_result),       FEEDER_BLOCK(unit_control),       FEEDER_BLOCK(journal_select),
            FEEDER_BLOCK(journal_status),    FEEDER_BLOCK(journal_entry),      FEEDER_BLOCK(sample_control),
            FEEDER_BLOCK(sample_select),     FEEDER_BLOCK(sample_status),      FEEDER_BLOCK(sample_batch),
            FEEDER_BLOCK(ident_profile),     FEEDER_BLOCK(ident_status),       FEEDER_BLOCK(learned),
            FEEDER_BLOCK(broadcast_stop),    FEEDER_BLOCK(broadcast_time)};
}
#undef FEEDER_BLOCK

void put_raw(const Elem& e, uint16_t* w, int64_t raw) {
    const auto u = static_cast<uint32_t>(raw);
    if (e.words == 1)
        w[0] = static_cast<uint16_t>(u);
    else {
        w[0] = static_cast<uint16_t>(u >> 16);
        w[1] = static_cast<uint16_t>(u);
    }
}
void put_f32(uint16_t* w, float f) {
    const uint32_t b = proto::f32_to_bits(f);
    w[0] = proto::high16(b);
    w[1] = proto::low16(b);
}

// A legal value for element e; variant 0 = low end, 1 = high end, 2 = middle (or enum values).
void put_valid(const Elem& e, uint16_t* w, int variant) {
    if (e.type == "f32") {
        const double v = variant == 0 ? e.min_f : variant == 1 ? e.max_f : 0.5 * (e.min_f + e.max_f);
        put_f32(w, static_cast<float>(v));
        return;
    }
    if (!e.enum_name.empty()) {
        const json& en = *find_enum(e.enum_name);
        const auto& vals = en["values"];
        if (en.value("kind", "values") == "bits") {
            int64_t mask = 0;
            for (const auto& v : vals) mask |= int64_t(1) << as_int(v["value"]);
            put_raw(e, w, variant == 0 ? 0 : variant == 1 ? mask : (int64_t(1) << as_int(vals[0]["value"])));
        } else {
            put_raw(e, w, as_int(vals[std::min<size_t>(variant, vals.size() - 1)]["value"]));
        }
        return;
    }
    put_raw(e, w, variant == 0 ? e.min_i : variant == 1 ? e.max_i : e.min_i + (e.max_i - e.min_i) / 2);
}

std::vector<Elem> block_elems(const std::string& block) {
    std::vector<Elem> out;
    for (const auto& e : elements())
        if (e.block == block) out.push_back(e);
    return out;
}

}  // namespace

TEST(ProtocolCodec, EveryBlockRoundTripsAtItsLimits) {
    const auto codecs = all_codecs();
    ASSERT_EQ(codecs.size(), proto::kBlockCount) << "a block was added: list it in all_codecs()";
    for (size_t bi = 0; bi < codecs.size(); ++bi) {
        const auto& b = proto::kBlocks[bi];
        ASSERT_STREQ(codecs[bi].name, b.name);
        const auto elems = block_elems(b.name);
        for (int variant = 0; variant < 3; ++variant) {
            SCOPED_TRACE(std::string(b.name) + " variant " + std::to_string(variant));
            std::vector<uint16_t> w(b.words, 0), back;
            for (const auto& e : elems) put_valid(e, &w[e.address - b.first], variant);
            const proto::CodecResult r = codecs[bi].roundtrip(w.data(), w.size(), back);
            ASSERT_TRUE(r) << r.field;
            EXPECT_EQ(back, w);
            // a short buffer is refused, not read past
            std::vector<uint16_t> tmp;
            EXPECT_EQ(codecs[bi].roundtrip(w.data(), w.size() - 1, tmp).error, proto::CodecError::kShort);
        }
    }
}

TEST(ProtocolCodec, DecodeRefusesEveryOutOfRangeRegister) {
    const auto codecs = all_codecs();
    int refused = 0;
    for (size_t bi = 0; bi < codecs.size(); ++bi) {
        const auto& b = proto::kBlocks[bi];
        const auto elems = block_elems(b.name);
        std::vector<uint16_t> good(b.words, 0);
        for (const auto& e : elems) put_valid(e, &good[e.address - b.first], 2);
        for (const auto& e : elems) {
            SCOPED_TRACE(e.name);
            std::vector<uint16_t> w = good, back;
            uint16_t* p = &w[e.address - b.first];
            if (e.type == "f32") {
                put_f32(p, std::numeric_limits<float>::quiet_NaN());
            } else {
                const int64_t tmin = e.type == "u16" || e.type == "u32" ? 0 : e.type == "i16" ? -32768 : INT32_MIN;
                const int64_t tmax = e.type == "u16"   ? 65535
                                     : e.type == "i16" ? 32767
                                     : e.type == "u32" ? 0xFFFFFFFFll
                                                       : INT32_MAX;
                if (e.max_i < tmax)
                    put_raw(e, p, e.max_i + 1);
                else if (e.min_i > tmin)
                    put_raw(e, p, e.min_i - 1);
                else
                    continue;  // the whole type is legal
            }
            const proto::CodecResult r = codecs[bi].roundtrip(w.data(), w.size(), back);
            EXPECT_EQ(r.error, proto::CodecError::kRange);
            EXPECT_EQ(r.address, e.address);
            ++refused;
        }
    }
    EXPECT_GT(refused, 80);
}

TEST(ProtocolCodec, DoseCommandEncodesAndRefusesBadValues) {
    proto::DoseCommand c;
    c.dose_id = 0xDEADBEEF;
    c.target_mg = 12345;
    c.controller = proto::controller::kStr;
    c.flags = static_cast<uint16_t>(proto::dose_flags::kAutoRelease);
    EXPECT_EQ(c.commit, proto::dose_commit::kStart);  // the key is the default
    uint16_t w[proto::kDoseCommandWords];
    ASSERT_TRUE(proto::encode_dose_command(c, w, proto::kDoseCommandWords));
    // high word first
    EXPECT_EQ(w[0], 0xDEAD);
    EXPECT_EQ(w[1], 0xBEEF);
    EXPECT_EQ(w[2], 0x0000);
    EXPECT_EQ(w[3], 12345);
    EXPECT_EQ(w[4], 2);
    EXPECT_EQ(w[6], 0x444F);
    proto::DoseCommand d;
    ASSERT_TRUE(proto::decode_dose_command(w, proto::kDoseCommandWords, d));
    EXPECT_EQ(d.dose_id, c.dose_id);
    EXPECT_EQ(d.target_mg, c.target_mg);
    // every word the slave will check, with the generated table
    for (uint16_t a = proto::kDoseCommandAddress; a < proto::kDoseCommandAddress + proto::kDoseCommandWords;) {
        const auto* r = proto::find_holding(a);
        ASSERT_NE(r, nullptr);
        EXPECT_TRUE(proto::valid_value(*r, &w[a - proto::kDoseCommandAddress])) << r->name;
        a = static_cast<uint16_t>(a + r->words);
    }

    auto refused = [&](proto::DoseCommand x, const char* field) {
        const proto::CodecResult r = proto::encode_dose_command(x, w, proto::kDoseCommandWords);
        EXPECT_EQ(r.error, proto::CodecError::kRange) << field;
        EXPECT_STREQ(r.field, field);
    };
    proto::DoseCommand x = c;
    x.target_mg = 0;
    refused(x, "cmd_target_mg");
    x = c;
    x.target_mg = 50000001;
    refused(x, "cmd_target_mg");
    x = c;
    x.dose_id = 0;
    refused(x, "cmd_dose_id");
    x = c;
    x.controller = 3;
    refused(x, "cmd_controller");
    x = c;
    x.flags = 2;
    refused(x, "cmd_flags");
    x = c;
    x.commit = 0;
    refused(x, "cmd_commit");
    EXPECT_EQ(proto::encode_dose_command(c, w, proto::kDoseCommandWords - 1).error, proto::CodecError::kShort);
}

TEST(ProtocolCodec, LiveStateScaledValues) {
    proto::LiveState s;
    s.mode = proto::unit_mode::kDosing;
    s.dose_state = proto::dose_state::kFill;
    s.fault_bits = static_cast<uint16_t>(proto::fault_bits::kNoFlow | proto::fault_bits::kTimeUnsynced);
    s.mass_filtered_mg = -1500;
    s.duty = 42.37;     // %
    s.pitch = -0.2618;  // rad
    s.roll = 3.1416;
    s.dose_progress = 100.0;
    s.encoder_counts = 0xFFFFFFF0u;
    s.hopper_mg = -1;
    uint16_t w[proto::kLiveStateWords];
    ASSERT_TRUE(proto::encode_live_state(s, w, proto::kLiveStateWords));
    EXPECT_EQ(w[proto::kRegDuty - proto::kLiveStateAddress], 4237);
    EXPECT_EQ(static_cast<int16_t>(w[proto::kRegPitch - proto::kLiveStateAddress]), -2618);
    proto::LiveState d;
    ASSERT_TRUE(proto::decode_live_state(w, proto::kLiveStateWords, d));
    EXPECT_NEAR(d.duty, 42.37, 1e-9);
    EXPECT_NEAR(d.pitch, -0.2618, 1e-9);
    EXPECT_EQ(d.mass_filtered_mg, -1500);
    EXPECT_EQ(d.encoder_counts, 0xFFFFFFF0u);
    EXPECT_EQ(d.fault_bits, s.fault_bits);

    proto::LiveState bad = s;
    bad.pitch = 3.2;  // beyond pi
    EXPECT_STREQ(proto::encode_live_state(bad, w, proto::kLiveStateWords).field, "pitch");
    bad = s;
    bad.duty = 100.01;
    EXPECT_STREQ(proto::encode_live_state(bad, w, proto::kLiveStateWords).field, "duty");
    bad = s;
    bad.duty = std::nan("");
    EXPECT_STREQ(proto::encode_live_state(bad, w, proto::kLiveStateWords).field, "duty");
    bad = s;
    bad.fault_bits = 1;  // bit 0 is no fault
    EXPECT_STREQ(proto::encode_live_state(bad, w, proto::kLiveStateWords).field, "fault_bits");
    bad = s;
    bad.dose_state = 7;
    EXPECT_STREQ(proto::encode_live_state(bad, w, proto::kLiveStateWords).field, "dose_state");
}

TEST(ProtocolCodec, ConfigurationDefaultsEncodeAndTheCommitCrcChainsTheStagedBlocks) {
    // defaults come from the schema and are the firmware's defaults
    proto::ConfigUnit unit;
    proto::ConfigDose dose;
    proto::ConfigController ctrl;
    proto::ConfigCalibration cal;
    const feeder::DoseConfig dc{};
    const feeder::EstimatorConfig ec{};
    EXPECT_EQ(unit.max_dose_mg, static_cast<int32_t>(dc.max_dose_g * 1000.0f));
    EXPECT_EQ(unit.tray_capacity_mg, static_cast<int32_t>(dc.tray_capacity_g * 1000.0f));
    EXPECT_EQ(unit.max_topups, dc.max_topups);
    EXPECT_FLOAT_EQ(dose.after_s, dc.after_s);
    EXPECT_FLOAT_EQ(dose.dribble, dc.dribble);
    EXPECT_EQ(cal.fir_taps, ec.fir_taps);
    EXPECT_EQ(cal.flow_delay_ticks, ec.flow_delay_ticks);
    EXPECT_FLOAT_EQ(ctrl.str_lambda, feeder::StrParams{}.lambda);
    EXPECT_EQ(ctrl.str_min_ticks, feeder::StrParams{}.min_ticks);
    EXPECT_EQ(ctrl.fuzzy_resolution, feeder::FuzzySystem{}.resolution);

    // a calibration set: every coefficient through the wire and back
    for (int i = 0; i < feeder::kPaperCoeffs; ++i) cal.paper_c[i] = 0.5f * float(i) - 1.25e-3f;
    for (int i = 0; i < feeder::kBestCoeffs; ++i) cal.best_p[i] = -3.0e5f + 12345.678f * float(i);
    cal.lin_counts_per_g = 421.5f;
    cal.lin_offset_counts = -81234.0f;
    uint16_t w[proto::kConfigCalibrationWords];
    ASSERT_TRUE(proto::encode_config_calibration(cal, w, proto::kConfigCalibrationWords));
    proto::ConfigCalibration back;
    ASSERT_TRUE(proto::decode_config_calibration(w, proto::kConfigCalibrationWords, back));
    // bit for bit, as the registers carry them
    EXPECT_EQ(std::memcmp(back.best_p.data(), cal.best_p.data(),  // NOLINT(bugprone-suspicious-memory-comparison)
                          sizeof(float) * feeder::kBestCoeffs),
              0);
    EXPECT_EQ(back.paper_c, cal.paper_c);
    EXPECT_EQ(back.lin_counts_per_g, cal.lin_counts_per_g);
    proto::ConfigCalibration bad = cal;
    bad.best_p[13] = std::numeric_limits<float>::infinity();
    const auto r = proto::encode_config_calibration(bad, w, proto::kConfigCalibrationWords);
    EXPECT_EQ(r.error, proto::CodecError::kRange);
    EXPECT_EQ(r.address, proto::kRegBestP + 13 * 2);

    // the commit CRC: CRC-16/MODBUS over the staged blocks' words in address order, high byte first;
    // the same CRC as the RTU layer's frame CRC over those bytes
    for (int i = 0; i < 5; ++i) ctrl.fuzzy_in_center_g[i] = float(i) * 2.0f - 4.0f;
    uint16_t crc = 0;
    ASSERT_TRUE(proto::config_crc(unit, dose, ctrl, cal, crc));
    std::vector<uint8_t> bytes;
    auto add = [&](const uint16_t* ws, size_t n) {
        for (size_t i = 0; i < n; ++i) {
            bytes.push_back(static_cast<uint8_t>(ws[i] >> 8));
            bytes.push_back(static_cast<uint8_t>(ws[i]));
        }
    };
    uint16_t wu[proto::kConfigUnitWords], wd[proto::kConfigDoseWords], wc[proto::kConfigControllerWords];
    ASSERT_TRUE(proto::encode_config_unit(unit, wu, proto::kConfigUnitWords));
    ASSERT_TRUE(proto::encode_config_dose(dose, wd, proto::kConfigDoseWords));
    ASSERT_TRUE(proto::encode_config_controller(ctrl, wc, proto::kConfigControllerWords));
    add(wu, proto::kConfigUnitWords);
    add(wd, proto::kConfigDoseWords);
    add(wc, proto::kConfigControllerWords);
    add(w, proto::kConfigCalibrationWords);
    EXPECT_EQ(crc, feeder::modbus_crc16(bytes.data(), bytes.size()));
    // a single changed coefficient changes it (a half-written set cannot pass the commit)
    cal.best_p[7] = std::nextafter(cal.best_p[7], 1e9f);
    uint16_t crc2 = 0;
    ASSERT_TRUE(proto::config_crc(unit, dose, ctrl, cal, crc2));
    EXPECT_NE(crc, crc2);
}

TEST(ProtocolCodec, JournalEntryAndIdentifyCheck) {
    proto::JournalEntry j;
    j.sequence = 77;
    j.dose_id = 4000000001u;
    j.target_mg = 250000;
    j.delivered_mg = 249870;
    j.status = proto::dose_status::kDelivered;
    j.fault = proto::fault_code::kNone;
    j.controller = proto::controller::kFuzzy;
    j.cycles = 1;
    j.start_s = 1765500000u;
    j.duration_ds = 934;
    uint16_t w[proto::kJournalEntryWords];
    ASSERT_TRUE(proto::encode_journal_entry(j, w, proto::kJournalEntryWords));
    proto::JournalEntry d;
    ASSERT_TRUE(proto::decode_journal_entry(w, proto::kJournalEntryWords, d));
    EXPECT_EQ(d.dose_id, j.dose_id);
    EXPECT_EQ(d.delivered_mg, j.delivered_mg);
    EXPECT_EQ(d.duration_ds, j.duration_ds);
    w[proto::kRegJrnFault - proto::kJournalEntryAddress] = 12;  // no such fault
    EXPECT_EQ(proto::decode_journal_entry(w, proto::kJournalEntryWords, d).address, proto::kRegJrnFault);

    proto::Identify id;
    id.vendor = static_cast<uint16_t>(proto::kVendorId);
    id.model = static_cast<uint16_t>(proto::kModelId);
    id.protocol_version = proto::kSchemaVersion;
    id.schema_hash = proto::kSchemaHash;
    id.unit_id = 17;
    id.journal_capacity = static_cast<uint16_t>(proto::kJournalCapacity);
    uint16_t iw[proto::kIdentifyWords];
    ASSERT_TRUE(proto::encode_identify(id, iw, proto::kIdentifyWords));
    proto::Identify got;
    ASSERT_TRUE(proto::decode_identify(iw, proto::kIdentifyWords, got));
    EXPECT_EQ(proto::check_identify(got, 17), proto::IdentifyCheck::kOk);
    EXPECT_EQ(proto::check_identify(got, 18), proto::IdentifyCheck::kUnitId);
    got.schema_hash ^= 1;
    EXPECT_EQ(proto::check_identify(got, 17), proto::IdentifyCheck::kSchemaHash);
    // another vendor's device already fails at the vendor register
    iw[proto::kRegIdVendor - proto::kIdentifyAddress] = 0x1234;
    EXPECT_EQ(proto::decode_identify(iw, proto::kIdentifyWords, got).address, proto::kRegIdVendor);
}

// ---- the generator on bad schemas ----
namespace {

struct GenRun {
    int status;
    std::string err;
    std::map<std::string, std::string> files;  // output path -> text (runs with outputs only)
};

GenRun run_generator(const json& doc, const std::string& tag, bool check_only = true,
                     const std::vector<std::string>& keep = {}) {
    const auto dir =
        std::filesystem::temp_directory_path() / ("feeder-proto-" + tag + "-" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    const auto schema_path = dir / "schema.json";
    const auto err_path = dir / "stderr.txt";
    std::ofstream(schema_path) << doc.dump(2);
    const std::string cmd = std::string("\"") + FEEDER_PYTHON + "\" \"" + FEEDER_PROTOCOL_GENERATOR + "\" --schema \"" +
                            schema_path.string() + "\" " +
                            (check_only ? std::string("--check") : "--out \"" + (dir / "out").string() + "\"") +
                            " >/dev/null 2>\"" + err_path.string() + "\"";
    const int rc = std::system(cmd.c_str());
    std::ifstream ef(err_path);
    std::stringstream ss;
    ss << ef.rdbuf();
    GenRun r{rc, ss.str(), {}};
    for (const auto& k : keep) {
        std::ifstream in(dir / "out" / k);
        std::stringstream text;
        text << in.rdbuf();
        r.files[k] = text.str();
    }
    std::filesystem::remove_all(dir);
    return r;
}

json& reg(json& doc, const std::string& block, const std::string& name) {
    for (auto& b : doc["blocks"])
        if (b["name"] == block)
            for (auto& r : b["registers"])
                if (r["name"] == name) return r;
    throw std::runtime_error("no register " + name);
}

}  // namespace

TEST(ProtocolGenerator, AcceptsTheSchema) {
    ASSERT_GT(std::strlen(FEEDER_PYTHON), 0u) << "no interpreter configured";
    const GenRun r = run_generator(schema(), "ok", false);
    EXPECT_EQ(r.status, 0) << r.err;
}

TEST(ProtocolGenerator, RejectsOverlappingRegistersNamingThem) {
    json doc = schema();
    // dose_state moved onto mode's address
    reg(doc, "live_state", "dose_state")["address"] = reg(doc, "live_state", "mode")["address"];
    const GenRun r = run_generator(doc, "overlap");
    EXPECT_NE(r.status, 0);
    EXPECT_NE(r.err.find("'dose_state'"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("overlaps"), std::string::npos) << r.err;
}

TEST(ProtocolGenerator, RejectsBadRangesTypesAndBlocks) {
    {
        json doc = schema();
        reg(doc, "dose_command", "cmd_target_mg")["min"] = 10;
        reg(doc, "dose_command", "cmd_target_mg")["max"] = 5;
        const GenRun r = run_generator(doc, "range");
        EXPECT_NE(r.status, 0);
        EXPECT_NE(r.err.find("'cmd_target_mg'"), std::string::npos) << r.err;
    }
    {
        json doc = schema();
        reg(doc, "live_state", "duty")["max"] = 70000;  // does not fit u16
        const GenRun r = run_generator(doc, "fit");
        EXPECT_NE(r.status, 0);
        EXPECT_NE(r.err.find("'duty'"), std::string::npos) << r.err;
    }
    {
        json doc = schema();
        reg(doc, "config_calibration", "noise_g")["type"] = "f64";
        const GenRun r = run_generator(doc, "type");
        EXPECT_NE(r.status, 0);
        EXPECT_NE(r.err.find("'noise_g'"), std::string::npos) << r.err;
    }
    {
        json doc = schema();
        reg(doc, "dose_command", "cmd_controller")["enum"] = "no_such_enum";
        const GenRun r = run_generator(doc, "enum");
        EXPECT_NE(r.status, 0);
        EXPECT_NE(r.err.find("'cmd_controller'"), std::string::npos) << r.err;
    }
    {
        json doc = schema();
        reg(doc, "config_unit", "max_topups")["name"] = "max_dose_mg";  // duplicate name
        const GenRun r = run_generator(doc, "dup");
        EXPECT_NE(r.status, 0);
        EXPECT_NE(r.err.find("'max_dose_mg'"), std::string::npos) << r.err;
    }
}

namespace {

json& topic_field(json& doc, const std::string& topic, const std::string& field) {
    for (auto& t : doc["topics"])
        if (t["name"] == topic)
            for (auto& f : t["fields"])
                if (f["name"] == field) return f;
    throw std::runtime_error("no field " + topic + "." + field);
}

json& block(json& doc, const std::string& name) {
    for (auto& b : doc["blocks"])
        if (b["name"] == name) return b;
    throw std::runtime_error("no block " + name);
}

}  // namespace

// "array": N on a topic field is a fixed-size array in every output; "remote" a block flag; a topic enum
// the gateway's named constants. Read from the generator's own output files.
TEST(ProtocolGenerator, ArrayFieldsRemoteFlagsAndTopicEnumsInItsOutputs) {
    const GenRun r = run_generator(schema(), "arrays", false,
                                   {"feeder.idl", "feeder/bus/messages.hpp", "feeder/dds/topic_map.hpp",
                                    "feeder/proto/registers.hpp", "register-map.md"});
    ASSERT_EQ(r.status, 0) << r.err;
    const std::string& idl = r.files.at("feeder.idl");
    EXPECT_NE(idl.find("unsigned short words[123];"), std::string::npos) << idl;
    EXPECT_NE(idl.find("unsigned short words[125];"), std::string::npos);
    EXPECT_NE(idl.find("octet status;  // how it ended (register_status)"), std::string::npos);
    EXPECT_NE(idl.find("@final\n  struct RegisterRequest"), std::string::npos);
    EXPECT_NE(idl.find("@appendable\n  struct RegisterReply"), std::string::npos);
    const std::string& msg = r.files.at("feeder/bus/messages.hpp");
    EXPECT_NE(msg.find("std::array<uint16_t, 123> words{};"), std::string::npos) << msg;
    EXPECT_NE(msg.find("std::array<uint16_t, 125> words{};"), std::string::npos);
    EXPECT_NE(msg.find("namespace register_status {"), std::string::npos);
    EXPECT_NE(msg.find("constexpr uint8_t kBusy = 5;"), std::string::npos);
    const std::string& map = r.files.at("feeder/dds/topic_map.hpp");
    EXPECT_NE(map.find("for (size_t i = 0; i < 125; ++i) s.words[i] = static_cast<uint16_t>(m.words[i]);"),
              std::string::npos)
        << map;
    EXPECT_NE(map.find("for (size_t i = 0; i < 125; ++i) m.words[i] = static_cast<uint16_t>(s.words[i]);"),
              std::string::npos);
    const std::string& regs = r.files.at("feeder/proto/registers.hpp");
    EXPECT_NE(regs.find("kStaged | kRemote FEEDER_PROTO_BLOCK_NAME(\"config_calibration\")"), std::string::npos);
    EXPECT_NE(regs.find("kAtomic FEEDER_PROTO_BLOCK_NAME(\"dose_command\")"), std::string::npos)
        << "dose_command stays not remote";
    EXPECT_NE(r.files.at("register-map.md").find("## Through the bridge (remote blocks)"), std::string::npos);
    // topics and their enums do not enter the hash: without them, the same kSchemaHash
    json bare = schema();
    bare.erase("topics");
    for (auto& b : bare["blocks"]) b.erase("remote");
    const GenRun plain = run_generator(bare, "bare", false, {"feeder/proto/registers.hpp"});
    ASSERT_EQ(plain.status, 0) << plain.err;
    const auto hash_line = [](const std::string& text) {
        const auto at = text.find("constexpr uint32_t kSchemaHash");
        return text.substr(at, text.find('\n', at) - at);
    };
    EXPECT_EQ(hash_line(plain.files.at("feeder/proto/registers.hpp")), hash_line(regs));
}

TEST(ProtocolGenerator, RejectsBadRemoteFlagsArraysAndTopicEnums) {
    const auto refused = [](const json& doc, const std::string& tag, const std::vector<std::string>& needles) {
        const GenRun r = run_generator(doc, tag);
        EXPECT_NE(r.status, 0) << tag;
        for (const auto& n : needles) EXPECT_NE(r.err.find(n), std::string::npos) << tag << ": " << r.err;
    };
    {
        json doc = schema();
        block(doc, "identify")["remote"] = "yes";
        refused(doc, "remote-type", {"block 'identify'", "remote must be true or false"});
    }
    {
        json doc = schema();
        block(doc, "broadcast_stop")["remote"] = true;
        refused(doc, "remote-bc", {"block 'broadcast_stop'", "broadcast"});
    }
    {
        json doc = schema();
        topic_field(doc, "RegisterReply", "words")["array"] = 0;
        refused(doc, "array-0", {"field 'words'", "array must be a length"});
    }
    {
        json doc = schema();
        topic_field(doc, "RegisterReply", "reason")["array"] = 4;  // an array of strings
        refused(doc, "array-str", {"field 'reason'", "numeric IDL type"});
    }
    {
        json doc = schema();
        topic_field(doc, "RegisterReply", "unit_id")["array"] = 2;  // a key
        refused(doc, "array-key", {"field 'unit_id'"});
    }
    {
        json doc = schema();
        topic_field(doc, "RegisterReply", "status")["enum"] = "no_such_enum";
        refused(doc, "enum", {"field 'status'", "unknown topic enum"});
    }
}
