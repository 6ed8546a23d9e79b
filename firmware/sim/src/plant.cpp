// Plant simulation at physics rate: rigid-body specific force, belt and pellets, load cell, IMU.
#include "feeder/sim/plant.hpp"

#include <algorithm>
#include <cmath>

namespace feeder::sim {

namespace {
double quantize(double x, double res) { return res > 0 ? std::round(x / res) * res : x; }

struct Vec3 {
    double x, y, z;
};
Vec3 cross(const Vec3& a, const Vec3& b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
Vec3 add(const Vec3& a, const Vec3& b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }

// Body orientation R = Ry(pitch) * Rx(roll); body x forward, z up along the cell axis.
struct Kinematics {
    Vec3 w, al, grav;  // body rates, angular acceleration, (g + heave_acc) * world-up in body
    double cth, sth, cph, sph;
    Kinematics(const MotionState& m, double g) {
        cth = std::cos(m.pitch);
        sth = std::sin(m.pitch);
        cph = std::cos(m.roll);
        sph = std::sin(m.roll);
        w = {m.roll_rate, m.pitch_rate * cph, -m.pitch_rate * sph};
        al = {m.roll_acc, m.pitch_acc * cph - m.pitch_rate * m.roll_rate * sph,
              -m.pitch_acc * sph - m.pitch_rate * m.roll_rate * cph};
        const double up = g + m.heave_acc;
        grav = {-up * sth, up * cth * sph, up * cth * cph};
    }
    // specific force (what an accelerometer reads) at body position r from the rotation centre
    Vec3 specific_force(const Vec3& r) const { return add(grav, add(cross(al, r), cross(w, cross(w, r)))); }
    // body vector to world
    Vec3 to_world(const Vec3& v) const {
        // Rx(roll) then Ry(pitch)
        const Vec3 a{v.x, cph * v.y - sph * v.z, sph * v.y + cph * v.z};
        return {cth * a.x + sth * a.z, a.y, -sth * a.x + cth * a.z};
    }
};
}  // namespace

void specific_force_body(const MotionState& m, double g, const double r[3], double out[3]) {
    const Kinematics k(m, g);
    const Vec3 f = k.specific_force({r[0], r[1], r[2]});
    out[0] = f.x;
    out[1] = f.y;
    out[2] = f.z;
}

Plant::Plant(const Scenario& s, const PlantOptions& o)
    : s_(s), motion_(s, o.seed, o.random_phase), rng_(o.seed * 0x9E3779B97F4A7C15ULL + 12345) {
    dt_ = 1.0 / s.physics_rate_hz;
    substeps_ = s.substeps();
    truth_.hopper_g = o.hopper_g < 0 ? s.feeder.hopper_capacity_g : o.hopper_g;
    truth_.tray_g = o.tray_g;
    // per-run sensor biases, uniform up to the stated bound
    std::uniform_real_distribution<double> ub(-1.0, 1.0);
    for (int i = 0; i < 3; ++i) {
        gyro_bias_[i] = s.imu.gyro_bias_rad_s * ub(rng_);
        accel_bias_[i] = s.imu.accel_bias_m_s2 * ub(rng_);
    }
    next_pellet_g_ = draw_pellet();
}

double Plant::draw_pellet() {
    const double mean = s_.feeder.pellet_mass_g, cv = s_.feeder.pellet_mass_cv;
    if (cv <= 0) return mean;
    const double sig2 = std::log(1.0 + cv * cv);
    return std::exp(std::log(mean) - 0.5 * sig2 + std::sqrt(sig2) * gauss());
}

bool Plant::fault_active(FaultKind k) const {
    for (const Fault& f : s_.faults)
        if (f.kind == k && f.active(truth_.t_s)) return true;
    return false;
}

void Plant::launch(double mass_g, double t) {
    flight_.push_back({t + s_.feeder.fall_time_s, mass_g});
    truth_.in_flight_g += mass_g;
}

void Plant::physics_step(const ActuatorCommand& cmd_in, double t_tick_end) {
    const Feeder& fd = s_.feeder;
    const Scale& sc = s_.scale;
    const double g = s_.gravity_m_s2;

    motion_.advance();
    ++step_count_;
    truth_.t_s = static_cast<double>(step_count_) * dt_;  // no drift from summing dt
    const double t = truth_.t_s;
    const MotionState ms = motion_.at_step();
    truth_.pitch_rad = ms.pitch;
    truth_.roll_rad = ms.roll;
    truth_.heave_m = ms.heave;

    truth_.mcu_powered = !fault_active(FaultKind::kBrownout);
    ActuatorCommand cmd = cmd_in;
    if (!truth_.mcu_powered) cmd = ActuatorCommand{};  // no power, no drive
    const double duty = std::clamp(static_cast<double>(cmd.motor_duty), 0.0, 1.0);

    // belt: stiction below the dead zone, first-order lag above it
    const bool stalled = fault_active(FaultKind::kMotorStall);
    const double target = duty <= fd.deadzone_duty ? 0.0 : (duty - fd.deadzone_duty) / (1.0 - fd.deadzone_duty);
    if (stalled) {
        truth_.belt_speed = 0;
    } else if (fd.motor_time_constant_s <= 0) {
        truth_.belt_speed = target;
    } else {
        truth_.belt_speed += (target - truth_.belt_speed) * (1.0 - std::exp(-dt_ / fd.motor_time_constant_s));
    }
    const double speed = truth_.belt_speed;

    // flow: gain falls as the hopper fills, multiplicative OU irregularity, clumps in belt travel
    const double e = std::exp(-dt_ / fd.flow_noise_tau_s);
    ou_ = ou_ * e + std::sqrt(1.0 - e * e) * gauss();
    const double factor = std::max(0.0, 1.0 + fd.flow_noise_cv * ou_);
    const bool bridged = fault_active(FaultKind::kHopperBridge);
    double rate =
        fd.max_flow_g_s * speed * (1.0 - fd.hopper_gain_drop * truth_.hopper_g / fd.hopper_capacity_g) * factor;
    if (bridged || truth_.hopper_g <= 0) rate = 0;
    const double out = std::min(rate * dt_, truth_.hopper_g);
    truth_.hopper_g -= out;
    truth_.flow_g_s = out / dt_;
    pellet_acc_g_ += out;
    while (pellet_acc_g_ >= next_pellet_g_) {
        launch(next_pellet_g_, t);
        pellet_acc_g_ -= next_pellet_g_;
        next_pellet_g_ = draw_pellet();
    }
    if (!bridged && truth_.hopper_g > 0 && fd.clump_rate_hz > 0 && uni_(rng_) < fd.clump_rate_hz * speed * dt_) {
        const double m =
            std::min(truth_.hopper_g, fd.clump_mass_min_g + (fd.clump_mass_max_g - fd.clump_mass_min_g) * uni_(rng_));
        truth_.hopper_g -= m;
        launch(m, t);
    }
    // encoder on the belt shaft: one revolution carries about g_per_rev at full flow
    enc_rev_ += speed * (fd.max_flow_g_s / fd.g_per_rev) * dt_;

    // tray release: starts on the command's rising edge, takes release_time_s, leaves a residue
    if (cmd.release && !release_cmd_prev_ && release_t0_ < 0) {
        release_t0_ = t;
        release_from_g_ = truth_.tray_g;
        release_residue_g_ =
            std::min(truth_.tray_g, fd.residue_min_g + (fd.residue_max_g - fd.residue_min_g) * uni_(rng_));
    }
    release_cmd_prev_ = cmd.release;
    truth_.releasing = release_t0_ >= 0;
    if (truth_.releasing) {
        const double prog = fd.release_time_s > 0 ? std::min(1.0, (t - release_t0_) / fd.release_time_s) : 1.0;
        const double now = release_from_g_ - (release_from_g_ - release_residue_g_) * prog;
        const double moved = std::max(0.0, truth_.tray_g - now);
        truth_.tray_g -= moved;
        truth_.pond_g += moved;
        if (prog >= 1.0) release_t0_ = -1;
    }

    // landing pellets: onto the tray, past a tipped tray into the pond, or over a full tray
    const double v_impact = std::sqrt(2.0 * g * fd.fall_height_m);
    double impulse_n_s = 0;
    while (!flight_.empty() && flight_.front().land_t_s <= t + 1e-12) {
        const double m = flight_.front().mass_g;
        flight_.pop_front();
        truth_.in_flight_g -= m;
        if (truth_.releasing) {
            truth_.pond_g += m;
        } else if (truth_.tray_g + truth_.calibration_g + m > fd.tray_capacity_g) {
            truth_.spilled_g += m;
        } else {
            truth_.tray_g += m;
            impulse_n_s += m * 1e-3 * v_impact;
        }
    }
    if (flight_.empty()) truth_.in_flight_g = 0;  // no round-off residue

    // rigid-body specific force at the cell and at the IMU
    const Kinematics k(ms, g);
    const double R = s_.platform.pivot_to_scale_m;
    const Vec3 f_cell = k.specific_force({0, 0, R});
    const double on_tray_g = truth_.tray_g + truth_.calibration_g;  // the cell cannot tell feed from a weight
    const double load_kg = (sc.tare_mass_g + on_tray_g) * 1e-3;
    const double coupling = sc.transverse_coupling *
                            (1.0 + sc.transverse_light_load_gain * std::exp(-on_tray_g / sc.transverse_mass_decay_g));
    const double axial_n = load_kg * f_cell.z + impulse_n_s / dt_ * k.cth * k.cph;
    const double across_n = load_kg * (f_cell.x + f_cell.y);
    const double force_n = axial_n + coupling * across_n;
    // mechanical resonance of the cell and tray (semi-implicit Euler, stable for w dt << 1)
    const double wn = 2.0 * M_PI * sc.resonance_hz;
    if (step_count_ == 1) res_x_ = force_n;  // the rig starts at rest, its cell already loaded
    res_v_ += dt_ * (wn * wn * (force_n - res_x_) - 2.0 * sc.resonance_damping * wn * res_v_);
    res_x_ += dt_ * res_v_;
    // the converter averages the force over the window that ends at the tick
    if (t > t_tick_end - sc.adc_window_s + 1e-9) {
        win_sum_ += res_x_;
        ++win_n_;
    }

    // IMU: fusion lag on the angles (first order), specific force at its mounting point
    if (!lag_init_) {
        lag_pitch_ = ms.pitch;
        lag_roll_ = ms.roll;
        lag_init_ = true;
    } else if (s_.imu.fusion_lag_s > 0) {
        const double a = 1.0 - std::exp(-dt_ / s_.imu.fusion_lag_s);
        lag_pitch_ += (ms.pitch - lag_pitch_) * a;
        lag_roll_ += (ms.roll - lag_roll_) * a;
    } else {
        lag_pitch_ = ms.pitch;
        lag_roll_ = ms.roll;
    }
    const Vec3 r_imu{s_.imu.lever_arm_m[0], s_.imu.lever_arm_m[1], R + s_.imu.lever_arm_m[2]};
    const Vec3 f_imu = k.specific_force(r_imu);
    const Vec3 f_world = k.to_world(f_imu);  // = acceleration + g up: horizontal part is acceleration
    imu_gyro_[0] = k.w.x;
    imu_gyro_[1] = k.w.y;
    imu_gyro_[2] = k.w.z;
    imu_acc_[0] = f_imu.x;
    imu_acc_[1] = f_imu.y;
    imu_acc_[2] = f_imu.z;
    imu_horiz_[0] = f_world.x;
    imu_horiz_[1] = f_world.y;
}

SensorSample Plant::tick(const ActuatorCommand& cmd) {
    const Scale& sc = s_.scale;
    const Imu& im = s_.imu;
    const double t_end = static_cast<double>(step_count_ + substeps_) * dt_;
    win_sum_ = 0;
    win_n_ = 0;
    for (int i = 0; i < substeps_; ++i) physics_step(cmd, t_end);

    if (truth_.mcu_powered && !was_powered_) ++resets_;
    was_powered_ = truth_.mcu_powered;

    SensorSample out;
    // load cell: window mean, then white noise, random-walk drift, motor vibration
    const double tick_s = 1.0 / s_.control_rate_hz;
    const double force_g = (win_n_ > 0 ? win_sum_ / win_n_ : res_x_) / s_.gravity_m_s2 * 1e3;
    truth_.cell_force_g = force_g;
    drift_g_ += sc.drift_g_per_sqrt_h * std::sqrt(tick_s / 3600.0) * gauss();
    double grams =
        force_g + sc.noise_g_rms * gauss() + drift_g_ + sc.motor_vibration_g_rms * truth_.belt_speed * gauss();
    grams = std::clamp(grams, -sc.adc_full_scale_g, sc.adc_full_scale_g);
    int32_t counts = static_cast<int32_t>(std::lround(sc.adc_offset_counts + sc.adc_counts_per_g * grams));
    if (fault_active(FaultKind::kLoadcellDisconnected)) {
        counts = static_cast<int32_t>(std::lround(sc.adc_offset_counts + sc.adc_counts_per_g * sc.adc_full_scale_g));
    } else if (fault_active(FaultKind::kLoadcellStuck) && have_counts_) {
        counts = last_counts_;  // the converter repeats its last value
    }
    last_counts_ = counts;
    have_counts_ = true;
    out.load_counts = counts;
    out.load_new = true;

    // IMU: fused angles with lag, tilt error from horizontal acceleration, noise, resolution
    const bool silent = fault_active(FaultKind::kImuSilent);
    const bool stuck = fault_active(FaultKind::kImuStuck);
    if ((silent || stuck) && have_imu_) {
        out.pitch_rad = last_imu_.pitch_rad;
        out.roll_rad = last_imu_.roll_rad;
        for (int i = 0; i < 3; ++i) {
            out.gyro_rad_s[i] = last_imu_.gyro_rad_s[i];
            out.accel_m_s2[i] = last_imu_.accel_m_s2[i];
        }
        out.imu_new = !silent;
    } else {
        const double kt = im.fusion_accel_sensitivity_rad_per_m_s2;
        out.pitch_rad = static_cast<float>(
            quantize(lag_pitch_ + kt * imu_horiz_[0] + im.euler_noise_rad * gauss(), im.euler_resolution_rad));
        out.roll_rad = static_cast<float>(
            quantize(lag_roll_ + kt * imu_horiz_[1] + im.euler_noise_rad * gauss(), im.euler_resolution_rad));
        for (int i = 0; i < 3; ++i) {
            out.gyro_rad_s[i] = static_cast<float>(
                quantize(imu_gyro_[i] + gyro_bias_[i] + im.gyro_noise_rad_s * gauss(), im.gyro_resolution_rad_s));
            out.accel_m_s2[i] = static_cast<float>(
                quantize(imu_acc_[i] + accel_bias_[i] + im.accel_noise_m_s2 * gauss(), im.accel_resolution_m_s2));
        }
        out.imu_new = true;
        last_imu_ = out;
        have_imu_ = true;
    }
    out.encoder_counts = static_cast<uint32_t>(static_cast<uint64_t>(std::floor(enc_rev_ * s_.feeder.encoder_cpr)));
    if (!truth_.mcu_powered) {
        out.load_new = false;
        out.imu_new = false;
    }
    return out;
}

}  // namespace feeder::sim
