// One control tick of sensor data as the firmware sees it, and the actuator commands it returns.
#pragma once
#include <stdint.h>

namespace feeder {

// What the board (or the host simulation) hands the firmware every tick.
// Only what real sensors give: no ground truth ever appears here.
struct SensorSample {
    int32_t load_counts = 0;                   // HX711 output, averaged over the last tick
    bool load_new = false;                     // false when the converter produced no new value
    float pitch_rad = 0.0f;                    // fused Euler pitch from the IMU
    float roll_rad = 0.0f;                     // fused Euler roll from the IMU
    float gyro_rad_s[3] = {0.0f, 0.0f, 0.0f};  // body rates x, y, z
    float accel_m_s2[3] = {0.0f, 0.0f, 0.0f};  // specific force at the IMU, body frame
    bool imu_new = false;                      // false when the IMU delivered no new sample this tick
    uint32_t encoder_counts = 0;               // belt encoder, free-running
};

// What the firmware drives. Duty is the belt motor PWM; the tray servo tips the
// tray into the pond while `release` is held.
struct ActuatorCommand {
    float motor_duty = 0.0f;  // [0, 1]
    bool release = false;
};

}  // namespace feeder
