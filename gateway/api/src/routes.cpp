// The route table: every /api/v1 route with its minimum permission, query parameters, body and handler.
// This is the one place that says who may do what; api.cpp enforces it and the tests iterate over it.
#include "routes.hpp"

#include <limits>

namespace feeder::api::detail {
namespace {

using P = Permission;

Response ok(const json& body) { return json_response(200, body); }

Response created(const json& body, const std::string& location = {}) {
    Response r = json_response(201, body);
    if (!location.empty()) r.headers.emplace("Location", location);
    return r;
}

Response no_content() {
    Response r;
    r.status = 204;
    r.content_type.clear();
    return r;
}

// A kept answer: its bytes shared, not copied, and 304 without them when the client has them already.
Response serialised(const Ctx& c, Service::Serialised s) {
    Response r;
    r.headers.emplace("ETag", s.etag);
    r.headers.emplace("Cache-Control", "no-cache");  // live state: a client revalidates every time
    if (etag_matches(c.req.header("If-None-Match"), s.etag)) {
        r.status = 304;
        r.content_type.clear();
        return r;
    }
    r.shared_body = std::move(s.body);
    return r;
}

// A list answer {items, next_cursor}, with `Link: <...>; rel="next"` carrying the same filters onward.
Response page(const Ctx& c, const json& body) {
    Response r = ok(body);
    if (!body.is_object()) return r;
    auto next = body.find("next_cursor");
    if (next == body.end() || !next->is_string() || next->get<std::string>().empty()) return r;
    std::string target = c.req.path + "?";
    for (const auto& [name, value] : c.args)
        if (name != "cursor") target += percent_encode(name) + "=" + percent_encode(value) + "&";
    target += "cursor=" + percent_encode(next->get<std::string>());
    r.headers.emplace("Link", "<" + target + ">; rel=\"next\"");
    return r;
}

template <class Int>
Int id_param(const Ctx& c, const std::string& name) {
    const std::string& s = c.param(name);
    const std::string what = name + " must be a positive integer, got '" + s + "'";
    if (s.empty() || s.size() > 19 || s.find_first_not_of("0123456789") != std::string::npos)
        throw ParamError{name, what};
    const unsigned long long v = std::stoull(s);
    if (v == 0 || v > static_cast<unsigned long long>(std::numeric_limits<Int>::max()))
        throw ParamError{name, name + " is out of range: " + s};
    return static_cast<Int>(v);
}

std::string id_location(const std::string& base, const json& obj) {
    if (!obj.is_object() || !obj.contains("id")) return {};
    const json& id = obj["id"];
    return base + "/" + percent_encode(id.is_string() ? id.get<std::string>() : id.dump());
}

std::string reason(const Ctx& c) {
    auto it = c.body.find("reason");
    return it != c.body.end() && it->is_string() ? it->get<std::string>() : std::string();
}

Param limit{"limit", ParamKind::kLimit};
Param cursor{"cursor", ParamKind::kCursor};
Param text(const char* name, bool required = false) { return Param{name, ParamKind::kText, {}, required}; }
Param date(const char* name, bool required = false) { return Param{name, ParamKind::kDate, {}, required}; }
Param when(const char* name) { return Param{name, ParamKind::kDateOrTime}; }
Param flag(const char* name) { return Param{name, ParamKind::kBool}; }
Param one_of(const char* name, std::vector<std::string> v) { return Param{name, ParamKind::kEnum, std::move(v)}; }

std::vector<Route> make_table() {
    const auto dose_status = one_of("status", {"pending", "sent", "running", "delivered", "aborted", "failed", "lost"});
    const auto meal_status =
        one_of("status", {"pending", "running", "done", "short", "stopped", "held", "skipped", "missed"});
    const auto job_state = one_of("status", {"running", "waiting", "done", "failed", "aborted", "rolled_back"});
    const auto obs_kind =
        one_of("kind", {"tray_leftover_pct", "shrimp_count", "activity_index", "do_mg_l", "temperature_c"});
    const Body none = Body::kNone, optional = Body::kOptional, required = Body::kRequired;
    const std::string v1 = "/api/v1";

    std::vector<Route> t = {
        // ---- farm and ponds
        // who the token belongs to: the dashboard offers only what the role may do
        {"GET",
         v1 + "/whoami",
         P::kRead,
         {},
         none,
         [](Ctx& c) {
             return ok(json{{"user", c.who.user}, {"role", to_string(c.who.role)}});
         }},
        {"GET", v1 + "/farm", P::kRead, {}, none, [](Ctx& c) { return ok(c.service.get_farm()); }},
        {"PATCH",
         v1 + "/farm",
         P::kAdmin,
         {},
         required,
         [](Ctx& c) { return ok(c.service.patch_farm(c.body, c.who)); }},
        {"POST",
         v1 + "/farm/pause",
         P::kOperate,
         {},
         optional,
         [](Ctx& c) { return ok(c.service.pause_farm(c.body, c.who)); }},
        {"POST", v1 + "/farm/resume", P::kOperate, {}, none, [](Ctx& c) { return ok(c.service.resume_farm(c.who)); }},
        {"GET", v1 + "/ponds", P::kRead, {}, none, [](Ctx& c) { return ok(c.service.list_ponds()); }},
        {"GET",
         v1 + "/ponds/{pond}",
         P::kRead,
         {},
         none,
         [](Ctx& c) { return ok(c.service.get_pond(c.param("pond"))); }},
        {"PATCH",
         v1 + "/ponds/{pond}",
         P::kAdmin,
         {},
         required,
         [](Ctx& c) { return ok(c.service.patch_pond(c.param("pond"), c.body, c.who)); }},
        {"POST",
         v1 + "/ponds/{pond}/pause",
         P::kOperate,
         {},
         optional,
         [](Ctx& c) { return ok(c.service.pause_pond(c.param("pond"), c.body, c.who)); }},
        {"POST",
         v1 + "/ponds/{pond}/resume",
         P::kOperate,
         {},
         optional,
         [](Ctx& c) { return ok(c.service.set_pond_paused(c.param("pond"), false, reason(c), c.who)); }},
        {"POST",
         v1 + "/ponds/{pond}/samplings",
         P::kIngest,
         {},
         required,
         [](Ctx& c) { return created(c.service.post_sampling(c.param("pond"), c.body, c.who)); }},
        // ---- zones
        {"GET",
         v1 + "/zones",
         P::kRead,
         {text("pond")},
         none,
         [](Ctx& c) { return ok(c.service.list_zones(c.list.pond)); }},
        {"GET",
         v1 + "/zones/{zone}",
         P::kRead,
         {},
         none,
         [](Ctx& c) { return ok(c.service.get_zone(c.param("zone"))); }},
        {"PUT",
         v1 + "/zones/{zone}/override",
         P::kOperate,
         {},
         required,
         [](Ctx& c) { return ok(c.service.set_zone_override(c.param("zone"), c.body, c.who)); }},
        {"DELETE",
         v1 + "/zones/{zone}/override",
         P::kOperate,
         {},
         none,
         [](Ctx& c) { return ok(c.service.clear_zone_override(c.param("zone"), c.who)); }},
        // ---- dispensers
        {"GET",
         v1 + "/dispensers",
         P::kRead,
         {},
         none,
         [](Ctx& c) { return serialised(c, c.service.list_dispensers_serialised()); }},
        {"POST",
         v1 + "/dispensers",
         P::kAdmin,
         {},
         required,
         [v1](Ctx& c) {
             json d = c.service.add_dispenser(c.body, c.who);
             return created(d, id_location(v1 + "/dispensers", d));
         }},
        {"GET",
         v1 + "/dispensers/{id}",
         P::kRead,
         {},
         none,
         [](Ctx& c) { return ok(c.service.get_dispenser(c.param("id"))); }},
        {"PATCH",
         v1 + "/dispensers/{id}",
         P::kAdmin,
         {},
         required,
         [](Ctx& c) { return ok(c.service.patch_dispenser(c.param("id"), c.body, c.who)); }},
        {"DELETE",
         v1 + "/dispensers/{id}",
         P::kAdmin,
         {},
         none,
         [](Ctx& c) {
             c.service.remove_dispenser(c.param("id"), c.who);
             return no_content();
         }},
        {"POST",
         v1 + "/dispensers/{id}/refill",
         P::kOperate,
         {},
         optional,
         [](Ctx& c) { return ok(c.service.refill_dispenser(c.param("id"), c.body, c.who)); }},
        // ---- plans and meals
        {"GET",
         v1 + "/plans",
         P::kRead,
         {text("pond", true), date("date", true)},
         none,
         [](Ctx& c) { return ok(c.service.get_plan(*c.arg("pond"), *c.arg("date"))); }},
        {"GET",
         v1 + "/meals",
         P::kRead,
         {text("pond"), date("date"), meal_status, flag("upcoming"), limit, cursor},
         none,
         [](Ctx& c) {
             // One farm-local day is the range [date, date].
             if (auto d = c.arg("date")) c.list.from = c.list.to = *d;
             return page(c, c.service.list_meals(c.list));
         }},
        // ---- doses
        {"GET",
         v1 + "/doses",
         P::kRead,
         {text("pond"), text("zone"), text("dispenser"), dose_status, text("meal"), flag("upcoming"), when("from"),
          when("to"), limit, cursor},
         none,
         [](Ctx& c) { return page(c, c.service.list_doses(c.list)); }},
        {"POST",
         v1 + "/doses",
         P::kIngest,
         {},
         required,
         [v1](Ctx& c) {
             // request_id makes the call idempotent: a repeat answers 200 with the first dose.
             json r = c.service.create_manual_dose(c.body, c.who);
             json dose = r.is_object() && r.contains("dose") ? r["dose"] : r;
             const bool fresh = !r.is_object() || r.value("created", true);
             Response out = fresh ? created(dose) : ok(dose);
             if (auto loc = id_location(v1 + "/doses", dose); !loc.empty()) out.headers.emplace("Location", loc);
             return out;
         }},
        {"GET",
         v1 + "/doses/{id}",
         P::kRead,
         {},
         none,
         [](Ctx& c) { return ok(c.service.get_dose(id_param<std::uint32_t>(c, "id"))); }},
        {"POST",
         v1 + "/stop-all",
         P::kOperate,
         {},
         required,
         [](Ctx& c) { return ok(c.service.stop_all(c.body, c.who)); }},
        // ---- observations
        {"GET",
         v1 + "/observations",
         P::kRead,
         {text("pond"), text("zone"), obs_kind, when("from"), when("to"), limit, cursor},
         none,
         [](Ctx& c) { return page(c, c.service.list_observations(c.list)); }},
        {"POST",
         v1 + "/observations",
         P::kIngest,
         {},
         required,
         [](Ctx& c) { return created(c.service.post_observation(c.body, c.who)); }},
        // ---- events and audit
        {"GET",
         v1 + "/events",
         P::kRead,
         {text("pond"), text("dispenser"), text("kind"), flag("active"), when("from"), when("to"), limit, cursor},
         none,
         [](Ctx& c) { return page(c, c.service.list_events(c.list)); }},
        {"POST",
         v1 + "/events/{id}/ack",
         P::kOperate,
         {},
         none,
         [](Ctx& c) { return ok(c.service.ack_event(id_param<std::int64_t>(c, "id"), c.who)); }},
        {"GET",
         v1 + "/audit",
         P::kAdmin,
         {when("from"), when("to"), limit, cursor},
         none,
         [](Ctx& c) { return page(c, c.service.list_audit(c.list)); }},
        // ---- commissioning
        {"GET",
         v1 + "/commissioning-jobs",
         P::kRead,
         {text("dispenser"), job_state, limit, cursor},
         none,
         [](Ctx& c) { return page(c, c.service.list_commissioning_jobs(c.list)); }},
        {"POST",
         v1 + "/commissioning-jobs",
         P::kOperate,
         {},
         required,
         [v1](Ctx& c) {
             json j = c.service.create_commissioning_job(c.body, c.who);
             return created(j, id_location(v1 + "/commissioning-jobs", j));
         }},
        {"GET",
         v1 + "/commissioning-jobs/{id}",
         P::kRead,
         {},
         none,
         [](Ctx& c) { return ok(c.service.get_commissioning_job(id_param<std::int64_t>(c, "id"))); }},
        {"GET",
         v1 + "/commissioning-jobs/{id}/report",
         P::kRead,
         {},
         none,
         [](Ctx& c) { return ok(c.service.commissioning_report(id_param<std::int64_t>(c, "id"))); }},
        {"POST",
         v1 + "/commissioning-jobs/{id}/actions",
         P::kOperate,
         {},
         required,
         [](Ctx& c) { return ok(c.service.commissioning_action(id_param<std::int64_t>(c, "id"), c.body, c.who)); }},
        // ---- reports and export
        {"GET",
         v1 + "/reports/feed",
         P::kRead,
         {when("from"), when("to"), text("pond"), one_of("group", {"pond", "zone"})},
         none,
         [](Ctx& c) { return ok(c.service.report_feed(c.list, c.arg("group").value_or("pond"))); }},
        {"GET",
         v1 + "/reports/fcr",
         P::kRead,
         {text("pond")},
         none,
         [](Ctx& c) { return ok(c.service.report_fcr(c.list.pond)); }},
        {"GET",
         v1 + "/export/doses.csv",
         P::kRead,
         {when("from"), when("to"), text("pond")},
         none,
         [](Ctx& c) {
             Response r;
             r.content_type = "text/csv; charset=utf-8";
             r.headers.emplace("Content-Disposition", "attachment; filename=\"doses.csv\"");
             r.body = c.service.export_doses_csv(c.list);
             return r;
         }},
        // ---- webhooks (issue 14): the endpoints alarms reach a person through; secrets are write-only
        {"GET", v1 + "/webhooks", P::kAdmin, {}, none, [](Ctx& c) { return ok(c.service.list_webhooks()); }},
        {"POST",
         v1 + "/webhooks",
         P::kAdmin,
         {},
         required,
         [v1](Ctx& c) {
             json w = c.service.create_webhook(c.body, c.who);
             return created(w, id_location(v1 + "/webhooks", w));
         }},
        {"GET",
         v1 + "/webhooks/{id}",
         P::kAdmin,
         {},
         none,
         [](Ctx& c) { return ok(c.service.get_webhook(c.param("id"))); }},
        {"PATCH",
         v1 + "/webhooks/{id}",
         P::kAdmin,
         {},
         required,
         [](Ctx& c) { return ok(c.service.patch_webhook(c.param("id"), c.body, c.who)); }},
        {"DELETE",
         v1 + "/webhooks/{id}",
         P::kAdmin,
         {},
         none,
         [](Ctx& c) {
             c.service.remove_webhook(c.param("id"), c.who);
             return no_content();
         }},
        {"POST",
         v1 + "/webhooks/{id}/test",
         P::kAdmin,
         {},
         none,
         [](Ctx& c) { return json_response(202, c.service.test_webhook(c.param("id"), c.who)); }},
        {"GET",
         v1 + "/webhooks/{id}/deliveries",
         P::kAdmin,
         {limit, cursor},
         none,
         [](Ctx& c) { return page(c, c.service.list_webhook_deliveries(c.param("id"), c.list)); }},
        // ---- firmware updates (issue 18): an image uploaded once, rolled out one unit at a time
        {"POST",
         v1 + "/firmware",
         P::kAdmin,
         {},
         Body::kOctets,
         [v1](Ctx& c) {
             json r = c.service.upload_firmware(c.req.body, c.who);
             const json& img = r.at("image");
             if (!r.value("created", false)) return ok(img);
             return created(img, id_location(v1 + "/firmware", img));
         }},
        {"GET", v1 + "/firmware", P::kAdmin, {}, none, [](Ctx& c) { return ok(c.service.list_firmware()); }},
        {"POST",
         v1 + "/firmware/rollouts",
         P::kAdmin,
         {},
         required,
         [v1](Ctx& c) {
             json r = c.service.create_rollout(c.body, c.who);
             return created(r, id_location(v1 + "/firmware/rollouts", r));
         }},
        {"GET", v1 + "/firmware/rollouts", P::kAdmin, {}, none, [](Ctx& c) { return ok(c.service.list_rollouts()); }},
        {"GET",
         v1 + "/firmware/rollouts/{id}",
         P::kAdmin,
         {},
         none,
         [](Ctx& c) { return ok(c.service.get_rollout(id_param<std::int64_t>(c, "id"))); }},
        {"POST",
         v1 + "/firmware/rollouts/{id}/cancel",
         P::kAdmin,
         {},
         none,
         [](Ctx& c) { return ok(c.service.cancel_rollout(id_param<std::int64_t>(c, "id"), c.who)); }},
        // ---- users
        {"GET", v1 + "/users", P::kAdmin, {}, none, [](Ctx& c) { return ok(c.service.list_users()); }},
        {"POST",
         v1 + "/users",
         P::kAdmin,
         {},
         required,
         [](Ctx& c) {
             Response r = created(c.service.create_user(c.body, c.who));
             r.headers.emplace("Cache-Control", "no-store");  // the token is in this answer only
             return r;
         }},
        {"DELETE",
         v1 + "/users/{name}",
         P::kAdmin,
         {},
         none,
         [](Ctx& c) {
             c.service.remove_user(c.param("name"), c.who);
             return no_content();
         }},
        // ---- operations (public)
        {"GET", "/healthz", P::kPublic, {}, none, nullptr},
        {"GET", v1 + "/healthz", P::kPublic, {}, none, nullptr},
        {"GET", "/metrics", P::kPublic, {}, none, nullptr},
        {"GET", v1 + "/openapi.json", P::kPublic, {}, none, nullptr},
        // ---- live stream: the server upgrades it; a plain GET gets 426 (api.cpp)
        {"GET", v1 + "/stream", P::kRead, {text("access_token")}, none, nullptr},
    };
    for (Route& r : t) {
        std::size_t start = 1;
        while (start <= r.path.size()) {
            std::size_t end = r.path.find('/', start);
            if (end == std::string::npos) end = r.path.size();
            r.segments.push_back(r.path.substr(start, end - start));
            start = end + 1;
        }
    }
    return t;
}

}  // namespace

const std::vector<Route>& route_table() {
    static const std::vector<Route> table = make_table();
    return table;
}

Response json_response(int status, const json& body) {
    Response r;
    r.status = status;
    r.content_type = "application/json";
    r.body = body.dump(-1, ' ', false, json::error_handler_t::replace);
    return r;
}

}  // namespace feeder::api::detail
