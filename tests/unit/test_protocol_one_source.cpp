// One source for each contract: every field the generator lists round-trips struct -> DDS -> struct and image -> AppConfig -> image.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <type_traits>
#include <vector>

#include "feeder/app.hpp"
#include "feeder/bus/messages.hpp"
#include "feeder/dds/topic_map.hpp"
#include "feeder/proto/config_image.hpp"

namespace proto = feeder::proto;
namespace bus = feeder::bus;
using nlohmann::json;

namespace {

json read_schema() {
    std::ifstream in(FEEDER_PROTOCOL_SCHEMA);
    return json::parse(in);
}

// A topic's fields that go on the wire, by IDL name, read from the schema itself and not from the generator's output.
std::vector<std::string> schema_wire_fields(const std::string& topic) {
    const json doc = read_schema();
    std::vector<std::string> names;
    for (const auto& t : doc.at("topics"))
        if (t.at("name") == topic)
            for (const auto& field : t.at("fields"))
                if (!field.value("local", false)) names.push_back(field.at("name"));
    return names;
}

template <class T>
struct IsStdArray : std::false_type {};
template <class T, std::size_t N>
struct IsStdArray<std::array<T, N>> : std::true_type {};

// Gives every wire field a value of its own (its position, 1-based; strings "f<n>"; array elements
// position x 1000 + index + 1), so a field or element that a mapping drops, or crosses with another,
// in either direction shows in the round trip.
struct FillDistinct {
    int n = 0;
    std::vector<std::string> names;
    template <class T>
    void operator()(const char* name, T& v) {
        ++n;
        names.emplace_back(name);
        if constexpr (IsStdArray<T>::value) {
            for (std::size_t i = 0; i < v.size(); ++i)
                v[i] = static_cast<typename T::value_type>(n * 1000 + static_cast<int>(i) + 1);
        } else if constexpr (std::is_same_v<T, std::string>)
            v = "f" + std::to_string(n);
        else if constexpr (std::is_same_v<T, bool>)
            v = (n % 2) == 1;
        else
            v = static_cast<T>(n);  // small integers: exact in every wire type, float included
    }
};

// The wire fields' values as text, in visit order.
struct DumpValues {
    std::vector<std::string> values;
    template <class T>
    void operator()(const char*, const T& v) {
        if constexpr (IsStdArray<T>::value) {
            for (const auto& e : v) values.push_back(std::to_string(e));
        } else if constexpr (std::is_same_v<T, std::string>)
            values.push_back(v);
        else
            values.push_back(std::to_string(v));
    }
};

template <class Msg>
void expect_dds_round_trip() {
    SCOPED_TRACE(Msg::kTopic);
    Msg m;
    FillDistinct fill;
    bus::visit_wire_fields(m, fill);
    // the struct's wire fields are the schema's topic fields, same names, same order
    EXPECT_EQ(fill.names, schema_wire_fields(Msg::kTopic));
    const Msg back = feeder::dds::from_dds(feeder::dds::to_dds(m));
    DumpValues sent, received;
    bus::visit_wire_fields(m, sent);
    bus::visit_wire_fields(back, received);
    EXPECT_EQ(sent.values, received.values);
}

// Bytes of a firmware field of the kind the configuration table records.
size_t kind_bytes(uint8_t kind) {
    switch (kind) {
        case proto::kAppFloat:
        case proto::kAppI32: return 4;
        case proto::kAppI16:
        case proto::kAppU16: return 2;
        default: return 1;
    }
}

// An image with a distinct value in range in every register element: f32 registers a fraction of their range,
// integer ones (scaled or not) an offset from their low end small enough to be exact as grams in a float.
std::vector<uint16_t> distinct_image() {
    std::vector<uint16_t> img(proto::kConfigImageWords, 0);
    for (size_t i = 0; i < proto::kConfigFieldCount; ++i) {
        const proto::ConfigField& f = proto::kConfigFields[i];
        const proto::RegisterInfo& r = proto::kHoldingRegisters[f.reg];
        uint16_t* w = img.data() + f.image;
        uint32_t bits = 0;
        if (r.type == proto::kF32) {
            bits = proto::f32_to_bits(proto::min_f(r) +
                                      (proto::max_f(r) - proto::min_f(r)) * static_cast<float>(i + 1) / 256.0f);
        } else {
            const int64_t span = std::min<int64_t>(proto::max_raw(r) - proto::min_raw(r), 100000);
            bits = static_cast<uint32_t>(proto::min_raw(r) + static_cast<int64_t>(i + 1) % (span + 1));
        }
        if (r.words == 1) {
            w[0] = static_cast<uint16_t>(bits);
        } else {
            w[0] = proto::high16(bits);
            w[1] = proto::low16(bits);
        }
    }
    return img;
}

// The table's roots of one configuration: where each row's field lives.
std::array<const uint8_t*, proto::kConfigRoots> roots_of(const feeder::AppConfig& c, const proto::ConfigImageOnly& u) {
    std::array<const uint8_t*, proto::kConfigRoots> r{};
    r[proto::kRootImageOnly] = reinterpret_cast<const uint8_t*>(&u);
    r[proto::kRootPipeline] = reinterpret_cast<const uint8_t*>(&c.pipeline);
    r[proto::kRootDose] = reinterpret_cast<const uint8_t*>(&c.dose);
    r[proto::kRootEstimator] = reinterpret_cast<const uint8_t*>(&c.estimator);
    return r;
}

}  // namespace

