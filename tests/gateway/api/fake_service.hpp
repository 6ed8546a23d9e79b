// A fake core for the API tests: records every call, answers with canned shapes of openapi.json, and
// can be told to throw (ApiError or anything else) on the next call.
#pragma once

#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "feeder/api/service.hpp"

namespace feeder::api::testing {

struct AuditRecord {
    std::string user;
    Role role;
    std::string method, path;
    int status;
    std::string summary;
    std::string address;
};

class FakeService : public Service {
public:
    // Tokens of the four roles; anything else is unknown.
    static constexpr const char* kViewer = "viewer-token";
    static constexpr const char* kOperator = "operator-token";
    static constexpr const char* kAdmin = "admin-token";
    static constexpr const char* kIntegration = "integration-token";

    // ---- test controls
    std::optional<ApiError> fail_next;      // thrown by the next non-auth, non-audit call
    std::optional<std::string> crash_next;  // thrown as std::runtime_error
    json next_cursor = nullptr;             // of every list answer
    bool created = true;                    // create_manual_dose: a new dose (201) or a repeat (200)
    std::string health_status = "ok";

    std::vector<std::string> calls() const {
        std::lock_guard<std::mutex> l(mu_);
        return calls_;
    }
    std::vector<AuditRecord> audits() const {
        std::lock_guard<std::mutex> l(mu_);
        return audits_;
    }
    json last_body() const {
        std::lock_guard<std::mutex> l(mu_);
        return last_body_;
    }
    ListQuery last_query() const {
        std::lock_guard<std::mutex> l(mu_);
        return last_query_;
    }
    std::string last_arg() const {
        std::lock_guard<std::mutex> l(mu_);
        return last_arg_;
    }
    std::optional<Principal> last_who() const {
        std::lock_guard<std::mutex> l(mu_);
        return last_who_;
    }
    void clear() {
        std::lock_guard<std::mutex> l(mu_);
        calls_.clear();
        audits_.clear();
        last_body_ = nullptr;
        last_query_ = {};
        last_arg_.clear();
        last_who_.reset();
    }
    // What the core does with a live message: hand it to the API's stream callback.
    bool emit(const json& message) {
        StreamFn fn;
        {
            std::lock_guard<std::mutex> l(mu_);
            fn = stream_;
        }
        if (!fn) return false;
        fn(message);
        return true;
    }
    bool has_stream() const {
        std::lock_guard<std::mutex> l(mu_);
        return static_cast<bool>(stream_);
    }
    json snapshot = json::array({{{"type", "unit_state"}, {"data", {{"dispenser", "d1"}, {"online", true}}}},
                                 {{"type", "pond"}, {"data", {{"id", "p1"}, {"paused", false}}}}});

