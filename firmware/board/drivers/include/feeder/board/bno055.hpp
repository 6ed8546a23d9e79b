// BNO055 IMU: decoding of its data registers into SI units, and the I2C burst-read plan.
#pragma once
#include <stdint.h>

namespace feeder::board {

// Page 0 registers (datasheet 4.2). The data block 0x08..0x2D is accel, mag, gyro, Euler,
// quaternion and linear acceleration, each little-endian int16 (LSB first).
namespace bno055 {
constexpr uint8_t kAddrLow = 0x28;   // COM3 low
constexpr uint8_t kAddrHigh = 0x29;  // COM3 high
constexpr uint8_t kChipId = 0x00;    // reads 0xA0
constexpr uint8_t kPageId = 0x07;
constexpr uint8_t kAccData = 0x08;
constexpr uint8_t kMagData = 0x0E;
constexpr uint8_t kGyrData = 0x14;
constexpr uint8_t kEulData = 0x1A;  // heading, roll, pitch
constexpr uint8_t kQuaData = 0x20;  // w, x, y, z
constexpr uint8_t kLiaData = 0x28;
constexpr uint8_t kGrvData = 0x2E;
constexpr uint8_t kCalibStat = 0x35;
constexpr uint8_t kBlockFirst = 0x08;
constexpr uint8_t kBlockLast = 0x2D;
constexpr uint8_t kBlockBytes = kBlockLast - kBlockFirst + 1;  // 38
constexpr uint8_t kGravityBytes = 6;
// Scale factors with UNIT_SEL = 0 (m/s^2, dps, degrees): LSB per unit.
constexpr float kAccelLsbPerMs2 = 100.0f;
constexpr float kMagLsbPerUt = 16.0f;
constexpr float kGyroLsbPerDps = 16.0f;
constexpr float kEulerLsbPerDeg = 16.0f;
constexpr float kQuatLsb = 16384.0f;  // 2^14 per unit quaternion
constexpr float kRadPerDeg = 0.017453292519943295f;
}  // namespace bno055

struct Bno055Vec3 {
    float x = 0.0f, y = 0.0f, z = 0.0f;
};

struct Bno055Data {
    Bno055Vec3 accel_m_s2;
    Bno055Vec3 mag_ut;
    Bno055Vec3 gyro_rad_s;
    float heading_rad = 0.0f, roll_rad = 0.0f, pitch_rad = 0.0f;
    float quat_w = 1.0f, quat_x = 0.0f, quat_y = 0.0f, quat_z = 0.0f;
    Bno055Vec3 linear_m_s2;  // acceleration without gravity (fusion modes only)
};

// CALIB_STAT (0x35): 2 bits each, 3 = fully calibrated.
struct Bno055CalibStatus {
    uint8_t sys = 0, gyro = 0, accel = 0, mag = 0;
    bool fully_calibrated() const { return sys == 3 && gyro == 3 && accel == 3 && mag == 3; }
};

// One I2C transfer: write the start register, then read n bytes (the address auto-increments).
struct I2cBurstRead {
    uint8_t device = bno055::kAddrLow;
    uint8_t first_reg = 0;
    uint8_t n_bytes = 0;
};

inline int16_t bno055_le16(const uint8_t* p) { return static_cast<int16_t>(static_cast<uint16_t>(p[0] | (p[1] << 8))); }
// Decodes the 38 bytes read from 0x08..0x2D.
void bno055_decode_block(const uint8_t (&raw)[bno055::kBlockBytes], Bno055Data* out);
Bno055Vec3 bno055_decode_accel(const uint8_t* raw6);  // accel, linear accel or gravity
Bno055Vec3 bno055_decode_gyro(const uint8_t* raw6);
Bno055CalibStatus bno055_decode_calib(uint8_t calib_stat);
// Splits registers first..last into bursts of at most max_bytes (bus drivers with a short
// DMA or buffer limit); returns how many it wrote to `out`, 0 when `cap` is too small.
int bno055_plan_burst(uint8_t device, uint8_t first, uint8_t last, uint8_t max_bytes, I2cBurstRead* out, int cap);

}  // namespace feeder::board
