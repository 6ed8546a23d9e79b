// Calibration sample recorder: quantises one tick into the wire's units and keeps the newest kCapacity of them.
#include "feeder/recorder.hpp"

#include <math.h>

namespace feeder {

namespace {
// v / unit rounded and saturated to what the register can carry
int16_t q16(float v, float per_unit, float lim) {
    float x = v * per_unit;
    if (!(x >= -lim)) x = -lim;  // NaN too: a broken sensor value reads as the limit, not as 0
    if (x > lim) x = lim;
    return static_cast<int16_t>(lroundf(x));
}
}  // namespace

void SampleRecorder::start(uint32_t tick, uint16_t period_ticks) {
    clear();
    start_tick_ = tick;
    period_ = period_ticks > 0 ? period_ticks : 1;
    on_ = true;
}

void SampleRecorder::clear() {
    next_ = 0;
    on_ = false;
}

void SampleRecorder::record(uint32_t tick, const SensorSample& s, float duty, bool ctrl, float error_g) {
    if (!on_ || tick < start_tick_ || (tick - start_tick_) % period_ != 0) return;
    // the tick is implied by the number: a sample missed (no call at that tick) would shift every
    // later one, so the number follows the tick, not the count of calls
    const uint32_t n = (tick - start_tick_) / period_;
    if (n < next_) return;
    CompactSample& c = ring_[n % kCapacity];
    c.load_counts = s.load_counts;
    if (ctrl) {
        float mg = error_g * 1000.0f;
        if (!(mg > -2.0e9f)) mg = -2.0e9f;
        if (mg > 2.0e9f) mg = 2.0e9f;
        c.error_mg = static_cast<int32_t>(lroundf(mg));
    } else {
        c.error_mg = kNoError;
    }
    c.pitch_e4 = q16(s.pitch_rad, 1.0e4f, 31416.0f);
    c.roll_e4 = q16(s.roll_rad, 1.0e4f, 31416.0f);
    for (int i = 0; i < 3; ++i) {
        c.gyro_e3[i] = q16(s.gyro_rad_s[i], 1.0e3f, 32767.0f);
        c.accel_e3[i] = q16(s.accel_m_s2[i], 1.0e3f, 32767.0f);
    }
    c.encoder_low = static_cast<uint16_t>(s.encoder_counts & 0xFFFFu);
    float cp = duty * 10000.0f;
    if (!(cp >= 0.0f)) cp = 0.0f;
    if (cp > 10000.0f) cp = 10000.0f;
    c.duty_fresh = static_cast<uint16_t>(static_cast<uint16_t>(lroundf(cp)) | (s.load_new ? 0x4000u : 0u) |
                                         (s.imu_new ? 0x8000u : 0u));
    next_ = n + 1;
}

const CompactSample* SampleRecorder::at(uint32_t n) const {
    if (n >= next_ || n < first()) return nullptr;
    return &ring_[n % kCapacity];
}

}  // namespace feeder
