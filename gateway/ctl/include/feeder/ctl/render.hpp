// Human-readable output of each feederctl command, from the API's JSON (shapes of service.hpp).
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace feeder::ctl {

using json = nlohmann::json;

// status: farm line, ponds table (paused, conditions), dispensers table (online, mode, faults,
// hopper_g, the dose in progress).
std::string render_status(const json& farm, const json& ponds, const json& dispensers);
// plan: header (ration, factors, reasons), per meal a zones and a dispensers table, held and
// reduced meals with their reason, refill requests.
std::string render_plan(const json& plan);
std::string render_meals(const json& meal_runs);
std::string render_doses(const json& doses);
std::string render_events(const json& events);
// healthz: overall status and every check, nested checks as dotted names ("buses.bus0").
std::string render_health(const json& health);

// One-line summaries, each ending in '\n'.
std::string describe_dose(const json& dose);  // "dose 42: dispenser d1 (pond p1, zone z1), target 120.0 g, pending"
std::string describe_pond(const json& pond);
std::string describe_event(const json& event);
std::string describe_observation(const json& observation);
// Progress while waiting: status, and the dispenser's progress_pct and mass when its state says
// it is on this dose (dispenser may be null).
std::string progress_line(const json& dose, const json& dispenser);

// Statuses after which a dose does not change any more.
bool dose_is_final(const std::string& status);

}  // namespace feeder::ctl
