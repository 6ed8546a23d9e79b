// Every route through Api::handle: the happy path (answer matches openapi.json), and the role matrix
// (401 without or with a bad token, 403 for each role that may not; the service untouched, writes audited).
#include <gtest/gtest.h>

#include <set>

#include "fake_service.hpp"
#include "feeder/api/api.hpp"
#include "feeder/api/json_schema.hpp"

namespace feeder::api {
namespace {

using testing::FakeService;

struct Case {
    std::string method;
    std::string route;   // template, as in the route table
    std::string target;  // a concrete request
    std::string body;    // "" = none
    const char* token;   // the role of the happy path; nullptr = none
    int status;
    std::string call;  // the service call it makes; "" = none
};

std::vector<Case> cases() {
    const char* V = FakeService::kViewer;
    const char* O = FakeService::kOperator;
    const char* A = FakeService::kAdmin;
    const char* I = FakeService::kIntegration;
    return {
        {"GET", "/api/v1/whoami", "/api/v1/whoami", "", V, 200, ""},
        {"GET", "/api/v1/farm", "/api/v1/farm", "", V, 200, "get_farm"},
        {"PATCH", "/api/v1/farm", "/api/v1/farm", R"({"name":"New farm"})", A, 200, "patch_farm"},
        {"GET", "/api/v1/ponds", "/api/v1/ponds", "", V, 200, "list_ponds"},
        {"GET", "/api/v1/ponds/{pond}", "/api/v1/ponds/p1", "", V, 200, "get_pond"},
        {"PATCH", "/api/v1/ponds/{pond}", "/api/v1/ponds/p1", R"({"area_m2":2100,"stock":{"count":90000}})", A, 200,
         "patch_pond"},
        {"POST", "/api/v1/ponds/{pond}/pause", "/api/v1/ponds/p1/pause", R"({"reason":"harvest"})", O, 200,
         "pause_pond"},
        {"POST", "/api/v1/ponds/{pond}/resume", "/api/v1/ponds/p1/resume", "", O, 200, "resume_pond"},
        {"POST", "/api/v1/farm/pause", "/api/v1/farm/pause", R"({"reason":"harvest","until":"2024-05-02T06:00"})", O,
         200, "pause_farm"},
        {"POST", "/api/v1/farm/resume", "/api/v1/farm/resume", "", O, 200, "resume_farm"},
        {"GET", "/api/v1/webhooks", "/api/v1/webhooks", "", A, 200, "list_webhooks"},
        {"POST", "/api/v1/webhooks", "/api/v1/webhooks",
         R"({"id":"ops-phone","url":"http://127.0.0.1:9000/hook","secret":"0123456789abcdef","events":["alarm.*"]})", A,
         201, "create_webhook"},
        {"GET", "/api/v1/webhooks/{id}", "/api/v1/webhooks/ops-phone", "", A, 200, "get_webhook"},
        {"PATCH", "/api/v1/webhooks/{id}", "/api/v1/webhooks/ops-phone", R"({"enabled":false})", A, 200,
         "patch_webhook"},
        {"DELETE", "/api/v1/webhooks/{id}", "/api/v1/webhooks/ops-phone", "", A, 204, "remove_webhook"},
        {"POST", "/api/v1/webhooks/{id}/test", "/api/v1/webhooks/ops-phone/test", "", A, 202, "test_webhook"},
        {"GET", "/api/v1/webhooks/{id}/deliveries", "/api/v1/webhooks/ops-phone/deliveries?limit=5", "", A, 200,
         "list_webhook_deliveries"},
        {"POST", "/api/v1/ponds/{pond}/samplings", "/api/v1/ponds/p1/samplings", R"({"count":50,"abw_g":5.5})", I, 201,
         "post_sampling"},
        {"POST", "/api/v1/firmware", "/api/v1/firmware", std::string("FDAP\x01\x00", 6), A, 201, "upload_firmware"},
        {"GET", "/api/v1/firmware", "/api/v1/firmware", "", A, 200, "list_firmware"},
        {"POST", "/api/v1/firmware/rollouts", "/api/v1/firmware/rollouts", R"({"image":"fw-0.3.0-1a2b3c4d"})", A, 201,
         "create_rollout"},
        {"GET", "/api/v1/firmware/rollouts", "/api/v1/firmware/rollouts", "", A, 200, "list_rollouts"},
        {"GET", "/api/v1/firmware/rollouts/{id}", "/api/v1/firmware/rollouts/3", "", A, 200, "get_rollout"},
        {"POST", "/api/v1/firmware/rollouts/{id}/cancel", "/api/v1/firmware/rollouts/3/cancel", "", A, 200,
         "cancel_rollout"},
        {"GET", "/api/v1/zones", "/api/v1/zones?pond=p1", "", V, 200, "list_zones"},
        {"GET", "/api/v1/zones/{zone}", "/api/v1/zones/z1", "", V, 200, "get_zone"},
        {"PUT", "/api/v1/zones/{zone}/override", "/api/v1/zones/z1/override",
         R"({"weight":0.5,"until":"2024-05-02T00:00:00Z"})", O, 200, "set_zone_override"},
        {"DELETE", "/api/v1/zones/{zone}/override", "/api/v1/zones/z1/override", "", O, 200, "clear_zone_override"},
        {"GET", "/api/v1/dispensers", "/api/v1/dispensers", "", V, 200, "list_dispensers"},
        {"POST", "/api/v1/dispensers", "/api/v1/dispensers",
         R"({"id":"d9","pond":"p1","zone":"z1","bus":"rs485-0","unit_id":9,"hopper_capacity_g":5000})", A, 201,
         "add_dispenser"},
        {"GET", "/api/v1/dispensers/{id}", "/api/v1/dispensers/d1", "", V, 200, "get_dispenser"},
        {"PATCH", "/api/v1/dispensers/{id}", "/api/v1/dispensers/d1", R"({"enabled":false})", A, 200,
         "patch_dispenser"},
        {"DELETE", "/api/v1/dispensers/{id}", "/api/v1/dispensers/d1", "", A, 204, "remove_dispenser"},
        {"POST", "/api/v1/dispensers/{id}/refill", "/api/v1/dispensers/d1/refill", "", O, 200, "refill_dispenser"},
        {"GET", "/api/v1/plans", "/api/v1/plans?pond=p1&date=2024-05-01", "", V, 200, "get_plan"},
        {"GET", "/api/v1/meals", "/api/v1/meals?date=2024-05-01&pond=p1", "", V, 200, "list_meals"},
        {"GET", "/api/v1/doses", "/api/v1/doses?dispenser=d1&status=delivered", "", V, 200, "list_doses"},
        {"POST", "/api/v1/doses", "/api/v1/doses", R"({"dispenser":"d1","target_g":50,"request_id":"r-1"})", I, 201,
         "create_manual_dose"},
        {"GET", "/api/v1/doses/{id}", "/api/v1/doses/7", "", V, 200, "get_dose"},
        {"POST", "/api/v1/stop-all", "/api/v1/stop-all", R"({"reason":"storm"})", O, 200, "stop_all"},
        {"GET", "/api/v1/observations", "/api/v1/observations?kind=do_mg_l", "", V, 200, "list_observations"},
        {"POST", "/api/v1/observations", "/api/v1/observations", R"({"pond":"p1","kind":"do_mg_l","value":5.1})", I,
         201, "post_observation"},
        {"GET", "/api/v1/events", "/api/v1/events?active=true", "", V, 200, "list_events"},
        {"POST", "/api/v1/events/{id}/ack", "/api/v1/events/3/ack", "", O, 200, "ack_event"},
        {"GET", "/api/v1/audit", "/api/v1/audit?from=2024-05-01", "", A, 200, "list_audit"},
        {"GET", "/api/v1/commissioning-jobs", "/api/v1/commissioning-jobs?dispenser=d1", "", V, 200,
         "list_commissioning_jobs"},
        {"POST", "/api/v1/commissioning-jobs", "/api/v1/commissioning-jobs", R"({"dispenser":"d1","masses_g":[0,100]})",
         O, 201, "create_commissioning_job"},
        {"GET", "/api/v1/commissioning-jobs/{id}", "/api/v1/commissioning-jobs/4", "", V, 200, "get_commissioning_job"},
        {"GET", "/api/v1/commissioning-jobs/{id}/report", "/api/v1/commissioning-jobs/4/report", "", V, 200,
         "commissioning_report"},
        {"POST", "/api/v1/commissioning-jobs/{id}/actions", "/api/v1/commissioning-jobs/4/actions",
         R"({"action":"next"})", O, 200, "commissioning_action"},
        {"GET", "/api/v1/reports/feed", "/api/v1/reports/feed?from=2024-05-01&to=2024-05-07&group=zone", "", V, 200,
         "report_feed"},
        {"GET", "/api/v1/reports/fcr", "/api/v1/reports/fcr?pond=p1", "", V, 200, "report_fcr"},
        {"GET", "/api/v1/export/doses.csv", "/api/v1/export/doses.csv?pond=p1", "", V, 200, "export_doses_csv"},
        {"GET", "/api/v1/users", "/api/v1/users", "", A, 200, "list_users"},
        {"POST", "/api/v1/users", "/api/v1/users", R"({"name":"bob","role":"viewer"})", A, 201, "create_user"},
        {"DELETE", "/api/v1/users/{name}", "/api/v1/users/bob", "", A, 204, "remove_user"},
        {"GET", "/healthz", "/healthz", "", nullptr, 200, "health"},
        {"GET", "/api/v1/healthz", "/api/v1/healthz", "", nullptr, 200, "health"},
        {"GET", "/metrics", "/metrics", "", nullptr, 200, "metrics_text"},
        {"GET", "/api/v1/openapi.json", "/api/v1/openapi.json", "", nullptr, 200, ""},
        {"GET", "/api/v1/stream", "/api/v1/stream", "", V, 426, ""},
    };
}

// Who may call what, written out from the brief independently of Api's permits(): reads are for every
// role unless listed; writes are for the roles listed.
std::set<Role> allowed_roles(const std::string& method, const std::string& route) {
    std::set<Role> all{Role::kViewer, Role::kOperator, Role::kAdmin, Role::kIntegration};
    const std::set<Role> admin{Role::kAdmin};
    const std::set<Role> ops{Role::kOperator, Role::kAdmin};
    const std::set<Role> ingest{Role::kOperator, Role::kAdmin, Role::kIntegration};
    static const std::map<std::string, int> kind = {
        {"GET /api/v1/audit", 0},
        {"GET /api/v1/users", 0},
        {"PATCH /api/v1/farm", 0},
        {"PATCH /api/v1/ponds/{pond}", 0},
        {"POST /api/v1/dispensers", 0},
        {"PATCH /api/v1/dispensers/{id}", 0},
        {"DELETE /api/v1/dispensers/{id}", 0},
        {"POST /api/v1/users", 0},
        {"DELETE /api/v1/users/{name}", 0},
        {"GET /api/v1/webhooks", 0},
        {"POST /api/v1/webhooks", 0},
        {"GET /api/v1/webhooks/{id}", 0},
        {"PATCH /api/v1/webhooks/{id}", 0},
        {"DELETE /api/v1/webhooks/{id}", 0},
        {"POST /api/v1/webhooks/{id}/test", 0},
        {"GET /api/v1/webhooks/{id}/deliveries", 0},
        {"POST /api/v1/firmware", 0},
        {"GET /api/v1/firmware", 0},
        {"POST /api/v1/firmware/rollouts", 0},
        {"GET /api/v1/firmware/rollouts", 0},
        {"GET /api/v1/firmware/rollouts/{id}", 0},
        {"POST /api/v1/firmware/rollouts/{id}/cancel", 0},
        {"POST /api/v1/ponds/{pond}/pause", 1},
        {"POST /api/v1/farm/pause", 1},
        {"POST /api/v1/farm/resume", 1},
        {"POST /api/v1/ponds/{pond}/resume", 1},
        {"PUT /api/v1/zones/{zone}/override", 1},
        {"DELETE /api/v1/zones/{zone}/override", 1},
        {"POST /api/v1/dispensers/{id}/refill", 1},
        {"POST /api/v1/stop-all", 1},
        {"POST /api/v1/events/{id}/ack", 1},
        {"POST /api/v1/commissioning-jobs", 1},
        {"POST /api/v1/commissioning-jobs/{id}/actions", 1},
        {"POST /api/v1/doses", 2},
        {"POST /api/v1/observations", 2},
        {"POST /api/v1/ponds/{pond}/samplings", 2},
    };
    auto it = kind.find(method + " " + route);
    if (it == kind.end()) {
        EXPECT_EQ(method, "GET") << route << ": a write missing from the expected-roles table";
        return all;
    }
    return it->second == 0 ? admin : it->second == 1 ? ops : ingest;
}

const char* token_of(Role r) {
    switch (r) {
        case Role::kViewer: return FakeService::kViewer;
        case Role::kOperator: return FakeService::kOperator;
        case Role::kAdmin: return FakeService::kAdmin;
        case Role::kIntegration: return FakeService::kIntegration;
    }
    return "";
}

Request make(const Case& c, const char* token) {
    Headers h;
    if (token) h.emplace("Authorization", std::string("Bearer ") + token);
    if (!c.body.empty())
        h.emplace("Content-Type", c.route == "/api/v1/firmware" ? "application/octet-stream" : "application/json");
    return Request::make(c.method, c.target, c.body, h);
}

bool is_write(const std::string& m) { return m != "GET"; }

// The documented schema of this answer, or nullptr.
const json* documented(const json& doc, const Case& c, int status, const std::string& content_type) {
    std::string method = c.method;
    for (auto& ch : method) ch = static_cast<char>(std::tolower(ch));
    const json& op = doc["paths"][c.route][method];
    auto r = op["responses"].find(std::to_string(status));
    if (r == op["responses"].end()) return nullptr;
    const json* resp = &*r;
    if (resp->contains("$ref")) resp = &doc.at(json::json_pointer((*resp)["$ref"].get<std::string>().substr(1)));
    if (!resp->contains("content")) return nullptr;
    const std::string media = content_type.substr(0, content_type.find(';'));
    auto m = (*resp)["content"].find(media);
    if (m == (*resp)["content"].end()) return nullptr;
    return &(*m)["schema"];
}

class RouteTest : public ::testing::TestWithParam<Case> {
protected:
    FakeService fake;
    Api api{fake};
};

TEST_P(RouteTest, HappyPath) {
    const Case& c = GetParam();
    const Response r = api.handle(make(c, c.token));
    ASSERT_EQ(r.status, c.status) << r.payload();
    if (!c.call.empty()) {
        ASSERT_FALSE(fake.calls().empty());
        EXPECT_EQ(fake.calls().back(), c.call);
    } else {
        EXPECT_TRUE(fake.calls().empty());
    }
    // The answer has the documented status, media type and shape.
    static const json doc = json::parse(Api::openapi_text());
    const json& op = doc["paths"][c.route];
    ASSERT_FALSE(op.is_null()) << c.route << " is not in openapi.json";
    if (r.status == 204) {
        EXPECT_TRUE(r.payload().empty());
    } else {
        const json* schema = documented(doc, c, r.status, r.content_type);
        ASSERT_NE(schema, nullptr) << "no documented " << r.status << " " << r.content_type << " answer";
        if (r.content_type.rfind("application/", 0) == 0 && r.content_type.find("json") != std::string::npos) {
            const json body = json::parse(r.payload());
            for (const auto& e : validate_schema(doc, *schema, body))
                ADD_FAILURE() << "answer" << e.pointer << " " << e.detail << "\n" << r.payload();
        }
    }
    // A write is audited once, with the caller and the status.
    const auto audits = fake.audits();
    if (is_write(c.method)) {
        ASSERT_EQ(audits.size(), 1u);
        EXPECT_EQ(audits[0].status, c.status);
        EXPECT_EQ(audits[0].path, c.target.substr(0, c.target.find('?')));
        EXPECT_EQ(audits[0].method, c.method);
        EXPECT_FALSE(audits[0].user.empty());
    } else {
        EXPECT_TRUE(audits.empty());
    }
}

TEST_P(RouteTest, RolesAndTokens) {
    const Case& c = GetParam();
    const auto info = std::find_if(Api::routes().begin(), Api::routes().end(),
                                   [&](const RouteInfo& r) { return r.method == c.method && r.path == c.route; });
    ASSERT_NE(info, Api::routes().end());
    if (info->permission == Permission::kPublic) {
        // Public routes answer anyone, even a caller with a bad token.
        EXPECT_EQ(api.handle(make(c, nullptr)).status, c.status);
        EXPECT_EQ(api.handle(make(c, "nonsense")).status, c.status);
        return;
    }
    auto expect_refused = [&](const char* token, int status, const std::string& user) {
        SCOPED_TRACE(token ? token : "(no token)");
        fake.clear();
        const Response r = api.handle(make(c, token));
        EXPECT_EQ(r.status, status) << r.body;
        EXPECT_EQ(r.content_type, "application/problem+json");
        EXPECT_TRUE(fake.calls().empty()) << "the service was called: " << fake.calls().front();
        if (status == 401) {
            EXPECT_EQ(r.header("WWW-Authenticate").rfind("Bearer", 0), 0u);
        }
        const auto audits = fake.audits();
        if (is_write(c.method)) {
            ASSERT_EQ(audits.size(), 1u) << "a refused write is audited";
            EXPECT_EQ(audits[0].status, status);
            EXPECT_EQ(audits[0].user, user);
            EXPECT_NE(audits[0].summary.find("refused"), std::string::npos);
        } else {
            EXPECT_TRUE(audits.empty());
        }
    };
    expect_refused(nullptr, 401, "");
    expect_refused("not-a-token", 401, "");
    const auto allowed = allowed_roles(c.method, c.route);
    for (Role role : {Role::kViewer, Role::kOperator, Role::kAdmin, Role::kIntegration}) {
        SCOPED_TRACE(to_string(role));
        EXPECT_EQ(permits(role, info->permission), allowed.count(role) == 1) << "route table disagrees with the brief";
        if (allowed.count(role)) {
            fake.clear();
            const int status = api.handle(make(c, token_of(role))).status;
            EXPECT_EQ(status, c.status);
        } else {
            expect_refused(token_of(role), 403, fake.authenticate(token_of(role))->user);
        }
    }
}

std::string case_name(const ::testing::TestParamInfo<Case>& info) {
    std::string n = info.param.method + info.param.route;
    for (auto& ch : n)
        if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
    return n;
}

INSTANTIATE_TEST_SUITE_P(AllRoutes, RouteTest, ::testing::ValuesIn(cases()), case_name);

TEST(RouteTable, EveryRouteHasACase) {
    std::set<std::string> tested;
    for (const auto& c : cases()) tested.insert(c.method + " " + c.route);
    for (const auto& r : Api::routes()) EXPECT_TRUE(tested.count(r.method + " " + r.path)) << r.method << " " << r.path;
    EXPECT_EQ(tested.size(), Api::routes().size());
}

}  // namespace
}  // namespace feeder::api