    // ---- canned shapes (as in openapi.json)
    static json zone() {
        return {{"id", "z1"},
                {"pond", "p1"},
                {"name", "North"},
                {"rect_m", {{"x", 0}, {"y", 0}, {"w", 20}, {"h", 10}}},
                {"neighbours", {"z2"}},
                {"weight", 0.25},
                {"weight_source", "estimate"},
                {"override", nullptr},
                {"density_index", 1.1}};
    }
    static json pond() {
        return {{"id", "p1"},
                {"name", "Pond 1"},
                {"area_m2", 2000},
                {"paused", false},
                {"stock", {{"count", 100000}, {"abw_g", 5.2}, {"sampled_on", "2024-05-01"}, {"growth_g_day", 0.2}}},
                {"meals", {{{"id", "m1"}, {"time", "06:30"}, {"share", 0.3}}}},
                {"zones", {zone()}},
                {"conditions",
                 {{"do_mg_l", 5.1},
                  {"temperature_c", 29.5},
                  {"do_at", "2024-05-01T06:00:00Z"},
                  {"temperature_at", nullptr}}}};
    }
    static json dispenser() {
        return {{"id", "d1"},
                {"pond", "p1"},
                {"zone", "z1"},
                {"bus", "rs485-0"},
                {"unit_id", 1},
                {"position_m", {{"x", 1}, {"y", 2}}},
                {"hopper_capacity_g", 5000},
                {"controller", "pid"},
                {"enabled", true},
                {"state",
                 {{"online", true},
                  {"mode", "auto"},
                  {"dose_state", "idle"},
                  {"faults", json::array()},
                  {"hopper_g", 4000},
                  {"mass_g", 0},
                  {"flow_g_s", 0},
                  {"dose_id", nullptr},
                  {"progress_pct", nullptr},
                  {"updated_at", "2024-05-01T06:00:00Z"}}}};
    }
    static json dose() {
        return {{"id", 7},
                {"pond", "p1"},
                {"zone", "z1"},
                {"dispenser", "d1"},
                {"meal", nullptr},
                {"target_g", 50},
                {"delivered_g", nullptr},
                {"error_g", nullptr},
                {"controller", "pid"},
                {"status", "pending"},
                {"fault", nullptr},
                {"requested_by", "op"},
                {"created_at", "2024-05-01T06:00:00Z"},
                {"started_at", nullptr},
                {"finished_at", nullptr}};
    }
    static json event() {
        return {{"id", 3},
                {"at", "2024-05-01T06:00:00Z"},
                {"severity", "alarm"},
                {"kind", "hopper_low"},
                {"pond", "p1"},
                {"dispenser", "d1"},
                {"dose", nullptr},
                {"text", "hopper low"},
                {"active", true},
                {"acked_by", nullptr},
                {"acked_at", nullptr}};
    }
    static json job() {
        return {
            {"id", 4},
            {"dispenser", "d1"},
            {"bus", "line-a"},
            {"unit_id", 1},
            {"state", "waiting"},
            {"step", "calibration"},
            {"progress", {{"fraction", 0.25}, {"text", "Place the 100 g calibration mass on the tray"}}},
            {"prompt", {{"kind", "place"}, {"mass_g", 100}, {"text", "Place the 100 g calibration mass on the tray"}}},
            {"accepts", {"next", "abort"}},
            {"created_at", "2024-05-01T06:00:00Z"},
            {"by", "op"}};
    }
    static json report() {
        return {{"calibration", json::object()},
                {"identification", json::object()},
                {"trials", json::object()},
                {"verification", json::array({{{"target_g", 25}, {"reported_g", 25.1}, {"error_g", 0.1}}})},
                {"final_generation", 3}};
    }
    json page(const json& item) const { return {{"items", {item}}, {"next_cursor", next_cursor}}; }

