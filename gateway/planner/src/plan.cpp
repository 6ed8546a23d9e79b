// Day and meal plans: the ration factors under the given conditions, meal gates, hopper use over the day, JSON.
#include "feeder/planner/plan.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <stdexcept>

#include "text.hpp"

namespace feeder::planner {

using json = nlohmann::json;
using detail::fixed;

namespace {

using Dg = std::int64_t;
Dg to_dg(double g) { return static_cast<Dg>(std::llround(g * 10.0)); }
double to_g(Dg dg) { return static_cast<double>(dg) / 10.0; }

// Largest remainder over the meal shares, so the meals sum to the day's ration exactly.
std::vector<Dg> split_by_shares(Dg total, const std::vector<farm::Meal>& meals) {
    std::vector<Dg> out(meals.size(), 0);
    if (total <= 0 || meals.empty()) return out;
    std::vector<std::pair<double, std::size_t>> rema;
    Dg given = 0;
    for (std::size_t i = 0; i < meals.size(); ++i) {
        const double exact = static_cast<double>(total) * meals[i].share;
        out[i] = static_cast<Dg>(std::floor(exact + 1e-9));
        given += out[i];
        rema.push_back({exact - static_cast<double>(out[i]), i});
    }
    std::sort(rema.begin(), rema.end(), [](const auto& a, const auto& b) {
        return a.first != b.first ? a.first > b.first : a.second < b.second;
    });
    for (std::size_t k = 0; given < total && k < rema.size(); ++k, ++given) out[rema[k].second] += 1;
    return out;
}

std::string hours(double h) { return fixed(h, 1) + " h"; }

struct Day {
    const farm::Pond* pond = nullptr;
    StockProjection stock;
    Factor rate, temperature, tray, water;
    Gate gate = Gate::kOpen;
    bool tray_skip = false;
    std::optional<farm::UtcTime> tray_at;
    Dg before_gate_dg = 0;  // biomass x rate x temperature x tray
    Dg daily_dg = 0;        // ... x water quality
    std::vector<std::string> reasons;
    ZoneEstimator zones;
    std::vector<std::string> servable;
};

// A reading's age at `now`; readings a little in the future (clock skew) count as fresh.
bool fresh(const farm::UtcTime& at, const farm::UtcTime& now, double max_age_h, double& age_h) {
    age_h = farm::hours_between(at, now);
    return std::fabs(age_h) <= max_age_h;
}

Day day_factors(const farm::Farm& farm, const std::string& pond_id, const farm::Date& date, const PlanInputs& in) {
    Day d;
    d.pond = farm.find_pond(pond_id);
    if (!d.pond) throw std::invalid_argument("no pond '" + pond_id + "'");
    const farm::Policies& pol = farm.policies;

    d.stock = project_stock(d.pond->stock, date);
    d.reasons.push_back(d.stock.reason);
    d.rate = rate_factor(farm.feeding_table, d.stock.abw_g);
    d.reasons.push_back(d.rate.reason);

    double age = 0;
    if (!in.temperature_c) {
        d.temperature = {1.0, "no temperature reading: no temperature factor applied"};
    } else if (!fresh(in.temperature_c->at, in.now, pol.observation_max_age_h, age)) {
        d.temperature = {1.0, "temperature reading " + hours(age) + " old (> " + hours(pol.observation_max_age_h) +
                                  "): ignored, no temperature factor applied"};
    } else {
        d.temperature = temperature_factor(pol.temperature, in.temperature_c->value);
    }
    d.reasons.push_back(d.temperature.reason);

    if (!in.last_tray_check || in.last_tray_check->trays.empty()) {
        d.tray = {1.0, "no tray check: no tray adjustment"};
    } else if (!fresh(in.last_tray_check->at, in.now, pol.tray.max_age_h, age)) {
        d.tray = {1.0, "tray check " + hours(age) + " old (> " + hours(pol.tray.max_age_h) +
                           "): ignored, no tray adjustment"};
    } else {
        double sum = 0;
        for (const auto& t : in.last_tray_check->trays) sum += t.leftover_pct;
        const TrayOutcome o = tray_rule(pol.tray, sum / static_cast<double>(in.last_tray_check->trays.size()));
        d.tray = o.factor;
        d.tray_skip = o.skip_next_meal;
        d.tray_at = in.last_tray_check->at;
    }
    d.reasons.push_back(d.tray.reason);

    if (!in.do_mg_l) {
        d.water = {1.0, "no DO reading: no DO limit applied"};
    } else if (!fresh(in.do_mg_l->at, in.now, pol.observation_max_age_h, age)) {
        d.water = {1.0, "DO reading " + hours(age) + " old (> " + hours(pol.observation_max_age_h) +
                            "): ignored, no DO limit applied"};
    } else {
        const WaterQuality w = water_quality_gate(pol, in.do_mg_l->value);
        d.water = w.factor;
        d.gate = w.gate;
    }
    d.reasons.push_back(d.water.reason);

    const double before_gate_g = d.stock.biomass_g * d.rate.value / 100.0 * d.temperature.value * d.tray.value;
    d.before_gate_dg = std::max<Dg>(0, to_dg(before_gate_g));
    d.daily_dg = std::max<Dg>(0, to_dg(before_gate_g * d.water.value));

    d.zones = in.zones;
    if (!in.zones.empty() && in.zones.pond() != d.pond->id)
        d.reasons.push_back("the zone estimate given is for pond '" + in.zones.pond() + "': priors used");
    else if (in.zones.empty())
        d.reasons.push_back("no zone estimate yet: zone priors used");
    if (d.zones.pond() != d.pond->id) d.zones = ZoneEstimator();
    d.zones.sync(*d.pond, pol.zone_model);
    d.servable = servable_zones(farm, *d.pond);
    return d;
}

// The first meal of the schedule strictly after `t` (looking at the day of t and the next).
std::optional<std::pair<farm::Date, std::string>> next_meal_after(const farm::Pond& pond, const farm::UtcTime& t,
                                                                  const time::Zone& zone) {
    const farm::Date first = zone.local_date(t);
    for (int k = 0; k <= 1; ++k) {
        const farm::Date day = farm::civil_from_days(farm::days_from_civil(first) + k);
        for (const auto& m : pond.meals)
            if (t < zone.to_utc(day, m.time)) return std::make_pair(day, m.id);
    }
    return std::nullopt;
}

// Status and reason of a meal under the day's gates.
void gate_meal(const Day& d, const farm::Date& date, const PlanInputs& in, PlannedMeal& pm) {
    std::vector<std::string> held, reduced;
    if (d.gate == Gate::kHold) held.push_back(d.water.reason);
    if (d.tray_skip && d.tray_at) {
        auto next = next_meal_after(*d.pond, *d.tray_at, in.zone);
        if (next && next->first == date && next->second == pm.meal)
            held.push_back(d.tray.reason + " (tray check of " + farm::to_rfc3339(*d.tray_at) + ")");
    }
    if (d.gate == Gate::kReduce) reduced.push_back(d.water.reason);
    if (d.temperature.value < 1.0) reduced.push_back(d.temperature.reason);
    if (!held.empty()) {
        pm.status = MealStatus::kHeld;
        for (const auto& r : held) pm.reason += (pm.reason.empty() ? "" : "; ") + r;
    } else if (!reduced.empty()) {
        pm.status = MealStatus::kReduced;
        for (const auto& r : reduced) pm.reason += (pm.reason.empty() ? "" : "; ") + r;
    }
}

farm::UtcTime later(const farm::UtcTime& a, const farm::UtcTime& b) { return a < b ? b : a; }

}  // namespace

const char* to_string(MealStatus s) {
    switch (s) {
        case MealStatus::kPlanned: return "planned";
        case MealStatus::kHeld: return "held";
        case MealStatus::kReduced: return "reduced";
    }
    return "planned";
}

Plan plan_pond_day(const farm::Farm& farm, const std::string& pond_id, const farm::Date& date, const PlanInputs& in) {
    Day d = day_factors(farm, pond_id, date, in);
    const farm::Policies& pol = farm.policies;
    Plan plan;
    plan.pond = pond_id;
    plan.date = date;
    plan.stock = d.stock;
    plan.rate_pct = d.rate;
    plan.temperature = d.temperature;
    plan.tray = d.tray;
    plan.water_quality = d.water;
    plan.daily_ration_g = to_g(d.daily_dg);
    plan.reasons = d.reasons;

    const std::vector<Dg> nominal = split_by_shares(d.before_gate_dg, d.pond->meals);
    const std::vector<Dg> total = split_by_shares(d.daily_dg, d.pond->meals);

    std::map<std::string, double> used_g;       // hopper draw of the upcoming meals so far
    std::map<std::string, double> rest_of_day;  // full-hopper share over the upcoming meals
    std::map<std::string, std::string> first_short;
    for (std::size_t i = 0; i < d.pond->meals.size(); ++i) {
        const farm::Meal& m = d.pond->meals[i];
        PlannedMeal pm;
        pm.meal = m.id;
        pm.time = m.time;
        pm.at = in.zone.to_utc(date, m.time);
        pm.share = m.share;
        pm.nominal_g = to_g(nominal[i]);
        gate_meal(d, date, in, pm);
        pm.allocation.meal = m.id;
        if (pm.status != MealStatus::kHeld) {
            const bool upcoming = in.now <= pm.at;
            AllocationOptions opt;
            opt.refill_requests = false;  // made once for the day below
            opt.ignore_hoppers = !upcoming;
            if (upcoming) opt.hopper_used_g = used_g;
            const auto weights = d.zones.weights(later(in.now, pm.at), &d.servable);
            pm.allocation = allocate_meal(farm, pond_id, m.id, to_g(total[i]), weights, in.dispensers, opt);
            if (upcoming) {
                for (const auto& [id, full_g] : pm.allocation.full_hopper_g) {
                    double got = 0;
                    for (const auto& s : pm.allocation.dispensers)
                        if (s.dispenser == id) got = s.mass_g;
                    used_g[id] += got;
                    rest_of_day[id] += full_g;
                    if (full_g > got + 0.05 && !first_short.count(id)) first_short[id] = m.id;
                }
            }
            for (const auto& n : pm.allocation.notes)
                if (std::find(plan.reasons.begin(), plan.reasons.end(), n) == plan.reasons.end())
                    plan.reasons.push_back(n);
        }
        plan.meals.push_back(std::move(pm));
    }
    for (const auto* disp : farm.dispensers_in_pond(pond_id)) {
        auto s = first_short.find(disp->id);
        if (s == first_short.end()) continue;
        auto st = in.dispensers.find(disp->id);
        if (st == in.dispensers.end() || !st->second.hopper_g) continue;  // unknown content: nothing to compute
        const double want = std::min(disp->hopper_capacity_g, rest_of_day[disp->id] + pol.refill_margin_g);
        const double needed = std::ceil((want - *st->second.hopper_g) * 10.0 - 1e-9) / 10.0;
        if (needed > 0) plan.refill_requests.push_back({disp->id, needed, st->second.hopper_g, s->second});
    }
    return plan;
}

PlannedMeal plan_meal(const farm::Farm& farm, const std::string& pond_id, const farm::Date& date,
                      const std::string& meal_id, const PlanInputs& in) {
    Day d = day_factors(farm, pond_id, date, in);
    std::size_t i = 0;
    while (i < d.pond->meals.size() && d.pond->meals[i].id != meal_id) ++i;
    if (i == d.pond->meals.size()) throw std::invalid_argument("no meal '" + meal_id + "' in pond '" + pond_id + "'");
    const farm::Meal& m = d.pond->meals[i];
    PlannedMeal pm;
    pm.meal = m.id;
    pm.time = m.time;
    pm.at = in.zone.to_utc(date, m.time);
    pm.share = m.share;
    pm.nominal_g = to_g(split_by_shares(d.before_gate_dg, d.pond->meals)[i]);
    gate_meal(d, date, in, pm);
    pm.allocation.meal = m.id;
    if (pm.status != MealStatus::kHeld) {
        const auto weights = d.zones.weights(later(in.now, pm.at), &d.servable);
        const auto per_meal = split_by_shares(d.daily_dg, d.pond->meals);
        const double meal_g = to_g(per_meal[i]);
        double this_and_later_g = 0;
        for (std::size_t j = i; j < per_meal.size(); ++j) this_and_later_g += to_g(per_meal[j]);
        const MakeUpGrant mu =
            cap_make_up(farm.policies, in.make_up_g, meal_g, to_g(d.daily_dg) - in.delivered_today_g - this_and_later_g,
                        d.tray.value, pm.status != MealStatus::kPlanned);
        pm.make_up_g = mu.granted_g;
        pm.make_up_reason = mu.reason;
        pm.allocation = allocate_meal(farm, pond_id, m.id, meal_g + mu.granted_g, weights, in.dispensers);
    }
    return pm;
}

MakeUpGrant cap_make_up(const farm::Policies& pol, double asked_g, double meal_g, double ration_left_g,
                        double tray_factor, bool held_or_reduced) {
    MakeUpGrant g;
    if (!(asked_g > 0)) return g;
    char buf[200];
    const auto say = [&](const char* fmt, double a, double b = 0) {
        std::snprintf(buf, sizeof buf, fmt, a, b);
        return std::string(buf);
    };
    if (pol.make_up == farm::MakeUp::kNone) {
        g.reason = say("%.1f g short earlier, not made up (policy none)", asked_g);
        return g;
    }
    if (held_or_reduced) {
        g.reason = say("%.1f g short earlier, not made up: this meal is held or reduced", asked_g);
        return g;
    }
    if (tray_factor < 1.0) {
        g.reason = say("%.1f g short earlier, not made up: the trays had feed left (tray x%.2f)", asked_g, tray_factor);
        return g;
    }
    const double by_meal = meal_g * pol.make_up_max_pct / 100.0;
    const double cap = std::max(0.0, std::min(by_meal, ration_left_g));
    g.granted_g = std::floor(std::min(asked_g, cap) * 10.0 + 1e-9) / 10.0;
    if (g.granted_g >= asked_g)
        g.reason = say("+%.1f g make-up of the earlier shortfall", g.granted_g);
    else if (cap == by_meal)
        g.reason =
            say("+%.1f g make-up of %.1f g short (capped at make_up_max_pct of this meal)", g.granted_g, asked_g);
    else
        g.reason = say("+%.1f g make-up of %.1f g short (capped by the day's ration)", g.granted_g, asked_g);
    return g;
}

namespace {
// Divides by a power of ten so the JSON shows 183.3, not 183.30000000000001.
double round_to(double v, double step) {
    const double k = std::round(1.0 / step);
    return std::round(v * k) / k;
}
json factor_json(const Factor& f) { return {{"value", round_to(f.value, 1e-4)}, {"reason", f.reason}}; }
}  // namespace

json to_json(const RefillRequest& r) {
    return {{"dispenser", r.dispenser},
            {"needed_g", r.needed_g},
            {"hopper_g", r.hopper_g ? json(*r.hopper_g) : json()},
            {"before_meal", r.before_meal}};
}

json to_json(const PlannedMeal& pm) {
    const MealAllocation& a = pm.allocation;
    json zones = json::array();
    for (const auto& z : a.zones)
        zones.push_back({{"zone", z.zone}, {"weight", round_to(z.weight, 1e-4)}, {"mass_g", z.mass_g}});
    json dispensers = json::array();
    for (const auto& s : a.dispensers)
        dispensers.push_back(
            {{"dispenser", s.dispenser}, {"zone", s.zone}, {"mass_g", s.mass_g}, {"doses", s.doses_g}});
    json refills = json::array();
    for (const auto& r : a.refill_requests) refills.push_back(to_json(r));
    return {{"meal", pm.meal},
            {"time", farm::to_string(pm.time)},
            {"at", farm::to_rfc3339(pm.at)},
            {"status", to_string(pm.status)},
            {"reason", pm.reason},
            {"share", pm.share},
            {"nominal_g", pm.nominal_g},
            {"make_up_g", pm.make_up_g},
            {"make_up_reason", pm.make_up_reason.empty() ? json() : json(pm.make_up_reason)},
            {"total_g", a.total_g},
            {"unserved_g", a.unserved_g},
            {"unserved_reason", a.unserved_reason.empty() ? json() : json(a.unserved_reason)},
            {"zones", zones},
            {"dispensers", dispensers},
            {"notes", a.notes},
            {"refill_requests", refills}};
}

json to_json(const Plan& p) {
    json meals = json::array();
    double planned = 0;
    for (const auto& m : p.meals) {
        json mj = to_json(m);
        mj.erase("refill_requests");  // the day's requests are at the plan level
        meals.push_back(mj);
        planned += m.allocation.total_g;
    }
    json refills = json::array();
    for (const auto& r : p.refill_requests) refills.push_back(to_json(r));
    return {{"pond", p.pond},
            {"date", farm::to_string(p.date)},
            {"daily_ration_g", p.daily_ration_g},
            {"planned_g", round_to(planned, 0.1)},
            {"stock",
             {{"count", std::round(p.stock.count)},
              {"abw_g", round_to(p.stock.abw_g, 0.01)},
              {"biomass_g", round_to(p.stock.biomass_g, 0.1)},
              {"days_since_sampling", p.stock.days_since_sampling}}},
            {"factors",
             {{"rate_pct", factor_json(p.rate_pct)},
              {"temperature", factor_json(p.temperature)},
              {"tray", factor_json(p.tray)},
              {"water_quality", factor_json(p.water_quality)}}},
            {"reasons", p.reasons},
            {"meals", meals},
            {"refill_requests", refills}};
}

}  // namespace feeder::planner
