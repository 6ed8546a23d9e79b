// HX711 protocol against a fake converter that checks pulse counts and SCK high times.
#include <gtest/gtest.h>

#include <algorithm>

#include "feeder/board/hx711.hpp"

using feeder::board::Hx711Gain;
using feeder::board::Hx711Pins;
using feeder::board::Hx711Status;
using feeder::board::Hx711Timing;

namespace {

// A converter on a virtual microsecond clock: DOUT low once the conversion is ready at
// ready_at_us, a data bit on each of the first 24 rising edges, high after the 25th; a high
// SCK phase of 60 us or more powers it down.
class FakeHx711 final : public Hx711Pins {
public:
    uint32_t raw24 = 0;
    uint64_t ready_at_us = 0;
    uint64_t now_us = 0;
    int pulses = 0;
    uint64_t max_high_us = 0, min_high_us = ~0ull, min_low_us = ~0ull;
    bool powered_down = false;
    bool read_while_low = false;  // DOUT sampled on a data bit while SCK was low

    void set_sck(bool high) override {
        if (high && !sck_) {
            if (pulses > 0) min_low_us = std::min(min_low_us, now_us - edge_us_);
            ++pulses;
            dout_ = pulses <= 24 ? ((raw24 >> (24 - pulses)) & 1u) != 0 : true;
        } else if (!high && sck_) {
            const uint64_t w = now_us - edge_us_;
            max_high_us = std::max(max_high_us, w);
            min_high_us = std::min(min_high_us, w);
            if (w >= 60) powered_down = true;
        }
        if (high != sck_) edge_us_ = now_us;
        sck_ = high;
    }
    bool read_dout() override {
        if (pulses == 0) return now_us < ready_at_us;
        if (!sck_ && pulses <= 24) read_while_low = true;
        return dout_;
    }
    void delay_us(uint32_t us) override { now_us += us; }

private:
    bool sck_ = false;
    bool dout_ = true;
    uint64_t edge_us_ = 0;
};

int32_t read_value(uint32_t raw24, Hx711Gain g = Hx711Gain::kA128, FakeHx711* out = nullptr) {
    FakeHx711 f;
    f.raw24 = raw24;
    int32_t v = 0;
    EXPECT_EQ(feeder::board::hx711_read(f, g, &v), Hx711Status::kOk);
    EXPECT_EQ(f.pulses, static_cast<int>(g));
    EXPECT_FALSE(f.powered_down);
    EXPECT_LT(f.max_high_us, 60u);
    EXPECT_GE(f.min_high_us, 1u);  // >= the 0.2 us minimum
    EXPECT_GE(f.min_low_us, 1u);
    EXPECT_FALSE(f.read_while_low);
    if (out != nullptr) *out = f;
    return v;
}

}  // namespace

TEST(BoardHx711, ReadsPositiveNegativeAndFullScale) {
    EXPECT_EQ(read_value(0x000000), 0);
    EXPECT_EQ(read_value(0x000001), 1);
    EXPECT_EQ(read_value(0x123456), 0x123456);
    EXPECT_EQ(read_value(0x7FFFFF), 8388607);
    EXPECT_EQ(read_value(0x800000), -8388608);
    EXPECT_EQ(read_value(0xFFFFFF), -1);
    EXPECT_EQ(read_value(static_cast<uint32_t>(-12345) & 0xFFFFFFu), -12345);
}

TEST(BoardHx711, GainPulsesSelectTheNextConversion) {
    EXPECT_EQ(read_value(0x0ABCDE, Hx711Gain::kA128), 0x0ABCDE);
    EXPECT_EQ(read_value(0x0ABCDE, Hx711Gain::kB32), 0x0ABCDE);
    EXPECT_EQ(read_value(0x0ABCDE, Hx711Gain::kA64), 0x0ABCDE);
}

TEST(BoardHx711, SignExtension) {
    static_assert(feeder::board::hx711_sign_extend(0x800000u) == -8388608);
    static_assert(feeder::board::hx711_sign_extend(0x7FFFFFu) == 8388607);
    static_assert(feeder::board::hx711_sign_extend(0xFFFFFFu) == -1);
    EXPECT_EQ(feeder::board::hx711_sign_extend(0xFF000001u), 1);  // bits above 24 ignored
}

TEST(BoardHx711, WaitsForDataReady) {
    FakeHx711 f;
    f.raw24 = 0x000400;
    f.ready_at_us = 5000;
    int32_t v = 0;
    ASSERT_EQ(feeder::board::hx711_read(f, Hx711Gain::kA128, &v), Hx711Status::kOk);
    EXPECT_EQ(v, 0x400);
    EXPECT_GE(f.now_us, 5000u);
    EXPECT_EQ(f.pulses, 25);
}

TEST(BoardHx711, NotReadyTimesOutWithoutClocking) {
    FakeHx711 f;
    f.ready_at_us = ~0ull;
    Hx711Timing t;
    t.timeout_us = 2000;
    t.poll_us = 50;
    int32_t v = 77;
    EXPECT_EQ(feeder::board::hx711_read(f, Hx711Gain::kA128, &v, t), Hx711Status::kNotReady);
    EXPECT_EQ(v, 77);
    EXPECT_EQ(f.pulses, 0);
    EXPECT_GE(f.now_us, 2000u);
    EXPECT_LE(f.now_us, 2050u);
}

TEST(BoardHx711, PowerDownHoldsSckHighPast60us) {
    FakeHx711 f;
    feeder::board::hx711_power_down(f);
    feeder::board::hx711_power_up(f);
    EXPECT_TRUE(f.powered_down);
    EXPECT_GE(f.max_high_us, 60u);
}
