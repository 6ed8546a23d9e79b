// The outcome of a finished meal run: done, short or stopped, with its reason and the grams short.
#include "feeder/service/meal_outcome.hpp"

#include <algorithm>
#include <cstdio>
#include <map>

namespace feeder::service {

double short_tolerance_g(double planned_g) { return std::max(kShortMinG, kShortFraction * planned_g); }

namespace {

std::string grams(double g) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.1f g", g);
    return buf;
}

}  // namespace

std::optional<MealOutcome> meal_outcome(double planned_g, const std::vector<store::DoseRecord>& doses,
                                        const std::string& stop_reason) {
    double delivered_g = 0;
    bool stopped = false;
    std::size_t not_delivered = 0;
    std::map<std::string, int> why;  // fault (or status) of the doses not delivered
    for (const auto& d : doses) {
        if (!store::is_final(d.status)) return std::nullopt;
        delivered_g += d.delivered_g.value_or(0.0);
        if (d.fault == "stopped") stopped = true;
        if (d.status != store::DoseStatus::kDelivered) {
            ++not_delivered;
            ++why[d.fault.empty() ? std::string(store::to_string(d.status)) : d.fault];
        }
    }
    MealOutcome o;
    o.short_g = std::max(0.0, planned_g - delivered_g);
    std::string detail = grams(delivered_g) + " of " + grams(planned_g) + " delivered";
    if (o.short_g > 0) detail += ", " + grams(o.short_g) + " short";
    if (not_delivered) {
        detail +=
            "; " + std::to_string(not_delivered) + " of " + std::to_string(doses.size()) + " doses not delivered (";
        bool first = true;
        for (const auto& [w, n] : why) {
            detail += (first ? "" : ", ") + w + (n > 1 ? " x" + std::to_string(n) : "");
            first = false;
        }
        detail += ")";
    }
    if (stopped) {
        o.status = store::MealStatus::kStopped;
        o.reason = "stopped" + (stop_reason.empty() ? std::string(" by an emergency stop") : " (" + stop_reason + ")") +
                   ": " + detail;
        return o;
    }
    if (doses.empty() && planned_g > 0) {
        o.status = store::MealStatus::kShort;
        o.reason = "no dispenser could serve it: " + grams(planned_g) + " short";
        return o;
    }
    if (planned_g - delivered_g > short_tolerance_g(planned_g)) {
        o.status = store::MealStatus::kShort;
        o.reason = "short: " + detail;
        return o;
    }
    o.status = store::MealStatus::kDone;
    o.reason = doses.empty() ? "nothing to dose" : std::to_string(doses.size()) + " doses, " + detail;
    return o;
}

}  // namespace feeder::service
