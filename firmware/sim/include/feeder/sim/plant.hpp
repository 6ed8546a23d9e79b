// The simulated dispenser on its platform: belt, hopper, pellets in flight, tray, load cell, IMU.
#pragma once
#include <algorithm>
#include <cstdint>
#include <deque>
#include <random>

#include "feeder/sample.hpp"
#include "feeder/sim/motion.hpp"
#include "feeder/sim/scenario.hpp"

namespace feeder::sim {

// Specific force (what an ideal accelerometer reads) in the body frame at body position r_m
// from the rotation centre, for orientation R = Ry(pitch) Rx(roll) and the rotation centre
// heaving along world z. Full rigid-body kinematics: gravity + heave, a x r, w x (w x r).
void specific_force_body(const MotionState& m, double gravity_m_s2, const double r_m[3], double out_m_s2[3]);

struct PlantOptions {
    uint64_t seed = 1;
    bool random_phase = true;  // slider-crank phase drawn per run unless a test fixes it
    double hopper_g = -1.0;    // initial hopper content; < 0 = full
    double tray_g = 0.0;       // initial feed on the tray
};

// Ground truth, for scoring only: the firmware never sees it.
struct Truth {
    double t_s = 0;
    double tray_g = 0;         // feed resting on the tray
    double calibration_g = 0;  // known masses placed on it by hand (not feed: a release keeps them)
    double in_flight_g = 0;    // left the belt, not landed yet
    double hopper_g = 0;
    double pond_g = 0;      // released into the pond (and pellets that fell past a tipped tray)
    double spilled_g = 0;   // overflowed a full tray
    double belt_speed = 0;  // 0..1 of full speed
    double flow_g_s = 0;    // mass leaving the belt
    double pitch_rad = 0, roll_rad = 0, heave_m = 0;
    double cell_force_g = 0;  // the converter's window mean before noise, grams
    bool releasing = false;
    bool mcu_powered = true;
};

class Plant {
public:
    Plant(const Scenario& s, const PlantOptions& o);
    // Holds `cmd` for one control period and returns the sample taken at its end.
    SensorSample tick(const ActuatorCommand& cmd);
    const Truth& truth() const { return truth_; }
    const Scenario& scenario() const { return s_; }
    double time_s() const { return truth_.t_s; }
    double dt_control_s() const { return 1.0 / s_.control_rate_hz; }
    // Hand actions on the rig (calibration weights, the step test). Mass placed on the tray.
    void place_mass(double g) { truth_.tray_g = std::max(0.0, truth_.tray_g + g); }
    void set_tray(double g) { truth_.tray_g = std::max(0.0, g); }
    // The commissioner's known masses: on the tray with the feed, weighed with it, never
    // released into the pond (held there, as a calibration weight is), taken off whole.
    void add_calibration_mass(double g) { truth_.calibration_g = std::max(0.0, truth_.calibration_g + g); }
    void remove_calibration_mass() { truth_.calibration_g = 0.0; }
    void set_hopper(double g) { truth_.hopper_g = std::max(0.0, g); }
    // Brownout: the dispenser's MCU is unpowered; each power-up edge counts a reset.
    bool mcu_powered() const { return truth_.mcu_powered; }
    uint32_t resets() const { return resets_; }
    bool fault_active(FaultKind k) const;

private:
    struct Pellet {
        double land_t_s;
        double mass_g;
    };
    void physics_step(const ActuatorCommand& cmd, double t_tick_end);
    void launch(double mass_g, double t);
    double draw_pellet();
    double gauss() { return normal_(rng_); }

    Scenario s_;
    MotionModel motion_;
    std::mt19937_64 rng_;
    std::normal_distribution<double> normal_{0.0, 1.0};
    std::uniform_real_distribution<double> uni_{0.0, 1.0};
    Truth truth_;
    double dt_ = 0.001;
    int substeps_ = 100;
    // feeder
    double ou_ = 0, pellet_acc_g_ = 0, next_pellet_g_ = 0, enc_rev_ = 0;
    std::deque<Pellet> flight_;
    bool release_cmd_prev_ = false;
    double release_t0_ = -1, release_from_g_ = 0, release_residue_g_ = 0;
    // scale
    double res_x_ = 0, res_v_ = 0, win_sum_ = 0, drift_g_ = 0;
    int win_n_ = 0;
    int32_t last_counts_ = 0;
    bool have_counts_ = false;
    // imu
    double lag_pitch_ = 0, lag_roll_ = 0;
    bool lag_init_ = false;
    double gyro_bias_[3] = {0, 0, 0}, accel_bias_[3] = {0, 0, 0};
    double imu_gyro_[3] = {0, 0, 0}, imu_acc_[3] = {0, 0, 0}, imu_horiz_[2] = {0, 0};
    SensorSample last_imu_{};
    bool have_imu_ = false;
    uint64_t step_count_ = 0;
    uint32_t resets_ = 0;
    bool was_powered_ = true;
};

}  // namespace feeder::sim
