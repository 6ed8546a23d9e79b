// Calibration sample recorder: a fixed ring of compact per-tick samples with absolute numbers, read in batches over Modbus.
#pragma once
#include <stdint.h>

#include "feeder/sample.hpp"

namespace feeder {

// One control tick as the gateway's fits need it, in the register units of sample_batch (the
// recorder stores what the bus carries: nothing is lost between the ring and the wire, and 28 B
// instead of the 48 B of a SensorSample plus duty and error lets the ring hold more).
struct CompactSample {
    int32_t load_counts = 0;
    int32_t error_mg = 0;               // controller input; kNoError when none ran
    int16_t pitch_e4 = 0, roll_e4 = 0;  // 1e-4 rad
    int16_t gyro_e3[3] = {0, 0, 0};     // 1e-3 rad/s
    int16_t accel_e3[3] = {0, 0, 0};    // 1e-3 m/s2
    uint16_t encoder_low = 0;           // belt encoder, low 16 bits
    uint16_t duty_fresh = 0;            // duty in 0.01 % (bits 0..13), bit 14 load new, bit 15 IMU new
    uint16_t duty_cp() const { return duty_fresh & 0x3FFFu; }
    uint16_t fresh() const { return static_cast<uint16_t>(duty_fresh >> 14); }
};
static_assert(sizeof(CompactSample) == 28, "the ring's RAM is counted in the budget");

class SampleRecorder {
public:
    // As large as the 12 KB RAM budget allows (docs/bench/firmware-budget.json); the schema's
    // sample_capacity constant says the same (checked in modbus_bank.cpp).
    static constexpr uint16_t kCapacity = 36;
    static constexpr int32_t kNoError = INT32_MIN;

    // Clears, then one sample every `period_ticks` control ticks from tick `tick` on (the next
    // record() call at that tick takes sample 0).
    void start(uint32_t tick, uint16_t period_ticks);
    void stop() { on_ = false; }  // keeps the samples
    void clear();                 // forgets them; numbers start again at 0
    // Once per control tick, after the tick's decision: `duty` is what the tick commanded,
    // `error_g` the controller's input when `ctrl` (a fill tick), else nothing.
    void record(uint32_t tick, const SensorSample& s, float duty, bool ctrl, float error_g);

    bool recording() const { return on_; }
    uint32_t first() const { return next_ > kCapacity ? next_ - kCapacity : 0; }
    uint32_t next() const { return next_; }
    uint32_t start_tick() const { return start_tick_; }
    uint16_t period_ticks() const { return period_; }
    // Sample number n, or nullptr when it is not held (overwritten or not taken yet).
    const CompactSample* at(uint32_t n) const;

private:
    CompactSample ring_[kCapacity];
    uint32_t next_ = 0;
    uint32_t start_tick_ = 0;
    uint16_t period_ = 0;
    bool on_ = false;
};

}  // namespace feeder
