// The port between the REST/WebSocket API and the gateway's core: what the API may ask and do.
//
// The API layer (gateway/api) parses requests, authenticates, authorises by role, limits, pages,
// audits and answers; the core (gateway/service) implements this interface on the farm model,
// the planner, the store and the DDS link. Keeping the boundary here lets the handlers be tested
// with a fake core and no socket, and the core be tested with no HTTP.
//
// Data crosses as JSON objects whose shapes are those of gateway/api/openapi.json (the schema
// names are given below). Everything is in SI-ish units with the unit in the name: masses in
// grams as numbers (`target_g`), times as RFC 3339 UTC strings (`started_at`), local meal times
// as "HH:MM" in the farm's time zone, dates as "YYYY-MM-DD" in the farm's time zone.
//
// Errors: a call that cannot be done throws ApiError with the HTTP status, and for a bad input
// the JSON pointer of the offending field and a message that says what to fix. A write that
// throws has changed nothing (the core validates first, then applies in one transaction).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

namespace feeder::api {

using json = nlohmann::json;

// Roles, from least to most. `integration` is farm-management software: it reads everything a
// viewer reads and may post doses and observations, but may not change the farm or stop it.
enum class Role { kViewer, kOperator, kAdmin, kIntegration };

const char* to_string(Role r);
std::optional<Role> role_from_string(const std::string& s);

struct Principal {
    std::string user;  // user name from the config / users table; "" = anonymous
    Role role = Role::kViewer;
};

// A failed call, mapped 1:1 onto an application/problem+json answer (RFC 9457).
class ApiError : public std::runtime_error {
public:
    ApiError(int status, std::string title, std::string detail, std::string field = {})
        : std::runtime_error(detail),
          status_(status),
          title_(std::move(title)),
          detail_(std::move(detail)),
          field_(std::move(field)) {}
    int status() const { return status_; }
    const std::string& title() const { return title_; }
    const std::string& detail() const { return detail_; }
    const std::string& field() const { return field_; }  // JSON pointer into the body, e.g. "/target_g"

    static ApiError bad_request(std::string field, std::string detail) {
        return ApiError(400, "Invalid request", std::move(detail), std::move(field));
    }
    static ApiError not_found(std::string detail) { return ApiError(404, "Not found", std::move(detail)); }
    static ApiError conflict(std::string detail) { return ApiError(409, "Conflict", std::move(detail)); }
    static ApiError unavailable(std::string detail) { return ApiError(503, "Unavailable", std::move(detail)); }

private:
    int status_;
    std::string title_;
    std::string detail_;
    std::string field_;
};

// Paging and filters of list calls. `cursor` is opaque to the client (the core makes it);
// `limit` is already clamped by the API to 1..500 (default 50).
struct ListQuery {
    std::size_t limit = 50;
    std::string cursor;
    std::optional<std::string> pond, zone, dispenser, status, kind, meal;
    std::optional<std::string> from, to;  // RFC 3339 or YYYY-MM-DD (farm-local day)
    std::optional<bool> active;           // events: only alarms not yet cleared / acknowledged
    std::optional<bool> upcoming;         // meals, doses: also those of meals handed over ahead, not due yet
};
// Every list answer is {"items": [...], "next_cursor": "..." | null}.

class Service {
public:
    virtual ~Service() = default;

    // ---- farm model ------------------------------------------------------------------------
    // GET /farm -> Farm: {name, timezone, policies{...}, feeding_table[...], ponds:[Pond], dispensers:[Dispenser]}
    virtual json get_farm() const = 0;
    // PATCH /farm (admin): JSON merge patch (RFC 7396) of {name, timezone, policies, feeding_table};
    // validated whole, then kept. Returns the new Farm.
    virtual json patch_farm(const json& merge_patch, const Principal& who) = 0;

