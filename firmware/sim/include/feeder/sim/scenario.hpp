// Scenario files of the simulated rig (../shared/scenarios/SPEC.md): typed model and a strict loader.
#pragma once
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

namespace feeder::sim {

// A bad scenario file: the message names the field ("feeder.max_flow_g_s: must be > 0").
class ScenarioError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

enum class Motion { kStill, kSliderCrank, kRandomSea };

struct DofSpectrum {
    double natural_period_s = 0;
    double damping = 0;
    double rms = 0;  // rad for pitch and roll, m for heave
};

struct Platform {
    Motion motion = Motion::kStill;
    double pivot_to_scale_m = 0;
    // slider_crank
    double crank_rpm = 0, crank_radius_m = 0, pivot_distance_m = 0, crank_phase_rad = 0;
    // random_sea
    double significant_wave_height_m = 0, peak_period_s = 0, gamma = 0;
    int components = 0;
    DofSpectrum pitch, roll, heave;
};

struct Feeder {
    double hopper_capacity_g = 0, max_flow_g_s = 0, hopper_gain_drop = 0;
    double motor_time_constant_s = 0, deadzone_duty = 0;
    double flow_noise_cv = 0, flow_noise_tau_s = 0;
    double clump_rate_hz = 0, clump_mass_min_g = 0, clump_mass_max_g = 0;
    double pellet_mass_g = 0, pellet_mass_cv = 0;
    double fall_time_s = 0, fall_height_m = 0;
    int encoder_cpr = 0;
    double g_per_rev = 0, tray_capacity_g = 0, release_time_s = 0;
    double residue_min_g = 0, residue_max_g = 0;
};

struct Scale {
    double tare_mass_g = 0, adc_counts_per_g = 0, adc_offset_counts = 0, adc_full_scale_g = 0;
    double adc_window_s = 0, noise_g_rms = 0, drift_g_per_sqrt_h = 0;
    double resonance_hz = 0, resonance_damping = 0;
    double transverse_coupling = 0, transverse_light_load_gain = 0, transverse_mass_decay_g = 0;
    double motor_vibration_g_rms = 0;
};

struct Imu {
    double lever_arm_m[3] = {0, 0, 0};
    double euler_resolution_rad = 0, euler_noise_rad = 0, fusion_lag_s = 0;
    double fusion_accel_sensitivity_rad_per_m_s2 = 0;
    double gyro_noise_rad_s = 0, gyro_bias_rad_s = 0, gyro_resolution_rad_s = 0;
    double accel_noise_m_s2 = 0, accel_bias_m_s2 = 0, accel_resolution_m_s2 = 0;
};

enum class FaultKind {
    kMotorStall,
    kHopperBridge,
    kLoadcellStuck,
    kLoadcellDisconnected,
    kImuStuck,
    kImuSilent,
    kBrownout,
};
const char* fault_kind_name(FaultKind k);

struct Fault {
    FaultKind kind = FaultKind::kMotorStall;
    double at_s = 0;
    double duration_s = std::numeric_limits<double>::infinity();  // permanent when absent
    bool active(double t_s) const { return t_s >= at_s && t_s < at_s + duration_s; }
};

struct Scenario {
    std::string name, description;
    double physics_rate_hz = 0, control_rate_hz = 0, gravity_m_s2 = 0;
    Platform platform;
    Feeder feeder;
    Scale scale;
    Imu imu;
    std::vector<Fault> faults;
    int substeps() const;  // physics steps per control tick
};

// Parses and validates; throws ScenarioError naming the field on any problem.
Scenario parse_scenario(const std::string& json_text);
Scenario load_scenario(const std::string& path);

}  // namespace feeder::sim
