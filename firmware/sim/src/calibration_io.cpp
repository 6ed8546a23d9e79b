// Calibration JSON: one schema for what the fit produces and what the firmware is given.
#include "feeder/sim/calibration_io.hpp"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

namespace feeder::sim {

using nlohmann::json;

namespace {
constexpr const char* kSchema = "feeder-calibration/1";

[[noreturn]] void fail(const std::string& field, const std::string& what) {
    throw CalibrationError(field + ": " + what);
}

const json& need(const json& j, const std::string& key, const std::string& path) {
    if (!j.is_object()) fail(path, "must be an object");
    if (!j.contains(key)) fail(path.empty() ? key : path + "." + key, "required field missing");
    return j.at(key);
}

float number(const json& j, const std::string& key, const std::string& path, double lo, double hi) {
    const json& v = need(j, key, path);
    const std::string f = path.empty() ? key : path + "." + key;
    if (!v.is_number()) fail(f, "must be a number");
    const double x = v.get<double>();
    if (!std::isfinite(x) || x < lo || x > hi) {
        std::ostringstream os;
        os << "must be within [" << lo << ", " << hi << "] (got " << x << ")";
        fail(f, os.str());
    }
    return static_cast<float>(x);
}

template <int N>
void array(const json& j, const std::string& key, const std::string& path, float (&out)[N]) {
    const json& v = need(j, key, path);
    const std::string f = path + "." + key;
    if (!v.is_array() || static_cast<int>(v.size()) != N)
        fail(f, "must be an array of " + std::to_string(N) + " numbers");
    for (int i = 0; i < N; ++i) {
        if (!v[i].is_number() || !std::isfinite(v[i].get<double>()))
            fail(f + "[" + std::to_string(i) + "]", "must be a finite number");
        out[i] = static_cast<float>(v[i].get<double>());
    }
}
}  // namespace

json calibration_to_json(const EstimatorConfig& c) {
    json j;
    j["schema"] = kSchema;
    j["tick_hz"] = c.tick_hz;
    j["linear"] = {{"offset_counts", c.lin_offset_counts}, {"counts_per_g", c.lin_counts_per_g}};
    j["paper"] = {{"coeffs", std::vector<float>(c.paper_c, c.paper_c + kPaperCoeffs)},
                  {"fir_taps", c.fir_taps},
                  {"fir_cutoff_hz", c.fir_cutoff_hz}};
    j["best"] = {{"coeffs", std::vector<float>(c.best_p, c.best_p + kBestCoeffs)},
                 {"noise_g", c.noise_g},
                 {"washout_s", c.washout_s},
                 {"flow_delay_ticks", c.flow_delay_ticks},
                 {"g_per_count", c.g_per_count}};
    return j;
}

EstimatorConfig calibration_from_json(const json& j) {
    EstimatorConfig c;
    const json& schema = need(j, "schema", "");
    if (!schema.is_string() || schema.get<std::string>() != kSchema)
        fail("schema", std::string("must be \"") + kSchema + "\"");
    c.tick_hz = number(j, "tick_hz", "", 0.1, 10000);
    const json& lin = need(j, "linear", "");
    c.lin_offset_counts = number(lin, "offset_counts", "linear", -1e9, 1e9);
    c.lin_counts_per_g = number(lin, "counts_per_g", "linear", -1e9, 1e9);
    if (c.lin_counts_per_g == 0.0f) fail("linear.counts_per_g", "must not be zero");
    const json& p = need(j, "paper", "");
    array(p, "coeffs", "paper", c.paper_c);
    const json& taps = need(p, "fir_taps", "paper");
    if (!taps.is_number_integer() || taps.get<int>() < 1 || taps.get<int>() > FirLowpass::kMaxTaps ||
        taps.get<int>() % 2 == 0)
        fail("paper.fir_taps", "must be an odd integer in [1, " + std::to_string(FirLowpass::kMaxTaps) + "]");
    c.fir_taps = static_cast<int16_t>(taps.get<int>());
    c.fir_cutoff_hz = number(p, "fir_cutoff_hz", "paper", 1e-4, 0.5 * c.tick_hz - 1e-6);
    const json& b = need(j, "best", "");
    array(b, "coeffs", "best", c.best_p);
    if (c.best_p[kCountsPerG] == 0.0f) fail("best.coeffs[1]", "counts per gram must not be zero");
    if (!(c.best_p[kCdG] > 0.0f)) fail("best.coeffs[8]", "coupling decay mass must be > 0");
    c.noise_g = number(b, "noise_g", "best", 1e-3, 1e4);
    c.washout_s = number(b, "washout_s", "best", 0.1, 1e5);
    const json& d = need(b, "flow_delay_ticks", "best");
    if (!d.is_number_integer() || d.get<int>() < 0 || d.get<int>() > 7)
        fail("best.flow_delay_ticks", "must be an integer in [0, 7]");
    c.flow_delay_ticks = static_cast<int16_t>(d.get<int>());
    c.g_per_count = number(b, "g_per_count", "best", 0.0, 1e3);
    return c;
}

EstimatorConfig load_calibration(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw CalibrationError(path + ": cannot open file");
    json j;
    try {
        j = json::parse(in);
    } catch (const json::parse_error& e) {
        throw CalibrationError(path + ": not valid JSON: " + e.what());
    }
    try {
        return calibration_from_json(j);
    } catch (const CalibrationError& e) {
        throw CalibrationError(path + ": " + e.what());
    }
}

void save_calibration(const std::string& path, const json& j) {
    const std::string tmp = path + ".tmp";
    {
        std::ofstream out(tmp, std::ios::trunc);
        if (!out) throw CalibrationError(path + ": cannot write");
        out << j.dump(2) << "\n";
        if (!out) throw CalibrationError(path + ": write failed");
    }
    if (std::rename(tmp.c_str(), path.c_str()) != 0) {
        std::remove(tmp.c_str());
        throw CalibrationError(path + ": cannot rename temporary file into place");
    }
}

}  // namespace feeder::sim
