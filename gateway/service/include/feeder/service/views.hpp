// The API's JSON views of the farm's parts (Dispenser, Zone, Pond), built from typed snapshots in one place each.
#pragma once

#include <optional>

#include <string>

#include "feeder/api/service.hpp"
#include "feeder/farm/farm.hpp"
#include "feeder/planner/zone_estimator.hpp"
#include "feeder/service/stream.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

// A pond's run-time switches (kept in the store, see MealScheduler).
struct PondRuntime {
    bool paused = false;
    std::string paused_reason;
    std::optional<TimeMs> paused_until_ms;  // farm time the scheduler resumes it by itself (finding 9)
};

// Dispenser: its configuration and `state`; `unit` null or unseen: the state is unknown.
api::json dispenser_json(const farm::Dispenser& d, const UnitView* unit);
// Zone: with the estimate (and any override) of `estimator` at `now_ms`; null: priors only.
api::json zone_json(const farm::Farm& farm, const farm::Pond& pond, const farm::Zone& z,
                    const planner::ZoneEstimator* estimator, TimeMs now_ms);
// Pond: its configuration, pause switch, zones and latest water readings (from the store).
api::json pond_json(const farm::Farm& farm, const farm::Pond& pond, const PondRuntime& rt,
                    const planner::ZoneEstimator* estimator, store::Store& store, TimeMs now_ms);

}  // namespace feeder::service