    // ---- Service
    json get_farm() const override {
        note("get_farm");
        return {{"name", "Farm"},
                {"timezone", "Asia/Ho_Chi_Minh"},
                {"policies", json::object()},
                {"feeding_table", json::array()},
                {"ponds", {pond()}},
                {"dispensers", {dispenser()}}};
    }
    json patch_farm(const json& p, const Principal& who) override {
        note("patch_farm", p, who);
        return get_farm_unrecorded();
    }
    json list_ponds() const override { return note("list_ponds"), json::array({pond()}); }
    json get_pond(const std::string& id) const override { return note("get_pond", nullptr, {}, id), pond(); }
    json patch_pond(const std::string& id, const json& p, const Principal& who) override {
        return note("patch_pond", p, who, id), pond();
    }
    json set_pond_paused(const std::string& id, bool paused, const std::string& reason, const Principal& who) override {
        note(paused ? "pause_pond" : "resume_pond", {{"reason", reason}}, who, id);
        json p = pond();
        p["paused"] = paused;
        return p;
    }
    json pause_pond(const std::string& id, const json& b, const Principal& who) override {
        note("pause_pond", b, who, id);
        json p = pond();
        p["paused"] = true;
        p["paused_reason"] = b.value("reason", "");
        p["paused_until"] = b.contains("until") ? json("2024-05-01T23:00:00Z") : json(nullptr);  // as the core reads it
        return p;
    }
    json pause_farm(const json& b, const Principal& who) override {
        note("pause_farm", b, who);
        return {{"paused_ponds", json::array({"pond-a"})},
                {"paused_until", b.contains("until") ? json("2024-05-01T23:00:00Z") : json(nullptr)}};
    }
    json resume_farm(const Principal& who) override {
        note("resume_farm", nullptr, who);
        return {{"resumed_ponds", json::array({"pond-a"})}};
    }
    // ---- firmware (issue 18)
    static json firmware_image() {
        return {{"id", "fw-0.3.0-1a2b3c4d"},
                {"version", "0.3.0"},
                {"image_bytes", 4352},
                {"blocks", 68},
                {"image_crc32", "0x1A2B3C4D"},
                {"schema_hash", "0x9F9F0D0F"},
                {"hw_revision", 0},
                {"uploaded_by", "alice"},
                {"uploaded_at", "2024-05-01T06:00:00Z"}};
    }
    static json rollout() {
        return {{"id", 3},
                {"image", "fw-0.3.0-1a2b3c4d"},
                {"version", "0.3.0"},
                {"state", "running"},
                {"reason", ""},
                {"created_by", "alice"},
                {"created_at", "2024-05-01T06:00:00Z"},
                {"finished_at", nullptr},
                {"units", json::array({{{"dispenser", "d1"},
                                        {"pond", "p1"},
                                        {"zone", "z1"},
                                        {"bus", "line-1"},
                                        {"unit_id", 1},
                                        {"state", "updating"},
                                        {"step", "transfer"},
                                        {"reason", ""},
                                        {"attempts", 1},
                                        {"next_block", 32},
                                        {"total_blocks", 68},
                                        {"resumed_from", 16},
                                        {"version_after", nullptr},
                                        {"started_at", "2024-05-01T06:00:01Z"},
                                        {"finished_at", nullptr}}})}};
    }
    json upload_firmware(const std::string& bytes, const Principal& who) override {
        return note("upload_firmware", json{{"bytes", bytes.size()}}, who),
               json{{"image", firmware_image()}, {"created", created}};
    }
    json list_firmware() const override {
        return note("list_firmware"), json{{"items", json::array({firmware_image()})}};
    }
    json create_rollout(const json& b, const Principal& who) override {
        return note("create_rollout", b, who), rollout();
    }
    json list_rollouts() const override { return note("list_rollouts"), json{{"items", json::array({rollout()})}}; }
    json get_rollout(std::int64_t id) const override {
        return note("get_rollout", nullptr, {}, std::to_string(id)), rollout();
    }
    json cancel_rollout(std::int64_t id, const Principal& who) override {
        return note("cancel_rollout", nullptr, who, std::to_string(id)), rollout();
    }
    json list_webhooks() const override { return note("list_webhooks"), json{{"items", json::array({webhook()})}}; }
    json get_webhook(const std::string& id) const override { return note("get_webhook", nullptr, {}, id), webhook(); }
    json create_webhook(const json& b, const Principal& who) override {
        return note("create_webhook", b, who), webhook();
    }
    json patch_webhook(const std::string& id, const json& p, const Principal& who) override {
        return note("patch_webhook", p, who, id), webhook();
    }
    void remove_webhook(const std::string& id, const Principal& who) override {
        note("remove_webhook", nullptr, who, id);
    }
    json test_webhook(const std::string& id, const Principal& who) override {
        return note("test_webhook", nullptr, who, id), json{{"delivery_id", "ping-1"}};
    }
    json list_webhook_deliveries(const std::string& id, const ListQuery& q) const override {
        note_query("list_webhook_deliveries", q);
        return page(json{{"id", 1},
                         {"endpoint", id},
                         {"delivery_id", "evt-7-raised"},
                         {"event", 7},
                         {"type", "alarm.raised"},
                         {"attempt", 1},
                         {"status_code", 200},
                         {"error", ""},
                         {"outcome", "delivered"},
                         {"at", "2024-05-01T06:00:00Z"},
                         {"duration_ms", 3}});
    }
    static json webhook() {
        return {{"id", "ops-phone"},
                {"url", "http://127.0.0.1:9000/hook"},
                {"events", json::array({"alarm.raised", "alarm.cleared"})},
                {"enabled", true},
                {"description", "the night shift's relay"},
                {"source", "api"},
                {"secret_set", true},
                {"queued", 0},
                {"created_at", "2024-05-01T06:00:00Z"},
                {"updated_at", "2024-05-01T06:00:00Z"}};
    }
    json post_sampling(const std::string& id, const json& b, const Principal& who) override {
        note("post_sampling", b, who, id);
        return {{"id", 1}, {"pond", id}, {"count", 50}, {"abw_g", 5}, {"at", "2024-05-01T06:00:00Z"}, {"by", who.user}};
    }
    json list_zones(const std::optional<std::string>& p) const override {
        return note("list_zones", nullptr, {}, p.value_or("")), json::array({zone()});
    }
    json get_zone(const std::string& id) const override { return note("get_zone", nullptr, {}, id), zone(); }
    json set_zone_override(const std::string& id, const json& b, const Principal& who) override {
        return note("set_zone_override", b, who, id), zone();
    }
    json clear_zone_override(const std::string& id, const Principal& who) override {
        return note("clear_zone_override", nullptr, who, id), zone();
    }
    json list_dispensers() const override { return note("list_dispensers"), json::array({dispenser()}); }
    json get_dispenser(const std::string& id) const override {
        return note("get_dispenser", nullptr, {}, id), dispenser();
    }
    json add_dispenser(const json& b, const Principal& who) override {
        return note("add_dispenser", b, who), dispenser();
    }
    json patch_dispenser(const std::string& id, const json& p, const Principal& who) override {
        return note("patch_dispenser", p, who, id), dispenser();
    }
    void remove_dispenser(const std::string& id, const Principal& who) override {
        note("remove_dispenser", nullptr, who, id);
    }
    json refill_dispenser(const std::string& id, const json& b, const Principal& who) override {
        return note("refill_dispenser", b, who, id), dispenser();
    }
    json get_plan(const std::string& p, const std::string& date) const override {
        note("get_plan", nullptr, {}, p + "@" + date);
        return {{"pond", p},
                {"date", date},
                {"daily_ration_g", 12000},
                {"factors",
                 {{"rate_pct", {{"value", 3}, {"reason", "ABW 12 g: 3 % of biomass per day"}}},
                  {"temperature", {{"value", 1}, {"reason", "30 C: optimum"}}},
                  {"tray", {{"value", 1}, {"reason", "no tray check"}}},
                  {"water_quality", {{"value", 1}, {"reason", "DO 5.0 mg/L"}}}}},
                {"reasons", json::array()},
                {"meals",
                 {{{"meal", "m1"},
                   {"time", "06:30"},
                   {"status", "planned"},
                   {"reason", nullptr},
                   {"total_g", 3600},
                   {"zones", {{{"zone", "z1"}, {"weight", 0.25}, {"mass_g", 900}}}},
                   {"dispensers", {{{"dispenser", "d1"}, {"zone", "z1"}, {"mass_g", 900}, {"doses", {450, 450}}}}}}}},
                {"refill_requests", json::array()}};
    }
    json list_meals(const ListQuery& q) const override {
        note_query("list_meals", q);
        return page({{"id", 11},
                     {"pond", "p1"},
                     {"meal", "m1"},
                     {"date", "2024-05-01"},
                     {"time", "06:30"},
                     {"status", "done"},
                     {"reason", nullptr},
                     {"planned_g", 3600},
                     {"delivered_g", 3590},
                     {"doses", {7}},
                     {"started_at", "2024-05-01T06:30:00Z"},
                     {"finished_at", "2024-05-01T06:40:00Z"}});
    }
    json list_doses(const ListQuery& q) const override { return note_query("list_doses", q), page(dose()); }
    json get_dose(std::uint32_t id) const override { return note("get_dose", nullptr, {}, std::to_string(id)), dose(); }
    json create_manual_dose(const json& b, const Principal& who) override {
        note("create_manual_dose", b, who);
        return {{"dose", dose()}, {"created", created}};
    }
    json stop_all(const json& b, const Principal& who) override {
        note("stop_all", b, who);
        return {{"stopped", {"d1"}}, {"paused", {"p1"}}};
    }
    json list_observations(const ListQuery& q) const override {
        note_query("list_observations", q);
        return page(observation());
    }
    json post_observation(const json& b, const Principal& who) override {
        return note("post_observation", b, who), observation();
    }
    json list_events(const ListQuery& q) const override { return note_query("list_events", q), page(event()); }
    json ack_event(std::int64_t id, const Principal& who) override {
        note("ack_event", nullptr, who, std::to_string(id));
        json e = event();
        e["acked_by"] = who.user;
        return e;
    }
    json list_audit(const ListQuery& q) const override {
        note_query("list_audit", q);
        return page({{"id", 1},
                     {"at", "2024-05-01T06:00:00Z"},
                     {"user", "op"},
                     {"role", "operator"},
                     {"method", "POST"},
                     {"path", "/api/v1/doses"},
                     {"status", 201},
                     {"summary", "{}"}});
    }
    void audit(const Principal& who, const std::string& method, const std::string& path, int status,
               const std::string& summary, const std::string& address) override {
        std::lock_guard<std::mutex> l(mu_);
        audits_.push_back({who.user, who.role, method, path, status, summary, address});
    }
    json list_commissioning_jobs(const ListQuery& q) const override {
        return note_query("list_commissioning_jobs", q), page(job());
    }
    json get_commissioning_job(std::int64_t id) const override {
        return note("get_commissioning_job", nullptr, {}, std::to_string(id)), job();
    }
    json commissioning_report(std::int64_t id) const override {
        return note("commissioning_report", nullptr, {}, std::to_string(id)), report();
    }
    json create_commissioning_job(const json& b, const Principal& who) override {
        return note("create_commissioning_job", b, who), job();
    }
    json commissioning_action(std::int64_t id, const json& b, const Principal& who) override {
        return note("commissioning_action", b, who, std::to_string(id)), job();
    }
    json report_feed(const ListQuery& q, const std::string& group) const override {
        note_query("report_feed", q, group);
        return {{"items", {{{"day", "2024-05-01"}, {"pond", "p1"}, {"delivered_g", 12000}, {"doses", 24}}}}};
    }
    json report_fcr(const std::optional<std::string>& p) const override {
        note("report_fcr", nullptr, {}, p.value_or(""));
        return {{"items",
                 {{{"pond", "p1"},
                   {"from", "2024-04-01"},
                   {"to", "2024-05-01"},
                   {"feed_g", 100000},
                   {"biomass_gain_g", 80000},
                   {"fcr", 1.25}}}}};
    }
    std::string export_doses_csv(const ListQuery& q) const override {
        note_query("export_doses_csv", q);
        return "id,dispenser,target_g\n7,d1,50\n";
    }
    std::optional<Principal> authenticate(const std::string& token) const override {
        {
            std::lock_guard<std::mutex> l(mu_);
            ++authentications_;
        }
        std::optional<Principal> p;
        if (token == kViewer) p = Principal{"vic", Role::kViewer};
        if (token == kOperator) p = Principal{"olga", Role::kOperator};
        if (token == kAdmin) p = Principal{"ada", Role::kAdmin};
        if (token == kIntegration) p = Principal{"erp", Role::kIntegration};
        std::lock_guard<std::mutex> l(mu_);
        if (p && removed_.count(p->user)) return std::nullopt;  // a removed user's token is dead, as in the core
        return p;
    }
    json list_users() const override {
        return note("list_users"),
               json::array({{{"name", "ada"}, {"role", "admin"}, {"created_at", "2024-05-01T06:00:00Z"}}});
    }
    json create_user(const json& b, const Principal& who) override {
        note("create_user", b, who);
        return {{"name", b.value("name", "")}, {"role", b.value("role", "")}, {"token", "t0ken"}};
    }
    void remove_user(const std::string& name, const Principal& who) override {
        note("remove_user", nullptr, who, name);
        std::lock_guard<std::mutex> l(mu_);
        removed_.insert(name);
    }
    json health() const override {
        note("health");
        return {{"status", health_status}, {"checks", {{"store", "ok"}, {"dds", "ok"}, {"buses", json::object()}}}};
    }
    std::string metrics_text() const override {
        note("metrics_text");
        return "# TYPE feeder_doses_total counter\nfeeder_doses_total 3\n";
    }
    void set_stream(StreamFn fn) override {
        std::lock_guard<std::mutex> l(mu_);
        stream_ = std::move(fn);
    }
    json stream_snapshot() const override {
        note("stream_snapshot");
        std::lock_guard<std::mutex> l(mu_);
        return snapshot;
    }

