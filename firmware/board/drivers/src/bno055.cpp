// BNO055 register decoding: little-endian int16 counts to SI units, CALIB_STAT, burst plans.
#include "feeder/board/bno055.hpp"

namespace feeder::board {

namespace {
Bno055Vec3 vec(const uint8_t* p, float lsb_per_unit, float unit_scale) {
    const float k = unit_scale / lsb_per_unit;
    return Bno055Vec3{static_cast<float>(bno055_le16(p)) * k, static_cast<float>(bno055_le16(p + 2)) * k,
                      static_cast<float>(bno055_le16(p + 4)) * k};
}
float eul(const uint8_t* p) {
    return static_cast<float>(bno055_le16(p)) * (bno055::kRadPerDeg / bno055::kEulerLsbPerDeg);
}
float quat(const uint8_t* p) { return static_cast<float>(bno055_le16(p)) / bno055::kQuatLsb; }
}  // namespace

Bno055Vec3 bno055_decode_accel(const uint8_t* raw6) { return vec(raw6, bno055::kAccelLsbPerMs2, 1.0f); }
Bno055Vec3 bno055_decode_gyro(const uint8_t* raw6) { return vec(raw6, bno055::kGyroLsbPerDps, bno055::kRadPerDeg); }

void bno055_decode_block(const uint8_t (&raw)[bno055::kBlockBytes], Bno055Data* out) {
    constexpr int b = bno055::kBlockFirst;
    out->accel_m_s2 = bno055_decode_accel(raw + (bno055::kAccData - b));
    out->mag_ut = vec(raw + (bno055::kMagData - b), bno055::kMagLsbPerUt, 1.0f);
    out->gyro_rad_s = bno055_decode_gyro(raw + (bno055::kGyrData - b));
    out->heading_rad = eul(raw + (bno055::kEulData - b));
    out->roll_rad = eul(raw + (bno055::kEulData - b + 2));
    out->pitch_rad = eul(raw + (bno055::kEulData - b + 4));
    out->quat_w = quat(raw + (bno055::kQuaData - b));
    out->quat_x = quat(raw + (bno055::kQuaData - b + 2));
    out->quat_y = quat(raw + (bno055::kQuaData - b + 4));
    out->quat_z = quat(raw + (bno055::kQuaData - b + 6));
    out->linear_m_s2 = bno055_decode_accel(raw + (bno055::kLiaData - b));
}

Bno055CalibStatus bno055_decode_calib(uint8_t s) {
    return Bno055CalibStatus{static_cast<uint8_t>((s >> 6) & 3u), static_cast<uint8_t>((s >> 4) & 3u),
                             static_cast<uint8_t>((s >> 2) & 3u), static_cast<uint8_t>(s & 3u)};
}

int bno055_plan_burst(uint8_t device, uint8_t first, uint8_t last, uint8_t max_bytes, I2cBurstRead* out, int cap) {
    if (last < first || max_bytes == 0) return 0;
    int n = 0;
    for (uint32_t reg = first; reg <= last;) {
        if (n >= cap) return 0;
        const uint32_t left = static_cast<uint32_t>(last) - reg + 1u;
        const uint32_t len = left < max_bytes ? left : max_bytes;
        out[n++] = I2cBurstRead{device, static_cast<uint8_t>(reg), static_cast<uint8_t>(len)};
        reg += len;
    }
    return n;
}

}  // namespace feeder::board
