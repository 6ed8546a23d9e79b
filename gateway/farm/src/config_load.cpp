// Loads and validates a feeder-farm/1 document: every error with the pointer of its field and what to fix.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "feeder/farm/config.hpp"
#include "json_reader.hpp"

namespace feeder::farm {

bool operator==(const ConfigError& a, const ConfigError& b) { return a.pointer == b.pointer && a.message == b.message; }

std::string to_string(const ConfigError& e) {
    return (e.pointer.empty() ? "(document)" : e.pointer) + ": " + e.message;
}

namespace {

using namespace detail;

// Share sums are checked to this tolerance: shares typed as 0.3/0.2/... are not exact in binary.
constexpr double kShareTolerance = 1e-6;
constexpr std::size_t kMaxBusName = 31;  // the bridge's line name field
const std::vector<int> kBauds = {1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600};

bool timezone_shape_ok(const std::string& tz) {
    // "UTC", "Asia/Ho_Chi_Minh", "America/Argentina/Buenos_Aires", "Etc/GMT+7": letters first, then
    // letters, digits, '_', '+', '-' in '/'-separated parts. Existence is the service's check (tz database).
    if (tz.empty() || tz.size() > 64 || tz.front() == '/' || tz.back() == '/') return false;
    if (!std::isalpha(static_cast<unsigned char>(tz.front()))) return false;
    char prev = 0;
    for (char c : tz) {
        const bool ok = std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '+' || c == '-' || c == '/';
        if (!ok || (c == '/' && prev == '/')) return false;
        prev = c;
    }
    return true;
}

// The rule of openapi.json UserCreate.name (^[a-z0-9_.-]{1,64}$): a user the config makes is one the API
// could have made, so both name the same people. This module does not read the schema: the farm and API
// tests check both against the same names.
bool user_name_ok(const std::string& s) {
    if (s.empty() || s.size() > 64) return false;
    return std::all_of(s.begin(), s.end(), [](char c) {
        return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' || c == '_' || c == '-';
    });
}

bool lower_hex_64(const std::string& s) {
    return s.size() == 64 &&
           std::all_of(s.begin(), s.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

std::optional<std::string> read_slug(ObjectReader& o, const char* key, Errors& e) {
    auto s = o.string(key, Need::kRequired);
    if (s && !is_slug(*s)) {
        e.add(o.at(key), "must be a slug of a-z, 0-9 and '-' (1-64 chars), got " + in_quotes(*s));
        return std::nullopt;
    }
    return s;
}

std::optional<std::string> read_name(ObjectReader& o, const char* key, Errors& e) {
    auto s = o.string(key, Need::kRequired);
    if (s && s->empty()) {
        e.add(o.at(key), "must not be empty");
        return std::nullopt;
    }
    return s;
}

// A number checked against a range; the message carries the unit and the value found.
struct Range {
    std::optional<double> gt, ge, lt, le;
};
std::string range_text(const Range& r, const std::string& unit) {
    std::vector<std::string> parts;
    const std::string u = unit.empty() ? "" : " " + unit;
    if (r.gt) parts.push_back("> " + num(*r.gt) + u);
    if (r.ge) parts.push_back(">= " + num(*r.ge) + u);
    if (r.lt) parts.push_back("< " + num(*r.lt) + u);
    if (r.le) parts.push_back("<= " + num(*r.le) + u);
    return join(parts, " and ");
}
bool in_range(double v, const Range& r) {
    return (!r.gt || v > *r.gt) && (!r.ge || v >= *r.ge) && (!r.lt || v < *r.lt) && (!r.le || v <= *r.le);
}
// Reads key into out (leaving the default when absent and optional). False when present but bad.
bool read_number(ObjectReader& o, const char* key, Need need, Range r, const std::string& unit, double& out,
                 Errors& e) {
    const bool present = o.has(key);
    auto v = o.number(key, need);
    if (!v) return !present && need == Need::kOptional;
    if (!in_range(*v, r)) {
        e.add(o.at(key), "must be " + range_text(r, unit) + ", got " + num(*v));
        return false;
    }
    out = *v;
    return true;
}

// ---- feeding table -------------------------------------------------------------------------------------------
std::vector<FeedingRow> read_feeding_table(const json& arr, const std::string& p, Errors& e) {
    std::vector<FeedingRow> rows;
    if (arr.size() < 2)
        e.add(p, "needs at least 2 rows {abw_g, rate_pct_bw_day} to interpolate, got " + std::to_string(arr.size()));
    for (std::size_t i = 0; i < arr.size(); ++i) {
        ObjectReader o(arr[i], ptr(p, i), e, {"abw_g", "rate_pct_bw_day"});
        FeedingRow row;
        const bool a = read_number(o, "abw_g", Need::kRequired, {0.0, {}, {}, 200.0}, "g", row.abw_g, e);
        const bool r =
            read_number(o, "rate_pct_bw_day", Need::kRequired, {0.0, {}, {}, 100.0}, "%/day", row.rate_pct_bw_day, e);
        if (a && !rows.empty() && row.abw_g <= rows.back().abw_g)
            e.add(o.at("abw_g"), "rows must be sorted by strictly increasing abw_g: " + num(row.abw_g) +
                                     " g comes after " + num(rows.back().abw_g) + " g");
        if (a && r) rows.push_back(row);
    }
    return rows;
}

// ---- policies ------------------------------------------------------------------------------------------------
void read_temperature(const json& j, const std::string& p, TemperaturePolicy& t, Errors& e) {
    ObjectReader o(j, p, e, {"optimum_min_c", "optimum_max_c", "table"});
    const bool mn = read_number(o, "optimum_min_c", Need::kOptional, {{}, 0.0, {}, 45.0}, "°C", t.optimum_min_c, e);
    const bool mx = read_number(o, "optimum_max_c", Need::kOptional, {{}, 0.0, {}, 45.0}, "°C", t.optimum_max_c, e);
    if (mn && mx && t.optimum_max_c < t.optimum_min_c)
        e.add(o.at("optimum_max_c"),
              "must be >= optimum_min_c (" + num(t.optimum_min_c) + " °C), got " + num(t.optimum_max_c));
    if (const json* arr = o.array("table", Need::kOptional)) {
        t.table.clear();
        const std::string tp = o.at("table");
        if (arr->empty()) e.add(tp, "needs at least 1 row {temperature_c, factor}");
        for (std::size_t i = 0; i < arr->size(); ++i) {
            ObjectReader r((*arr)[i], ptr(tp, i), e, {"temperature_c", "factor"});
            TemperatureRow row;
            const bool tc =
                read_number(r, "temperature_c", Need::kRequired, {{}, 0.0, {}, 45.0}, "°C", row.temperature_c, e);
            const bool f = read_number(r, "factor", Need::kRequired, {{}, 0.0, {}, 1.5}, "", row.factor, e);
            if (tc && !t.table.empty() && row.temperature_c <= t.table.back().temperature_c)
                e.add(r.at("temperature_c"),
                      "rows must be sorted by strictly increasing temperature_c: " + num(row.temperature_c) +
                          " °C comes after " + num(t.table.back().temperature_c) + " °C");
            // Heat: shrimp eat more without growing faster (DOMAIN.md), so above the optimum the table may cap
            // or cut rations but never raise them.
            if (tc && f && mx && row.temperature_c > t.optimum_max_c && row.factor > 1.0)
                e.add(r.at("factor"), "must be <= 1 above the optimum (" + num(t.optimum_max_c) +
                                          " °C): cap rations in heat, do not raise them; got " + num(row.factor));
            if (tc && f) t.table.push_back(row);
        }
    }
}

void read_tray(const json& j, const std::string& p, TrayPolicy& t, Errors& e) {
    ObjectReader o(j, p, e, {"rules", "max_age_h"});
    read_number(o, "max_age_h", Need::kOptional, {0.0, {}, {}, 24.0 * 14}, "h", t.max_age_h, e);
    const json* arr = o.array("rules", Need::kOptional);
    if (!arr) return;
    t.rules.clear();
    const std::string rp = o.at("rules");
    if (arr->empty()) e.add(rp, "needs at least 1 band {up_to_pct, adjust_pct, skip_next_meal}");
    for (std::size_t i = 0; i < arr->size(); ++i) {
        ObjectReader r((*arr)[i], ptr(rp, i), e, {"up_to_pct", "adjust_pct", "skip_next_meal"});
        TrayRule rule;
        const bool u = read_number(r, "up_to_pct", Need::kRequired, {{}, 0.0, {}, 100.0}, "%", rule.up_to_pct, e);
        const bool a = read_number(r, "adjust_pct", Need::kOptional, {-100.0, {}, {}, 50.0}, "%", rule.adjust_pct, e);
        auto skip = r.boolean("skip_next_meal", Need::kOptional);
        if (skip) rule.skip_next_meal = *skip;
        if (u && !t.rules.empty() && rule.up_to_pct <= t.rules.back().up_to_pct)
            e.add(r.at("up_to_pct"), "bands must be sorted by strictly increasing up_to_pct: " + num(rule.up_to_pct) +
                                         " % comes after " + num(t.rules.back().up_to_pct) + " %");
        if (u && a) t.rules.push_back(rule);
    }
    if (!arr->empty() && !t.rules.empty() && t.rules.size() == arr->size() && t.rules.back().up_to_pct != 100.0)
        e.add(ptr(ptr(rp, arr->size() - 1), "up_to_pct"),
              "the last band must end at 100 % so every leftover has a rule, got " + num(t.rules.back().up_to_pct));
}

void read_zone_model(const json& j, const std::string& p, ZoneModelPolicy& z, Errors& e) {
    ObjectReader o(j, p, e, {"alpha", "half_life_h", "window_h"});
    read_number(o, "alpha", Need::kOptional, {0.0, {}, {}, 1.0}, "", z.alpha, e);
    read_number(o, "half_life_h", Need::kOptional, {0.0, {}, {}, {}}, "h", z.half_life_h, e);
    read_number(o, "window_h", Need::kOptional, {0.0, {}, {}, {}}, "h", z.window_h, e);
}

Policies read_policies(const json* j, const std::string& p, Errors& e) {
    Policies pol = default_policies();
    if (!j) return pol;
    ObjectReader o(*j, p, e,
                   {"missed_meal", "catch_up_window_min", "do_hold_below_mg_l", "do_reduce_below_mg_l",
                    "do_reduce_factor", "temperature", "tray", "zone_model", "max_dose_g", "min_dose_g",
                    "refill_margin_g", "observation_max_age_h", "make_up", "make_up_window_min", "make_up_max_pct"});
    if (auto s = o.string("missed_meal", Need::kOptional)) {
        if (auto m = missed_meal_from_string(*s))
            pol.missed_meal = *m;
        else
            e.add(o.at("missed_meal"), "must be \"skip\" or \"catch_up\", got " + in_quotes(*s));
    }
    if (auto v = o.integer("catch_up_window_min", Need::kOptional)) {
        if (*v < 0 || *v > 720)
            e.add(o.at("catch_up_window_min"), "must be between 0 and 720 min, got " + std::to_string(*v));
        else
            pol.catch_up_window_min = static_cast<int>(*v);
    }
    const bool hold =
        read_number(o, "do_hold_below_mg_l", Need::kOptional, {{}, 0.0, {}, 20.0}, "mg/L", pol.do_hold_below_mg_l, e);
    const bool reduce = read_number(o, "do_reduce_below_mg_l", Need::kOptional, {{}, 0.0, {}, 20.0}, "mg/L",
                                    pol.do_reduce_below_mg_l, e);
    if (hold && reduce && pol.do_reduce_below_mg_l < pol.do_hold_below_mg_l)
        e.add(o.at("do_reduce_below_mg_l"), "must be >= do_hold_below_mg_l (" + num(pol.do_hold_below_mg_l) +
                                                " mg/L), got " + num(pol.do_reduce_below_mg_l));
    read_number(o, "do_reduce_factor", Need::kOptional, {0.0, {}, {}, 1.0}, "", pol.do_reduce_factor, e);
    if (const json* t = o.object("temperature", Need::kOptional))
        read_temperature(*t, o.at("temperature"), pol.temperature, e);
    if (const json* t = o.object("tray", Need::kOptional)) read_tray(*t, o.at("tray"), pol.tray, e);
    if (const json* z = o.object("zone_model", Need::kOptional))
        read_zone_model(*z, o.at("zone_model"), pol.zone_model, e);
    const bool mx = read_number(o, "max_dose_g", Need::kOptional, {0.0, {}, {}, 100000.0}, "g", pol.max_dose_g, e);
    const bool mn = read_number(o, "min_dose_g", Need::kOptional, {{}, 0.0, {}, {}}, "g", pol.min_dose_g, e);
    // A share just over max_dose_g becomes two doses of about max/2 each; they must not fall below the minimum.
    if (mx && mn && pol.max_dose_g < 2 * pol.min_dose_g)
        e.add(o.at("max_dose_g"), "must be >= 2 x min_dose_g (" + num(2 * pol.min_dose_g) +
                                      " g) so that splitting a share never makes a dose below the minimum, got " +
                                      num(pol.max_dose_g));
    read_number(o, "refill_margin_g", Need::kOptional, {{}, 0.0, {}, {}}, "g", pol.refill_margin_g, e);
    read_number(o, "observation_max_age_h", Need::kOptional, {0.0, {}, {}, {}}, "h", pol.observation_max_age_h, e);
    if (auto s = o.string("make_up", Need::kOptional)) {
        if (auto m = make_up_from_string(*s))
            pol.make_up = *m;
        else
            e.add(o.at("make_up"), "must be \"none\", \"next_meal\" or \"window\", got " + in_quotes(*s));
    }
    if (auto v = o.integer("make_up_window_min", Need::kOptional)) {
        if (*v < 0 || *v > 1440)
            e.add(o.at("make_up_window_min"), "must be between 0 and 1440 min, got " + std::to_string(*v));
        else
            pol.make_up_window_min = static_cast<int>(*v);
    }
    read_number(o, "make_up_max_pct", Need::kOptional, {{}, 0.0, {}, 100.0}, "%", pol.make_up_max_pct, e);
    return pol;
}

// ---- ponds ---------------------------------------------------------------------------------------------------
void read_stock(const json& j, const std::string& p, Stock& s, Errors& e) {
    ObjectReader o(j, p, e, {"count", "abw_g", "sampled_on", "growth_g_day", "daily_mortality_pct"});
    if (auto c = o.integer("count", Need::kRequired)) {
        if (*c < 0)
            e.add(o.at("count"), "must be >= 0 shrimp, got " + std::to_string(*c));
        else
            s.count = *c;
    }
    read_number(o, "abw_g", Need::kRequired, {0.0, {}, {}, 200.0}, "g", s.abw_g, e);
    if (auto d = o.string("sampled_on", Need::kRequired)) {
        if (auto date = parse_date(*d))
            s.sampled_on = *date;
        else
            e.add(o.at("sampled_on"), "must be a date YYYY-MM-DD, got " + in_quotes(*d));
    }
    read_number(o, "growth_g_day", Need::kRequired, {{}, 0.0, {}, 5.0}, "g/day", s.growth_g_day, e);
    read_number(o, "daily_mortality_pct", Need::kOptional, {{}, 0.0, 100.0, {}}, "%/day", s.daily_mortality_pct, e);
}

void read_meals(const json& arr, const std::string& p, std::vector<Meal>& meals, Errors& e) {
    if (arr.empty()) e.add(p, "needs at least 1 meal {id, time, share}");
    std::size_t with_share = 0;
    bool all_ok = true;
    std::set<std::string> ids;
    for (std::size_t i = 0; i < arr.size(); ++i) {
        const std::size_t before = e.size();
        ObjectReader o(arr[i], ptr(p, i), e, {"id", "time", "share"});
        Meal m;
        if (auto id = read_slug(o, "id", e)) {
            if (!ids.insert(*id).second) e.add(o.at("id"), "duplicate meal id " + in_quotes(*id) + " in this pond");
            m.id = *id;
        }
        if (auto t = o.string("time", Need::kRequired)) {
            if (auto lt = parse_local_time(*t)) {
                m.time = *lt;
                if (!meals.empty() && !(meals.back().time < m.time))
                    e.add(o.at("time"), "meals must be in time order without repeats: " + *t + " comes after " +
                                            to_string(meals.back().time));
            } else {
                e.add(o.at("time"), "must be a local time HH:MM between 00:00 and 23:59, got " + in_quotes(*t));
            }
        }
        if (o.has("share")) {
            ++with_share;
            read_number(o, "share", Need::kRequired, {0.0, {}, {}, 1.0}, "", m.share, e);
        }
        if (e.size() != before) all_ok = false;
        meals.push_back(m);
    }
    if (with_share != 0 && with_share != arr.size()) {
        e.add(p, "give a share on every meal or on none (none: equal shares); " + std::to_string(with_share) + " of " +
                     std::to_string(arr.size()) + " have one");
        return;
    }
    if (!all_ok || meals.empty()) return;
    if (with_share == 0) {
        for (auto& m : meals) m.share = 1.0 / static_cast<double>(meals.size());
        return;
    }
    double sum = 0;
    for (const auto& m : meals) sum += m.share;
    if (std::fabs(sum - 1.0) > kShareTolerance)
        e.add(p, "meal shares must sum to 1 (fractions of the daily ration), got " + num(sum));
}

// Zones whose rect_m did not load: positions are not checked against them (that would only echo the error).
using BadRects = std::set<std::string>;

void read_zones(const json& arr, const std::string& p, std::vector<Zone>& zones, BadRects& bad_rects, Errors& e) {
    if (arr.empty()) e.add(p, "needs at least 1 zone {id, name, rect_m}");
    for (std::size_t i = 0; i < arr.size(); ++i) {
        ObjectReader o(arr[i], ptr(p, i), e, {"id", "name", "rect_m", "neighbours", "prior_weight"});
        Zone z;
        if (auto id = read_slug(o, "id", e)) z.id = *id;
        if (auto n = read_name(o, "name", e)) z.name = *n;
        bool rect_ok = false;
        if (const json* r = o.object("rect_m", Need::kRequired)) {
            ObjectReader ro(*r, o.at("rect_m"), e, {"x", "y", "w", "h"});
            rect_ok = read_number(ro, "x", Need::kRequired, {}, "m", z.rect_m.x, e);
            rect_ok &= read_number(ro, "y", Need::kRequired, {}, "m", z.rect_m.y, e);
            rect_ok &= read_number(ro, "w", Need::kRequired, {0.0, {}, {}, {}}, "m", z.rect_m.w, e);
            rect_ok &= read_number(ro, "h", Need::kRequired, {0.0, {}, {}, {}}, "m", z.rect_m.h, e);
        }
        if (!rect_ok) bad_rects.insert(z.id);
        if (const json* nb = o.array("neighbours", Need::kOptional)) {
            for (std::size_t k = 0; k < nb->size(); ++k) {
                if ((*nb)[k].is_string())
                    z.neighbours.push_back((*nb)[k].get<std::string>());
                else
                    e.add(ptr(o.at("neighbours"), k), "must be a zone id (string), got " + shown((*nb)[k]));
            }
        }
        read_number(o, "prior_weight", Need::kOptional, {{}, 0.0, {}, {}}, "", z.prior_weight, e);
        zones.push_back(z);
    }
}

Pond read_pond(const json& j, const std::string& p, BadRects& bad_rects, Errors& e) {
    Pond pond;
    ObjectReader o(j, p, e, {"id", "name", "area_m2", "stock", "meals", "zones"});
    if (!o.valid()) return pond;
    if (auto id = read_slug(o, "id", e)) pond.id = *id;
    if (auto n = read_name(o, "name", e)) pond.name = *n;
    read_number(o, "area_m2", Need::kRequired, {0.0, {}, {}, {}}, "m²", pond.area_m2, e);
    if (const json* s = o.object("stock", Need::kRequired)) read_stock(*s, o.at("stock"), pond.stock, e);
    if (const json* m = o.array("meals", Need::kRequired)) read_meals(*m, o.at("meals"), pond.meals, e);
    if (const json* z = o.array("zones", Need::kRequired)) read_zones(*z, o.at("zones"), pond.zones, bad_rects, e);
    double prior_sum = 0;
    for (const auto& z : pond.zones) prior_sum += z.prior_weight;
    if (!pond.zones.empty() && prior_sum <= 0)
        e.add(o.at("zones"), "at least one zone needs prior_weight > 0 (the planner needs somewhere to feed)");
    return pond;
}

// Zone neighbours and farm-wide zone id uniqueness, once every pond is read.
void check_zone_links(const std::vector<Pond>& ponds, Errors& e) {
    std::map<std::string, std::pair<std::string, std::string>> seen;  // zone id -> (pond id, pointer)
    for (std::size_t pi = 0; pi < ponds.size(); ++pi) {
        const std::string zp = ptr(ptr("/ponds", pi), "zones");
        for (std::size_t zi = 0; zi < ponds[pi].zones.size(); ++zi) {
            const Zone& z = ponds[pi].zones[zi];
            if (z.id.empty()) continue;
            auto [it, fresh] = seen.emplace(z.id, std::make_pair(ponds[pi].id, ptr(zp, zi)));
            if (!fresh)
                e.add(ptr(ptr(zp, zi), "id"), "zone id " + in_quotes(z.id) + " is already used at " +
                                                  it->second.second + " (zone ids are unique farm-wide)");
        }
    }
    for (std::size_t pi = 0; pi < ponds.size(); ++pi) {
        const Pond& pond = ponds[pi];
        const std::string zp = ptr(ptr("/ponds", pi), "zones");
        for (std::size_t zi = 0; zi < pond.zones.size(); ++zi) {
            const Zone& z = pond.zones[zi];
            std::set<std::string> listed;
            for (std::size_t k = 0; k < z.neighbours.size(); ++k) {
                const std::string& nb = z.neighbours[k];
                const std::string np = ptr(ptr(ptr(zp, zi), "neighbours"), k);
                if (nb == z.id) {
                    e.add(np, "a zone cannot be its own neighbour");
                } else if (!listed.insert(nb).second) {
                    e.add(np, "zone " + in_quotes(nb) + " is listed twice");
                } else if (!pond.find_zone(nb)) {
                    auto it = seen.find(nb);
                    if (it != seen.end())
                        e.add(np, "zone " + in_quotes(nb) + " is in pond " + in_quotes(it->second.first) +
                                      "; neighbours must be zones of the same pond");
                    else {
                        std::vector<std::string> ids;
                        for (const auto& oz : pond.zones) ids.push_back(oz.id);
                        e.add(np, "no zone " + in_quotes(nb) + " in this pond (zones: " + join(ids) + ")");
                    }
                }
            }
        }
    }
}

// ---- buses, dispensers, users --------------------------------------------------------------------------------
std::vector<Bus> read_buses(const json& arr, const std::string& p, Errors& e) {
    std::vector<Bus> buses;
    std::set<std::string> names;
    for (std::size_t i = 0; i < arr.size(); ++i) {
        ObjectReader o(arr[i], ptr(p, i), e, {"name", "device", "baud"});
        Bus b;
        if (auto n = read_name(o, "name", e)) {
            if (n->size() > kMaxBusName)
                e.add(o.at("name"), "must be at most 31 characters, got " + std::to_string(n->size()));
            else if (!names.insert(*n).second)
                e.add(o.at("name"), "duplicate bus name " + in_quotes(*n));
            b.name = *n;
        }
        if (auto d = read_name(o, "device", e)) b.device = *d;
        if (auto baud = o.integer("baud", Need::kRequired)) {
            if (std::find(kBauds.begin(), kBauds.end(), *baud) == kBauds.end()) {
                std::vector<std::string> opts;
                for (int v : kBauds) opts.push_back(std::to_string(v));
                e.add(o.at("baud"), "must be a standard rate (" + join(opts) + "), got " + std::to_string(*baud));
            } else {
                b.baud = static_cast<int>(*baud);
            }
        }
        buses.push_back(b);
    }
    return buses;
}

void read_dispensers(const json& arr, const std::string& p, Farm& f, const BadRects& bad_rects, Errors& e) {
    std::map<std::string, std::string> ids;                        // id -> pointer
    std::map<std::pair<std::string, int>, std::string> addresses;  // (bus, unit) -> dispenser id
    for (std::size_t i = 0; i < arr.size(); ++i) {
        ObjectReader o(
            arr[i], ptr(p, i), e,
            {"id", "pond", "zone", "bus", "unit_id", "position_m", "hopper_capacity_g", "controller", "enabled"});
        Dispenser d;
        if (!o.valid()) continue;
        if (auto id = read_slug(o, "id", e)) {
            auto [it, fresh] = ids.emplace(*id, o.pointer());
            if (!fresh) e.add(o.at("id"), "dispenser id " + in_quotes(*id) + " is already used at " + it->second);
            d.id = *id;
        }
        const Pond* pond = nullptr;
        if (auto pid = o.string("pond", Need::kRequired)) {
            d.pond = *pid;
            pond = f.find_pond(*pid);
            if (!pond) {
                std::vector<std::string> pids;
                for (const auto& pp : f.ponds) pids.push_back(pp.id);
                e.add(o.at("pond"), "no pond " + in_quotes(*pid) + " (ponds: " + join(pids) + ")");
            }
        }
        const Zone* zone = nullptr;
        if (auto zid = o.string("zone", Need::kRequired)) {
            d.zone = *zid;
            if (pond) {
                zone = pond->find_zone(*zid);
                if (!zone) {
                    if (const Pond* other = f.pond_of_zone(*zid)) {
                        e.add(o.at("zone"), "zone " + in_quotes(*zid) + " is in pond " + in_quotes(other->id) +
                                                ", not in " + in_quotes(pond->id));
                    } else {
                        std::vector<std::string> zids;
                        for (const auto& z : pond->zones) zids.push_back(z.id);
                        e.add(o.at("zone"), "no zone " + in_quotes(*zid) + " in pond " + in_quotes(pond->id) +
                                                " (zones: " + join(zids) + ")");
                    }
                }
            }
        }
        bool bus_ok = false;
        if (auto b = read_name(o, "bus", e)) {
            d.bus = *b;
            if (b->size() > kMaxBusName) {
                e.add(o.at("bus"), "must be at most 31 characters, got " + std::to_string(b->size()));
            } else if (f.buses && !f.find_bus(*b)) {
                std::vector<std::string> names;
                for (const auto& bb : *f.buses) names.push_back(bb.name);
                e.add(o.at("bus"), "bus " + in_quotes(*b) + " is not listed in /buses (buses: " + join(names) +
                                       "); add it there or fix the name");
            } else {
                bus_ok = true;
            }
        }
        if (auto u = o.integer("unit_id", Need::kRequired)) {
            if (*u < 1 || *u > 247) {
                e.add(o.at("unit_id"), "must be a Modbus address 1..247, got " + std::to_string(*u));
            } else {
                d.unit_id = static_cast<int>(*u);
                if (bus_ok) {
                    auto [it, fresh] = addresses.emplace(std::make_pair(d.bus, d.unit_id), d.id);
                    if (!fresh)
                        e.add(o.at("unit_id"), "unit " + std::to_string(d.unit_id) + " on bus " + in_quotes(d.bus) +
                                                   " is already dispenser " + in_quotes(it->second) +
                                                   "; each (bus, unit_id) must be unique");
                }
            }
        }
        if (const json* pos = o.object("position_m", Need::kRequired)) {
            ObjectReader po(*pos, o.at("position_m"), e, {"x", "y"});
            const bool x = read_number(po, "x", Need::kRequired, {}, "m", d.position_m.x, e);
            const bool y = read_number(po, "y", Need::kRequired, {}, "m", d.position_m.y, e);
            if (x && y && zone && !bad_rects.count(zone->id) && !zone->rect_m.contains(d.position_m)) {
                const RectM& r = zone->rect_m;
                e.add(o.at("position_m"), "(" + num(d.position_m.x) + ", " + num(d.position_m.y) +
                                              ") m is outside zone " + in_quotes(zone->id) + " (x " + num(r.x) + ".." +
                                              num(r.x + r.w) + " m, y " + num(r.y) + ".." + num(r.y + r.h) +
                                              " m); move the dispenser or its zone");
            }
        }
        if (read_number(o, "hopper_capacity_g", Need::kOptional, {0.0, {}, {}, 1.0e6}, "g", d.hopper_capacity_g, e) &&
            d.hopper_capacity_g <= f.policies.refill_margin_g)
            e.add(o.at("hopper_capacity_g"), "must be > refill_margin_g (" + num(f.policies.refill_margin_g) +
                                                 " g): a hopper that small could never be planned for, got " +
                                                 num(d.hopper_capacity_g));
        if (auto c = o.string("controller", Need::kOptional)) {
            if (auto ctl = controller_from_string(*c))
                d.controller = *ctl;
            else
                e.add(o.at("controller"), "must be \"p\", \"fuzzy\" or \"str\", got " + in_quotes(*c));
        }
        if (auto en = o.boolean("enabled", Need::kOptional)) d.enabled = *en;
        f.dispensers.push_back(d);
    }
}

std::vector<User> read_users(const json& arr, const std::string& p, Errors& e) {
    std::vector<User> users;
    std::map<std::string, std::string> names, hashes;
    for (std::size_t i = 0; i < arr.size(); ++i) {
        ObjectReader o(arr[i], ptr(p, i), e, {"name", "role", "token_hash"});
        User u;
        if (auto n = o.string("name", Need::kRequired)) {
            if (!user_name_ok(*n))
                e.add(o.at("name"),
                      "must be 1-64 characters of a-z, 0-9, '.', '_', '-' (lower case only), got " + in_quotes(*n));
            else if (!names.emplace(*n, o.pointer()).second)
                e.add(o.at("name"), "duplicate user name " + in_quotes(*n));
            u.name = *n;
        }
        if (auto r = o.string("role", Need::kRequired)) {
            if (auto role = role_from_string(*r))
                u.role = *role;
            else
                e.add(o.at("role"),
                      "must be \"viewer\", \"operator\", \"admin\" or \"integration\", got " + in_quotes(*r));
        }
        if (auto h = o.string("token_hash", Need::kOptional)) {
            if (!lower_hex_64(*h)) {
                e.add(o.at("token_hash"),
                      "must be 64 lowercase hex digits (BLAKE2b-256 of the token, see "
                      "config/README.md), got " +
                          in_quotes(h->substr(0, 70)));
            } else {
                auto [it, fresh] = hashes.emplace(*h, u.name);
                if (!fresh)
                    e.add(o.at("token_hash"), "the same token hash is already given to user " + in_quotes(it->second) +
                                                  "; each user needs their own token");
                u.token_hash = *h;
            }
        }
        users.push_back(u);
    }
    return users;
}

// Issue 14: the endpoints alarms and chosen events are posted to (seeded into the store at start-up).
std::vector<Webhook> read_webhooks(const json& arr, const std::string& p, Errors& e) {
    std::vector<Webhook> hooks;
    std::map<std::string, std::string> ids;
    for (std::size_t i = 0; i < arr.size(); ++i) {
        ObjectReader o(arr[i], ptr(p, i), e, {"id", "url", "secret", "events", "enabled", "description"});
        if (!o.valid()) continue;
        Webhook w;
        if (auto id = read_slug(o, "id", e)) {
            if (!ids.emplace(*id, o.pointer()).second) e.add(o.at("id"), "duplicate webhook id " + in_quotes(*id));
            w.id = *id;
        }
        if (auto u = o.string("url", Need::kRequired)) {
            std::string why;
            if (!parse_http_url(*u, why)) e.add(o.at("url"), why);
            w.url = *u;
        }
        if (auto sec = o.string("secret", Need::kRequired)) {
            if (auto why = webhook_secret_problem(*sec); !why.empty()) e.add(o.at("secret"), why);
            w.secret = *sec;
        }
        if (const json* ev = o.array("events", Need::kOptional)) {
            w.events.clear();
            if (ev->empty()) e.add(o.at("events"), "must name at least one event (or leave it out: the alarm changes)");
            for (std::size_t k = 0; k < ev->size(); ++k) {
                const json& n = (*ev)[k];
                if (!n.is_string()) {
                    e.add(ptr(o.at("events"), k), "must be a string, got " + shown(n));
                    continue;
                }
                if (auto why = webhook_event_problem(n.get<std::string>()); !why.empty())
                    e.add(ptr(o.at("events"), k), why);
                w.events.push_back(n.get<std::string>());
            }
        }
        if (auto en = o.boolean("enabled", Need::kOptional)) w.enabled = *en;
        if (auto d = o.string("description", Need::kOptional)) w.description = *d;
        hooks.push_back(std::move(w));
    }
    return hooks;
}

}  // namespace

LoadResult load_farm(const json& doc) {
    Errors e;
    Farm f;
    ObjectReader root(
        doc, "", e,
        {"format", "farm", "ponds", "dispensers", "buses", "feeding_table", "policies", "users", "webhooks"});
    if (!root.valid()) return {std::nullopt, e.list};

    if (auto fmt = root.string("format", Need::kRequired)) {
        if (*fmt != kFarmFormat)
            e.add("/format", std::string("must be \"") + kFarmFormat + "\" (the only format this gateway reads), got " +
                                 in_quotes(*fmt));
    }
    if (const json* fj = root.object("farm", Need::kRequired)) {
        ObjectReader fo(*fj, "/farm", e, {"name", "timezone"});
        if (auto n = read_name(fo, "name", e)) f.name = *n;
        if (auto tz = fo.string("timezone", Need::kRequired)) {
            if (!timezone_shape_ok(*tz))
                e.add("/farm/timezone",
                      "must be an IANA time zone name such as \"Asia/Ho_Chi_Minh\", got " + in_quotes(*tz));
            f.timezone = *tz;
        }
    }
    if (const json* t = root.array("feeding_table", Need::kOptional))
        f.feeding_table = read_feeding_table(*t, "/feeding_table", e);
    else if (!root.has("feeding_table"))
        f.feeding_table = default_feeding_table();
    f.policies = read_policies(root.object("policies", Need::kOptional), "/policies", e);
    if (const json* b = root.array("buses", Need::kOptional)) f.buses = read_buses(*b, "/buses", e);
    BadRects bad_rects;
    if (const json* ponds = root.array("ponds", Need::kRequired)) {
        std::map<std::string, std::string> ids;
        for (std::size_t i = 0; i < ponds->size(); ++i) {
            Pond pond = read_pond((*ponds)[i], ptr("/ponds", i), bad_rects, e);
            if (!pond.id.empty()) {
                auto [it, fresh] = ids.emplace(pond.id, ptr("/ponds", i));
                if (!fresh)
                    e.add(ptr(ptr("/ponds", i), "id"),
                          "pond id " + in_quotes(pond.id) + " is already used at " + it->second);
            }
            f.ponds.push_back(std::move(pond));
        }
        check_zone_links(f.ponds, e);
    }
    if (const json* d = root.array("dispensers", Need::kOptional)) read_dispensers(*d, "/dispensers", f, bad_rects, e);
    if (const json* u = root.array("users", Need::kOptional)) f.users = read_users(*u, "/users", e);
    if (const json* w = root.array("webhooks", Need::kOptional)) f.webhooks = read_webhooks(*w, "/webhooks", e);

    if (!e.list.empty()) return {std::nullopt, e.list};
    return {std::move(f), {}};
}

LoadResult load_farm_file(const std::filesystem::path& path) {
    std::ifstream in(path);
    if (!in) return {std::nullopt, {{"", "cannot read " + path.string()}}};
    std::stringstream ss;
    ss << in.rdbuf();
    json doc;
    try {
        doc = json::parse(ss.str());
    } catch (const json::parse_error& ex) {
        return {std::nullopt, {{"", path.string() + " is not valid JSON: " + ex.what()}}};
    }
    return load_farm(doc);
}

}  // namespace feeder::farm
