// Frames of the PIL link (firmware under QEMU <-> host plant): round trips, a corrupted frame dropped, the reader back in step at the next frame.
#include <gtest/gtest.h>

#include <vector>

#include "feeder/board/pil_link.hpp"

namespace {

using namespace feeder;
using namespace feeder::pil;

std::vector<uint8_t> frame_of(const SensorSample& s) {
    uint8_t buf[kMaxPayload + 5];
    const size_t n = encode_sample(5, s, buf);
    return std::vector<uint8_t>(buf, buf + n);
}

bool feed(FrameReader& r, const std::vector<uint8_t>& bytes, int* frames) {
    bool last = false;
    for (uint8_t b : bytes) {
        last = r.push(b);
        if (last) ++*frames;
    }
    return last;
}

TEST(PilLink, SampleAndTickRoundTrip) {
    SensorSample s;
    s.load_counts = -123456;
    s.load_new = true;
    s.pitch_rad = 0.25f;
    s.roll_rad = -0.125f;
    s.gyro_rad_s[2] = 1.5f;
    s.accel_m_s2[0] = 9.81f;
    s.imu_new = false;
    s.encoder_counts = 0xFFFFFFF0u;
    FrameReader r;
    int frames = 0;
    ASSERT_TRUE(feed(r, frame_of(s), &frames));
    ASSERT_EQ(r.type(), MsgType::kSample);
    SensorSample back;
    uint32_t answered = 0;
    ASSERT_TRUE(decode_sample(r.payload(), r.length(), &answered, &back));
    EXPECT_EQ(answered, 5u);
    EXPECT_EQ(back.load_counts, s.load_counts);
    EXPECT_TRUE(back.load_new);
    EXPECT_FALSE(back.imu_new);
    EXPECT_EQ(back.pitch_rad, s.pitch_rad);
    EXPECT_EQ(back.gyro_rad_s[2], s.gyro_rad_s[2]);
    EXPECT_EQ(back.accel_m_s2[0], s.accel_m_s2[0]);
    EXPECT_EQ(back.encoder_counts, s.encoder_counts);

    TickMsg t;
    t.tick = 77;
    t.motor_duty = 0.5f;
    t.release = 1;
    t.tick_cycles = 65811;
    t.stack_used_bytes = 1992;
    t.dose_id = 61448900;
    uint8_t buf[kMaxPayload + 5];
    const size_t n = encode_tick(t, buf);
    ASSERT_TRUE(feed(r, std::vector<uint8_t>(buf, buf + n), &frames));
    TickMsg tb;
    ASSERT_TRUE(decode_tick(r.payload(), r.length(), &tb));
    EXPECT_EQ(tb.tick, 77u);
    EXPECT_EQ(tb.tick_cycles, 65811u);
    EXPECT_EQ(tb.dose_id, 61448900u);
    EXPECT_EQ(tb.release, 1);
    // a payload of the wrong length is not a TickMsg
    EXPECT_FALSE(decode_tick(r.payload(), static_cast<uint8_t>(r.length() - 1), &tb));
    EXPECT_FALSE(decode_sample(r.payload(), r.length(), &answered, &back));
}

TEST(PilLink, ACorruptFrameIsDroppedAndTheNextOneRead) {
    SensorSample s;
    s.load_counts = 42;
    std::vector<uint8_t> bad = frame_of(s);
    bad[6] ^= 0x10;
    FrameReader r;
    int frames = 0;
    EXPECT_FALSE(feed(r, bad, &frames));
    EXPECT_EQ(r.crc_errors(), 1u);
    // garbage between frames, then a good one
    EXPECT_FALSE(feed(r, {0x00, 0x13, 0x37}, &frames));
    EXPECT_TRUE(feed(r, frame_of(s), &frames));
    EXPECT_EQ(frames, 1);
    SensorSample back;
    uint32_t answered = 0;
    ASSERT_TRUE(decode_sample(r.payload(), r.length(), &answered, &back));
    EXPECT_EQ(back.load_counts, 42);
}

}  // namespace
