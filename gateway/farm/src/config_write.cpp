// Writes a Farm back as a feeder-farm/1 document with every default spelled out (so it loads to the same Farm).
#include "feeder/farm/config.hpp"

namespace feeder::farm {
namespace {

json rect_json(const RectM& r) { return {{"x", r.x}, {"y", r.y}, {"w", r.w}, {"h", r.h}}; }

json pond_json(const Pond& p) {
    json meals = json::array();
    for (const auto& m : p.meals) meals.push_back({{"id", m.id}, {"time", to_string(m.time)}, {"share", m.share}});
    json zones = json::array();
    for (const auto& z : p.zones)
        zones.push_back({{"id", z.id},
                         {"name", z.name},
                         {"rect_m", rect_json(z.rect_m)},
                         {"neighbours", z.neighbours},
                         {"prior_weight", z.prior_weight}});
    return {{"id", p.id},
            {"name", p.name},
            {"area_m2", p.area_m2},
            {"stock",
             {{"count", p.stock.count},
              {"abw_g", p.stock.abw_g},
              {"sampled_on", to_string(p.stock.sampled_on)},
              {"growth_g_day", p.stock.growth_g_day},
              {"daily_mortality_pct", p.stock.daily_mortality_pct}}},
            {"meals", meals},
            {"zones", zones}};
}

json policies_json(const Policies& p) {
    json temp_rows = json::array();
    for (const auto& r : p.temperature.table)
        temp_rows.push_back({{"temperature_c", r.temperature_c}, {"factor", r.factor}});
    json tray_rows = json::array();
    for (const auto& r : p.tray.rules)
        tray_rows.push_back(
            {{"up_to_pct", r.up_to_pct}, {"adjust_pct", r.adjust_pct}, {"skip_next_meal", r.skip_next_meal}});
    return {{"missed_meal", to_string(p.missed_meal)},
            {"catch_up_window_min", p.catch_up_window_min},
            {"do_hold_below_mg_l", p.do_hold_below_mg_l},
            {"do_reduce_below_mg_l", p.do_reduce_below_mg_l},
            {"do_reduce_factor", p.do_reduce_factor},
            {"temperature",
             {{"optimum_min_c", p.temperature.optimum_min_c},
              {"optimum_max_c", p.temperature.optimum_max_c},
              {"table", temp_rows}}},
            {"tray", {{"max_age_h", p.tray.max_age_h}, {"rules", tray_rows}}},
            {"zone_model",
             {{"alpha", p.zone_model.alpha},
              {"half_life_h", p.zone_model.half_life_h},
              {"window_h", p.zone_model.window_h}}},
            {"max_dose_g", p.max_dose_g},
            {"min_dose_g", p.min_dose_g},
            {"refill_margin_g", p.refill_margin_g},
            {"observation_max_age_h", p.observation_max_age_h},
            {"make_up", to_string(p.make_up)},
            {"make_up_window_min", p.make_up_window_min},
            {"make_up_max_pct", p.make_up_max_pct}};
}

}  // namespace

json dispenser_json(const Dispenser& d) {
    return {{"id", d.id},
            {"pond", d.pond},
            {"zone", d.zone},
            {"bus", d.bus},
            {"unit_id", d.unit_id},
            {"position_m", {{"x", d.position_m.x}, {"y", d.position_m.y}}},
            {"hopper_capacity_g", d.hopper_capacity_g},
            {"controller", to_string(d.controller)},
            {"enabled", d.enabled}};
}

json to_json(const Farm& f) {
    json ponds = json::array();
    for (const auto& p : f.ponds) ponds.push_back(pond_json(p));
    json dispensers = json::array();
    for (const auto& d : f.dispensers) dispensers.push_back(dispenser_json(d));
    json table = json::array();
    for (const auto& r : f.feeding_table) table.push_back({{"abw_g", r.abw_g}, {"rate_pct_bw_day", r.rate_pct_bw_day}});
    json users = json::array();
    for (const auto& u : f.users) {
        json j = {{"name", u.name}, {"role", to_string(u.role)}};
        if (u.token_hash) j["token_hash"] = *u.token_hash;
        users.push_back(j);
    }
    json doc = {{"format", kFarmFormat},  {"farm", {{"name", f.name}, {"timezone", f.timezone}}},
                {"feeding_table", table}, {"policies", policies_json(f.policies)},
                {"ponds", ponds},         {"dispensers", dispensers},
                {"users", users}};
    if (!f.webhooks.empty()) {  // written only when there are some: older documents stay as they were
        json hooks = json::array();
        for (const auto& w : f.webhooks)
            hooks.push_back({{"id", w.id},
                             {"url", w.url},
                             {"secret", w.secret},
                             {"events", w.events},
                             {"enabled", w.enabled},
                             {"description", w.description}});
        doc["webhooks"] = hooks;
    }
    if (f.buses) {
        json buses = json::array();
        for (const auto& b : *f.buses) buses.push_back({{"name", b.name}, {"device", b.device}, {"baud", b.baud}});
        doc["buses"] = buses;
    }
    return doc;
}

}  // namespace feeder::farm
