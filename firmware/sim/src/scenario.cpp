// Strict scenario loader: every field required unless optional, unknown fields rejected, ranges checked.
#include "feeder/sim/scenario.hpp"

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

namespace feeder::sim {

using nlohmann::json;

const char* fault_kind_name(FaultKind k) {
    switch (k) {
        case FaultKind::kMotorStall: return "motor_stall";
        case FaultKind::kHopperBridge: return "hopper_bridge";
        case FaultKind::kLoadcellStuck: return "loadcell_stuck";
        case FaultKind::kLoadcellDisconnected: return "loadcell_disconnected";
        case FaultKind::kImuStuck: return "imu_stuck";
        case FaultKind::kImuSilent: return "imu_silent";
        case FaultKind::kBrownout: return "brownout";
    }
    return "?";
}

int Scenario::substeps() const { return static_cast<int>(std::lround(physics_rate_hz / control_rate_hz)); }

namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) { throw ScenarioError(path + ": " + what); }

// Walks one JSON object, records which keys were used, and rejects the rest.
class Obj {
public:
    Obj(const json& j, std::string path) : j_(j), path_(std::move(path)) {
        if (!j_.is_object()) fail(path_.empty() ? "(top level)" : path_, "must be an object");
    }
    std::string at(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
    bool has(const std::string& key) const { return j_.contains(key); }
    const json& raw(const std::string& key) {
        used_.insert(key);
        if (!j_.contains(key)) fail(at(key), "required field missing");
        return j_.at(key);
    }
    double num(const std::string& key, double lo, double hi, bool lo_open = false) {
        const json& v = raw(key);
        if (!v.is_number()) fail(at(key), "must be a number");
        const double x = v.get<double>();
        if (!std::isfinite(x)) fail(at(key), "must be finite");
        if (lo_open ? !(x > lo) : !(x >= lo)) {
            std::ostringstream os;
            os << "must be " << (lo_open ? "> " : ">= ") << lo << " (got " << x << ")";
            fail(at(key), os.str());
        }
        if (x > hi) {
            std::ostringstream os;
            os << "must be <= " << hi << " (got " << x << ")";
            fail(at(key), os.str());
        }
        return x;
    }
    double pos(const std::string& key, double hi = 1e12) { return num(key, 0.0, hi, true); }
    double nonneg(const std::string& key, double hi = 1e12) { return num(key, 0.0, hi, false); }
    int integer(const std::string& key, int lo, int hi) {
        const json& v = raw(key);
        if (!v.is_number_integer()) fail(at(key), "must be an integer");
        const long long x = v.get<long long>();
        if (x < lo || x > hi) {
            std::ostringstream os;
            os << "must be in [" << lo << ", " << hi << "] (got " << x << ")";
            fail(at(key), os.str());
        }
        return static_cast<int>(x);
    }
    std::string str(const std::string& key) {
        const json& v = raw(key);
        if (!v.is_string()) fail(at(key), "must be a string");
        return v.get<std::string>();
    }
    void range(const std::string& key, double& lo, double& hi, double min_allowed) {
        const json& v = raw(key);
        if (!v.is_array() || v.size() != 2 || !v[0].is_number() || !v[1].is_number())
            fail(at(key), "must be an array of two numbers [min, max]");
        lo = v[0].get<double>();
        hi = v[1].get<double>();
        if (!std::isfinite(lo) || !std::isfinite(hi) || lo < min_allowed || hi < lo)
            fail(at(key), "must satisfy " + std::to_string(min_allowed) + " <= min <= max");
    }
    Obj child(const std::string& key) { return Obj(raw(key), at(key)); }
    void finish() const {
        for (auto it = j_.begin(); it != j_.end(); ++it)
            if (!used_.count(it.key())) fail(at(it.key()), "unknown field");
    }

private:
    const json& j_;
    std::string path_;
    std::set<std::string> used_;
};

DofSpectrum parse_dof(Obj o, const char* rms_key, double rms_max) {
    DofSpectrum d;
    d.natural_period_s = o.pos("natural_period_s", 1e4);
    d.damping = o.pos("damping", 10.0);
    d.rms = o.nonneg(rms_key, rms_max);
    o.finish();
    return d;
}

}  // namespace