// Every topic the generator gives a struct: each wire field, listed by the generated visitor, goes to the
// idlc-generated C type and back unchanged; the fields that are not on the wire keep their defaults.
TEST(OneSource, TopicStructsRoundTripThroughDds) {
    expect_dds_round_trip<bus::UnitIdentityMsg>();
    expect_dds_round_trip<bus::UnitStateMsg>();
    expect_dds_round_trip<bus::DoseProgressMsg>();
    expect_dds_round_trip<bus::DoseResultMsg>();
    expect_dds_round_trip<bus::BusHealthMsg>();
    expect_dds_round_trip<bus::DoseRequest>();
    expect_dds_round_trip<bus::RegisterRequest>();
    expect_dds_round_trip<bus::RegisterReply>();

    // DoseResult's outcome, reason and attempts are on the wire (schema 2, appended) ...
    bus::DoseResultMsg r;
    r.outcome = bus::dose_outcome::kRejected;
    r.reason = "unit 9 is not served by the bridge of line-a";
    r.attempts = 3;
    const bus::DoseResultMsg back = feeder::dds::from_dds(feeder::dds::to_dds(r));
    EXPECT_EQ(back.outcome, bus::dose_outcome::kRejected);
    EXPECT_EQ(back.reason, r.reason);
    EXPECT_EQ(back.attempts, 3);
    EXPECT_STREQ(bus::dose_outcome::name(back.outcome), "rejected");
    // ... a local field (the bridge's own statistics) is not
    bus::BusHealthMsg h;
    h.bad_frames = 7;
    EXPECT_EQ(feeder::dds::from_dds(feeder::dds::to_dds(h)).bad_frames, 0u);
    // the schema's cpp_default
    EXPECT_EQ(bus::DoseRequest{}.controller, proto::controller::kFuzzy);
}

// Array fields ("array": N in the schema) are fixed-size on both sides: a C array of N in the DDS type (no heap,
// so samples copy by value), std::array of N in the gateway's struct; the lengths are the schema's Modbus limits.
TEST(OneSource, ArrayFieldsAreFixedSizeOnBothSides) {
    static_assert(std::is_same_v<decltype(bus::RegisterRequest::words), std::array<uint16_t, 123>>);
    static_assert(std::is_same_v<decltype(bus::RegisterReply::words), std::array<uint16_t, 125>>);
    static_assert(sizeof(feeder_RegisterRequest::words) == sizeof(uint16_t) * proto::kMaxWriteWords);
    static_assert(sizeof(feeder_RegisterReply::words) == sizeof(uint16_t) * proto::kMaxReadWords);
    static_assert(std::is_array_v<decltype(feeder_RegisterReply::words)>);
    size_t from_schema = 0;
    const json doc = read_schema();  // by name: a range-for over a temporary's member reads freed memory
    for (const auto& t : doc.at("topics"))
        for (const auto& f : t.at("fields"))
            if (f.contains("array")) ++from_schema;
    EXPECT_EQ(from_schema, 2u) << "a new array field: add it to the asserts above";
    // the topic enum of RegisterReply::status, with its names
    EXPECT_STREQ(bus::register_status::name(bus::register_status::kRefused), "refused");
    EXPECT_EQ(bus::register_status::name(77), nullptr);
}

