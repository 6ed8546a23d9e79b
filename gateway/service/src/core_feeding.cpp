// GatewayCore's API for feeding: plans, meals, doses, stop-all, observations (bodies validated by openapi.json).
#include <chrono>
#include <cmath>
#include <optional>
#include <thread>

#include <spdlog/spdlog.h>

#include "api_support.hpp"
#include "feeder/service/core.hpp"
#include "feeder/store/json.hpp"

namespace feeder::service {

namespace {

// A dose for dispenser d, where it is: what a manual dose and a commissioning dose share.
store::NewDose new_dose(const farm::Dispenser& d, double target_g) {
    store::NewDose nd;
    nd.pond = d.pond;
    nd.zone = d.zone;
    nd.dispenser = d.id;
    nd.bus = d.bus;
    nd.unit_id = d.unit_id;
    nd.target_g = target_g;
    return nd;
}

}  // namespace

using namespace detail;  // api::json, api::ApiError and the helpers of api_support.hpp

namespace {

// `now`: the doses of meals not due by then (handed to the lines ahead) are left out unless the
// query asks for them (upcoming=true): a day's list is what was fed or is being fed.
store::DoseFilter dose_filter(const api::ListQuery& q, TimeMs now) {
    store::DoseFilter f;
    if (!q.upcoming.value_or(false)) f.meal_due_by_ms = now;
    f.pond = q.pond;
    f.zone = q.zone;
    f.dispenser = q.dispenser;
    if (q.status) {
        f.status = store::dose_status_from_string(*q.status);
        if (!f.status)
            throw ApiError::bad_request("status",
                                        "status must be one of pending, sent, running, delivered, aborted, "
                                        "failed, lost; got '" +
                                            *q.status + "'");
    }
    // a bare date is a farm-local day; a full time is an instant
    if (q.from && is_day(*q.from))
        f.from_day = *q.from;
    else
        f.from_ms = time_param(q.from, "from");
    if (q.to && is_day(*q.to))
        f.to_day = *q.to;
    else
        f.to_ms = time_param(q.to, "to");
    if (q.meal) {
        try {
            f.meal_run = std::stoll(*q.meal);
        } catch (const std::exception&) {
            throw ApiError::bad_request("meal", "meal must be a meal run id (a number)");
        }
    }
    return f;
}

// Rule (issue 17): an idempotency key is the requesting user's own, as a payment API scopes it per account. The
// same request_id from the same user returns the first dose (409 when its parameters differ); from another user
// it is a new dose. (DoseDispatcher::prior_request looks the key up across all users; this replaces it.)
std::optional<store::DoseRecord> prior_request(const store::Store& s, const store::NewDose& d) {
    auto prior = s.find_request(d.requested_by, *d.request_id);
    if (!prior) return std::nullopt;
    if (prior->dispenser != d.dispenser || std::fabs(prior->target_g - d.target_g) > 1e-6 ||
        prior->controller != d.controller)
        throw ApiError::conflict("request_id '" + *d.request_id + "' was used for dose " + std::to_string(prior->id) +
                                 " with other parameters");
    return prior;
}

}  // namespace

std::string GatewayCore::export_doses_csv(const api::ListQuery& q) const {
    const auto f = dose_filter(q, options_.clock.now_ms());
    // the local columns in the farm's zone (issue 14, finding 7: UTC times only)
    const time::Zone zone = editor_->snapshot().calendar->zone();
    return guard_store([&] { return store_->export_doses_csv(f, zone); });
}

// ---- plans and meals --------------------------------------------------------------------------------

json GatewayCore::get_plan(const std::string& pond, const std::string& date) const {
    const auto f = editor_->farm();
    if (!f->find_pond(pond)) throw ApiError::not_found("no pond '" + pond + "'");
    const auto d = farm::parse_date(date);
    if (!d) throw ApiError::bad_request("date", "date must be YYYY-MM-DD (a day that exists), got '" + date + "'");
    try {
        json j = planner::to_json(scheduler_->preview(*f, pond, *d));
        j["preview"] = true;
        // what the pond was fed that day, every dose (meal or manual): the plan's day against the truth
        const auto fed = guard_store([&] { return store_->day_delivered(pond, date); });
        j["delivered"] = {{"total_g", fed.total_g},
                          {"meals_g", fed.meals_g},
                          {"manual_g", fed.manual_g},
                          {"doses", fed.doses},
                          {"manual_doses", fed.manual_doses}};
        return j;
    } catch (const std::invalid_argument& e) {
        throw ApiError::bad_request("", e.what());
    }
}

json GatewayCore::list_meals(const api::ListQuery& q) const {
    store::MealFilter f;
    f.pond = q.pond;
    if (q.from && !is_day(*q.from)) throw ApiError::bad_request("date", "date must be YYYY-MM-DD");
    f.local_date = q.from;                                                   // the API passes ?date= as from
    if (!q.upcoming.value_or(false)) f.due_by_ms = options_.clock.now_ms();  // meals handed over ahead: on request
    if (q.status) {
        f.status = store::meal_status_from_string(*q.status);
        if (!f.status) throw ApiError::bad_request("status", "unknown meal status '" + *q.status + "'");
    }
    return guard_store([&] {
        return page_json<store::MealRunRecord>(store_->list_meal_runs(f, q.limit, q.cursor),
                                               [](const store::MealRunRecord& m) { return json(m); });
    });
}

// ---- doses ------------------------------------------------------------------------------------------

json GatewayCore::list_doses(const api::ListQuery& q) const {
    const auto f = dose_filter(q, options_.clock.now_ms());
    return guard_store([&] {
        return page_json<store::DoseRecord>(store_->list_doses(f, q.limit, q.cursor),
                                            [](const store::DoseRecord& d) { return json(d); });
    });
}

json GatewayCore::get_dose(std::uint32_t id) const {
    auto d = store_->get_dose(id);
    if (!d) throw ApiError::not_found("no dose " + std::to_string(id));
    return json(*d);
}

json GatewayCore::create_manual_dose(const json& body, const api::Principal& who) {
    Outbox out;
    // Under the scheduler's run lock, as a meal's doses are made: the checks (busy, paused, offline),
    // the request id's first use and the creation are one step, as they were behind the one mutex.
    json result = scheduler_->exclusive([&]() -> json {
        const auto s = editor_->snapshot();
        const std::string id = body.at("dispenser").get<std::string>();
        const farm::Dispenser* d = s.farm->find_dispenser(id);
        if (!d) throw ApiError::bad_request("/dispenser", "no dispenser '" + id + "' (see GET /api/v1/dispensers)");
        const double target = body.at("target_g").get<double>();
        const double max_g = s.farm->policies.max_dose_g;
        if (target > max_g)
            throw ApiError::bad_request("/target_g", "target_g must be between 1 and " +
                                                         std::to_string(static_cast<int>(max_g)) +
                                                         " g (policies.max_dose_g); split larger doses");
        store::NewDose nd = new_dose(*d, target);
        nd.controller = body.value("controller", farm::to_string(d->controller));
        nd.requested_by = who.user;
        if (auto r = body.find("request_id"); r != body.end()) {
            nd.request_id = r->get<std::string>();
            if (auto prior = prior_request(*store_, nd)) return {{"dose", json(*prior)}, {"created", false}};
        }
        if (!d->enabled) throw ApiError::conflict("dispenser '" + id + "' is disabled in the farm model");
        const PondRuntime rt = scheduler_->runtime(d->pond);
        if (rt.paused)
            throw ApiError::conflict("pond '" + d->pond + "' is paused (" + rt.paused_reason + "): resume it first");
        const UnitView u = units_.view(id);
        if (!u.seen || !u.online) throw ApiError::conflict("dispenser '" + id + "' is offline: it cannot dose now");
        if (const std::uint32_t faults = blocking_faults(u.fault_bits))
            throw ApiError::conflict("dispenser '" + id + "' is faulted (" + fault_list(faults) + ")");
        if (u.hopper_g && *u.hopper_g < target)
            throw ApiError::conflict("dispenser '" + id + "' holds about " +
                                     std::to_string(static_cast<int>(*u.hopper_g)) + " g: refill it first");
        nd.created_at_ms = options_.clock.now_ms();
        nd.local_day = s.calendar->local_date(nd.created_at_ms);
        const auto rec = guard_store([&] { return dispatcher_.create_manual(nd, out); });
        return {{"dose", json(rec)}, {"created", true}};
    });
    emit(out);
    return result;
}

commission::DoseOutcomeOnLink GatewayCore::commissioning_dose(const std::string& dispenser, double target_g,
                                                              ControllerKind k, double timeout_s,
                                                              const std::function<void()>& meanwhile,
                                                              const std::string& by) {
    Outbox out;
    commission::DoseOutcomeOnLink r;
    // Under the run lock, as a manual dose: the dispenser's meals leave it alone meanwhile (it is
    // out of service while its commissioning runs), but its doses are ordinary history records.
    const store::DoseRecord rec = scheduler_->exclusive([&] {
        const auto s = editor_->snapshot();
        const farm::Dispenser* d = s.farm->find_dispenser(dispenser);
        if (!d) throw std::runtime_error("dispenser '" + dispenser + "' is no longer in the farm");
        store::NewDose nd = new_dose(*d, target_g);
        nd.controller = k == ControllerKind::kP ? "p" : k == ControllerKind::kStr ? "str" : "fuzzy";
        nd.requested_by = by;
        nd.created_at_ms = options_.clock.now_ms();
        nd.local_day = s.calendar->local_date(nd.created_at_ms);
        return guard_store([&] { return dispatcher_.create_manual(nd, out); });
    });
    emit(out);
    const auto t0 = std::chrono::steady_clock::now();
    for (;;) {
        const auto d = store_->get_dose(rec.id);
        if (d && store::is_final(d->status)) {
            r.outcome = store::to_string(d->status);
            r.delivered = d->status == store::DoseStatus::kDelivered;
            r.reported_g = d->delivered_g.value_or(0.0);
            r.reason = d->fault;
            return r;
        }
        if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > timeout_s) {
            r.outcome = "timeout";
            r.reason = "dose " + std::to_string(rec.id) + " had no result after " +
                       std::to_string(static_cast<int>(timeout_s)) + " s";
            return r;
        }
        if (meanwhile) meanwhile();
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
}

json GatewayCore::stop_all(const json& body, const api::Principal& who) {
    std::string reason = body.is_object() ? body.value("reason", "") : "";
    reason = (reason.empty() ? "stop-all" : reason) + " (" + who.user + ")";
    std::string error;
    const bool sent = dispatcher_.stop_all(reason, error);
    const auto f = editor_->farm();
    json paused = scheduler_->pause_all(*f, "stop-all: " + reason);
    Outbox out;
    raise_event(*store_, options_.clock.now_ms(), store::Severity::kAlarm, "stop_all",
                "stop-all by " + who.user + ": " + reason + (sent ? "" : " — NOT sent to the bridges: " + error),
                std::nullopt, std::nullopt, std::nullopt, out);
    for (const auto& p : f->ponds) out.push(PondMessage{pond_view(*f, p)});
    emit(out);
    json j = {{"sent", sent}, {"paused_ponds", paused}, {"reason", reason}};
    if (!sent) j["error"] = error.empty() ? "no link to the bridges" : error;
    return j;
}

// ---- observations -----------------------------------------------------------------------------------

json GatewayCore::list_observations(const api::ListQuery& q) const {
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

// The kind's range, and whether it needs a zone, are openapi.json's ObservationRequest rules.
json GatewayCore::post_observation(const json& body, const api::Principal& who) {
    const auto f = editor_->farm();
    const std::string pond = body.at("pond").get<std::string>();
    const farm::Pond* p = f->find_pond(pond);
    if (!p) throw ApiError::bad_request("/pond", "no pond '" + pond + "'");
    const auto z = body.find("zone");
    const std::string zone = z != body.end() && z->is_string() ? z->get<std::string>() : "";
    if (!zone.empty() && !p->find_zone(zone))
        throw ApiError::bad_request("/zone", "pond '" + pond + "' has no zone '" + zone + "'");
    store::NewObservation o;
    o.pond = pond;
    if (!zone.empty()) o.zone = zone;
    o.kind = body.at("kind").get<std::string>();
    o.value = body.at("value").get<double>();
    o.at_ms = options_.clock.now_ms();
    if (auto at = body.find("at"); at != body.end()) {
        const TimeMs t = parse_utc(at->get<std::string>());  // the schema checks the syntax only
        if (t < 0) throw ApiError::bad_request("/at", "at must be RFC 3339, e.g. 2026-12-13T06:00:00Z");
        if (t > o.at_ms + 300'000) throw ApiError::bad_request("/at", "at is in the future");
        o.at_ms = t;
    }
    o.source = body.value("source", "api");
    o.by = who.user;
    // the zone model first: a value it refuses is not recorded either
    std::string note;
    const auto zone_kind = planner::observation_kind_from_string(o.kind);
    if (zone_kind) {
        try {
            note = editor_->observe(pond, *zone_kind, o.at_ms, zone, o.value);
        } catch (const std::invalid_argument& e) {
            throw ApiError::bad_request("/value", e.what());
        }
    }
    const auto rec = guard_store([&] { return store_->add_observation(o); });
    if (!note.empty()) spdlog::info("observation {}: {}", rec.id, note);
    json j = json(rec);
    if (!note.empty()) j["note"] = note;
    Outbox out;
    out.push(PondMessage{pond_view(*f, *p)});
    emit(out);
    return j;
}

}  // namespace feeder::service