    // GET /ponds -> [Pond]; Pond: {id, name, area_m2, paused, stock{count, abw_g, sampled_on,
    //   growth_g_day}, meals:[{id, time, share}], zones:[Zone], conditions{do_mg_l, temperature_c, at}}
    virtual json list_ponds() const = 0;
    virtual json get_pond(const std::string& pond) const = 0;  // 404 if unknown
    // PATCH /ponds/{pond} (admin): merge patch of {name, area_m2, stock, meals}; returns Pond.
    virtual json patch_pond(const std::string& pond, const json& merge_patch, const Principal& who) = 0;
    // POST /ponds/{pond}/pause, /resume (operator): no new doses start in the pond (running ones
    // finish). Returns Pond.
    virtual json set_pond_paused(const std::string& pond, bool paused, const std::string& reason,
                                 const Principal& who) = 0;
    // POST /ponds/{pond}/pause (operator) with PauseRequest {reason?, until?}: until is RFC 3339 with an
    // offset, or a farm-local "YYYY-MM-DDTHH:MM" in the farm's time zone; the scheduler resumes the pond by
    // itself then (audited, streamed). Pond then shows paused_until. 400 for an until not in the future.
    virtual json pause_pond(const std::string& pond, const json& body, const Principal& who) = 0;
    // POST /farm/pause (operator): the same for every pond -> {paused_ponds:[...], paused_until|null}
    // POST /farm/resume (operator): every paused pond resumed -> {resumed_ponds:[...]}
    virtual json pause_farm(const json& body, const Principal& who) = 0;
    virtual json resume_farm(const Principal& who) = 0;
    // POST /ponds/{pond}/samplings (operator, integration): {count, abw_g, at?} -> Sampling
    virtual json post_sampling(const std::string& pond, const json& body, const Principal& who) = 0;

    // Zone: {id, pond, name, rect_m{x, y, w, h}, neighbours[], weight (estimated share 0..1),
    //   weight_source: "estimate"|"override", override{weight, until, by}|null, density_index}
    virtual json list_zones(const std::optional<std::string>& pond) const = 0;
    virtual json get_zone(const std::string& zone) const = 0;
    // PUT /zones/{zone}/override (operator): {weight (>= 0, relative), until? (RFC 3339)} -> Zone
    virtual json set_zone_override(const std::string& zone, const json& body, const Principal& who) = 0;
    // DELETE /zones/{zone}/override (operator) -> Zone
    virtual json clear_zone_override(const std::string& zone, const Principal& who) = 0;

    // Dispenser: {id, pond, zone, bus, unit_id, position_m{x, y}, hopper_capacity_g, controller,
    //   enabled, state{online, mode, dose_state, faults[], hopper_g, mass_g, flow_g_s, dose_id,
    //   progress_pct, updated_at}}
    virtual json list_dispensers() const = 0;
    // GET /dispensers as the bytes of its answer and their entity tag (a quoted strong ETag: it changes
    // whenever the bytes do). The default serialises list_dispensers() each call; a core keeps the bytes and
    // rebuilds them only when something they show changed (issue 16: a farm of 1,000 dispensers polled by
    // many dashboards).
    struct Serialised {
        std::shared_ptr<const std::string> body;
        std::string etag;
    };
    virtual Serialised list_dispensers_serialised() const;
    virtual json get_dispenser(const std::string& id) const = 0;
    // POST /dispensers (admin): a new Dispenser without state -> Dispenser (201)
    virtual json add_dispenser(const json& body, const Principal& who) = 0;
    // PATCH /dispensers/{id} (admin): merge patch of {zone, position_m, enabled, controller, hopper_capacity_g}
    virtual json patch_dispenser(const std::string& id, const json& merge_patch, const Principal& who) = 0;
    // DELETE /dispensers/{id} (admin): 409 while it doses
    virtual void remove_dispenser(const std::string& id, const Principal& who) = 0;
    // POST /dispensers/{id}/refill (operator): {mass_g?} (default: full) -> Dispenser
    virtual json refill_dispenser(const std::string& id, const json& body, const Principal& who) = 0;

    // ---- plans and meals -------------------------------------------------------------------
    // GET /plans?pond=&date= -> Plan (a preview; nothing is dosed). Plan: {pond, date,
    //   daily_ration_g, factors{rate_pct, temperature, tray, water_quality}, reasons[],
    //   meals:[{meal, time, status: "planned"|"held"|"reduced", reason, total_g,
    //   zones:[{zone, weight, mass_g}], dispensers:[{dispenser, zone, mass_g, doses:[mass_g]}]}],
    //   refill_requests:[{dispenser, needed_g, hopper_g, before_meal}],
    //   delivered:{total_g, meals_g, manual_g, doses, manual_doses} (every dose of the day, meal or manual)}
    virtual json get_plan(const std::string& pond, const std::string& date) const = 0;
    // GET /meals?date=&pond= -> list of MealRun: {id, pond, meal, date, time, status:
    //   "pending"|"running"|"done"|"short"|"stopped"|"held"|"skipped"|"missed", reason, planned_g, delivered_g,
    //   short_g (once ended), doses:[dose ids], started_at, finished_at}
    virtual json list_meals(const ListQuery& q) const = 0;

