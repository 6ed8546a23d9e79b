// A pond's feeding plan for one farm-local day, and one meal's plan at meal time; JSON as the API's "Plan".
//
// plan_pond_day() previews a whole day under the conditions given (the latest DO and temperature, the last tray
// check, the zone estimate, the dispensers' state now); the scheduler calls plan_meal() at each meal with fresh
// inputs, so a preview made in the morning does not decide the evening meal. Time is always a parameter: no
// clock is read, no file or network touched. Each meal's instant is its local time on the plan date in the
// farm's zone (time::Zone::to_utc), so a plan across a daylight-saving change agrees with the scheduler.
//
// Conditions: a DO or temperature reading older than policies.observation_max_age_h (at `now`) is ignored and
// the plan says so; so is a tray check older than policies.tray.max_age_h.
// Meal status: "held" when DO is below the hold threshold, or for the first meal after a tray check whose
// leftover falls in a skip band (aqtinfo: more than 50 % left => skip the next meal); "reduced" when DO or
// temperature lowers the ration; "planned" otherwise. Tray adjustments are applied to the table ration of the
// day (they do not compound from day to day: the feeding table stays the baseline).
// Hoppers over the day: upcoming meals draw on each hopper in turn; meals before `now` are split as if hoppers
// were full and draw nothing. One refill request per dispenser that falls short, before the first meal it
// cannot serve, for enough to serve the rest of the day (within its capacity).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/farm/farm.hpp"
#include "feeder/planner/allocation.hpp"
#include "feeder/planner/ration.hpp"
#include "feeder/planner/zone_estimator.hpp"
#include "feeder/time/time.hpp"

namespace feeder::planner {

struct Reading {
    double value = 0;
    farm::UtcTime at;
};

struct TrayReading {
    std::string zone;  // informational here (the zone estimator uses it); the tray rule takes the pond mean
    double leftover_pct = 0;
};
struct TrayCheck {
    farm::UtcTime at;  // when the trays were read (1-3 h after a meal)
    std::vector<TrayReading> trays;
};

struct PlanInputs {
    farm::UtcTime now;
    time::Zone zone;  // the farm's (farm.timezone); maps each meal's local time on the date to its instant
    std::optional<Reading> do_mg_l;
    std::optional<Reading> temperature_c;
    std::optional<TrayCheck> last_tray_check;
    ZoneEstimator zones;      // the pond's; an empty one or another pond's means the priors
    Availability dispensers;  // by dispenser id
    // plan_meal only: the make-up the farm's policy asks for this meal (what an earlier meal did not deliver),
    // and what the pond was fed so far today (the ration cap); cap_make_up decides what is granted.
    double make_up_g = 0;
    double delivered_today_g = 0;
};

// The make-up rule's caps (issue 14). Granted, to 0.1 g: the asked grams, but
//  - nothing when the policy is none, the meal is held or reduced (DO or temperature say feed less), or the
//    tray rule cut the day's ration (tray factor below 1: feed was left on the trays);
//  - at most make_up_max_pct of the meal's own plan;
//  - at most what keeps the day within its ration: ration - delivered today - this and the later meals' plans.
struct MakeUpGrant {
    double granted_g = 0;
    std::string reason;  // why granted or capped ("" when nothing was asked)
};
MakeUpGrant cap_make_up(const farm::Policies& policies, double asked_g, double meal_g, double ration_left_g,
                        double tray_factor, bool held_or_reduced);

enum class MealStatus { kPlanned, kHeld, kReduced };
const char* to_string(MealStatus s);  // "planned", "held", "reduced"

struct PlannedMeal {
    std::string meal;
    farm::LocalTime time;
    farm::UtcTime at;
    MealStatus status = MealStatus::kPlanned;
    std::string reason;  // why held / reduced ("" when planned)
    double share = 0;
    double nominal_g = 0;  // its share of the ration before the meal gates (DO, tray skip)
    double make_up_g = 0;  // added by the make-up rule (in allocation.total_g)
    std::string make_up_reason;
    MealAllocation allocation;  // total_g, zones, dispensers, doses, unserved_g; empty when held
};

struct Plan {
    std::string pond;
    farm::Date date;
    StockProjection stock;
    Factor rate_pct;  // value in % of biomass per day
    Factor temperature;
    Factor tray;
    Factor water_quality;
    double daily_ration_g = 0;  // biomass x rate x temperature x tray x water quality, 0.1 g
    std::vector<std::string> reasons;
    std::vector<PlannedMeal> meals;
    std::vector<RefillRequest> refill_requests;
};

// Throws std::invalid_argument for an unknown pond.
Plan plan_pond_day(const farm::Farm& farm, const std::string& pond_id, const farm::Date& date,
                   const PlanInputs& inputs);
// One meal with fresh inputs: its status and allocation against the hoppers as they are now, with this meal's
// refill requests. Throws std::invalid_argument for an unknown pond or meal.
PlannedMeal plan_meal(const farm::Farm& farm, const std::string& pond_id, const farm::Date& date,
                      const std::string& meal_id, const PlanInputs& inputs);

nlohmann::json to_json(const Plan& plan);
nlohmann::json to_json(const PlannedMeal& meal);
nlohmann::json to_json(const RefillRequest& r);

}  // namespace feeder::planner
