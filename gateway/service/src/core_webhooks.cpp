// GatewayCore: the webhook endpoints over the API (admin; secrets write-only) and pauses that end by themselves.
#include <algorithm>

#include <spdlog/spdlog.h>

#include "api_support.hpp"
#include "feeder/service/core.hpp"
#include "feeder/store/json.hpp"

namespace feeder::service {

using api::ApiError;
using api::json;
using detail::guard_store;

namespace {

json webhook_json(const store::WebhookEndpoint& e, std::size_t queued) {
    return {{"id", e.id},
            {"url", e.url},
            {"events", e.events},
            {"enabled", e.enabled},
            {"description", e.description},
            {"source", e.source},
            {"secret_set", !e.secret.empty()},
            {"queued", queued},
            {"created_at", format_utc(e.created_at_ms)},
            {"updated_at", format_utc(e.updated_at_ms)}};
}

json delivery_json(const store::WebhookDelivery& d) {
    return {{"id", d.id},
            {"endpoint", d.endpoint},
            {"delivery_id", d.delivery_id},
            {"event", d.event_id > 0 ? json(d.event_id) : json(nullptr)},
            {"type", d.type},
            {"attempt", d.attempt},
            {"status_code", d.status_code ? json(*d.status_code) : json(nullptr)},
            {"error", d.error},
            {"outcome", d.outcome},
            {"at", format_utc(d.at_ms)},
            {"duration_ms", d.duration_ms}};
}

// The fields of a create or a merge patch onto `e`, each checked with the rule the farm config uses;
// openapi.json's WebhookCreate / WebhookPatch already refused unknown keys and wrong types.
void apply_fields(store::WebhookEndpoint& e, const json& body) {
    if (auto u = body.find("url"); u != body.end()) {
        if (!u->is_string()) throw ApiError::bad_request("/url", "url must be a string");
        std::string why;
        if (!farm::parse_http_url(u->get<std::string>(), why)) throw ApiError::bad_request("/url", "url " + why);
        e.url = u->get<std::string>();
    }
    if (auto sec = body.find("secret"); sec != body.end()) {
        if (!sec->is_string()) throw ApiError::bad_request("/secret", "secret must be a string");
        if (auto why = farm::webhook_secret_problem(sec->get<std::string>()); !why.empty())
            throw ApiError::bad_request("/secret", "secret " + why);
        e.secret = sec->get<std::string>();
    }
    if (auto ev = body.find("events"); ev != body.end()) {
        if (ev->is_null()) {
            e.events = farm::default_webhook_events();
        } else {
            if (!ev->is_array() || ev->empty())
                throw ApiError::bad_request("/events", "events must be a non-empty list (null: the alarm changes)");
            std::vector<std::string> list;
            for (std::size_t i = 0; i < ev->size(); ++i) {
                const json& n = (*ev)[i];
                const std::string at = "/events/" + std::to_string(i);
                if (!n.is_string()) throw ApiError::bad_request(at, "each event must be a string");
                if (auto why = farm::webhook_event_problem(n.get<std::string>()); !why.empty())
                    throw ApiError::bad_request(at, "event " + why);
                if (std::find(list.begin(), list.end(), n.get<std::string>()) == list.end())
                    list.push_back(n.get<std::string>());
            }
            e.events = std::move(list);
        }
    }
    if (auto en = body.find("enabled"); en != body.end()) {
        if (!en->is_boolean()) throw ApiError::bad_request("/enabled", "enabled must be true or false");
        e.enabled = en->get<bool>();
    }
    if (auto d = body.find("description"); d != body.end())
        e.description = d->is_string() ? d->get<std::string>() : std::string();
}

bool slug_ok(const std::string& s) {
    return !s.empty() && s.size() <= 64 && std::all_of(s.begin(), s.end(), [](char c) {
        return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-';
    });
}

}  // namespace

// ---- webhooks ---------------------------------------------------------------------------------------

void GatewayCore::seed_webhooks() {
    const auto f = editor_->farm();
    const TimeMs now = options_.clock.now_ms();
    for (const auto& w : f->webhooks) {
        if (store_->get_webhook(w.id)) continue;
        store::WebhookEndpoint e;
        e.id = w.id;
        e.url = w.url;
        e.secret = w.secret;
        e.events = w.events;
        e.enabled = w.enabled;
        e.description = w.description;
        e.source = "config";
        e.created_at_ms = e.updated_at_ms = now;
        store_->add_webhook(e);
        spdlog::info("webhook {}: {} (from the farm config)", e.id, e.url);
    }
    webhooks_->reload();
}

json GatewayCore::list_webhooks() const {
    json items = json::array();
    const auto queued = store_->queued_webhooks();
    for (const auto& e : store_->list_webhooks())
        items.push_back(webhook_json(e, queued == 0 ? 0 : store_->queued_webhooks_of(e.id)));
    return {{"items", items}};
}

json GatewayCore::get_webhook(const std::string& id) const {
    const auto e = store_->get_webhook(id);
    if (!e) throw ApiError::not_found("no webhook endpoint '" + id + "'");
    return webhook_json(*e, store_->queued_webhooks_of(id));
}

json GatewayCore::create_webhook(const json& body, const api::Principal& who) {
    store::WebhookEndpoint e;
    e.id = body.value("id", "");
    if (!slug_ok(e.id))
        throw ApiError::bad_request("/id", "id must be a slug of a-z, 0-9 and '-' (1-64 chars), got '" + e.id + "'");
    if (!body.contains("url")) throw ApiError::bad_request("/url", "url is required (http://host[:port]/path)");
    if (!body.contains("secret"))
        throw ApiError::bad_request("/secret", "secret is required (16-256 characters the receiver also holds)");
    apply_fields(e, body);
    e.source = "api";
    e.created_at_ms = e.updated_at_ms = options_.clock.now_ms();
    guard_store([&] { store_->add_webhook(e); });
    webhooks_->reload();
    spdlog::info("webhook {}: {} added by {}", e.id, e.url, who.user);
    return webhook_json(e, 0);
}

json GatewayCore::patch_webhook(const std::string& id, const json& merge_patch, const api::Principal& who) {
    auto e = store_->get_webhook(id);
    if (!e) throw ApiError::not_found("no webhook endpoint '" + id + "'");
    if (merge_patch.contains("id") && merge_patch["id"] != id)
        throw ApiError::bad_request("/id", "an endpoint's id cannot change: delete it and add a new one");
    apply_fields(*e, merge_patch);
    e->updated_at_ms = options_.clock.now_ms();
    guard_store([&] { store_->update_webhook(*e); });
    webhooks_->reload();
    spdlog::info("webhook {}: changed by {}", id, who.user);
    return webhook_json(*e, store_->queued_webhooks_of(id));
}

void GatewayCore::remove_webhook(const std::string& id, const api::Principal& who) {
    if (!guard_store([&] { return store_->remove_webhook(id); }))
        throw ApiError::not_found("no webhook endpoint '" + id + "'");
    webhooks_->reload();
    spdlog::info("webhook {}: removed by {}", id, who.user);
}

json GatewayCore::test_webhook(const std::string& id, const api::Principal& who) {
    if (!store_->get_webhook(id)) throw ApiError::not_found("no webhook endpoint '" + id + "'");
    webhooks_->reload();
    return {{"delivery_id", webhooks_->test(id, who.user)}};
}

json GatewayCore::list_webhook_deliveries(const std::string& id, const api::ListQuery& q) const {
    if (!store_->get_webhook(id)) throw ApiError::not_found("no webhook endpoint '" + id + "'");
    const auto page = guard_store([&] { return store_->list_webhook_deliveries(id, q.limit, q.cursor); });
    return detail::page_json<store::WebhookDelivery>(page, delivery_json);
}

// ---- pauses that end by themselves (finding 9) -----------------------------------------------------------

TimeMs GatewayCore::pause_until_ms(const json& body) const {
    const auto u = body.find("until");
    if (u == body.end() || u->is_null()) return -1;
    if (!u->is_string()) throw ApiError::bad_request("/until", "until must be a string (RFC 3339 or YYYY-MM-DDTHH:MM)");
    const std::string s = u->get<std::string>();
    const auto cal = editor_->snapshot().calendar;
    TimeMs t = -1;
    // farm-local wall-clock time: what the dashboard's date-time field gives, read in the farm's zone
    const bool local = (s.size() == 16 || s.size() == 19) && s[10] == 'T' &&
                       s.find_first_of("Zz+", 10) == std::string::npos && s.find('-', 11) == std::string::npos;
    if (local) {
        const int minute = parse_hh_mm(s.substr(11, 5));
        if (detail::is_day(s.substr(0, 10)) && minute >= 0 && (s.size() == 16 || s.substr(16) == ":00"))
            t = cal->to_utc(s.substr(0, 10), minute);
    } else {
        t = parse_utc(s);
        if (s.size() <= 10) t = -1;  // a bare date is not a moment
    }
    if (t < 0)
        throw ApiError::bad_request("/until",
                                    "until must be RFC 3339 (2026-12-24T14:00:00+07:00) or the farm's local "
                                    "time YYYY-MM-DDTHH:MM (" +
                                        cal->name() + "), got '" + s + "'");
    if (t <= options_.clock.now_ms())
        throw ApiError::bad_request("/until", "until must be in the future (farm time now " +
                                                  format_utc(options_.clock.now_ms()) + "), got '" + s + "'");
    return t;
}

json GatewayCore::pause_pond(const std::string& id, const json& body, const api::Principal& who) {
    const auto f = editor_->farm();
    const auto* p = f->find_pond(id);
    if (!p) throw ApiError::not_found("no pond '" + id + "'");
    const TimeMs until = pause_until_ms(body);
    const std::string reason = body.value("reason", "");
    const std::string why = reason.empty() ? "paused by " + who.user : reason + " (" + who.user + ")";
    Outbox out;
    const auto until_opt = until >= 0 ? std::optional<TimeMs>(until) : std::nullopt;
    if (scheduler_->set_paused(id, true, why, until_opt))
        raise_event(*store_, options_.clock.now_ms(), store::Severity::kInfo, "pond_paused",
                    "pond " + id + " paused: " + why + (until_opt ? " until " + format_utc(until) : ""), id,
                    std::nullopt, std::nullopt, out);
    json j = pond_view(*f, *p);
    out.push(PondMessage{j});
    emit(out);
    return j;
}

json GatewayCore::pause_farm(const json& body, const api::Principal& who) {
    const auto f = editor_->farm();
    const TimeMs until = pause_until_ms(body);
    const std::string reason = body.value("reason", "");
    const std::string why = reason.empty() ? "farm paused by " + who.user : reason + " (" + who.user + ")";
    const auto until_opt = until >= 0 ? std::optional<TimeMs>(until) : std::nullopt;
    Outbox out;
    json paused = json::array();
    for (const auto& p : f->ponds)
        if (scheduler_->set_paused(p.id, true, why, until_opt)) paused.push_back(p.id);
    if (!paused.empty())
        raise_event(*store_, options_.clock.now_ms(), store::Severity::kInfo, "pond_paused",
                    "farm paused: " + why + (until_opt ? " until " + format_utc(until) : "") + " (" +
                        std::to_string(paused.size()) + " ponds)",
                    std::nullopt, std::nullopt, std::nullopt, out);
    for (const auto& p : f->ponds) out.push(PondMessage{pond_view(*f, p)});
    emit(out);
    return {{"paused_ponds", paused}, {"paused_until", until_opt ? json(format_utc(until)) : json(nullptr)}};
}

json GatewayCore::resume_farm(const api::Principal& who) {
    const auto f = editor_->farm();
    Outbox out;
    json resumed = json::array();
    for (const auto& p : f->ponds)
        if (scheduler_->set_paused(p.id, false, "")) resumed.push_back(p.id);
    if (!resumed.empty())
        raise_event(*store_, options_.clock.now_ms(), store::Severity::kInfo, "pond_resumed",
                    "farm resumed by " + who.user + " (" + std::to_string(resumed.size()) + " ponds)", std::nullopt,
                    std::nullopt, std::nullopt, out);
    for (const auto& p : f->ponds) out.push(PondMessage{pond_view(*f, p)});
    emit(out);
    return {{"resumed_ponds", resumed}};
}

void GatewayCore::resume_due(Outbox& out) {
    const TimeMs now = options_.clock.now_ms();
    std::vector<std::pair<std::string, PondRuntime>> due;
    try {
        due = scheduler_->resume_due(now);
    } catch (const std::exception& e) {
        spdlog::error("timed pauses: {}", e.what());
        return;
    }
    if (due.empty()) return;
    const auto f = editor_->farm();
    for (const auto& [id, rt] : due) {
        const std::string text = "pond " + id + " resumed by the scheduler: its pause (" + rt.paused_reason +
                                 ") ended at " + format_utc(rt.paused_until_ms.value_or(now));
        try {
            raise_event(*store_, now, store::Severity::kInfo, "pond_resumed", text, id, std::nullopt, std::nullopt,
                        out);
            // the audit says who did it: nobody at a screen, the pause's own end
            store::NewAudit a;
            a.at_ms = now;
            a.user = "(scheduler)";
            a.role = "system";
            a.method = "POST";
            a.path = "/api/v1/ponds/" + id + "/resume";
            a.status = 200;
            a.summary = text;
            store_->append_audit(a);
        } catch (const std::exception& e) {
            spdlog::error("pond {} resumed, not recorded: {}", id, e.what());
        }
        if (const auto* p = f->find_pond(id)) out.push(PondMessage{pond_view(*f, *p)});
    }
}

}  // namespace feeder::service
