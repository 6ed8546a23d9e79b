// GatewayCore's API side: JSON views of the farm and its history, and the validated writes.
#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

#include <spdlog/spdlog.h>

#include "feeder/api/token.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/service/core.hpp"
#include "feeder/store/json.hpp"

namespace feeder::service {

namespace p = feeder::proto;
using api::ApiError;
using api::json;

namespace {

farm::UtcTime to_utc_s(TimeMs ms) { return farm::UtcTime{ms / 1000}; }

[[noreturn]] void rethrow_store(const store::StoreError& e) {
    switch (e.code()) {
        case store::ErrorCode::kInvalid: throw ApiError::bad_request("", e.what());
        case store::ErrorCode::kNotFound: throw ApiError::not_found(e.what());
        case store::ErrorCode::kConflict: throw ApiError::conflict(e.what());
        case store::ErrorCode::kBusy: throw ApiError::unavailable(e.what());
        default: throw;
    }
}

template <class F>
auto guard_store(F&& f) -> decltype(f()) {
    try {
        return f();
    } catch (const store::StoreError& e) {
        rethrow_store(e);
    }
}

[[noreturn]] void throw_config_errors(const std::vector<farm::ConfigError>& errors) {
    std::string detail;
    for (const auto& e : errors) {
        if (!detail.empty()) detail += "; ";
        detail += (e.pointer.empty() ? std::string("(whole)") : e.pointer) + ": " + e.message;
    }
    throw ApiError::bad_request(errors.empty() ? "" : errors.front().pointer, detail.empty() ? "invalid" : detail);
}

void only_keys(const json& body, std::initializer_list<const char*> keys) {
    if (!body.is_object()) throw ApiError::bad_request("", "the body must be a JSON object");
    for (auto it = body.begin(); it != body.end(); ++it) {
        bool known = false;
        for (const char* k : keys) known = known || it.key() == k;
        if (!known) {
            std::string list;
            for (const char* k : keys) list += (list.empty() ? "" : ", ") + std::string(k);
            throw ApiError::bad_request("/" + it.key(), "unknown field '" + it.key() + "'; allowed: " + list);
        }
    }
}

const json* field(const json& body, const char* key) {
    auto it = body.find(key);
    return it == body.end() || it->is_null() ? nullptr : &*it;
}

double number_field(const json& body, const char* key, const char* what, bool required = true,
                    double fallback = 0) {
    const json* v = field(body, key);
    if (!v) {
        if (required) throw ApiError::bad_request(std::string("/") + key, std::string(key) + " is required: " + what);
        return fallback;
    }
    if (!v->is_number() || !std::isfinite(v->get<double>()))
        throw ApiError::bad_request(std::string("/") + key, std::string(key) + " must be a number: " + what);
    return v->get<double>();
}

std::string string_field(const json& body, const char* key, const char* what, bool required = true) {
    const json* v = field(body, key);
    if (!v) {
        if (required) throw ApiError::bad_request(std::string("/") + key, std::string(key) + " is required: " + what);
        return {};
    }
    if (!v->is_string() || v->get<std::string>().empty())
        throw ApiError::bad_request(std::string("/") + key, std::string(key) + " must be a non-empty string: " + what);
    return v->get<std::string>();
}

std::optional<TimeMs> time_param(const std::optional<std::string>& s, const char* name) {
    if (!s) return std::nullopt;
    const TimeMs t = parse_utc(*s);
    if (t < 0)
        throw ApiError::bad_request(name, std::string(name) + " must be RFC 3339 (2026-12-13T06:00:00Z) or YYYY-MM-DD");
    return t;
}

bool is_day(const std::string& s) { return s.size() == 10 && farm::parse_date(s).has_value(); }

template <class T>
json page_json(const store::Page<T>& page, const std::function<json(const T&)>& f) {
    json items = json::array();
    for (const auto& x : page.items) items.push_back(f(x));
    return {{"items", items}, {"next_cursor", page.next_cursor ? json(*page.next_cursor) : json(nullptr)}};
}

store::DoseFilter dose_filter(const api::ListQuery& q) {
    store::DoseFilter f;
    f.pond = q.pond;
    f.zone = q.zone;
    f.dispenser = q.dispenser;
    if (q.status) {
        f.status = store::dose_status_from_string(*q.status);
        if (!f.status)
            throw ApiError::bad_request("status", "status must be one of pending, sent, running, delivered, aborted, "
                                                  "failed, lost; got '" + *q.status + "'");
    }
    // a bare date is a farm-local day; a full time is an instant
    if (q.from && is_day(*q.from)) f.from_day = *q.from;
    else f.from_ms = time_param(q.from, "from");
    if (q.to && is_day(*q.to)) f.to_day = *q.to;
    else f.to_ms = time_param(q.to, "to");
    if (q.meal) {
        try {
            f.meal_run = std::stoll(*q.meal);
        } catch (const std::exception&) {
            throw ApiError::bad_request("meal", "meal must be a meal run id (a number)");
        }
    }
    return f;
}

}  // namespace

// ---- JSON views -------------------------------------------------------------------------------------

json GatewayCore::dose_json(const store::DoseRecord& d) const { return json(d); }
json GatewayCore::meal_json(const store::MealRunRecord& m) const { return json(m); }
json GatewayCore::event_json(const store::EventRecord& e) const { return json(e); }

std::map<std::string, double> GatewayCore::zone_weights_locked(const farm::Pond& pond, TimeMs now) const {
    std::map<std::string, double> w;
    auto it = estimators_.find(pond.id);
    if (it == estimators_.end()) return w;
    const auto servable = planner::servable_zones(farm_, pond);
    for (const auto& zw : it->second.weights(to_utc_s(now), &servable)) w[zw.zone] = zw.weight;
    return w;
}

json GatewayCore::zone_json_locked(const farm::Pond& pond, const farm::Zone& z) const {
    const TimeMs now = options_.clock.now_ms();
    json j = {{"id", z.id},
              {"pond", pond.id},
              {"name", z.name},
              {"rect_m", {{"x", z.rect_m.x}, {"y", z.rect_m.y}, {"w", z.rect_m.w}, {"h", z.rect_m.h}}},
              {"neighbours", z.neighbours},
              {"prior_weight", z.prior_weight},
              {"weight", 0.0},
              {"estimate", 0.0},
              {"weight_source", "estimate"},
              {"override", nullptr},
              {"density_index", 1.0}};
    auto it = estimators_.find(pond.id);
    if (it != estimators_.end()) {
        const auto servable = planner::servable_zones(farm_, pond);
        for (const auto& zw : it->second.weights(to_utc_s(now), &servable)) {
            if (zw.zone != z.id) continue;
            j["weight"] = zw.weight;
            j["estimate"] = zw.estimate;
            j["density_index"] = zw.density_index;
            if (zw.overridden && zw.operator_override) {
                j["weight_source"] = "override";
                j["override"] = {{"weight", zw.operator_override->weight},
                                 {"until", zw.operator_override->until
                                               ? json(farm::to_rfc3339(*zw.operator_override->until))
                                               : json(nullptr)},
                                 {"by", zw.operator_override->by}};
            }
        }
        for (const auto& zs : it->second.zones()) {
            if (zs.zone != z.id) continue;
            json latest = json::object();
            for (const auto& [kind, l] : zs.latest)
                latest[planner::to_string(kind)] = {{"value", l.value}, {"at", farm::to_rfc3339(l.at)}};
            j["observations"] = latest;
        }
    }
    return j;
}

json GatewayCore::pond_json_locked(const farm::Pond& pond) const {
    const json cfg = farm::to_json(farm_);
    json j;
    for (const auto& pj : cfg.at("ponds"))
        if (pj.at("id") == pond.id) j = pj;
    auto rt = ponds_rt_.find(pond.id);
    j["paused"] = rt != ponds_rt_.end() && rt->second.paused;
    j["paused_reason"] = rt != ponds_rt_.end() ? rt->second.paused_reason : "";
    json zones = json::array();
    for (const auto& z : pond.zones) zones.push_back(zone_json_locked(pond, z));
    j["zones"] = zones;
    json cond = {{"do_mg_l", nullptr}, {"temperature_c", nullptr}, {"do_at", nullptr}, {"temperature_at", nullptr}};
    for (const char* kind : {"do_mg_l", "temperature_c"}) {
        store::ObservationFilter f;
        f.pond = pond.id;
        f.kind = kind;
        const auto page = store_->list_observations(f, 1);
        if (!page.items.empty()) {
            cond[kind] = page.items.front().value;
            cond[std::string(kind) == "do_mg_l" ? "do_at" : "temperature_at"] = format_utc(page.items.front().at_ms);
        }
    }
    j["conditions"] = cond;
    return j;
}

json GatewayCore::dispenser_json_locked(const farm::Dispenser& d) const {
    json j = {{"id", d.id},
              {"pond", d.pond},
              {"zone", d.zone},
              {"bus", d.bus},
              {"unit_id", d.unit_id},
              {"position_m", {{"x", d.position_m.x}, {"y", d.position_m.y}}},
              {"hopper_capacity_g", d.hopper_capacity_g},
              {"controller", farm::to_string(d.controller)},
              {"enabled", d.enabled}};
    json st = {{"online", false}, {"seen", false}, {"mode", "unknown"}, {"dose_state", "unknown"},
               {"faults", json::array()}, {"hopper_g", nullptr}, {"mass_g", nullptr}, {"flow_g_s", nullptr},
               {"dose_id", nullptr}, {"progress_pct", nullptr}, {"duty_pct", nullptr}, {"updated_at", nullptr}};
    auto it = units_.find(d.id);
    if (it != units_.end() && it->second.seen) {
        const auto& u = it->second;
        const auto& l = u.last.live;
        const char* mode = p::unit_mode::name(l.mode);
        const char* ds = p::dose_state::name(l.dose_state);
        json faults = json::array();
        for (std::uint32_t b = 0; b < 16; ++b)
            if (l.fault_bits & (1u << b)) {
                const char* n = p::fault_bits::name(b);
                faults.push_back(n ? n : "bit" + std::to_string(b));
            }
        st = {{"online", u.online},
              {"seen", true},
              {"compatible", u.compatible},
              {"mode", mode ? mode : "?"},
              {"dose_state", ds ? ds : "?"},
              {"faults", faults},
              {"hopper_g", u.hopper_g ? json(*u.hopper_g) : json(nullptr)},
              {"mass_g", l.mass_filtered_mg / 1000.0},
              {"flow_g_s", l.flow_mg_s / 1000.0},
              {"duty_pct", l.duty},
              {"dose_id", u.dose_id ? json(u.dose_id) : (l.dose_id ? json(l.dose_id) : json(nullptr))},
              {"dose_status", u.dose_status.empty() ? json(nullptr) : json(u.dose_status)},
              {"progress_pct", u.dose_id ? json(u.progress_pct) : json(nullptr)},
              {"updated_at", format_utc(u.updated_ms)}};
    }
    j["state"] = st;
    return j;
}

// ---- farm -------------------------------------------------------------------------------------------

json GatewayCore::get_farm() const {
    Lock lock(mu_);
    json j = farm::to_json(farm_);
    j.erase("users");  // token hashes are not for the API; /users lists accounts
    // the API's Farm is flat: name and timezone at the top, no file format tag
    j.erase("format");
    j.erase("farm");
    j["name"] = farm_.name;
    j["timezone"] = farm_.timezone;
    json ponds = json::array();
    for (const auto& p : farm_.ponds) ponds.push_back(pond_json_locked(p));
    j["ponds"] = ponds;
    json ds = json::array();
    for (const auto& d : farm_.dispensers) ds.push_back(dispenser_json_locked(d));
    j["dispensers"] = ds;
    j["now"] = format_utc(options_.clock.now_ms());
    j["local_date"] = calendar_->local_date(options_.clock.now_ms());
    j["utc_offset_min"] = calendar_->utc_offset_min(options_.clock.now_ms());
    return j;
}

json GatewayCore::patch_farm(const json& patch, const api::Principal& who) {
    {
        Lock lock(mu_);
        if (!patch.is_object()) throw ApiError::bad_request("", "a JSON merge patch (an object) is expected");
        if (patch.contains("users"))
            throw ApiError::bad_request("/users", "accounts are managed with /api/v1/users, not in the farm");
        auto r = farm::apply_merge_patch(farm_, farm::PatchScope::kFarm, "", patch);
        if (!r.ok()) throw_config_errors(r.errors);
        try {
            MealCalendar check(r.farm->timezone);
        } catch (const std::exception& e) {
            throw ApiError::bad_request("/timezone", e.what());
        }
        persist_farm_locked(*r.farm);
        apply_farm_locked(std::move(*r.farm));
        spdlog::info("farm edited by {}", who.user);
    }
    return get_farm();
}

json GatewayCore::list_ponds() const {
    Lock lock(mu_);
    json a = json::array();
    for (const auto& p : farm_.ponds) a.push_back(pond_json_locked(p));
    return a;
}

json GatewayCore::get_pond(const std::string& id) const {
    Lock lock(mu_);
    const auto* p = farm_.find_pond(id);
    if (!p) throw ApiError::not_found("no pond '" + id + "'");
    return pond_json_locked(*p);
}

json GatewayCore::patch_pond(const std::string& id, const json& patch, const api::Principal& who) {
    Messages out;
    json j;
    {
        Lock lock(mu_);
        if (!farm_.find_pond(id)) throw ApiError::not_found("no pond '" + id + "'");
        auto r = farm::apply_merge_patch(farm_, farm::PatchScope::kPond, id, patch);
        if (!r.ok()) throw_config_errors(r.errors);
        persist_farm_locked(*r.farm);
        apply_farm_locked(std::move(*r.farm));
        persist_runtime_locked();
        spdlog::info("pond {} edited by {}", id, who.user);
        j = pond_json_locked(*farm_.find_pond(id));
        out.push_back({{"type", "pond"}, {"data", j}});
    }
    emit(out);
    return j;
}

json GatewayCore::set_pond_paused(const std::string& id, bool paused, const std::string& reason,
                                  const api::Principal& who) {
    Messages out;
    json j;
    {
        Lock lock(mu_);
        const auto* p = farm_.find_pond(id);
        if (!p) throw ApiError::not_found("no pond '" + id + "'");
        auto& rt = ponds_rt_[id];
        if (rt.paused != paused) {
            rt.paused = paused;
            rt.paused_reason = paused ? (reason.empty() ? "paused by " + who.user : reason + " (" + who.user + ")") : "";
            persist_runtime_locked();
            event_locked(store::Severity::kInfo, paused ? "pond_paused" : "pond_resumed",
                         "pond " + id + (paused ? " paused: " + rt.paused_reason : " resumed by " + who.user), id,
                         std::nullopt, std::nullopt, out);
        }
        j = pond_json_locked(*p);
        out.push_back({{"type", "pond"}, {"data", j}});
    }
    emit(out);
    return j;
}

json GatewayCore::post_sampling(const std::string& pond, const json& body, const api::Principal& who) {
    Lock lock(mu_);
    if (!farm_.find_pond(pond)) throw ApiError::not_found("no pond '" + pond + "'");
    only_keys(body, {"count", "abw_g", "at"});
    const double count = number_field(body, "count", "shrimp in the pond (estimate)");
    const double abw = number_field(body, "abw_g", "average body weight in grams");
    if (count < 0 || count != std::floor(count)) throw ApiError::bad_request("/count", "count must be a whole number >= 0");
    if (abw <= 0 || abw > 200) throw ApiError::bad_request("/abw_g", "abw_g must be > 0 and <= 200 g");
    store::NewSampling s;
    s.pond = pond;
    s.count = static_cast<std::int64_t>(count);
    s.abw_g = abw;
    s.by = who.user;
    s.at_ms = options_.clock.now_ms();
    if (const json* at = field(body, "at")) {
        const TimeMs t = at->is_string() ? parse_utc(at->get<std::string>()) : -1;
        if (t < 0) throw ApiError::bad_request("/at", "at must be RFC 3339, e.g. 2026-12-13T06:00:00Z");
        s.at_ms = t;
    }
    s.local_day = calendar_->local_date(s.at_ms);
    const auto rec = guard_store([&] { return store_->add_sampling(s); });
    // the stock the planner projects from follows the newest sampling
    auto f = farm_;
    for (auto& p : f.ponds)
        if (p.id == pond) {
            p.stock.count = s.count;
            p.stock.abw_g = abw;
            p.stock.sampled_on = *farm::parse_date(calendar_->local_date(s.at_ms));
        }
    persist_farm_locked(f);
    apply_farm_locked(std::move(f));
    return json(rec);
}

// ---- zones ------------------------------------------------------------------------------------------

json GatewayCore::list_zones(const std::optional<std::string>& pond) const {
    Lock lock(mu_);
    if (pond && !farm_.find_pond(*pond)) throw ApiError::not_found("no pond '" + *pond + "'");
    json a = json::array();
    for (const auto& p : farm_.ponds)
        if (!pond || p.id == *pond)
            for (const auto& z : p.zones) a.push_back(zone_json_locked(p, z));
    return a;
}

json GatewayCore::get_zone(const std::string& zone) const {
    Lock lock(mu_);
    const auto* p = farm_.pond_of_zone(zone);
    if (!p) throw ApiError::not_found("no zone '" + zone + "'");
    return zone_json_locked(*p, *p->find_zone(zone));
}

json GatewayCore::set_zone_override(const std::string& zone, const json& body, const api::Principal& who) {
    Messages out;
    json j;
    {
        Lock lock(mu_);
        const auto* p = farm_.pond_of_zone(zone);
        if (!p) throw ApiError::not_found("no zone '" + zone + "'");
        only_keys(body, {"weight", "until"});
        const double w = number_field(body, "weight", "the zone's share of the pond's shrimp, 0..1");
        if (w < 0 || w > 1) throw ApiError::bad_request("/weight", "weight must be between 0 and 1 (a share of the pond)");
        planner::ZoneOverride o;
        o.weight = w;
        o.by = who.user;
        if (const json* u = field(body, "until")) {
            auto t = u->is_string() ? farm::parse_rfc3339(u->get<std::string>()) : std::nullopt;
            if (!t) throw ApiError::bad_request("/until", "until must be RFC 3339, e.g. 2026-12-14T06:00:00Z");
            if (t->unix_s * 1000 <= options_.clock.now_ms())
                throw ApiError::bad_request("/until", "until must be in the future");
            o.until = *t;
        }
        estimator_locked(p->id).set_override(zone, o);
        persist_runtime_locked();
        j = zone_json_locked(*p, *p->find_zone(zone));
        out.push_back({{"type", "zone"}, {"data", j}});
    }
    emit(out);
    return j;
}

json GatewayCore::clear_zone_override(const std::string& zone, const api::Principal&) {
    Messages out;
    json j;
    {
        Lock lock(mu_);
        const auto* p = farm_.pond_of_zone(zone);
        if (!p) throw ApiError::not_found("no zone '" + zone + "'");
        estimator_locked(p->id).clear_override(zone);
        persist_runtime_locked();
        j = zone_json_locked(*p, *p->find_zone(zone));
        out.push_back({{"type", "zone"}, {"data", j}});
    }
    emit(out);
    return j;
}

// ---- dispensers -------------------------------------------------------------------------------------

json GatewayCore::list_dispensers() const {
    Lock lock(mu_);
    json a = json::array();
    for (const auto& d : farm_.dispensers) a.push_back(dispenser_json_locked(d));
    return a;
}

json GatewayCore::get_dispenser(const std::string& id) const {
    Lock lock(mu_);
    const auto* d = farm_.find_dispenser(id);
    if (!d) throw ApiError::not_found("no dispenser '" + id + "'");
    return dispenser_json_locked(*d);
}

json GatewayCore::add_dispenser(const json& body, const api::Principal& who) {
    Lock lock(mu_);
    auto r = farm::add_dispenser(farm_, body);
    if (!r.ok()) throw_config_errors(r.errors);
    persist_farm_locked(*r.farm);
    apply_farm_locked(std::move(*r.farm));
    const std::string id = body.value("id", "");
    spdlog::info("dispenser {} added by {}", id, who.user);
    return dispenser_json_locked(*farm_.find_dispenser(id));
}

json GatewayCore::patch_dispenser(const std::string& id, const json& patch, const api::Principal& who) {
    Lock lock(mu_);
    if (!farm_.find_dispenser(id)) throw ApiError::not_found("no dispenser '" + id + "'");
    auto r = farm::apply_merge_patch(farm_, farm::PatchScope::kDispenser, id, patch);
    if (!r.ok()) throw_config_errors(r.errors);
    persist_farm_locked(*r.farm);
    apply_farm_locked(std::move(*r.farm));
    spdlog::info("dispenser {} edited by {}", id, who.user);
    return dispenser_json_locked(*farm_.find_dispenser(id));
}

void GatewayCore::remove_dispenser(const std::string& id, const api::Principal& who) {
    Lock lock(mu_);
    if (!farm_.find_dispenser(id)) throw ApiError::not_found("no dispenser '" + id + "'");
    store::DoseFilter f;
    f.dispenser = id;
    for (const auto& d : store_->unfinished_doses())
        if (d.dispenser == id)
            throw ApiError::conflict("dispenser '" + id + "' has dose " + std::to_string(d.id) + " " +
                                     store::to_string(d.status) + ": wait for it to end (or stop it) first");
    auto r = farm::remove_dispenser(farm_, id);
    if (!r.ok()) throw_config_errors(r.errors);
    persist_farm_locked(*r.farm);
    apply_farm_locked(std::move(*r.farm));
    units_.erase(id);
    spdlog::info("dispenser {} removed by {}", id, who.user);
}

json GatewayCore::refill_dispenser(const std::string& id, const json& body, const api::Principal& who) {
    Messages out;
    json j;
    {
        Lock lock(mu_);
        const auto* d = farm_.find_dispenser(id);
        if (!d) throw ApiError::not_found("no dispenser '" + id + "'");
        only_keys(body.is_null() ? json::object() : body, {"mass_g"});
        const double mass = body.is_null() ? d->hopper_capacity_g
                                           : number_field(body, "mass_g", "feed now in the hopper", false,
                                                          d->hopper_capacity_g);
        if (mass < 0 || mass > d->hopper_capacity_g)
            throw ApiError::bad_request("/mass_g", "mass_g must be between 0 and the hopper capacity (" +
                                                       std::to_string(static_cast<int>(d->hopper_capacity_g)) + " g)");
        units_[id].hopper_g = mass;
        event_locked(store::Severity::kInfo, "refilled",
                     id + " refilled to " + std::to_string(static_cast<int>(mass)) + " g by " + who.user, d->pond, id,
                     std::nullopt, out);
        j = dispenser_json_locked(*d);
        out.push_back({{"type", "unit_state"}, {"data", j}});
    }
    emit(out);
    return j;
}

// ---- plans and meals --------------------------------------------------------------------------------

json GatewayCore::get_plan(const std::string& pond, const std::string& date) const {
    Lock lock(mu_);
    const auto* p = farm_.find_pond(pond);
    if (!p) throw ApiError::not_found("no pond '" + pond + "'");
    const auto d = farm::parse_date(date);
    if (!d) throw ApiError::bad_request("date", "date must be YYYY-MM-DD (a day that exists), got '" + date + "'");
    const TimeMs now = options_.clock.now_ms();
    try {
        const auto plan = planner::plan_pond_day(farm_, pond, *d, plan_inputs_locked(pond, now));
        json j = planner::to_json(plan);
        j["preview"] = true;
        return j;
    } catch (const std::invalid_argument& e) {
        throw ApiError::bad_request("", e.what());
    }
}

json GatewayCore::list_meals(const api::ListQuery& q) const {
    Lock lock(mu_);
    store::MealFilter f;
    f.pond = q.pond;
    if (q.from && !is_day(*q.from)) throw ApiError::bad_request("date", "date must be YYYY-MM-DD");
    f.local_date = q.from;  // the API passes ?date= as from
    if (q.status) {
        f.status = store::meal_status_from_string(*q.status);
        if (!f.status) throw ApiError::bad_request("status", "unknown meal status '" + *q.status + "'");
    }
    return guard_store([&] {
        return page_json<store::MealRunRecord>(store_->list_meal_runs(f, q.limit, q.cursor),
                                               [this](const store::MealRunRecord& m) { return meal_json(m); });
    });
}

// ---- doses ------------------------------------------------------------------------------------------

json GatewayCore::list_doses(const api::ListQuery& q) const {
    Lock lock(mu_);
    const auto f = dose_filter(q);
    return guard_store([&] {
        return page_json<store::DoseRecord>(store_->list_doses(f, q.limit, q.cursor),
                                            [this](const store::DoseRecord& d) { return dose_json(d); });
    });
}

json GatewayCore::get_dose(std::uint32_t id) const {
    Lock lock(mu_);
    auto d = store_->get_dose(id);
    if (!d) throw ApiError::not_found("no dose " + std::to_string(id));
    return dose_json(*d);
}

json GatewayCore::create_manual_dose(const json& body, const api::Principal& who) {
    Messages out;
    json result;
    {
        Lock lock(mu_);
        only_keys(body, {"dispenser", "target_g", "controller", "request_id"});
        const std::string id = string_field(body, "dispenser", "the dispenser's id");
        const farm::Dispenser* d = farm_.find_dispenser(id);
        if (!d) throw ApiError::bad_request("/dispenser", "no dispenser '" + id + "' (see GET /api/v1/dispensers)");
        const double target = number_field(body, "target_g", "grams to dose");
        const double max_g = farm_.policies.max_dose_g;
        if (target < 1 || target > max_g)
            throw ApiError::bad_request("/target_g", "target_g must be between 1 and " +
                                                         std::to_string(static_cast<int>(max_g)) +
                                                         " g (policies.max_dose_g); split larger doses");
        std::string controller = farm::to_string(d->controller);
        if (const json* c = field(body, "controller")) {
            if (!c->is_string() || !farm::controller_from_string(c->get<std::string>()))
                throw ApiError::bad_request("/controller", "controller must be one of p, fuzzy, str");
            controller = c->get<std::string>();
        }
        std::optional<std::string> request_id;
        if (const json* r = field(body, "request_id")) {
            if (!r->is_string() || r->get<std::string>().empty() || r->get<std::string>().size() > 128)
                throw ApiError::bad_request("/request_id", "request_id must be a string of 1..128 characters");
            request_id = r->get<std::string>();
            if (auto prior = store_->find_by_request_id(*request_id)) {
                if (prior->dispenser != id || std::fabs(prior->target_g - target) > 1e-6 ||
                    prior->controller != controller)
                    throw ApiError::conflict("request_id '" + *request_id + "' was used for dose " +
                                             std::to_string(prior->id) + " with other parameters");
                return {{"dose", dose_json(*prior)}, {"created", false}};
            }
        }
        if (!d->enabled) throw ApiError::conflict("dispenser '" + id + "' is disabled in the farm model");
        auto rt = ponds_rt_.find(d->pond);
        if (rt != ponds_rt_.end() && rt->second.paused)
            throw ApiError::conflict("pond '" + d->pond + "' is paused (" + rt->second.paused_reason +
                                     "): resume it first");
        auto u = units_.find(id);
        if (u == units_.end() || !u->second.seen || !u->second.online)
            throw ApiError::conflict("dispenser '" + id + "' is offline: it cannot dose now");
        if (u->second.fault_bits & (p::fault_bits::kMask & ~p::fault_bits::kTimeUnsynced)) {
            std::string names;
            for (std::uint32_t b = 0; b < 16; ++b)
                if (u->second.fault_bits & (1u << b) & ~p::fault_bits::kTimeUnsynced)
                    names += (names.empty() ? "" : ", ") + std::string(p::fault_bits::name(b) ? p::fault_bits::name(b) : "?");
            throw ApiError::conflict("dispenser '" + id + "' is faulted (" + names + ")");
        }
        if (u->second.hopper_g && *u->second.hopper_g < target)
            throw ApiError::conflict("dispenser '" + id + "' holds about " +
                                     std::to_string(static_cast<int>(*u->second.hopper_g)) + " g: refill it first");
        for (const auto& x : store_->unfinished_doses())
            if (x.dispenser == id)
                throw ApiError::conflict("dispenser '" + id + "' is busy with dose " + std::to_string(x.id) +
                                         " (" + store::to_string(x.status) + ")");
        store::NewDose nd;
        nd.pond = d->pond;
        nd.zone = d->zone;
        nd.dispenser = id;
        nd.bus = d->bus;
        nd.unit_id = d->unit_id;
        nd.target_g = target;
        nd.controller = controller;
        nd.requested_by = who.user;
        nd.request_id = request_id;
        nd.created_at_ms = options_.clock.now_ms();
        nd.local_day = calendar_->local_date(nd.created_at_ms);
        const auto rec = guard_store([&] { return create_and_send_locked(nd, out); });
        result = {{"dose", dose_json(rec)}, {"created", true}};
    }
    emit(out);
    return result;
}

json GatewayCore::stop_all(const json& body, const api::Principal& who) {
    Messages out;
    json j;
    {
        Lock lock(mu_);
        const json b = body.is_null() ? json::object() : body;
        only_keys(b, {"reason"});
        std::string reason = b.value("reason", "");
        reason = (reason.empty() ? "stop-all" : reason) + " (" + who.user + ")";
        bool sent = false;
        std::string error;
        if (link_) {
            try {
                link_->stop_all("", reason);
                sent = true;
            } catch (const std::exception& e) {
                error = e.what();
            }
        }
        json paused = json::array();
        for (const auto& p : farm_.ponds) {
            auto& rt = ponds_rt_[p.id];
            if (!rt.paused) {
                rt.paused = true;
                rt.paused_reason = "stop-all: " + reason;
                paused.push_back(p.id);
            }
        }
        persist_runtime_locked();
        event_locked(store::Severity::kAlarm, "stop_all",
                     "stop-all by " + who.user + ": " + reason + (sent ? "" : " — NOT sent to the bridges: " + error),
                     std::nullopt, std::nullopt, std::nullopt, out);
        for (const auto& p : farm_.ponds) out.push_back({{"type", "pond"}, {"data", pond_json_locked(p)}});
        j = {{"sent", sent}, {"paused_ponds", paused}, {"reason", reason}};
        if (!sent) j["error"] = error.empty() ? "no link to the bridges" : error;
    }
    emit(out);
    return j;
}

// ---- observations -----------------------------------------------------------------------------------

json GatewayCore::list_observations(const api::ListQuery& q) const {
    Lock lock(mu_);
    store::ObservationFilter f;
    f.pond = q.pond;
    f.zone = q.zone;
    f.kind = q.kind;
    f.from_ms = time_param(q.from, "from");
    f.to_ms = time_param(q.to, "to");
    return guard_store([&] {
        return page_json<store::ObservationRecord>(store_->list_observations(f, q.limit, q.cursor),
                                                   [](const store::ObservationRecord& o) { return json(o); });
    });
}

json GatewayCore::post_observation(const json& body, const api::Principal& who) {
    Messages out;
    json j;
    {
        Lock lock(mu_);
        only_keys(body, {"pond", "zone", "kind", "value", "at", "source"});
        const std::string pond = string_field(body, "pond", "the pond's id");
        const farm::Pond* p = farm_.find_pond(pond);
        if (!p) throw ApiError::bad_request("/pond", "no pond '" + pond + "'");
        const std::string zone = string_field(body, "zone", "the zone's id (zone observations)", false);
        if (!zone.empty() && !p->find_zone(zone))
            throw ApiError::bad_request("/zone", "pond '" + pond + "' has no zone '" + zone + "'");
        const std::string kind = string_field(body, "kind", "what was observed");
        const double value = number_field(body, "value", "the observed value");
        struct Range {
            const char* kind;
            double lo, hi;
            bool zone_kind;
            const char* unit;
        };
        static const Range ranges[] = {{"tray_leftover_pct", 0, 100, true, "% of the feed on the tray left"},
                                       {"shrimp_count", 0, 1e7, true, "shrimp counted in the zone's sample"},
                                       {"activity_index", 0, 1, true, "external activity index 0..1"},
                                       {"do_mg_l", 0, 30, false, "dissolved oxygen in mg/L"},
                                       {"temperature_c", 0, 45, false, "water temperature in °C"}};
        const Range* r = nullptr;
        for (const auto& x : ranges)
            if (kind == x.kind) r = &x;
        if (!r)
            throw ApiError::bad_request("/kind", "kind must be one of tray_leftover_pct, shrimp_count, activity_index, "
                                                 "do_mg_l, temperature_c; got '" + kind + "'");
        if (value < r->lo || value > r->hi)
            throw ApiError::bad_request("/value", "value for " + kind + " (" + r->unit + ") must be between " +
                                                      std::to_string(r->lo) + " and " + std::to_string(r->hi));
        if (r->zone_kind && zone.empty())
            throw ApiError::bad_request("/zone", kind + " is a zone observation: give the zone");
        store::NewObservation o;
        o.pond = pond;
        if (!zone.empty()) o.zone = zone;
        o.kind = kind;
        o.value = value;
        o.at_ms = options_.clock.now_ms();
        if (const json* at = field(body, "at")) {
            const TimeMs t = at->is_string() ? parse_utc(at->get<std::string>()) : -1;
            if (t < 0) throw ApiError::bad_request("/at", "at must be RFC 3339, e.g. 2026-12-13T06:00:00Z");
            if (t > o.at_ms + 300'000) throw ApiError::bad_request("/at", "at is in the future");
            o.at_ms = t;
        }
        o.source = body.value("source", "api");
        o.by = who.user;
        // the zone model first: a value it refuses is not recorded either
        std::string note;
        if (r->zone_kind) {
            auto k = planner::observation_kind_from_string(kind);
            try {
                note = estimator_locked(pond).observe(*k, to_utc_s(o.at_ms), {{zone, value}});
            } catch (const std::invalid_argument& e) {
                throw ApiError::bad_request("/value", e.what());
            }
        }
        const auto rec = guard_store([&] { return store_->add_observation(o); });
        if (r->zone_kind) persist_runtime_locked();
        if (!note.empty()) spdlog::info("observation {}: {}", rec.id, note);
        j = json(rec);
        if (!note.empty()) j["note"] = note;
        out.push_back({{"type", "pond"}, {"data", pond_json_locked(*p)}});
    }
    emit(out);
    return j;
}

// ---- events, audit ----------------------------------------------------------------------------------

json GatewayCore::list_events(const api::ListQuery& q) const {
    Lock lock(mu_);
    store::EventFilter f;
    f.pond = q.pond;
    f.dispenser = q.dispenser;
    f.kind = q.kind;
    f.active = q.active;
    if (q.status) {
        f.severity = store::severity_from_string(*q.status);
        if (!f.severity) throw ApiError::bad_request("status", "severity must be info, warning or alarm");
    }
    f.from_ms = time_param(q.from, "from");
    f.to_ms = time_param(q.to, "to");
    return guard_store([&] {
        return page_json<store::EventRecord>(store_->list_events(f, q.limit, q.cursor),
                                             [this](const store::EventRecord& e) { return event_json(e); });
    });
}

json GatewayCore::ack_event(std::int64_t id, const api::Principal& who) {
    Messages out;
    json j;
    {
        Lock lock(mu_);
        const auto r = guard_store([&] { return store_->ack_event(id, who.user, options_.clock.now_ms()); });
        j = event_json(r.event);
        out.push_back({{"type", "event"}, {"data", j}});
    }
    emit(out);
    return j;
}

json GatewayCore::list_audit(const api::ListQuery& q) const {
    Lock lock(mu_);
    store::AuditFilter f;
    f.from_ms = time_param(q.from, "from");
    f.to_ms = time_param(q.to, "to");
    return guard_store([&] {
        return page_json<store::AuditRecord>(store_->list_audit(f, q.limit, q.cursor),
                                             [](const store::AuditRecord& a) { return json(a); });
    });
}

void GatewayCore::audit(const api::Principal& who, const std::string& method, const std::string& path, int status,
                        const std::string& summary) {
    Lock lock(mu_);
    store::NewAudit a;
    a.at_ms = options_.clock.now_ms();
    a.user = who.user.empty() ? "(anonymous)" : who.user;
    a.role = api::to_string(who.role);
    a.method = method;
    a.path = path;
    a.status = status;
    a.summary = summary;
    try {
        store_->append_audit(a);
    } catch (const std::exception& e) {
        spdlog::error("audit not written ({} {} by {}): {}", method, path, a.user, e.what());
    }
}

// ---- calibration ------------------------------------------------------------------------------------
// The jobs are kept in the store's kv; the recording step needs the unit's sample recorder, which
// the firmware does not have yet (capacity 0), so a job cannot get past "created" on real units.

json GatewayCore::list_calibration_jobs(const api::ListQuery&) const {
    Lock lock(mu_);
    json items = json::array();
    if (auto kv = store_->get_kv("calibration_jobs")) items = json::parse(kv->value_json);
    std::reverse(items.begin(), items.end());
    return {{"items", items}, {"next_cursor", nullptr}};
}

json GatewayCore::get_calibration_job(std::int64_t id) const {
    Lock lock(mu_);
    if (auto kv = store_->get_kv("calibration_jobs"))
        for (const auto& j : json::parse(kv->value_json))
            if (j.value("id", 0) == id) return j;
    throw ApiError::not_found("no calibration job " + std::to_string(id));
}

json GatewayCore::create_calibration_job(const json& body, const api::Principal& who) {
    Lock lock(mu_);
    only_keys(body, {"dispenser", "masses_g"});
    const std::string id = string_field(body, "dispenser", "the dispenser to calibrate");
    if (!farm_.find_dispenser(id)) throw ApiError::bad_request("/dispenser", "no dispenser '" + id + "'");
    const json* masses = field(body, "masses_g");
    if (!masses || !masses->is_array() || masses->empty() || masses->size() > 12)
        throw ApiError::bad_request("/masses_g", "masses_g must list 1..12 known masses in grams, e.g. [0, 50, 100, 200]");
    json steps = json::array();
    for (std::size_t i = 0; i < masses->size(); ++i) {
        const auto& m = (*masses)[i];
        if (!m.is_number() || m.get<double>() < 0 || m.get<double>() > 2000)
            throw ApiError::bad_request("/masses_g/" + std::to_string(i), "each mass must be 0..2000 g");
        steps.push_back({{"mass_g", m.get<double>()}, {"state", "waiting"}});
    }
    json jobs = json::array();
    if (auto kv = store_->get_kv("calibration_jobs")) jobs = json::parse(kv->value_json);
    const std::int64_t next = jobs.empty() ? 1 : jobs.back().value("id", 0) + 1;
    json job = {{"id", next},
                {"dispenser", id},
                {"state", "created"},
                {"steps", steps},
                {"fit", nullptr},
                {"created_at", format_utc(options_.clock.now_ms())},
                {"by", who.user},
                {"note", "the unit firmware has no sample recorder yet: recording cannot start on this version"}};
    jobs.push_back(job);
    store_->put_kv("calibration_jobs", jobs.dump(), options_.clock.now_ms());
    return job;
}

json GatewayCore::calibration_action(std::int64_t id, const json& body, const api::Principal&) {
    Lock lock(mu_);
    only_keys(body, {"action"});
    const std::string action = string_field(body, "action", "next, fit, apply or cancel");
    if (action != "next" && action != "fit" && action != "apply" && action != "cancel")
        throw ApiError::bad_request("/action", "action must be next, fit, apply or cancel");
    json jobs = json::array();
    if (auto kv = store_->get_kv("calibration_jobs")) jobs = json::parse(kv->value_json);
    for (auto& j : jobs) {
        if (j.value("id", 0) != id) continue;
        const std::string st = j.value("state", "");
        if (st == "applied" || st == "failed" || st == "cancelled")
            throw ApiError::conflict("calibration job " + std::to_string(id) + " is " + st);
        if (action == "cancel") {
            j["state"] = "cancelled";
        } else {
            throw ApiError(501, "Not implemented",
                           "calibration job " + std::to_string(id) + ": '" + action +
                               "' needs the unit's sample recorder, which this firmware does not have (capacity 0); "
                               "calibrate with feeder-sim calibrate on a recorded run for now");
        }
        store_->put_kv("calibration_jobs", jobs.dump(), options_.clock.now_ms());
        return j;
    }
    throw ApiError::not_found("no calibration job " + std::to_string(id));
}

// ---- reports ----------------------------------------------------------------------------------------

json GatewayCore::report_feed(const api::ListQuery& q, const std::string& group) const {
    Lock lock(mu_);
    store::FeedQuery fq;
    if (group != "pond" && group != "zone") throw ApiError::bad_request("group", "group must be pond or zone");
    fq.group = group == "zone" ? store::FeedGroup::kZone : store::FeedGroup::kPond;
    const std::string today = calendar_->local_date(options_.clock.now_ms());
    fq.to_day = q.to.value_or(today);
    if (!is_day(fq.to_day)) throw ApiError::bad_request("to", "to must be YYYY-MM-DD");
    if (q.from) {
        if (!is_day(*q.from)) throw ApiError::bad_request("from", "from must be YYYY-MM-DD");
        fq.from_day = *q.from;
    } else {
        fq.from_day = farm::to_string(farm::civil_from_days(farm::days_from_civil(*farm::parse_date(fq.to_day)) - 29));
    }
    fq.pond = q.pond;
    json items = json::array();
    guard_store([&] {
        for (const auto& r : store_->feed_report(fq)) items.push_back(json(r));
        return 0;
    });
    return {{"items", items}, {"from", fq.from_day}, {"to", fq.to_day}, {"group", group}};
}

json GatewayCore::report_fcr(const std::optional<std::string>& pond) const {
    Lock lock(mu_);
    if (pond && !farm_.find_pond(*pond)) throw ApiError::not_found("no pond '" + *pond + "'");
    json items = json::array();
    for (const auto& r : store_->fcr_report(pond)) items.push_back(json(r));
    return {{"items", items}};
}

std::string GatewayCore::export_doses_csv(const api::ListQuery& q) const {
    Lock lock(mu_);
    const auto f = dose_filter(q);
    return guard_store([&] { return store_->export_doses_csv(f); });
}

// ---- users ------------------------------------------------------------------------------------------

std::optional<api::Principal> GatewayCore::authenticate(const std::string& token) const {
    if (token.empty() || token.size() > 256) return std::nullopt;
    const std::string h = api::hash_token(token);
    Lock lock(mu_);
    auto u = store_->user_by_token_hash(h);
    if (!u) return std::nullopt;
    auto role = api::role_from_string(u->role);
    if (!role) return std::nullopt;
    return api::Principal{u->name, *role};
}

json GatewayCore::list_users() const {
    Lock lock(mu_);
    json a = json::array();
    for (const auto& u : store_->list_users(1000).items) a.push_back(json(u));
    return a;
}

json GatewayCore::create_user(const json& body, const api::Principal& who) {
    Lock lock(mu_);
    only_keys(body, {"name", "role"});
    const std::string name = string_field(body, "name", "the account's name");
    if (name.size() > 64 || name.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789-_.") != std::string::npos)
        throw ApiError::bad_request("/name", "name must be 1..64 of a-z, 0-9, '-', '_', '.'");
    const std::string role = string_field(body, "role", "viewer, operator, admin or integration");
    if (!api::role_from_string(role))
        throw ApiError::bad_request("/role", "role must be viewer, operator, admin or integration");
    const std::string token = api::new_token();
    guard_store([&] { return store_->add_user(name, role, api::hash_token(token), options_.clock.now_ms()); });
    spdlog::info("user {} ({}) created by {}", name, role, who.user);
    return {{"name", name}, {"role", role}, {"token", token}};
}

void GatewayCore::remove_user(const std::string& name, const api::Principal& who) {
    Lock lock(mu_);
    if (!store_->get_user(name)) throw ApiError::not_found("no user '" + name + "'");
    guard_store([&] { return store_->revoke_user(name, options_.clock.now_ms()); });
    spdlog::info("user {} revoked by {}", name, who.user);
}

std::string GatewayCore::whoami_role(const api::Principal& p) const { return api::to_string(p.role); }

// ---- operations -------------------------------------------------------------------------------------

json GatewayCore::health() const {
    Lock lock(mu_);
    json checks = json::object();
    bool ok = true;
    try {
        store_->get_kv("scheduler_mark");
        checks["store"] = "ok";
    } catch (const std::exception& e) {
        checks["store"] = std::string("error: ") + e.what();
        ok = false;
    }
    const int bridges = link_ ? link_->bridges_matched() : 0;
    checks["dds"] = {{"bridges_matched", bridges}};
    if (link_ && bridges == 0) ok = false;
    json buses = json::object();
    for (const auto& [name, h] : bus_health_)
        buses[name] = {{"units_online", h.units_online}, {"units_configured", h.units_configured},
                       {"poll_period_ms", h.poll_period_ms}, {"timeouts", h.timeouts}};
    checks["buses"] = buses;
    int online = 0;
    for (const auto& [id, u] : units_) online += u.online;
    checks["dispensers_online"] = online;
    checks["dispensers"] = farm_.dispensers.size();
    checks["scheduler"] = started_ ? "running" : "not started";
    if (!started_) ok = false;
    return {{"status", ok ? "ok" : "degraded"}, {"checks", checks}, {"now", format_utc(options_.clock.now_ms())}};
}

std::string GatewayCore::metrics_text() const {
    Lock lock(mu_);
    std::ostringstream m;
    auto counter = [&](const char* name, const char* help, std::uint64_t v) {
        m << "# HELP " << name << " " << help << "\n# TYPE " << name << " counter\n" << name << " " << v << "\n";
    };
    counter("feeder_doses_sent_total", "Dose commands published to the bridges (first sends).", doses_sent_);
    counter("feeder_doses_resent_total", "Dose commands published again after a restart (same id).", doses_resent_);
    counter("feeder_doses_final_total", "Doses that reached a final status.", doses_final_);
    counter("feeder_meals_fired_total", "Meals started by the scheduler.", meals_fired_);
    counter("feeder_meals_held_total", "Meals held by the planner (water quality, tray rule).", meals_held_);
    counter("feeder_meals_missed_total", "Meals missed or skipped (downtime, paused pond).", meals_missed_);
    counter("feeder_bridge_reports_total", "Reports taken from the bridges.", reports_);
    m << "# HELP feeder_dispenser_online 1 when the dispenser answered its last poll.\n"
         "# TYPE feeder_dispenser_online gauge\n";
    for (const auto& d : farm_.dispensers) {
        auto it = units_.find(d.id);
        m << "feeder_dispenser_online{dispenser=\"" << d.id << "\",pond=\"" << d.pond << "\"} "
          << (it != units_.end() && it->second.online ? 1 : 0) << "\n";
    }
    m << "# HELP feeder_dispenser_hopper_grams Feed in the hopper, as the unit estimates it.\n"
         "# TYPE feeder_dispenser_hopper_grams gauge\n";
    for (const auto& d : farm_.dispensers) {
        auto it = units_.find(d.id);
        if (it != units_.end() && it->second.hopper_g)
            m << "feeder_dispenser_hopper_grams{dispenser=\"" << d.id << "\"} " << *it->second.hopper_g << "\n";
    }
    m << "# HELP feeder_bus_poll_period_ms Time of one poll round of all units of a line.\n"
         "# TYPE feeder_bus_poll_period_ms gauge\n";
    for (const auto& [name, h] : bus_health_)
        m << "feeder_bus_poll_period_ms{bus=\"" << name << "\"} " << h.poll_period_ms << "\n";
    return m.str();
}

json GatewayCore::stream_snapshot() const {
    Lock lock(mu_);
    json a = json::array();
    for (const auto& p : farm_.ponds) a.push_back({{"type", "pond"}, {"data", pond_json_locked(p)}});
    for (const auto& d : farm_.dispensers) a.push_back({{"type", "unit_state"}, {"data", dispenser_json_locked(d)}});
    return a;
}

}  // namespace feeder::service