Scenario parse_scenario(const std::string& text) {
    json j;
    try {
        j = json::parse(text);
    } catch (const json::parse_error& e) {
        throw ScenarioError(std::string("(file): not valid JSON: ") + e.what());
    } catch (const json::out_of_range& e) {
        // A number no double can hold (1e400) is a range error in nlohmann, not a parse error (fuzz_scenario).
        throw ScenarioError(std::string("(file): a number is out of range for a double: ") + e.what());
    }
    Scenario s;
    Obj top(j, "");
    if (top.str("schema") != "feeder-scenario/1") fail("schema", "must be \"feeder-scenario/1\"");
    s.name = top.str("name");
    if (s.name.empty()) fail("name", "must not be empty");
    s.description = top.str("description");
    s.physics_rate_hz = top.num("physics_rate_hz", 1.0, 1e6);
    s.control_rate_hz = top.num("control_rate_hz", 0.1, 1e4);
    const double ratio = s.physics_rate_hz / s.control_rate_hz;
    if (ratio < 1.0 || std::fabs(ratio - std::round(ratio)) > 1e-9)
        fail("physics_rate_hz", "must be a whole multiple of control_rate_hz");
    s.gravity_m_s2 = top.num("gravity_m_s2", 1.0, 30.0);

    {
        Obj p = top.child("platform");
        Platform& pl = s.platform;
        const std::string motion = p.str("motion");
        pl.pivot_to_scale_m = p.nonneg("pivot_to_scale_m", 10.0);
        if (motion == "still") {
            pl.motion = Motion::kStill;
        } else if (motion == "slider_crank") {
            pl.motion = Motion::kSliderCrank;
            pl.crank_rpm = p.nonneg("crank_rpm", 1e4);
            pl.crank_radius_m = p.pos("crank_radius_m", 10.0);
            pl.pivot_distance_m = p.pos("pivot_distance_m", 100.0);
            if (pl.crank_radius_m >= pl.pivot_distance_m)
                fail("platform.crank_radius_m", "must be smaller than pivot_distance_m");
            pl.crank_phase_rad = p.num("crank_phase_rad", -1e3, 1e3);
        } else if (motion == "random_sea") {
            pl.motion = Motion::kRandomSea;
            pl.significant_wave_height_m = p.pos("significant_wave_height_m", 100.0);
            pl.peak_period_s = p.pos("peak_period_s", 1e3);
            pl.gamma = p.num("gamma", 1.0, 20.0);
            pl.components = p.integer("components", 1, 100000);
            pl.pitch = parse_dof(p.child("pitch"), "rms_rad", 1.0);
            pl.roll = parse_dof(p.child("roll"), "rms_rad", 1.0);
            pl.heave = parse_dof(p.child("heave"), "rms_m", 10.0);
        } else {
            fail("platform.motion",
                 "must be one of \"still\", \"slider_crank\", \"random_sea\" (got \"" + motion + "\")");
        }
        p.finish();
    }
    {
        Obj f = top.child("feeder");
        Feeder& fd = s.feeder;
        fd.hopper_capacity_g = f.pos("hopper_capacity_g");
        fd.max_flow_g_s = f.pos("max_flow_g_s");
        fd.hopper_gain_drop = f.num("hopper_gain_drop", 0.0, 0.99);
        fd.motor_time_constant_s = f.nonneg("motor_time_constant_s", 1e3);
        fd.deadzone_duty = f.num("deadzone_duty", 0.0, 0.95);
        fd.flow_noise_cv = f.nonneg("flow_noise_cv", 5.0);
        fd.flow_noise_tau_s = f.pos("flow_noise_tau_s", 1e4);
        fd.clump_rate_hz = f.nonneg("clump_rate_hz", 1e3);
        f.range("clump_mass_g", fd.clump_mass_min_g, fd.clump_mass_max_g, 0.0);
        fd.pellet_mass_g = f.pos("pellet_mass_g", 1e3);
        fd.pellet_mass_cv = f.nonneg("pellet_mass_cv", 5.0);
        fd.fall_time_s = f.nonneg("fall_time_s", 10.0);
        fd.fall_height_m = f.nonneg("fall_height_m", 10.0);
        fd.encoder_cpr = f.integer("encoder_cpr", 1, 1 << 24);
        fd.g_per_rev = f.pos("g_per_rev");
        fd.tray_capacity_g = f.pos("tray_capacity_g");
        fd.release_time_s = f.nonneg("release_time_s", 1e3);
        f.range("residue_g", fd.residue_min_g, fd.residue_max_g, 0.0);
        f.finish();
    }
    {
        Obj c = top.child("scale");
        Scale& sc = s.scale;
        sc.tare_mass_g = c.nonneg("tare_mass_g");
        sc.adc_counts_per_g = c.num("adc_counts_per_g", 1e-6, 1e9, true);
        sc.adc_offset_counts = c.num("adc_offset_counts", -8388608.0, 8388607.0);
        sc.adc_full_scale_g = c.pos("adc_full_scale_g");
        if (std::fabs(sc.adc_offset_counts) + sc.adc_counts_per_g * sc.adc_full_scale_g > 2147483647.0)
            fail("scale.adc_full_scale_g", "counts at full scale overflow a 32-bit reading");
        sc.adc_window_s = c.pos("adc_window_s", 1e3);
        if (sc.adc_window_s > 1.0 / s.control_rate_hz + 1e-12)
            fail("scale.adc_window_s", "must not exceed one control period (1 / control_rate_hz)");
        sc.noise_g_rms = c.nonneg("noise_g_rms");
        sc.drift_g_per_sqrt_h = c.nonneg("drift_g_per_sqrt_h");
        sc.resonance_hz = c.pos("resonance_hz", 1e5);
        if (sc.resonance_hz >= 0.25 * s.physics_rate_hz)
            fail("scale.resonance_hz", "must be below a quarter of physics_rate_hz to be integrated");
        sc.resonance_damping = c.pos("resonance_damping", 100.0);
        sc.transverse_coupling = c.num("transverse_coupling", -10.0, 10.0);
        sc.transverse_light_load_gain = c.nonneg("transverse_light_load_gain", 100.0);
        sc.transverse_mass_decay_g = c.pos("transverse_mass_decay_g");
        sc.motor_vibration_g_rms = c.nonneg("motor_vibration_g_rms");
        c.finish();
    }
    {
        Obj m = top.child("imu");
        Imu& im = s.imu;
        const json& la = m.raw("lever_arm_m");
        if (!la.is_array() || la.size() != 3) fail("imu.lever_arm_m", "must be an array of three numbers [x, y, z]");
        for (int i = 0; i < 3; ++i) {
            if (!la[i].is_number() || !std::isfinite(la[i].get<double>()) || std::fabs(la[i].get<double>()) > 10.0)
                fail("imu.lever_arm_m[" + std::to_string(i) + "]", "must be a number within +-10 m");
            im.lever_arm_m[i] = la[i].get<double>();
        }
        im.euler_resolution_rad = m.nonneg("euler_resolution_rad", 1.0);
        im.euler_noise_rad = m.nonneg("euler_noise_rad", 1.0);
        im.fusion_lag_s = m.nonneg("fusion_lag_s", 10.0);
        im.fusion_accel_sensitivity_rad_per_m_s2 = m.num("fusion_accel_sensitivity_rad_per_m_s2", -1.0, 1.0);
        im.gyro_noise_rad_s = m.nonneg("gyro_noise_rad_s", 10.0);
        im.gyro_bias_rad_s = m.nonneg("gyro_bias_rad_s", 10.0);
        im.gyro_resolution_rad_s = m.nonneg("gyro_resolution_rad_s", 1.0);
        im.accel_noise_m_s2 = m.nonneg("accel_noise_m_s2", 100.0);
        im.accel_bias_m_s2 = m.nonneg("accel_bias_m_s2", 100.0);
        im.accel_resolution_m_s2 = m.nonneg("accel_resolution_m_s2", 10.0);
        m.finish();
    }
    if (top.has("faults")) {
        const json& fl = top.raw("faults");
        if (!fl.is_array()) fail("faults", "must be an array");
        for (size_t i = 0; i < fl.size(); ++i) {
            Obj f(fl[i], "faults[" + std::to_string(i) + "]");
            Fault ft;
            const std::string kind = f.str("kind");
            static const std::pair<const char*, FaultKind> kinds[] = {
                {"motor_stall", FaultKind::kMotorStall},
                {"hopper_bridge", FaultKind::kHopperBridge},
                {"loadcell_stuck", FaultKind::kLoadcellStuck},
                {"loadcell_disconnected", FaultKind::kLoadcellDisconnected},
                {"imu_stuck", FaultKind::kImuStuck},
                {"imu_silent", FaultKind::kImuSilent},
                {"brownout", FaultKind::kBrownout},
            };
            bool found = false;
            for (const auto& [n, k] : kinds)
                if (kind == n) {
                    ft.kind = k;
                    found = true;
                }
            if (!found)
                fail(f.at("kind"), "unknown fault kind \"" + kind +
                                       "\" (motor_stall, hopper_bridge, loadcell_stuck, "
                                       "loadcell_disconnected, imu_stuck, imu_silent, brownout)");
            ft.at_s = f.nonneg("at_s", 1e9);
            if (f.has("duration_s")) ft.duration_s = f.pos("duration_s", 1e9);
            f.finish();
            s.faults.push_back(ft);
        }
    }
    top.finish();
    return s;
}

Scenario load_scenario(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw ScenarioError(path + ": cannot open file");
    std::stringstream ss;
    ss << in.rdbuf();
    try {
        return parse_scenario(ss.str());
    } catch (const ScenarioError& e) {
        throw ScenarioError(path + ": " + e.what());
    }
}

}  // namespace feeder::sim
