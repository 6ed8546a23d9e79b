// How far a unit's recorded dose may be from the plant's truth, taken from the estimator's benchmark file, never from the test's own results.
#pragma once

#include <algorithm>
#include <cmath>
#include <fstream>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

namespace feeder::test {

// A recorded dose is the difference of two steady readings of the tray (the tare before the fill,
// the tray after the settle), each within the best pipeline's worst steady error on the scenario,
// plus the scale's error in proportion to the mass: the largest change of the steady bias between
// the empty tray and a known mass, per gram. Both come from docs/bench/estimator-<scenario>.json,
// which the bench_files_* tests keep equal to what the current code measures, so a test bound
// follows the estimator instead of a number picked from a run of the test itself.
struct DoseTolerance {
    double reading_g = 0;  // steady_max_abs_error_g of the best pipeline
    double per_g = 0;      // max over the benchmark's masses of |bias(m) - bias(0)| / m
    double at(double mass_g) const { return 2 * reading_g + per_g * mass_g; }
};

inline DoseTolerance dose_tolerance_for(const std::string& scenario) {
    const std::string path = std::string(FEEDER_BENCH_DIR) + "/estimator-" + scenario + ".json";
    std::ifstream f(path);
    if (!f) throw std::runtime_error("no estimator benchmark " + path + ": run make bench-regen");
    const auto best = nlohmann::json::parse(f).at("pipelines").at("best");
    DoseTolerance t;
    t.reading_g = best.at("steady_max_abs_error_g").get<double>();
    double bias0 = 0;
    for (const auto& m : best.at("per_mass"))
        if (m.at("mass_g").get<double>() == 0.0) bias0 = m.at("bias_g").get<double>();
    for (const auto& m : best.at("per_mass")) {
        const double mass_g = m.at("mass_g").get<double>();
        if (mass_g > 0) t.per_g = std::max(t.per_g, std::fabs(m.at("bias_g").get<double>() - bias0) / mass_g);
    }
    return t;
}

// The widest of the public scenarios' bounds: a reading taken right after a fill, on a tray still
// ringing from the pellets' impacts and the settle cut short by its timeout, has a tail that the
// lab's steady figure does not cover (measured on the paper-lab soak: p95 67 mg, but single doses
// up to 237 mg short, 4.5 x the lab's steady worst), so no single dose may be worse than a steady
// reading on the roughest water; the bulk is held to the scenario's own bound by the caller.
inline DoseTolerance dose_tolerance_worst() {
    DoseTolerance w;
    for (const char* s : {"still", "paper-lab", "random-sea"}) {
        const DoseTolerance t = dose_tolerance_for(s);
        w.reading_g = std::max(w.reading_g, t.reading_g);
        w.per_g = std::max(w.per_g, t.per_g);
    }
    return w;
}

}  // namespace feeder::test