    // ---- doses -----------------------------------------------------------------------------
    // Dose: {id, pond, zone, dispenser, meal (MealRun id or null for manual), target_g,
    //   delivered_g|null, error_g|null, controller, status: "pending"|"sent"|"running"|"delivered"|
    //   "aborted"|"failed"|"lost", fault, requested_by, created_at, started_at, finished_at}
    virtual json list_doses(const ListQuery& q) const = 0;
    virtual json get_dose(std::uint32_t id) const = 0;
    // POST /doses (operator, integration): {dispenser, target_g, controller?, request_id?}.
    // request_id makes the call idempotent per user: the same user's same request_id returns the dose made
    // the first time (200) instead of a new one (201); another user's equal key is their own request.
    // Returns {dose: Dose, created: bool}.
    virtual json create_manual_dose(const json& body, const Principal& who) = 0;
    // POST /stop-all (operator): {reason}. Stops every dispenser now and pauses every pond.
    virtual json stop_all(const json& body, const Principal& who) = 0;

    // ---- observations ----------------------------------------------------------------------
    // Observation: {id, pond, zone|null, kind: "tray_leftover_pct"|"shrimp_count"|"activity_index"|
    //   "do_mg_l"|"temperature_c", value, at, source, by}
    virtual json list_observations(const ListQuery& q) const = 0;
    // POST /observations (operator, integration) -> Observation (201)
    virtual json post_observation(const json& body, const Principal& who) = 0;

    // ---- events, alarms, audit -------------------------------------------------------------
    // Event: {id, at, severity: "info"|"warning"|"alarm", kind, pond, dispenser, dose, text,
    //   active, acked_by, acked_at}
    virtual json list_events(const ListQuery& q) const = 0;
    // POST /events/{id}/ack (operator) -> Event
    virtual json ack_event(std::int64_t id, const Principal& who) = 0;
    // GET /audit (admin): {id, at, user, role, method, path, status, summary}
    virtual json list_audit(const ListQuery& q) const = 0;
    // Called by the API after every write (also a refused one, an anonymous one included), so the audit is
    // complete; `address` is the client's. Anonymous attempts may be counted into one row a minute per address.
    virtual void audit(const Principal& who, const std::string& method, const std::string& path, int status,
                       const std::string& summary, const std::string& address) = 0;

    // ---- commissioning ---------------------------------------------------------------------
    // CommissioningJob (openapi.json): {id, dispenser, bus, unit_id, state, step, progress, prompt,
    //   accepts, plan, summary, error, created_at, by, ...}; jobs run on the gateway and wait for
    //   the operator through `prompt`, answered with an action.
    virtual json list_commissioning_jobs(const ListQuery& q) const = 0;
    virtual json get_commissioning_job(std::int64_t id) const = 0;
    virtual json commissioning_report(std::int64_t id) const = 0;
    // POST /commissioning-jobs (operator): CommissioningJobRequest -> CommissioningJob (201)
    virtual json create_commissioning_job(const json& body, const Principal& who) = 0;
    // POST /commissioning-jobs/{id}/actions (operator): {action: next|accept|redo|abort|rollback}
    virtual json commissioning_action(std::int64_t id, const json& body, const Principal& who) = 0;

    // ---- reports ---------------------------------------------------------------------------
    // GET /reports/feed?from=&to=&group=pond|zone -> {items:[{day, pond, zone?, delivered_g, doses}]}
    virtual json report_feed(const ListQuery& q, const std::string& group) const = 0;
    // GET /reports/fcr?pond= -> {items:[{pond, from, to, feed_g, biomass_gain_g, fcr|null}]}
    virtual json report_fcr(const std::optional<std::string>& pond) const = 0;
    // GET /export/doses.csv?from=&to=&pond= -> text/csv (header line, one line per dose)
    virtual std::string export_doses_csv(const ListQuery& q) const = 0;

