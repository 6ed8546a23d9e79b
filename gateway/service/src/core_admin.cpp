// GatewayCore's API for operations: events, audit, commissioning jobs, reports, users, health, metrics, stream snapshot.
#include <algorithm>
#include <sstream>

#include <spdlog/spdlog.h>

#include "api_support.hpp"
#include "feeder/service/core.hpp"
#include "feeder/store/json.hpp"

namespace feeder::service {

using namespace detail;  // api::json, api::ApiError and the helpers of api_support.hpp

namespace {
constexpr std::int64_t kAnonymousAuditWindow_ms = 60'000;  // one audit row a minute per anonymous address
}  // namespace

// ---- events, audit ----------------------------------------------------------------------------------

json GatewayCore::list_events(const api::ListQuery& q) const {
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
                                             [](const store::EventRecord& e) { return json(e); });
    });
}

json GatewayCore::ack_event(std::int64_t id, const api::Principal& who) {
    const auto r = guard_store([&] { return store_->ack_event(id, who.user, options_.clock.now_ms()); });
    Outbox out;
    // a repeated ack changes nothing: the stream shows the event again, a webhook is not sent twice
    out.push(EventMessage{r.event, r.changed ? EventChange::kAcked : EventChange::kUnchanged});
    emit(out);
    return json(r.event);
}

json GatewayCore::list_audit(const api::ListQuery& q) const {
    store::AuditFilter f;
    f.from_ms = time_param(q.from, "from");
    f.to_ms = time_param(q.to, "to");
    return guard_store([&] {
        return page_json<store::AuditRecord>(store_->list_audit(f, q.limit, q.cursor),
                                             [](const store::AuditRecord& a) { return json(a); });
    });
}

// Rule (issue 17): every write is audited, but an anonymous attempt (always refused: a write needs a token) is
// counted into the row its address began less than a minute ago, so a flood of refused writes adds at most
// one row a minute per address; authenticated users' writes are each a row. Retention: StoreOptions.
void GatewayCore::audit(const api::Principal& who, const std::string& method, const std::string& path, int status,
                        const std::string& summary, const std::string& address) {
    store::NewAudit a;
    a.at_ms = options_.clock.now_ms();
    a.user = who.user.empty() ? "(anonymous)" : who.user;
    a.role = api::to_string(who.role);
    a.method = method;
    a.path = path;
    a.status = status;
    a.summary = summary;
    a.address = address;
    if (who.user.empty()) a.coalesce_window_ms = kAnonymousAuditWindow_ms;
    try {
        store_->append_audit(a);
    } catch (const std::exception& e) {
        spdlog::error("audit not written ({} {} by {}): {}", method, path, a.user, e.what());
    }
}

// ---- commissioning --------------------------------------------------------------------------------
// The jobs are the Commissioning component's; bodies (CommissioningJobRequest, CommissioningAction)
// are openapi.json's rules.

json GatewayCore::list_commissioning_jobs(const api::ListQuery& q) const {
    json page = commissioning_->list(q.dispenser);
    if (q.status) {
        json kept = json::array();
        for (auto& j : page["items"])
            if (j.value("state", "") == *q.status) kept.push_back(std::move(j));
        page["items"] = std::move(kept);
    }
    return page;
}

json GatewayCore::get_commissioning_job(std::int64_t id) const { return commissioning_->get(id); }

json GatewayCore::commissioning_report(std::int64_t id) const { return commissioning_->report(id); }

json GatewayCore::create_commissioning_job(const json& body, const api::Principal& who) {
    const auto farm = editor_->farm();
    const std::string id = body.at("dispenser").get<std::string>();
    if (!farm->find_dispenser(id))
        throw ApiError::bad_request("/dispenser", "no dispenser '" + id + "' (see GET /api/v1/dispensers)");
    if (link_ == nullptr || link_->registers() == nullptr)
        throw ApiError::unavailable("this gateway has no link to the bridges' register tunnel: commissioning needs it");
    return commissioning_->create(body, *farm, who.user);
}

json GatewayCore::commissioning_action(std::int64_t id, const json& body, const api::Principal& who) {
    return commissioning_->action(id, body, who.user);
}

// ---- reports ----------------------------------------------------------------------------------------

json GatewayCore::report_feed(const api::ListQuery& q, const std::string& group) const {
    store::FeedQuery fq;
    if (group != "pond" && group != "zone") throw ApiError::bad_request("group", "group must be pond or zone");
    fq.group = group == "zone" ? store::FeedGroup::kZone : store::FeedGroup::kPond;
    const std::string today = editor_->snapshot().calendar->local_date(options_.clock.now_ms());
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
    if (pond && !editor_->farm()->find_pond(*pond)) throw ApiError::not_found("no pond '" + *pond + "'");
    json items = json::array();
    for (const auto& r : store_->fcr_report(pond)) items.push_back(json(r));
    return {{"items", items}};
}

// ---- users ------------------------------------------------------------------------------------------

std::optional<api::Principal> GatewayCore::authenticate(const std::string& token) const {
    return editor_->authenticate(token);
}

json GatewayCore::list_users() const {
    json a = json::array();
    for (const auto& u : editor_->list_users()) a.push_back(json(u));
    return a;
}