    int authentications() const {
        std::lock_guard<std::mutex> l(mu_);
        return authentications_;
    }

private:
    static json observation() {
        return {{"id", 5},           {"pond", "p1"}, {"zone", nullptr},
                {"kind", "do_mg_l"}, {"value", 5.1}, {"at", "2024-05-01T06:00:00Z"},
                {"source", "probe"}, {"by", "erp"}};
    }
    json get_farm_unrecorded() const {
        return {{"name", "Farm"},
                {"timezone", "Asia/Ho_Chi_Minh"},
                {"policies", json::object()},
                {"feeding_table", json::array()},
                {"ponds", {pond()}},
                {"dispensers", {dispenser()}}};
    }
    // Records a call, then throws if told to: the record shows the service was reached.
    int note(const std::string& name, const json& body = nullptr, const std::optional<Principal>& who = {},
             const std::string& arg = {}) const {
        std::optional<ApiError> fail;
        std::optional<std::string> crash;
        {
            std::lock_guard<std::mutex> l(mu_);
            calls_.push_back(name);
            last_body_ = body;
            last_arg_ = arg;
            if (who) last_who_ = who;
            fail.swap(const_cast<FakeService*>(this)->fail_next);
            crash.swap(const_cast<FakeService*>(this)->crash_next);
        }
        if (fail) throw *fail;
        if (crash) throw std::runtime_error(*crash);
        return 0;
    }
    int note_query(const std::string& name, const ListQuery& q, const std::string& arg = {}) const {
        {
            std::lock_guard<std::mutex> l(mu_);
            last_query_ = q;
        }
        return note(name, nullptr, {}, arg);
    }

    mutable std::mutex mu_;
    mutable std::vector<std::string> calls_;
    mutable json last_body_;
    mutable ListQuery last_query_;
    mutable std::string last_arg_;
    mutable std::optional<Principal> last_who_;
    mutable int authentications_ = 0;
    std::set<std::string> removed_;  // users removed with remove_user
    std::vector<AuditRecord> audits_;
    StreamFn stream_;
};

}  // namespace feeder::api::testing
