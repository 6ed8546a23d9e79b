// GatewayCore's API for the farm model: farm, ponds, samplings, zones, dispensers (bodies validated by openapi.json).
#include <atomic>
#include <chrono>
#include <memory>

#include <spdlog/spdlog.h>

#include "api_support.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/service/core.hpp"
#include "feeder/store/json.hpp"

namespace feeder::service {

using namespace detail;  // api::json, api::ApiError and the helpers of api_support.hpp

// ---- farm -------------------------------------------------------------------------------------------

json GatewayCore::get_farm() const {
    const auto s = editor_->snapshot();
    const farm::Farm& f = *s.farm;
    json j = farm::to_json(f);
    j.erase("users");     // token hashes are not for the API; /users lists accounts
    j.erase("webhooks");  // their secrets neither; /webhooks lists the endpoints
    // the API's Farm is flat: name and timezone at the top, no file format tag
    j.erase("format");
    j.erase("farm");
    j["name"] = f.name;
    j["timezone"] = f.timezone;
    json ponds = json::array();
    for (const auto& p : f.ponds) ponds.push_back(pond_view(f, p));
    j["ponds"] = ponds;
    json ds = json::array();
    for (const auto& d : f.dispensers) ds.push_back(dispenser_view(d));
    j["dispensers"] = ds;
    const TimeMs now = options_.clock.now_ms();
    j["now"] = format_utc(now);
    j["local_date"] = s.calendar->local_date(now);
    j["utc_offset_min"] = s.calendar->utc_offset_min(now);
    // what the lines do while the gateway is away: the dashboard's stale-data banner says it from the last answer
    j["line_handover"] = {{"ahead_min", options_.handover_ahead_ms / 60'000},
                          {"grace_min", options_.line_grace_ms / 60'000},
                          {"window_min", options_.line_window_ms / 60'000}};
    return j;
}

json GatewayCore::patch_farm(const json& patch, const api::Principal& who) {
    editor_->patch(farm::PatchScope::kFarm, "", patch);
    spdlog::info("farm edited by {}", who.user);
    return get_farm();
}

json GatewayCore::list_ponds() const {
    const auto f = editor_->farm();
    json a = json::array();
    for (const auto& p : f->ponds) a.push_back(pond_view(*f, p));
    return a;
}

json GatewayCore::get_pond(const std::string& id) const {
    const auto f = editor_->farm();
    const auto* p = f->find_pond(id);
    if (!p) throw ApiError::not_found("no pond '" + id + "'");
    return pond_view(*f, *p);
}

json GatewayCore::patch_pond(const std::string& id, const json& patch, const api::Principal& who) {
    if (!editor_->farm()->find_pond(id)) throw ApiError::not_found("no pond '" + id + "'");
    editor_->patch(farm::PatchScope::kPond, id, patch);
    spdlog::info("pond {} edited by {}", id, who.user);
    const auto f = editor_->farm();
    json j = pond_view(*f, *f->find_pond(id));
    Outbox out;
    out.push(PondMessage{j});
    emit(out);
    return j;
}

json GatewayCore::set_pond_paused(const std::string& id, bool paused, const std::string& reason,
                                  const api::Principal& who) {
    const auto f = editor_->farm();
    const auto* p = f->find_pond(id);
    if (!p) throw ApiError::not_found("no pond '" + id + "'");
    Outbox out;
    const std::string why = reason.empty() ? "paused by " + who.user : reason + " (" + who.user + ")";
    if (scheduler_->set_paused(id, paused, why))
        raise_event(*store_, options_.clock.now_ms(), store::Severity::kInfo, paused ? "pond_paused" : "pond_resumed",
                    "pond " + id + (paused ? " paused: " + why : " resumed by " + who.user), id, std::nullopt,
                    std::nullopt, out);
    json j = pond_view(*f, *p);
    out.push(PondMessage{j});
    emit(out);
    return j;
}

json GatewayCore::post_sampling(const std::string& pond, const json& body, const api::Principal& who) {
    const auto s = editor_->snapshot();
    if (!s.farm->find_pond(pond)) throw ApiError::not_found("no pond '" + pond + "'");
    store::NewSampling sm;
    sm.pond = pond;
    sm.count = body.at("count").get<std::int64_t>();
    sm.abw_g = body.at("abw_g").get<double>();
    sm.by = who.user;
    sm.at_ms = options_.clock.now_ms();
    if (auto at = body.find("at"); at != body.end()) {
        // the schema checks the syntax; whether the day exists is ours to say
        sm.at_ms = parse_utc(at->get<std::string>());
        if (sm.at_ms < 0) throw ApiError::bad_request("/at", "at must be RFC 3339, e.g. 2026-12-13T06:00:00Z");
    }
    sm.local_day = s.calendar->local_date(sm.at_ms);
    const auto rec = guard_store([&] { return store_->add_sampling(sm); });
    // the stock the planner projects from follows the newest sampling
    editor_->set_stock(pond, sm.count, sm.abw_g, *farm::parse_date(sm.local_day));
    return json(rec);
}

// ---- zones ------------------------------------------------------------------------------------------

json GatewayCore::list_zones(const std::optional<std::string>& pond) const {
    const auto f = editor_->farm();
    if (pond && !f->find_pond(*pond)) throw ApiError::not_found("no pond '" + *pond + "'");
    json a = json::array();
    for (const auto& p : f->ponds)
        if (!pond || p.id == *pond)
            for (const auto& z : p.zones) a.push_back(zone_view(*f, p, z));
    return a;
}

json GatewayCore::get_zone(const std::string& zone) const {
    const auto f = editor_->farm();
    const auto* p = f->pond_of_zone(zone);
    if (!p) throw ApiError::not_found("no zone '" + zone + "'");
    return zone_view(*f, *p, *p->find_zone(zone));
}

json GatewayCore::set_zone_override(const std::string& zone, const json& body, const api::Principal& who) {
    const auto f = editor_->farm();
    const auto* p = f->pond_of_zone(zone);
    if (!p) throw ApiError::not_found("no zone '" + zone + "'");
    planner::ZoneOverride o;
    o.weight = body.at("weight").get<double>();
    o.by = who.user;
    if (auto u = body.find("until"); u != body.end()) {
        const auto t = farm::parse_rfc3339(u->get<std::string>());
        if (!t) throw ApiError::bad_request("/until", "until must be RFC 3339, e.g. 2026-12-14T06:00:00Z");
        if (t->unix_s * 1000 <= options_.clock.now_ms())
            throw ApiError::bad_request("/until", "until must be in the future");
        o.until = *t;
    }
    editor_->set_zone_override(p->id, zone, o);
    json j = zone_view(*f, *p, *p->find_zone(zone));
    Outbox out;
    out.push(ZoneMessage{j});
    emit(out);
    return j;
}

json GatewayCore::clear_zone_override(const std::string& zone, const api::Principal&) {
    const auto f = editor_->farm();
    const auto* p = f->pond_of_zone(zone);
    if (!p) throw ApiError::not_found("no zone '" + zone + "'");
    editor_->clear_zone_override(p->id, zone);
    json j = zone_view(*f, *p, *p->find_zone(zone));
    Outbox out;
    out.push(ZoneMessage{j});
    emit(out);
    return j;
}

// ---- dispensers -------------------------------------------------------------------------------------

json GatewayCore::list_dispensers() const {
    const auto f = editor_->farm();
    json a = json::array();
    for (const auto& d : f->dispensers) a.push_back(dispenser_view(d));
    return a;
}

api::Service::Serialised GatewayCore::list_dispensers_serialised() const {
    const auto farm = editor_->farm();
    auto kept = std::atomic_load(&list_);
    if (kept && kept->farm == farm && kept->unit_changes == units_.changes()) return kept->answer;
    std::unique_lock<std::mutex> lock(list_mu_, std::try_to_lock);
    if (!lock.owns_lock()) {
        // another caller is rebuilding: the list as last built, unless the farm was edited since
        if (kept && kept->farm == farm) return kept->answer;
        lock.lock();
    }
    kept = std::atomic_load(&list_);
    if (kept && kept->farm == farm && kept->unit_changes == units_.changes()) return kept->answer;
    kept = build_dispenser_list(farm);
    std::atomic_store(&list_, kept);
    return kept->answer;
}

// list_mu_ held. The bytes are list_dispensers().dump(): "[" the dispensers' texts joined by "," "]".
std::shared_ptr<const GatewayCore::DispenserList> GatewayCore::build_dispenser_list(
    const std::shared_ptr<const farm::Farm>& farm) const {
    const auto prev = std::atomic_load(&list_);
    const bool all = !prev || prev->farm != farm;
    std::map<std::string, UnitView> changed;
    auto next = std::make_shared<DispenserList>();
    next->farm = farm;
    next->unit_changes = units_.changed_since(all ? 0 : prev->unit_changes, changed);
    if (all) list_fragments_.clear();
    const UnitView unseen;
    std::size_t size = 2;
    for (const auto& d : farm->dispensers) {
        auto it = changed.find(d.id);
        auto& text = list_fragments_[d.id];
        if (it != changed.end() || all)
            text = dispenser_json(d, it != changed.end() ? &it->second : &unseen)
                       .dump(-1, ' ', false, json::error_handler_t::replace);
        size += text.size() + 1;
    }
    std::string body;
    body.reserve(size);
    body += '[';
    for (const auto& d : farm->dispensers) {
        if (body.size() > 1) body += ',';
        body += list_fragments_[d.id];
    }
    body += ']';
    next->answer.body = std::make_shared<const std::string>(std::move(body));
    next->answer.etag = "\"" + list_nonce_ + "-" + std::to_string(++list_generation_) + "\"";
    return next;
}

json GatewayCore::get_dispenser(const std::string& id) const {
    const auto f = editor_->farm();
    const auto* d = f->find_dispenser(id);
    if (!d) throw ApiError::not_found("no dispenser '" + id + "'");
    return dispenser_view(*d);
}

json GatewayCore::add_dispenser(const json& body, const api::Principal& who) {
    editor_->add_dispenser(body);
    const std::string id = body.value("id", "");
    spdlog::info("dispenser {} added by {}", id, who.user);
    return dispenser_view(*editor_->farm()->find_dispenser(id));
}

json GatewayCore::patch_dispenser(const std::string& id, const json& patch, const api::Principal& who) {
    if (!editor_->farm()->find_dispenser(id)) throw ApiError::not_found("no dispenser '" + id + "'");
    editor_->patch(farm::PatchScope::kDispenser, id, patch);
    spdlog::info("dispenser {} edited by {}", id, who.user);
    return dispenser_view(*editor_->farm()->find_dispenser(id));
}

void GatewayCore::remove_dispenser(const std::string& id, const api::Principal& who) {
    // under the run lock: no meal makes a dose for it between the check and the removal
    scheduler_->exclusive([&] {
        if (!editor_->farm()->find_dispenser(id)) throw ApiError::not_found("no dispenser '" + id + "'");
        for (const auto& d : store_->unfinished_doses())
            if (d.dispenser == id)
                throw ApiError::conflict("dispenser '" + id + "' has dose " + std::to_string(d.id) + " " +
                                         store::to_string(d.status) + ": wait for it to end (or stop it) first");
        editor_->remove_dispenser(id);
        units_.forget(id);
    });
    spdlog::info("dispenser {} removed by {}", id, who.user);
}

json GatewayCore::refill_dispenser(const std::string& id, const json& body, const api::Principal& who) {
    const auto f = editor_->farm();
    const auto* d = f->find_dispenser(id);
    if (!d) throw ApiError::not_found("no dispenser '" + id + "'");
    const double mass = body.is_object() ? body.value("mass_g", d->hopper_capacity_g) : d->hopper_capacity_g;
    if (mass > d->hopper_capacity_g)
        throw ApiError::bad_request("/mass_g", "mass_g must be at most the hopper capacity (" +
                                                   std::to_string(static_cast<int>(d->hopper_capacity_g)) + " g)");
    Outbox out;
    auto msg = units_.refill(*d, mass);
    // The unit keeps its own hopper estimate (it refuses doses it cannot hold): tell it too, over
    // the register tunnel. A unit that is not reached keeps its old estimate; the event says so.
    std::string told = "the unit was told";
    try {
        bus::RegisterPort* port = link_ != nullptr ? link_->registers() : nullptr;
        if (port == nullptr) throw std::runtime_error("no register tunnel to the bridges");
        const bus::RegisterReply r = port->write_single(d->bus, d->unit_id, proto::kRegUnitCommand,
                                                        proto::unit_command::kHopperRefilled, std::chrono::seconds(2));
        if (!bus::ok(r)) throw std::runtime_error(bus::describe(r));
    } catch (const std::exception& e) {
        told = std::string("the unit was NOT told (") + e.what() + "): its own estimate stays until it is";
    }
    raise_event(*store_, options_.clock.now_ms(), store::Severity::kInfo, "refilled",
                id + " refilled to " + std::to_string(static_cast<int>(mass)) + " g by " + who.user + "; " + told,
                d->pond, id, std::nullopt, out);
    json j = dispenser_json(msg.dispenser, &msg.unit);
    out.push(std::move(msg));
    emit(out);
    return j;
}

}  // namespace feeder::service