// Bus names are bounded on the wire (string<32>): cut to the bound, never past it.
TEST(OneSource, BoundedStringsAreCutToTheirBound) {
    bus::BusHealthMsg m;
    m.bus = std::string(40, 'b');
    EXPECT_EQ(feeder::dds::from_dds(feeder::dds::to_dds(m)).bus, std::string(32, 'b'));
}

// Every register of the staged blocks, as the generated table lists it: image -> AppConfig -> image gives the
// image back, and AppConfig -> image -> AppConfig every field (every copy of an array of structs) back.
TEST(OneSource, ConfigImageRoundTripsThroughAppConfig) {
    const std::vector<uint16_t> img = distinct_image();
    feeder::AppConfig cfg;
    proto::ConfigImageOnly only;
    proto::decode_config(img.data(), cfg, &only);
    std::vector<uint16_t> back(proto::kConfigImageWords, 0xFFFF);
    proto::encode_config(only, cfg.pipeline, cfg.dose, cfg.estimator, back.data());
    for (size_t i = 0; i < proto::kConfigFieldCount; ++i) {
        const proto::ConfigField& f = proto::kConfigFields[i];
        for (int k = 0; k < proto::kHoldingRegisters[f.reg].words; ++k)
            EXPECT_EQ(back[f.image + k], img[f.image + k])
                << "row " << i << ", register 0x" << std::hex << proto::kHoldingRegisters[f.reg].address;
    }
    EXPECT_EQ(back, img);

    feeder::AppConfig again;
    proto::ConfigImageOnly only_again;
    proto::decode_config(back.data(), again, &only_again);
    const auto a = roots_of(cfg, only);
    const auto b = roots_of(again, only_again);
    for (size_t i = 0; i < proto::kConfigFieldCount; ++i) {
        const proto::ConfigField& f = proto::kConfigFields[i];
        const int root = f.root_kind & 15;
        const size_t bytes = kind_bytes(static_cast<uint8_t>(f.root_kind >> 4));
        for (int c = 0; c < (f.copies_from & 15); ++c) {
            const size_t at = f.offset + static_cast<size_t>(c) * f.stride;
            EXPECT_EQ(std::memcmp(a[root] + at, b[root] + at, bytes), 0) << "row " << i << ", copy " << c;
            // an array of structs: decode gives every copy the one value on the wire
            EXPECT_EQ(std::memcmp(a[root] + at, a[root] + f.offset, bytes), 0) << "row " << i << ", copy " << c;
        }
    }
}

// A staged register that names no firmware field (nor "app": null for the image only) is refused by the
// generator: a field added to the configuration blocks cannot be forgotten by the firmware's encode/decode.
TEST(OneSource, StagedRegisterWithoutAppFieldIsRefused) {
    json doc = read_schema();
    for (auto& b : doc["blocks"])
        if (b["name"] == "config_unit") b["registers"][0].erase("app");
    const auto dir = std::filesystem::temp_directory_path() / ("feeder-one-source-" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    std::ofstream(dir / "schema.json") << doc.dump();
    const std::string cmd = std::string("\"") + FEEDER_PYTHON + "\" \"" + FEEDER_PROTOCOL_GENERATOR +
                            "\" --check --schema \"" + (dir / "schema.json").string() + "\" 2>&1";
    std::string out;
    if (FILE* p = ::popen(cmd.c_str(), "r")) {
        for (int ch; (ch = std::fgetc(p)) != EOF;) out.push_back(static_cast<char>(ch));
        EXPECT_NE(::pclose(p), 0) << out;
    }
    std::filesystem::remove_all(dir);
    EXPECT_NE(out.find("'modbus_address'"), std::string::npos) << out;
    EXPECT_NE(out.find("\"app\""), std::string::npos) << out;
}
