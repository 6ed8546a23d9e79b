// The calibration file (JSON) that the firmware loads: estimator configuration <-> JSON, validated.
#pragma once
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "feeder/estimator.hpp"

namespace feeder::sim {

class CalibrationError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

nlohmann::json calibration_to_json(const EstimatorConfig& c);
// Throws CalibrationError naming the field for anything missing, mistyped or out of range.
EstimatorConfig calibration_from_json(const nlohmann::json& j);
EstimatorConfig load_calibration(const std::string& path);
// Writes atomically (temporary file, then rename): a half-written calibration never exists.
void save_calibration(const std::string& path, const nlohmann::json& j);

}  // namespace feeder::sim