    // ---- webhooks (issue 14; admin) -----------------------------------------------------------
    // Webhook: {id, url, events[], enabled, description, source: "config"|"api", secret_set, created_at,
    //   updated_at}; the secret is write-only (never answered).
    virtual json list_webhooks() const = 0;                     // GET /webhooks -> {items:[Webhook]}
    virtual json get_webhook(const std::string& id) const = 0;  // 404 if unknown
    // POST /webhooks: WebhookCreate {id, url, secret, events?, enabled?, description?} -> Webhook (201)
    virtual json create_webhook(const json& body, const Principal& who) = 0;
    // PATCH /webhooks/{id}: merge patch of {url, secret, events, enabled, description} -> Webhook
    virtual json patch_webhook(const std::string& id, const json& merge_patch, const Principal& who) = 0;
    virtual void remove_webhook(const std::string& id, const Principal& who) = 0;  // DELETE; queued ones go too
    // POST /webhooks/{id}/test: a "ping" delivery queued -> {delivery_id} (202)
    virtual json test_webhook(const std::string& id, const Principal& who) = 0;
    // GET /webhooks/{id}/deliveries -> {items:[WebhookDelivery], next_cursor}, newest first
    virtual json list_webhook_deliveries(const std::string& id, const ListQuery& q) const = 0;

    // ---- firmware updates (issue 18; admin) --------------------------------------------------
    // FirmwareImage: {id, version, image_bytes, blocks, image_crc32, schema_hash, hw_revision, uploaded_by,
    //   uploaded_at}. POST /firmware: the image file's bytes (application/octet-stream), checked as
    //   fw_image.py --check does and against this gateway's schema hash -> {image, created} (the same bytes twice:
    //   the same image, created false). 400/422 say what is wrong with the file.
    // FirmwareRollout: {id, image, version, state: running|done|failed|cancelled, reason, created_by, created_at,
    //   finished_at, units:[{dispenser, pond, zone, bus, unit_id, state: pending|waiting|updating|done|failed|
    //   cancelled, reason, attempts, next_block, total_blocks, resumed_from, version_after, started_at, finished_at}]}
    // The defaults answer 501 (a core without the updater).
    virtual json upload_firmware(const std::string& bytes, const Principal& who);
    virtual json list_firmware() const;
    virtual json create_rollout(const json& body, const Principal& who);  // {image, dispensers?} -> 201
    virtual json list_rollouts() const;
    virtual json get_rollout(std::int64_t id) const;
    virtual json cancel_rollout(std::int64_t id, const Principal& who);

    // ---- users and tokens ------------------------------------------------------------------
    // Who holds this bearer token (the core compares hashes; it never stores a token).
    virtual std::optional<Principal> authenticate(const std::string& bearer_token) const = 0;
    // GET /users (admin) -> [{name, role, created_at}]
    virtual json list_users() const = 0;
    // POST /users (admin): {name, role} -> {name, role, token} (the token is shown only here)
    virtual json create_user(const json& body, const Principal& who) = 0;
    // DELETE /users/{name} (admin): revokes the user's token; 409 for the last admin
    virtual void remove_user(const std::string& name, const Principal& who) = 0;

    // ---- operations ------------------------------------------------------------------------
    // GET /healthz -> {status: "ok"|"degraded", checks:{store, dds, buses:{...}}}; 503 when not ok
    virtual json health() const = 0;
    // Lines of /metrics in Prometheus text format from the core (bus, doses, meals); the API adds
    // its own (requests, latency) to them.
    virtual std::string metrics_text() const = 0;

    // ---- live stream -----------------------------------------------------------------------
    // The core calls this with every live message: {type: "unit_state"|"dose_progress"|"dose"|
    // "event"|"meal"|"pond"|"zone", data:{...}}. The API fans it out to /stream clients. Set once
    // at start-up, before the core starts; the callback may be called from any thread.
    using StreamFn = std::function<void(const json& message)>;
    virtual void set_stream(StreamFn fn) = 0;
    // The first messages a new /stream client gets: the current state of every dispenser and pond.
    virtual json stream_snapshot() const = 0;
};

}  // namespace feeder::api
