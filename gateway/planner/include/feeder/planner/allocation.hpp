// One meal's mass split over a pond's zones and dispensers: availability, hoppers, failover, doses and rounding.
//
// The split, in order:
//  1. Zone targets: the meal total x zone weights (weights of the zones that can be served, summing to 1).
//  2. Within a zone the target is split equally over the dispensers that can serve: enabled (config and run
//     time), online, not faulted and with feed above the refill margin. Each takes at most
//     hopper_g - refill_margin_g (minus what earlier meals of the same plan take); the excess goes to the
//     zone's other dispensers. A dispenser that cannot serve gets nothing and its share moves to the others.
//  3. What a zone cannot place goes to its listed neighbours, in their order; then, if still left, over the
//     pond's other zones by weight; what no hopper can hold is `unserved_g`, with the reason.
//  4. A dispenser share below min_dose_g is merged onto another dispenser (same zone first, then the
//     neighbours, then any), and every share is cut into equal doses <= max_dose_g.
// Masses are in 0.1 g steps and every step uses integer 0.1 g units with largest-remainder apportionment, so
// the dispensers' masses sum to the meal total exactly unless some mass is unserved. `notes` says why.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "feeder/farm/farm.hpp"
#include "feeder/planner/zone_estimator.hpp"

namespace feeder::planner {

// What the gateway knows of a dispenser now (from the bus).
struct DispenserStatus {
    bool enabled = true;  // run-time switch; the config's `enabled` must be true as well
    bool online = false;
    bool faulted = false;
    std::optional<double> hopper_g;  // feed in the hopper; none: unknown (then up to the capacity is assumed)
};
// By dispenser id. A dispenser missing here is not served ("no state reported").
using Availability = std::map<std::string, DispenserStatus>;

struct DispenserShare {
    std::string dispenser;
    std::string zone;
    double mass_g = 0;
    std::vector<double> doses_g;  // each <= max_dose_g, summing to mass_g
};

struct ZoneShare {
    std::string zone;
    double weight = 0;  // the zone weight used (normalised over servable zones)
    double mass_g = 0;  // what its dispensers get after failover and merging
};

struct RefillRequest {
    std::string dispenser;
    double needed_g = 0;             // feed to add (rounded up to 0.1 g), never beyond the capacity
    std::optional<double> hopper_g;  // content when planned
    std::string before_meal;         // meal id
};

struct MealAllocation {
    std::string meal;
    double total_g = 0;                      // the mass asked for, 0.1 g resolution
    std::vector<ZoneShare> zones;            // every zone of the pond, pond order
    std::vector<DispenserShare> dispensers;  // those that get feed, config order
    double unserved_g = 0;
    std::string unserved_reason;
    std::vector<std::string> notes;
    std::vector<RefillRequest> refill_requests;
    // Per dispenser of the pond: what it would get if every hopper were full (for the day's refill planning).
    std::map<std::string, double> full_hopper_g;
};

// Options the day planner uses; the scheduler leaves them at their defaults.
struct AllocationOptions {
    std::map<std::string, double> hopper_used_g;  // already planned from each hopper by earlier meals
    bool ignore_hoppers = false;                  // split as if every hopper were full (past meals)
    bool refill_requests = true;                  // make this meal's refill requests
};

// Zones of the pond with at least one dispenser enabled in the config: only these get a weight.
std::vector<std::string> servable_zones(const farm::Farm& farm, const farm::Pond& pond);

// `weights`: ZoneEstimator::weights() for the pond (any zone missing counts 0). Throws std::invalid_argument for
// an unknown pond.
MealAllocation allocate_meal(const farm::Farm& farm, const std::string& pond_id, const std::string& meal_id,
                             double total_g, const std::vector<ZoneWeight>& weights, const Availability& availability,
                             const AllocationOptions& options = {});

// For the scheduler at meal time: weights from the estimator at `now` over the servable zones.
MealAllocation allocate_meal(const farm::Farm& farm, const std::string& pond_id, const std::string& meal_id,
                             double total_g, const ZoneEstimator& zones, const farm::UtcTime& now,
                             const Availability& availability);

}  // namespace feeder::planner
