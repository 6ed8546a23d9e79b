// Ration factors: projected stock, feeding-table rate, temperature, tray rule and DO gate, each with its reason.
#include "feeder/planner/ration.hpp"

#include <algorithm>
#include <cmath>

#include "text.hpp"

namespace feeder::planner {

using detail::fixed;

StockProjection project_stock(const farm::Stock& stock, const farm::Date& on) {
    StockProjection s;
    const std::int64_t days = farm::days_between(stock.sampled_on, on);
    s.days_since_sampling = std::max<std::int64_t>(0, days);
    const double d = static_cast<double>(s.days_since_sampling);
    s.count = static_cast<double>(stock.count) * std::pow(1.0 - stock.daily_mortality_pct / 100.0, d);
    s.abw_g = stock.abw_g + stock.growth_g_day * d;
    s.biomass_g = s.count * s.abw_g;
    s.reason = std::to_string(stock.count) + " shrimp at " + fixed(stock.abw_g, 2) + " g sampled " +
               farm::to_string(stock.sampled_on);
    if (days < 0)
        s.reason += " (after this day: the sampling is used as is)";
    else if (days > 0)
        s.reason += "; " + std::to_string(days) + " d on at " + fixed(stock.growth_g_day, 2) + " g/d and " +
                    fixed(stock.daily_mortality_pct, 2) + " %/d mortality";
    s.reason += ": " + fixed(s.count, 0) + " shrimp x " + fixed(s.abw_g, 2) + " g = " + fixed(s.biomass_g / 1000.0, 2) +
                " kg biomass";
    return s;
}

double feeding_rate_pct(const std::vector<farm::FeedingRow>& table, double abw_g) {
    if (table.empty()) return 0.0;
    if (abw_g <= table.front().abw_g) return table.front().rate_pct_bw_day;
    if (abw_g >= table.back().abw_g) return table.back().rate_pct_bw_day;
    for (std::size_t i = 1; i < table.size(); ++i) {
        if (abw_g <= table[i].abw_g) {
            const auto& a = table[i - 1];
            const auto& b = table[i];
            const double t = (abw_g - a.abw_g) / (b.abw_g - a.abw_g);
            return a.rate_pct_bw_day + t * (b.rate_pct_bw_day - a.rate_pct_bw_day);
        }
    }
    return table.back().rate_pct_bw_day;
}

Factor rate_factor(const std::vector<farm::FeedingRow>& table, double abw_g) {
    Factor f;
    f.value = feeding_rate_pct(table, abw_g);
    f.reason = "ABW " + fixed(abw_g, 2) + " g: " + fixed(f.value, 2) + " % of biomass per day (feeding table";
    if (!table.empty() && abw_g < table.front().abw_g)
        f.reason += ", below its first row " + fixed(table.front().abw_g, 2) + " g";
    else if (!table.empty() && abw_g > table.back().abw_g)
        f.reason += ", above its last row " + fixed(table.back().abw_g, 2) + " g";
    f.reason += ")";
    return f;
}

Factor temperature_factor(const farm::TemperaturePolicy& p, double temperature_c) {
    Factor f;
    const auto& t = p.table;
    double v = 1.0;
    if (!t.empty()) {
        if (temperature_c <= t.front().temperature_c)
            v = t.front().factor;
        else if (temperature_c >= t.back().temperature_c)
            v = t.back().factor;
        else
            for (std::size_t i = 1; i < t.size(); ++i)
                if (temperature_c <= t[i].temperature_c) {
                    const double u =
                        (temperature_c - t[i - 1].temperature_c) / (t[i].temperature_c - t[i - 1].temperature_c);
                    v = t[i - 1].factor + u * (t[i].factor - t[i - 1].factor);
                    break;
                }
    }
    const std::string optimum = fixed(p.optimum_min_c, 0) + "-" + fixed(p.optimum_max_c, 0) + " °C";
    const std::string at = fixed(temperature_c, 1) + " °C";
    if (temperature_c > p.optimum_max_c) {
        // Heat: intake rises without growth (DOMAIN.md), so never raise; the table may still lower.
        v = std::min(v, 1.0);
        f.reason = at + " above the optimum " + optimum + ": ration capped at x" + fixed(v, 2) +
                   " (in heat shrimp eat more without growing faster)";
    } else if (temperature_c < p.optimum_min_c) {
        f.reason =
            at + " below the optimum " + optimum + ": ration " + (v < 1.0 ? "cut to" : "kept at") + " x" + fixed(v, 2);
    } else {
        f.reason = at + " within the optimum " + optimum + ": x" + fixed(v, 2);
    }
    f.value = v;
    return f;
}

TrayOutcome tray_rule(const farm::TrayPolicy& p, double leftover_pct) {
    TrayOutcome out;
    out.leftover_pct = leftover_pct;
    const farm::TrayRule* band = nullptr;
    double lower = 0;
    for (const auto& r : p.rules) {
        if (leftover_pct <= r.up_to_pct) {
            band = &r;
            break;
        }
        lower = r.up_to_pct;
    }
    if (!band) {
        out.factor = {1.0,
                      "trays " + fixed(leftover_pct, 0) + " % left: no band of the tray rule covers it, ration kept"};
        return out;
    }
    out.skip_next_meal = band->skip_next_meal;
    out.factor.value = 1.0 + band->adjust_pct / 100.0;
    std::string text = band->up_to_pct <= 0        ? "trays all eaten (0 % left)"
                       : &*p.rules.begin() == band ? "trays " + fixed(leftover_pct, 0) + " % left (band up to " +
                                                         fixed(band->up_to_pct, 0) + " %)"
                                                   : "trays " + fixed(leftover_pct, 0) + " % left (band " +
                                                         fixed(lower, 0) + "-" + fixed(band->up_to_pct, 0) + " %)";
    if (band->adjust_pct == 0.0)
        text += band->skip_next_meal ? "" : ": ration kept";
    else
        text += ": ration " + detail::signed_pct(band->adjust_pct);
    if (band->skip_next_meal) text += (band->adjust_pct == 0.0 ? ": " : ", ") + std::string("next meal skipped");
    out.factor.reason = text;
    return out;
}

WaterQuality water_quality_gate(const farm::Policies& p, double do_mg_l) {
    WaterQuality w;
    const std::string at = "DO " + fixed(do_mg_l, 1) + " mg/L";
    if (do_mg_l < p.do_hold_below_mg_l) {
        w.gate = Gate::kHold;
        w.factor = {0.0, at + " < hold " + fixed(p.do_hold_below_mg_l, 1) + " mg/L: meal held"};
    } else if (do_mg_l < p.do_reduce_below_mg_l) {
        w.gate = Gate::kReduce;
        w.factor = {p.do_reduce_factor, at + " < reduce " + fixed(p.do_reduce_below_mg_l, 1) + " mg/L: ration x" +
                                            fixed(p.do_reduce_factor, 2)};
    } else {
        w.factor = {1.0, at + " >= " + fixed(p.do_reduce_below_mg_l, 1) + " mg/L: no limit"};
    }
    return w;
}

}  // namespace feeder::planner
