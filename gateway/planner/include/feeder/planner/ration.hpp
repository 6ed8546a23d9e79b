// The daily ration and its factors: stock projection, feeding-table rate, temperature, feed trays, dissolved oxygen.
//
//   daily ration_g = biomass_g x rate_pct / 100 x temperature factor x tray factor x water-quality factor
//   biomass_g      = count x (1 - mortality_pct/100)^days x (abw_g + growth_g_day x days),  days since sampling
//
// Each factor comes with its value and a reason a person can read in the plan ("DO 2.6 mg/L < hold 3.0 mg/L:
// meal held"), as commercial controllers log "feeding cancelled due to O2". Pure functions of the farm's
// policies and the readings; the freshness of readings is decided by the caller (plan.hpp).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "feeder/farm/farm.hpp"

namespace feeder::planner {

struct Factor {
    double value = 1.0;
    std::string reason;
};

struct StockProjection {
    std::int64_t days_since_sampling = 0;  // plan date - sampling date, 0 when the plan date is before it
    double count = 0;                      // live shrimp after mortality (fractional: an expectation)
    double abw_g = 0;
    double biomass_g = 0;
    std::string reason;
};
StockProjection project_stock(const farm::Stock& stock, const farm::Date& on);

// Linear on ABW between the table's rows, clamped to the first / last row outside them.
double feeding_rate_pct(const std::vector<farm::FeedingRow>& table, double abw_g);
Factor rate_factor(const std::vector<farm::FeedingRow>& table, double abw_g);  // value in % of biomass per day

// Interpolated in the policy's table, clamped at its ends; never above 1 above the optimum (a heat cap).
Factor temperature_factor(const farm::TemperaturePolicy& policy, double temperature_c);

struct TrayOutcome {
    Factor factor;  // 1 + adjust_pct / 100 of the matching band
    bool skip_next_meal = false;
    double leftover_pct = 0;  // the pond's mean over the trays checked
};
// The band with the smallest up_to_pct >= leftover_pct (the aqtinfo rule by default).
TrayOutcome tray_rule(const farm::TrayPolicy& policy, double leftover_pct);

enum class Gate { kOpen, kReduce, kHold };
struct WaterQuality {
    Factor factor;  // 0 (hold), do_reduce_factor or 1
    Gate gate = Gate::kOpen;
};
WaterQuality water_quality_gate(const farm::Policies& policies, double do_mg_l);

}  // namespace feeder::planner