json GatewayCore::create_user(const json& body, const api::Principal& who) {
    const std::string name = body.at("name").get<std::string>();
    const std::string role = body.at("role").get<std::string>();
    const std::string token = editor_->create_user(name, role);
    spdlog::info("user {} ({}) created by {}", name, role, who.user);
    return {{"name", name}, {"role", role}, {"token", token}};
}

void GatewayCore::remove_user(const std::string& name, const api::Principal& who) {
    editor_->remove_user(name);
    spdlog::info("user {} revoked by {}", name, who.user);
}

std::string GatewayCore::whoami_role(const api::Principal& p) const { return api::to_string(p.role); }

// ---- operations -------------------------------------------------------------------------------------

json GatewayCore::health() const {
    json checks = json::object();
    bool ok = true;
    try {
        store_->get_kv("scheduler_mark");
        checks["store"] = "ok";
    } catch (const std::exception& e) {
        checks["store"] = std::string("error: ") + e.what();
        ok = false;
    }
    const int bridges = dispatcher_.bridges_matched();
    checks["dds"] = {{"bridges_matched", bridges}};
    if (dispatcher_.has_link() && bridges == 0) ok = false;
    json buses = json::object();
    for (const auto& [name, h] : units_.buses())
        buses[name] = {{"units_online", h.units_online},
                       {"units_configured", h.units_configured},
                       {"poll_period_ms", h.poll_period_ms},
                       {"timeouts", h.timeouts}};
    checks["buses"] = buses;
    checks["dispensers_online"] = units_.online_count();
    checks["dispensers"] = editor_->farm()->dispensers.size();
    const bool started = scheduler_->started();
    checks["scheduler"] = started ? "running" : "not started";
    if (!started) ok = false;
    return {{"status", ok ? "ok" : "degraded"}, {"checks", checks}, {"now", format_utc(options_.clock.now_ms())}};
}

std::string GatewayCore::metrics_text() const {
    std::ostringstream m;
    auto counter = [&](const char* name, const char* help, std::uint64_t v) {
        m << "# HELP " << name << " " << help << "\n# TYPE " << name << " counter\n" << name << " " << v << "\n";
    };
    const auto dc = dispatcher_.counters();
    const auto mc = scheduler_->counters();
    counter("feeder_doses_sent_total", "Dose commands published to the bridges (first sends).", dc.sent);
    counter("feeder_doses_resent_total", "Dose commands published again after a restart (same id).", dc.resent);
    counter("feeder_doses_final_total", "Doses that reached a final status.", dc.final);
    counter("feeder_meals_fired_total", "Meals started by the scheduler.", mc.fired);
    counter("feeder_meals_held_total", "Meals held by the planner (water quality, tray rule).", mc.held);
    counter("feeder_meals_missed_total", "Meals missed or skipped (downtime, paused pond).", mc.missed);
    counter("feeder_bridge_reports_total", "Reports taken from the bridges.", units_.reports());
    const auto wc = webhooks_->stats();
    counter("feeder_webhooks_queued_total", "Webhook deliveries queued (one per endpoint and event change).",
            wc.queued);
    counter("feeder_webhooks_delivered_total", "Webhook deliveries a receiver answered 2xx.", wc.delivered);
    counter("feeder_webhooks_retried_total", "Webhook attempts that failed and were rescheduled.", wc.retried);
    counter("feeder_webhooks_given_up_total", "Webhook deliveries given up after their last attempt.", wc.given_up);
    const auto f = editor_->farm();
    const auto views = units_.views();
    m << "# HELP feeder_dispenser_online 1 when the dispenser answered its last poll.\n"
         "# TYPE feeder_dispenser_online gauge\n";
    for (const auto& d : f->dispensers) {
        auto it = views.find(d.id);
        m << "feeder_dispenser_online{dispenser=\"" << d.id << "\",pond=\"" << d.pond << "\"} "
          << (it != views.end() && it->second.online ? 1 : 0) << "\n";
    }
    m << "# HELP feeder_dispenser_hopper_grams Feed in the hopper, as the unit estimates it.\n"
         "# TYPE feeder_dispenser_hopper_grams gauge\n";
    for (const auto& d : f->dispensers) {
        auto it = views.find(d.id);
        if (it != views.end() && it->second.hopper_g)
            m << "feeder_dispenser_hopper_grams{dispenser=\"" << d.id << "\"} " << *it->second.hopper_g << "\n";
    }
    m << "# HELP feeder_bus_poll_period_ms Time of one poll round of all units of a line.\n"
         "# TYPE feeder_bus_poll_period_ms gauge\n";
    for (const auto& [name, h] : units_.buses())
        m << "feeder_bus_poll_period_ms{bus=\"" << name << "\"} " << h.poll_period_ms << "\n";
    return m.str();
}

json GatewayCore::stream_snapshot() const {
    const auto f = editor_->farm();
    json a = json::array();
    for (const auto& p : f->ponds) a.push_back(to_json(PondMessage{pond_view(*f, p)}));
    for (const auto& d : f->dispensers) a.push_back(to_json(UnitStateMessage{d, units_.view(d.id)}));
    return a;
}

}  // namespace feeder::service
