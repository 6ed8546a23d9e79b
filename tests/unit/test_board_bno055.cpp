// BNO055 decoding on hand-built register bytes (datasheet scale factors) and burst plans.
#include <gtest/gtest.h>

#include <cmath>

#include "feeder/board/bno055.hpp"

namespace b = feeder::board;
namespace r = feeder::board::bno055;

namespace {
constexpr float kPi = 3.14159265358979f;
void put16(uint8_t* raw, int reg, int16_t v) {
    const auto u = static_cast<uint16_t>(v);
    raw[reg - r::kBlockFirst] = static_cast<uint8_t>(u & 0xFF);
    raw[reg - r::kBlockFirst + 1] = static_cast<uint8_t>(u >> 8);
}
}  // namespace

TEST(BoardBno055, BlockLayoutMatchesTheRegisterMap) {
    static_assert(r::kBlockBytes == 38);
    EXPECT_EQ(r::kLiaData + 6, r::kBlockLast + 1);
    EXPECT_EQ(r::kGrvData, r::kBlockLast + 1);
}

TEST(BoardBno055, DecodesTheDataBlock) {
    uint8_t raw[r::kBlockBytes] = {};
    // accel 1 m/s^2 = 100 LSB: 9.81, -1.00, 0
    raw[0] = 0xD5;
    raw[1] = 0x03;  // 981, LSB first
    put16(raw, 0x0A, -100);
    put16(raw, 0x0C, 0);
    // mag 1 uT = 16 LSB
    put16(raw, 0x0E, 16);
    put16(raw, 0x10, -800);
    put16(raw, 0x12, 320);
    // gyro 1 dps = 16 LSB: 1 dps, -90 dps, 360 dps
    put16(raw, 0x14, 16);
    put16(raw, 0x16, -1440);
    put16(raw, 0x18, 5760);
    // Euler 1 deg = 16 LSB: heading 180, roll -90, pitch 45
    put16(raw, 0x1A, 2880);
    put16(raw, 0x1C, -1440);
    put16(raw, 0x1E, 720);
    // quaternion 2^14 = 1
    put16(raw, 0x20, 16384);
    put16(raw, 0x22, -8192);
    put16(raw, 0x24, 4096);
    put16(raw, 0x26, 0);
    // linear acceleration, same scale as accel
    put16(raw, 0x28, 250);
    put16(raw, 0x2A, -5);
    put16(raw, 0x2C, 32767);

    b::Bno055Data d;
    b::bno055_decode_block(raw, &d);
    EXPECT_NEAR(d.accel_m_s2.x, 9.81f, 1e-5f);
    EXPECT_NEAR(d.accel_m_s2.y, -1.0f, 1e-6f);
    EXPECT_EQ(d.accel_m_s2.z, 0.0f);
    EXPECT_NEAR(d.mag_ut.x, 1.0f, 1e-6f);
    EXPECT_NEAR(d.mag_ut.y, -50.0f, 1e-5f);
    EXPECT_NEAR(d.mag_ut.z, 20.0f, 1e-5f);
    EXPECT_NEAR(d.gyro_rad_s.x, kPi / 180.0f, 1e-6f);
    EXPECT_NEAR(d.gyro_rad_s.y, -kPi / 2.0f, 1e-5f);
    EXPECT_NEAR(d.gyro_rad_s.z, 2.0f * kPi, 1e-5f);
    EXPECT_NEAR(d.heading_rad, kPi, 1e-5f);
    EXPECT_NEAR(d.roll_rad, -kPi / 2.0f, 1e-5f);
    EXPECT_NEAR(d.pitch_rad, kPi / 4.0f, 1e-5f);
    EXPECT_FLOAT_EQ(d.quat_w, 1.0f);
    EXPECT_FLOAT_EQ(d.quat_x, -0.5f);
    EXPECT_FLOAT_EQ(d.quat_y, 0.25f);
    EXPECT_FLOAT_EQ(d.quat_z, 0.0f);
    EXPECT_NEAR(d.linear_m_s2.x, 2.5f, 1e-6f);
    EXPECT_NEAR(d.linear_m_s2.y, -0.05f, 1e-6f);
    EXPECT_NEAR(d.linear_m_s2.z, 327.67f, 1e-3f);
}

TEST(BoardBno055, DecodesGravityAndExtremes) {
    const uint8_t grav[6] = {0x00, 0x00, 0x00, 0x00, 0xD5, 0x03};  // z = 9.81 m/s^2
    const b::Bno055Vec3 g = b::bno055_decode_accel(grav);
    EXPECT_EQ(g.x, 0.0f);
    EXPECT_NEAR(g.z, 9.81f, 1e-5f);
    const uint8_t ext[6] = {0x00, 0x80, 0xFF, 0x7F, 0xFF, 0xFF};  // -32768, 32767, -1
    const b::Bno055Vec3 w = b::bno055_decode_gyro(ext);
    EXPECT_NEAR(w.x, -2048.0f * kPi / 180.0f, 1e-3f);
    EXPECT_NEAR(w.y, 2047.9375f * kPi / 180.0f, 1e-3f);
    EXPECT_NEAR(w.z, -kPi / 180.0f / 16.0f, 1e-7f);
}

TEST(BoardBno055, CalibStatBits) {
    const b::Bno055CalibStatus all = b::bno055_decode_calib(0xFF);
    EXPECT_TRUE(all.fully_calibrated());
    const b::Bno055CalibStatus s = b::bno055_decode_calib(0xE4);  // 11 10 01 00
    EXPECT_EQ(s.sys, 3);
    EXPECT_EQ(s.gyro, 2);
    EXPECT_EQ(s.accel, 1);
    EXPECT_EQ(s.mag, 0);
    EXPECT_FALSE(s.fully_calibrated());
    EXPECT_FALSE(b::bno055_decode_calib(0x3F).fully_calibrated());  // all but the system
}

TEST(BoardBno055, BurstReadPlan) {
    b::I2cBurstRead plan[4];
    ASSERT_EQ(b::bno055_plan_burst(r::kAddrLow, r::kBlockFirst, r::kBlockLast, 255, plan, 4), 1);
    EXPECT_EQ(plan[0].device, 0x28);
    EXPECT_EQ(plan[0].first_reg, 0x08);
    EXPECT_EQ(plan[0].n_bytes, 38);
    ASSERT_EQ(b::bno055_plan_burst(r::kAddrHigh, r::kBlockFirst, r::kBlockLast, 16, plan, 4), 3);
    EXPECT_EQ(plan[0].first_reg, 0x08);
    EXPECT_EQ(plan[0].n_bytes, 16);
    EXPECT_EQ(plan[1].first_reg, 0x18);
    EXPECT_EQ(plan[1].n_bytes, 16);
    EXPECT_EQ(plan[2].first_reg, 0x28);
    EXPECT_EQ(plan[2].n_bytes, 6);
    EXPECT_EQ(plan[2].device, 0x29);
    EXPECT_EQ(b::bno055_plan_burst(r::kAddrLow, r::kBlockFirst, r::kBlockLast, 16, plan, 2), 0);
    EXPECT_EQ(b::bno055_plan_burst(r::kAddrLow, 0x2D, 0x08, 16, plan, 4), 0);
    EXPECT_EQ(b::bno055_plan_burst(r::kAddrLow, 0x35, 0x35, 16, plan, 4), 1);  // CALIB_STAT alone
    EXPECT_EQ(plan[0].n_bytes, 1);
}
