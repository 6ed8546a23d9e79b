// Api::handle behaviour across routes: bad input as problem+json, limits (413, 415, 429), 404/405,
// paging and the Link header, service errors, metrics, the stream admission, and the token helpers.
#include <gtest/gtest.h>

#include <set>

#include "fake_service.hpp"
#include "feeder/api/api.hpp"
#include "feeder/api/rate_limit.hpp"
#include "feeder/api/token.hpp"

namespace feeder::api {
namespace {

using testing::FakeService;

Request req(const std::string& method, const std::string& target, const std::string& body = "",
            const char* token = FakeService::kAdmin, const std::string& content_type = "application/json") {
    Headers h;
    if (token) h.emplace("Authorization", std::string("Bearer ") + token);
    if (!body.empty() && !content_type.empty()) h.emplace("Content-Type", content_type);
    return Request::make(method, target, body, h);
}

json problem_of(const Response& r) {
    EXPECT_EQ(r.content_type, "application/problem+json");
    json p = json::parse(r.body);
    for (const char* k : {"type", "title", "status", "detail", "instance"})
        EXPECT_TRUE(p.contains(k)) << k << " in " << r.body;
    EXPECT_EQ(p.value("status", 0), r.status);
    return p;
}

class ApiTest : public ::testing::Test {
protected:
    FakeService fake;
    Api api{fake};
};

// ---- bad bodies ---------------------------------------------------------------------------------------
TEST_F(ApiTest, BodyFieldErrorsNameThePointerAndSkipTheService) {
    struct Bad {
        std::string body, pointer, words;
    } bad[] = {
        {R"({"dispenser":"d1","target_g":-5})", "/target_g", "greater than 0"},
        {R"({"target_g":5})", "/dispenser", "required"},
        {R"({"dispenser":"d1","target_g":"five"})", "/target_g", "must be number"},
        {R"({"dispenser":"d1","target_g":5,"tagret":1})", "/tagret", "not a known field"},
        {R"({"dispenser":"","target_g":5})", "/dispenser", "empty"},
    };
    for (const auto& b : bad) {
        SCOPED_TRACE(b.body);
        fake.clear();
        const Response r = api.handle(req("POST", "/api/v1/doses", b.body));
        ASSERT_EQ(r.status, 400);
        const json p = problem_of(r);
        ASSERT_TRUE(p.contains("errors"));
        EXPECT_EQ(p["errors"][0]["pointer"], b.pointer);
        EXPECT_NE(p["errors"][0]["detail"].get<std::string>().find(b.words), std::string::npos) << p.dump();
        EXPECT_TRUE(fake.calls().empty());
        ASSERT_EQ(fake.audits().size(), 1u);
        EXPECT_EQ(fake.audits()[0].status, 400);
    }
}

TEST_F(ApiTest, NestedFieldPointers) {
    const Response r = api.handle(
        req("PATCH", "/api/v1/ponds/p1", R"({"meals":[{"time":"06:30","share":0.3},{"time":"25:00","share":2}]})"));
    ASSERT_EQ(r.status, 400);
    const json p = problem_of(r);
    std::set<std::string> pointers;
    for (const auto& e : p["errors"]) pointers.insert(e["pointer"].get<std::string>());
    EXPECT_EQ(pointers, (std::set<std::string>{"/meals/1/time", "/meals/1/share"}));
}

TEST_F(ApiTest, InvalidJsonSaysAtWhichByte) {
    const Response r = api.handle(req("POST", "/api/v1/doses", R"({"dispenser": "d1", target_g: 5})"));
    ASSERT_EQ(r.status, 400);
    const json p = problem_of(r);
    EXPECT_NE(p["detail"].get<std::string>().find("at byte 22"), std::string::npos) << p["detail"];
    EXPECT_EQ(p["errors"][0]["pointer"], "");
}

// Issue 17, defect 4: a number no double can hold (nlohmann's out_of_range.406) is the client's fault.
TEST_F(ApiTest, NumberTooLargeForADoubleIs400WithItsPointer) {
    struct Case {
        std::string path, body, pointer;
    } cases[] = {
        {"/api/v1/doses", R"({"dispenser":"d1","target_g":1e400})", "/target_g"},
        {"/api/v1/doses", R"({"dispenser":"d1","target_g":-1e400})", "/target_g"},
        {"/api/v1/doses", R"({"dispenser":"d1","target_g":1)" + std::string(400, '0') + "}", "/target_g"},
        {"/api/v1/observations", R"({"pond":"p1","kind":"do_mg_l","value":1e999})", "/value"},
        {"/api/v1/ponds/p1/samplings", R"({"count":1e400,"abw_g":2})", "/count"},
        {"/api/v1/commissioning-jobs", R"({"dispenser":"d1","masses_g":[10,1e400]})", "/masses_g/1"},
    };
    for (const auto& c : cases) {
        SCOPED_TRACE(c.body);
        fake.clear();
        const Response r = api.handle(req("POST", c.path, c.body));
        ASSERT_EQ(r.status, 400) << r.body;
        const json p = problem_of(r);
        ASSERT_TRUE(p.contains("errors")) << p.dump();
        EXPECT_EQ(p["errors"][0]["pointer"], c.pointer);
        const std::string detail = p["detail"];
        EXPECT_NE(detail.find(c.pointer), std::string::npos) << detail;
        EXPECT_NE(detail.find("too large"), std::string::npos) << detail;
        EXPECT_TRUE(fake.calls().empty());
    }
}

// Found by fuzz_api_http: nlohmann copies, dumps and merge-patches a value by recursing once per level, so a farm
// patch with 30,000 nested arrays in its free-form feeding_table overflowed the stack. Rule: a body nests at most
// 32 levels of objects and arrays (the body itself is level 1); deeper is a 400 at the first value too deep.
TEST_F(ApiTest, BodiesNestAtMost32Levels) {
    auto nest = [](int levels) {  // {"policies": {"a": {"a": ... 1}}} with `levels` objects in all
        std::string open = R"({"policies":)", close = "}";
        for (int i = 1; i < levels; ++i) open += i + 1 < levels ? R"({"a":)" : R"({"a":1)", close += "}";
        return open + close;
    };
    const Response ok = api.handle(req("PATCH", "/api/v1/farm", nest(32)));
    EXPECT_EQ(ok.status, 200) << ok.body;

    std::string pointer = "/policies";
    for (int i = 1; i < 32; ++i) pointer += "/a";
    struct Case {
        std::string body, pointer;
    } cases[] = {
        {nest(33), pointer},
        {R"({"feeding_table":[{"a":)" + std::string(30000, '[') + std::string(30000, ']') + "}]}",
         "/feeding_table/0/a" +
             [] {
                 std::string p;
                 for (int i = 3; i < 32; ++i) p += "/0";
                 return p;
             }()},
    };
    for (const auto& c : cases) {
        SCOPED_TRACE(c.body.substr(0, 80));
        fake.clear();
        const Response r = api.handle(req("PATCH", "/api/v1/farm", c.body));
        ASSERT_EQ(r.status, 400) << r.body.substr(0, 400);
        const json p = problem_of(r);
        ASSERT_TRUE(p.contains("errors")) << p.dump();
        EXPECT_EQ(p["errors"][0]["pointer"], c.pointer);
        EXPECT_NE(p["detail"].get<std::string>().find("deeper than 32 levels"), std::string::npos) << p["detail"];
        EXPECT_TRUE(fake.calls().empty()) << "refused before the core";
    }
}

// Found by fuzz_api_http: the date-time format was a std::regex, which libstdc++ matches by recursing once per
// character of `(\.\d+)?`, so an "at" with 60,000 digits of fraction overflowed the stack. RFC 3339 sets no limit on
// the fraction: such a time is valid (the core rounds it), a malformed one a 400, and neither crashes.
TEST_F(ApiTest, LongDateTimesAreCheckedWithoutOverflowingTheStack) {
    const std::string digits(60000, '5');
    const Response ok = api.handle(req("POST", "/api/v1/ponds/p1/samplings",
                                       R"({"count":9,"abw_g":2,"at":"2024-05-01T06:30:00.)" + digits + R"(Z"})"));
    EXPECT_EQ(ok.status, 201) << ok.body.substr(0, 400);
    for (const std::string& at : {"2024-05-01T06:30:00." + digits + "x", "2024-05-01T06:30:00." + digits + "+07:0",
                                  "2024-05-01T06:30:00" + digits + "Z", std::string("2024-05-01T06:30:00.Z")}) {
        SCOPED_TRACE(at.substr(0, 30) + "..." + at.substr(at.size() - 6));
        const Response r =
            api.handle(req("POST", "/api/v1/ponds/p1/samplings", R"({"count":9,"abw_g":2,"at":")" + at + R"("})"));
        ASSERT_EQ(r.status, 400) << r.body.substr(0, 400);
        EXPECT_EQ(problem_of(r)["errors"][0]["pointer"], "/at");
    }
    // The formats as before: date, date-time with and without fraction and zone offsets.
    for (const char* at : {"2024-05-01T06:30:00Z", "2024-05-01t06:30:00.25+07:00", "2024-05-01T06:30:00-03:30"})
        EXPECT_EQ(api.handle(req("POST", "/api/v1/ponds/p1/samplings",
                                 std::string(R"({"count":9,"abw_g":2,"at":")") + at + R"("})"))
                      .status,
                  201)
            << at;
    for (const char* at : {"2024-05-01 06:30:00Z", "2024-05-01T06:30Z", "24-05-01T06:30:00Z",
                           "2024-05-01T06:30:00+0700", "2024-05-01T06:30:00.5"})
        EXPECT_EQ(api.handle(req("POST", "/api/v1/ponds/p1/samplings",
                                 std::string(R"({"count":9,"abw_g":2,"at":")") + at + R"("})"))
                      .status,
                  400)
            << at;
}

// Found by fuzz_api_http under UBSan: an integer field's float was checked by casting it to long long, undefined
// for 1e300 (x86 happens to give LLONG_MIN, so g++ builds refused it by luck). Rule: a float is an integer when it
// has no fraction and an int64 holds it; 2.0 and 1e15 are integers, 1e300, 9.3e18 and 2.5 are not.
TEST_F(ApiTest, IntegerFieldsAreWholeNumbersAnInt64Holds) {
    for (const char* count : {"2.0", "1e15", "9007199254740992"}) {
        const Response r = api.handle(
            req("POST", "/api/v1/ponds/p1/samplings", std::string(R"({"count":)") + count + R"(,"abw_g":2})"));
        EXPECT_EQ(r.status, 201) << count << ": " << r.body;
    }
    for (const char* count : {"1e300", "-1e300", "9.3e18", "2.5"}) {
        fake.clear();
        const Response r = api.handle(
            req("POST", "/api/v1/ponds/p1/samplings", std::string(R"({"count":)") + count + R"(,"abw_g":2})"));
        ASSERT_EQ(r.status, 400) << count << ": " << r.body;
        const json p = problem_of(r);
        EXPECT_EQ(p["errors"][0]["pointer"], "/count") << count;
        EXPECT_NE(p["errors"][0]["detail"].get<std::string>().find("integer"), std::string::npos) << p.dump();
        EXPECT_TRUE(fake.calls().empty());
    }
}

// Issue 17, risk: duplicate keys were accepted, the last one winning. Rule: a key given twice in one object
// of a body is a 400 naming it (its pointer), before the schema and the core see the body; equal keys in
// different objects are fine.
TEST_F(ApiTest, DuplicateKeysAre400NamingTheKey) {
    struct Case {
        std::string method, path, body, pointer, key;
    } cases[] = {
        {"POST", "/api/v1/doses", R"({"dispenser":"d1","target_g":5,"target_g":900})", "/target_g", "target_g"},
        {"POST", "/api/v1/doses", R"({"dispenser":"d1","target_g":5,"dispens\u0065r":"d2"})", "/dispenser",
         "dispenser"},
        {"PATCH", "/api/v1/farm", R"({"policies":{"max_dose_g":100,"max_dose_g":5000}})", "/policies/max_dose_g",
         "max_dose_g"},
        {"PATCH", "/api/v1/farm", R"({"feeding_table":[{"abw_g":1},{"abw_g":2,"abw_g":3}]})", "/feeding_table/1/abw_g",
         "abw_g"},
        {"PATCH", "/api/v1/farm", R"({"name":"a","policies":{},"name":"b"})", "/name", "name"},
        {"POST", "/api/v1/doses", R"({"a/b~":1,"a/b~":2})", "/a~1b~0", "a/b~"},
    };
    for (const auto& c : cases) {
        SCOPED_TRACE(c.body);
        fake.clear();
        const Response r = api.handle(req(c.method, c.path, c.body));
        ASSERT_EQ(r.status, 400) << r.body;
        const json p = problem_of(r);
        ASSERT_TRUE(p.contains("errors")) << p.dump();
        EXPECT_EQ(p["errors"][0]["pointer"], c.pointer);
        const std::string detail = p["detail"];
        EXPECT_NE(detail.find("duplicate key '" + c.key + "'"), std::string::npos) << detail;
        EXPECT_EQ(detail.rfind(c.pointer, 0), 0u) << detail;
        EXPECT_TRUE(fake.calls().empty()) << "refused before the core";
    }
    // The same key in sibling objects (and in an object nested under itself) is no duplicate.
    fake.clear();
    EXPECT_EQ(api.handle(req("PATCH", "/api/v1/farm",
                             R"({"feeding_table":[{"abw_g":1,"x":{"abw_g":1}},{"abw_g":2}],"policies":{"name":"n"}})"))
                  .status,
              200);
    EXPECT_EQ(fake.last_body()["feeding_table"][1]["abw_g"], 2);
}

TEST_F(ApiTest, BodyMustBeAnObject) {
    const Response r = api.handle(req("POST", "/api/v1/doses", "[1,2]"));
    ASSERT_EQ(r.status, 400);
    EXPECT_EQ(problem_of(r)["errors"][0]["pointer"], "");
}

TEST_F(ApiTest, RequiredBodyMissing) {
    const Response r = api.handle(req("POST", "/api/v1/stop-all", ""));
    ASSERT_EQ(r.status, 400);
    EXPECT_NE(problem_of(r)["detail"].get<std::string>().find("body is required"), std::string::npos);
}

TEST_F(ApiTest, ServiceFieldErrorsPassThrough) {
    fake.fail_next = ApiError::bad_request("/dispenser", "no dispenser 'd42'");
    const Response r = api.handle(req("POST", "/api/v1/doses", R"({"dispenser":"d42","target_g":5})"));
    ASSERT_EQ(r.status, 400);
    const json p = problem_of(r);
    EXPECT_EQ(p["errors"][0]["pointer"], "/dispenser");
    EXPECT_EQ(p["detail"], "no dispenser 'd42'");
    EXPECT_EQ(p["instance"], "/api/v1/doses");
}

TEST_F(ApiTest, ServiceStatusErrorsPassThrough) {
    fake.fail_next = ApiError::not_found("no pond 'p9'");
    Response r = api.handle(req("GET", "/api/v1/ponds/p9"));
    EXPECT_EQ(r.status, 404);
    EXPECT_EQ(problem_of(r)["detail"], "no pond 'p9'");
    fake.fail_next = ApiError::conflict("d1 is dosing");
    r = api.handle(req("DELETE", "/api/v1/dispensers/d1"));
    EXPECT_EQ(r.status, 409);
    EXPECT_FALSE(problem_of(r).contains("errors"));
    ASSERT_EQ(fake.audits().size(), 1u);
    EXPECT_EQ(fake.audits()[0].status, 409);
}

TEST_F(ApiTest, UnexpectedExceptionsAre500WithoutTheirText) {
    fake.crash_next = "sqlite: disk I/O error at /var/lib/feeder/db";
    const Response r = api.handle(req("GET", "/api/v1/farm"));
    ASSERT_EQ(r.status, 500);
    const json p = problem_of(r);
    EXPECT_EQ(p["detail"].get<std::string>().find("sqlite"), std::string::npos);
    EXPECT_NE(p["detail"].get<std::string>().find("incident"), std::string::npos);
}

// ---- limits -------------------------------------------------------------------------------------------
TEST_F(ApiTest, BodyOverTheLimitIs413) {
    std::string big = R"({"reason":")" + std::string(70 * 1024, 'x') + R"("})";
    const Response r = api.handle(req("POST", "/api/v1/stop-all", big));
    EXPECT_EQ(r.status, 413);
    problem_of(r);
    EXPECT_TRUE(fake.calls().empty());
}

TEST(ApiLimits, BodyLimitIsConfigurable) {
    FakeService fake;
    ApiOptions o;
    o.body_limit = 16;
    Api api(fake, o);
    EXPECT_EQ(api.handle(req("POST", "/api/v1/stop-all", R"({"reason":"a long enough reason"})")).status, 413);
    EXPECT_EQ(api.handle(req("POST", "/api/v1/stop-all", R"({"reason":"x"})")).status, 200);
}

TEST_F(ApiTest, WrongContentTypeIs415) {
    Response r = api.handle(req("POST", "/api/v1/stop-all", R"({"reason":"x"})", FakeService::kAdmin, "text/plain"));
    EXPECT_EQ(r.status, 415);
    problem_of(r);
    r = api.handle(req("POST", "/api/v1/stop-all", R"({"reason":"x"})", FakeService::kAdmin, ""));
    EXPECT_EQ(r.status, 415);
    // Parameters and case do not matter; merge-patch is a JSON body for PATCH.
    EXPECT_EQ(api.handle(req("POST", "/api/v1/stop-all", R"({"reason":"x"})", FakeService::kAdmin,
                             "Application/JSON; charset=utf-8"))
                  .status,
              200);
    EXPECT_EQ(
        api.handle(req("PATCH", "/api/v1/farm", R"({"name":"x"})", FakeService::kAdmin, "application/merge-patch+json"))
            .status,
        200);
    EXPECT_EQ(api.handle(req("POST", "/api/v1/stop-all", R"({"reason":"x"})", FakeService::kAdmin,
                             "application/merge-patch+json"))
                  .status,
              415);
}

TEST(ApiLimits, RateLimitPerPrincipalAndAddress) {
    FakeService fake;
    auto now = std::chrono::steady_clock::time_point{} + std::chrono::hours(1);
    ApiOptions o;
    o.rate_per_s = 1;
    o.rate_burst = 2;
    o.clock = [&] { return now; };
    Api api(fake, o);
    auto get = [&](const char* token, const std::string& addr = "10.0.0.1") {
        Request r = req("GET", "/api/v1/farm", "", token);
        r.remote_addr = addr;
        return api.handle(r);
    };
    EXPECT_EQ(get(FakeService::kViewer).status, 200);
    EXPECT_EQ(get(FakeService::kViewer).status, 200);
    const Response limited = get(FakeService::kViewer);
    ASSERT_EQ(limited.status, 429);
    problem_of(limited);
    EXPECT_EQ(limited.header("Retry-After"), "1");
    // Another principal from the same address has its own bucket.
    EXPECT_EQ(get(FakeService::kOperator).status, 200);
    // Anonymous callers are limited per address (and are 401 while allowed through).
    EXPECT_EQ(get(nullptr).status, 401);
    EXPECT_EQ(get(nullptr).status, 401);
    EXPECT_EQ(get(nullptr).status, 429);
    EXPECT_EQ(get(nullptr, "10.0.0.2").status, 401);
    // Tokens come back with time.
    now += std::chrono::seconds(1);
    EXPECT_EQ(get(FakeService::kViewer).status, 200);
    EXPECT_EQ(get(FakeService::kViewer).status, 429);
    // A rate-limited write is not audited (a flood would fill the trail); the others are.
    fake.clear();
    Request w = req("POST", "/api/v1/stop-all", R"({"reason":"x"})", FakeService::kViewer);
    w.remote_addr = "10.0.0.1";
    EXPECT_EQ(api.handle(w).status, 429);
    EXPECT_TRUE(fake.audits().empty());
}

// Issue 17, risk: a flood of failed logins from a proxy's address put its health probes behind 429. Rule:
// GET /healthz and /api/v1/healthz are never rate-limited and take no token from the caller's bucket.
TEST(ApiLimits, HealthIsNeverRateLimited) {
    FakeService fake;
    const auto now = std::chrono::steady_clock::time_point{} + std::chrono::hours(1);
    ApiOptions o;
    o.rate_per_s = 1;
    o.rate_burst = 2;
    o.clock = [&] { return now; };
    Api api(fake, o);
    auto from_proxy = [&](const std::string& method, const std::string& path, const char* token) {
        Request r = req(method, path, method == "POST" ? R"({"reason":"x"})" : "", token);
        r.remote_addr = "10.0.0.9";
        return api.handle(r);
    };
    for (int i = 0; i < 20; ++i) from_proxy("POST", "/api/v1/stop-all", "not-a-token");
    ASSERT_EQ(from_proxy("GET", "/api/v1/farm", nullptr).status, 429) << "the address is behind 429";
    for (int i = 0; i < 50; ++i) {
        EXPECT_EQ(from_proxy("GET", "/healthz", nullptr).status, 200);
        EXPECT_EQ(from_proxy("GET", "/api/v1/healthz", nullptr).status, 200);
        EXPECT_EQ(from_proxy("GET", "/healthz/", "not-a-token").status, 200);
    }
    // The rest of the public routes stay limited (health is the only exemption).
    EXPECT_EQ(from_proxy("GET", "/metrics", nullptr).status, 429);
    EXPECT_EQ(from_proxy("GET", "/api/v1/openapi.json", nullptr).status, 429);
    // Probes take no token: a fresh address probing 100 times still has its whole burst.
    for (int i = 0; i < 100; ++i) {
        Request r = req("GET", "/healthz", "", nullptr);
        r.remote_addr = "10.0.0.10";
        ASSERT_EQ(api.handle(r).status, 200);
    }
    Request r = req("GET", "/api/v1/farm", "", nullptr);
    r.remote_addr = "10.0.0.10";
    EXPECT_EQ(api.handle(r).status, 401);
    EXPECT_EQ(api.handle(r).status, 401);
    EXPECT_EQ(api.handle(r).status, 429);
}

TEST(ApiLimits, RateLimiterForgetsIdleKeys) {
    RateLimiter rl(10, 20);
    const auto t0 = std::chrono::steady_clock::time_point{} + std::chrono::hours(1);
    for (int i = 0; i < 2000; ++i) rl.take("addr:" + std::to_string(i), t0);
    EXPECT_GE(rl.keys(), 1000u);
    for (int i = 0; i < 1100; ++i) rl.take("late", t0 + std::chrono::seconds(10));
    EXPECT_LE(rl.keys(), 100u);
}

// ---- routing ------------------------------------------------------------------------------------------
TEST_F(ApiTest, UnknownPathIs404Problem) {
    const Response r = api.handle(req("GET", "/api/v1/ponds/p1/nothing-here"));
    EXPECT_EQ(r.status, 404);
    EXPECT_EQ(problem_of(r)["instance"], "/api/v1/ponds/p1/nothing-here");
    EXPECT_EQ(api.handle(req("GET", "/api/v2/farm")).status, 404);
    EXPECT_EQ(api.handle(req("GET", "/")).status, 404);
}

TEST_F(ApiTest, WrongMethodIs405WithAllow) {
    Response r = api.handle(req("DELETE", "/api/v1/farm"));
    EXPECT_EQ(r.status, 405);
    problem_of(r);
    EXPECT_EQ(r.header("Allow"), "GET, PATCH");
    r = api.handle(req("POST", "/api/v1/dispensers/d1"));
    EXPECT_EQ(r.header("Allow"), "GET, PATCH, DELETE");
    ASSERT_EQ(fake.audits().size(), 2u);  // refused writes, audited
    EXPECT_EQ(fake.audits()[1].status, 405);
}

TEST_F(ApiTest, PathParametersAreDecodedAndTrailingSlashIgnored) {
    EXPECT_EQ(api.handle(req("GET", "/api/v1/ponds/pond%20A")).status, 200);
    EXPECT_EQ(fake.last_arg(), "pond A");
    EXPECT_EQ(api.handle(req("GET", "/api/v1/ponds/")).status, 200);
    EXPECT_EQ(fake.calls().back(), "list_ponds");
}

TEST_F(ApiTest, NumericIdsAreChecked) {
    for (const char* bad : {"/api/v1/doses/abc", "/api/v1/doses/0", "/api/v1/doses/99999999999", "/api/v1/doses/-1"}) {
        SCOPED_TRACE(bad);
        const Response r = api.handle(req("GET", bad));
        ASSERT_EQ(r.status, 400);
        EXPECT_EQ(problem_of(r)["errors"][0]["parameter"], "id");
    }
    EXPECT_EQ(api.handle(req("GET", "/api/v1/doses/4294967295")).status, 200);
    EXPECT_EQ(fake.last_arg(), "4294967295");
    EXPECT_EQ(api.handle(req("POST", "/api/v1/events/x/ack")).status, 400);
}

// ---- query parameters and paging ---------------------------------------------------------------------
TEST_F(ApiTest, QueryValuesAreChecked) {
    struct Bad {
        std::string target, parameter;
    } bad[] = {
        {"/api/v1/doses?limit=abc", "limit"},        {"/api/v1/doses?limit=", "limit"},
        {"/api/v1/doses?status=done", "status"},     {"/api/v1/doses?from=yesterday", "from"},
        {"/api/v1/doses?to=2024-13-01", "to"},       {"/api/v1/doses?pnd=p1", "pnd"},
        {"/api/v1/doses?pond=p1&pond=p2", "pond"},   {"/api/v1/events?active=yes", "active"},
        {"/api/v1/reports/feed?group=day", "group"}, {"/api/v1/plans?pond=p1", "date"},
        {"/api/v1/plans?date=2024-05-01", "pond"},   {"/api/v1/farm?verbose=1", "verbose"},
    };
    for (const auto& b : bad) {
        SCOPED_TRACE(b.target);
        fake.clear();
        const Response r = api.handle(req("GET", b.target));
        ASSERT_EQ(r.status, 400);
        const json p = problem_of(r);
        EXPECT_EQ(p["errors"][0]["parameter"], b.parameter);
        EXPECT_NE(p["detail"].get<std::string>().find(b.parameter), std::string::npos);
        EXPECT_TRUE(fake.calls().empty());
    }
}

TEST_F(ApiTest, ListQueryCarriesFiltersAndClampedLimit) {
    ASSERT_EQ(api.handle(req("GET",
                             "/api/v1/doses?pond=p1&zone=z1&dispenser=d1&status=running&meal=11"
                             "&from=2024-05-01&to=2024-05-02T00:00:00Z&cursor=c1"))
                  .status,
              200);
    ListQuery q = fake.last_query();
    EXPECT_EQ(q.limit, 50u);
    EXPECT_EQ(q.cursor, "c1");
    EXPECT_EQ(q.pond, "p1");
    EXPECT_EQ(q.zone, "z1");
    EXPECT_EQ(q.dispenser, "d1");
    EXPECT_EQ(q.status, "running");
    EXPECT_EQ(q.meal, "11");
    EXPECT_EQ(q.from, "2024-05-01");
    EXPECT_EQ(q.to, "2024-05-02T00:00:00Z");
    api.handle(req("GET", "/api/v1/doses?limit=1000"));
    EXPECT_EQ(fake.last_query().limit, 500u);
    api.handle(req("GET", "/api/v1/doses?limit=0"));
    EXPECT_EQ(fake.last_query().limit, 1u);
    api.handle(req("GET", "/api/v1/doses?limit=20"));
    EXPECT_EQ(fake.last_query().limit, 20u);
    api.handle(req("GET", "/api/v1/events?active=false"));
    EXPECT_EQ(fake.last_query().active, false);
    api.handle(req("GET", "/api/v1/meals?date=2024-05-03"));
    EXPECT_EQ(fake.last_query().from, "2024-05-03");
    EXPECT_EQ(fake.last_query().to, "2024-05-03");
    api.handle(req("GET", "/api/v1/reports/feed"));
    EXPECT_EQ(fake.last_arg(), "pond");  // the default group
}

TEST_F(ApiTest, NextPageLinkKeepsTheFilters) {
    Response r = api.handle(req("GET", "/api/v1/doses?pond=p%201&limit=10"));
    EXPECT_EQ(r.header("Link"), "") << "no next page, no Link";
    fake.next_cursor = "abc/def+1";
    r = api.handle(req("GET", "/api/v1/doses?pond=p%201&limit=10&cursor=old"));
    ASSERT_EQ(r.status, 200);
    EXPECT_EQ(r.header("Link"), "</api/v1/doses?limit=10&pond=p%201&cursor=abc%2Fdef%2B1>; rel=\"next\"");
    EXPECT_EQ(json::parse(r.body)["next_cursor"], "abc/def+1");
    // The link, followed, asks the service for that cursor.
    const std::string link = r.header("Link");
    const std::string target = link.substr(1, link.find('>') - 1);
    api.handle(req("GET", target));
    EXPECT_EQ(fake.last_query().cursor, "abc/def+1");
    EXPECT_EQ(fake.last_query().pond, "p 1");
    EXPECT_EQ(fake.last_query().limit, 10u);
}

// ---- answers ------------------------------------------------------------------------------------------
TEST_F(ApiTest, RepeatedDoseRequestIs200WithLocation) {
    fake.created = false;
    const Response r = api.handle(
        req("POST", "/api/v1/doses", R"({"dispenser":"d1","target_g":50,"request_id":"r-1"})", FakeService::kOperator));
    EXPECT_EQ(r.status, 200);
    EXPECT_EQ(r.header("Location"), "/api/v1/doses/7");
    EXPECT_EQ(json::parse(r.body)["id"], 7);
    EXPECT_EQ(fake.last_body()["request_id"], "r-1");
    EXPECT_EQ(fake.last_who()->user, "olga");
}

TEST_F(ApiTest, PauseReasonReachesTheService) {
    api.handle(req("POST", "/api/v1/ponds/p1/pause", R"({"reason":"harvest"})", FakeService::kOperator));
    EXPECT_EQ(fake.last_body()["reason"], "harvest");
    EXPECT_EQ(fake.last_arg(), "p1");
}

TEST_F(ApiTest, NewUserTokenIsNotCached) {
    const Response r = api.handle(req("POST", "/api/v1/users", R"({"name":"bob","role":"operator"})"));
    EXPECT_EQ(r.status, 201);
    EXPECT_EQ(r.header("Cache-Control"), "no-store");
    EXPECT_EQ(api.handle(req("POST", "/api/v1/users", R"({"name":"bob","role":"root"})")).status, 400);
}

// Issue 17, defect 6: one user name rule, the schema's; the same names as FarmConfig.UserNamesAreLowerCaseAsInTheApi.
TEST_F(ApiTest, UserNameRuleIsTheSchemasLowerCaseOne) {
    const json spec = json::parse(Api::openapi_text());
    EXPECT_EQ(spec["components"]["schemas"]["UserCreate"]["properties"]["name"]["pattern"], "^[a-z0-9_.-]{1,64}$");
    for (const std::string& bad : std::vector<std::string>{"Bob", "ADMIN", "bob smith", "", std::string(65, 'a')}) {
        SCOPED_TRACE(bad);
        fake.clear();
        const Response r = api.handle(req("POST", "/api/v1/users", json{{"name", bad}, {"role", "viewer"}}.dump()));
        ASSERT_EQ(r.status, 400);
        EXPECT_EQ(problem_of(r)["errors"][0]["pointer"], "/name");
        EXPECT_TRUE(fake.calls().empty()) << "refused by the schema before the core";
    }
    for (const char* good : {"bob", "b.o-b_2", "x"})
        EXPECT_EQ(api.handle(req("POST", "/api/v1/users", json{{"name", good}, {"role", "viewer"}}.dump())).status, 201)
            << good;
}

TEST_F(ApiTest, CsvExport) {
    const Response r =
        api.handle(req("GET", "/api/v1/export/doses.csv?from=2024-05-01&to=2024-05-02", "", FakeService::kViewer));
    EXPECT_EQ(r.status, 200);
    EXPECT_EQ(r.content_type, "text/csv; charset=utf-8");
    EXPECT_EQ(r.body.substr(0, 3), "id,");
    EXPECT_NE(r.header("Content-Disposition").find("doses.csv"), std::string::npos);
}

TEST_F(ApiTest, HealthIs503WhenDegraded) {
    fake.health_status = "degraded";
    const Response r = api.handle(req("GET", "/healthz", "", nullptr));
    EXPECT_EQ(r.status, 503);
    EXPECT_EQ(json::parse(r.body)["status"], "degraded");
}

TEST_F(ApiTest, MetricsHaveCoreAndApiSeries) {
    api.handle(req("GET", "/api/v1/farm", "", FakeService::kViewer));
    api.handle(req("GET", "/api/v1/ponds/p1", "", FakeService::kViewer));
    api.handle(req("GET", "/api/v1/ponds/p2", "", FakeService::kViewer));
    api.handle(req("GET", "/api/v1/nowhere", "", FakeService::kViewer));
    const Response r = api.handle(req("GET", "/metrics", "", nullptr));
    ASSERT_EQ(r.status, 200);
    EXPECT_EQ(r.content_type.rfind("text/plain", 0), 0u);
    const std::string& m = r.body;
    EXPECT_NE(m.find("feeder_doses_total 3\n"), std::string::npos) << "the core's lines";
    EXPECT_NE(m.find("feeder_http_requests_total{route=\"/api/v1/farm\",method=\"GET\",status=\"200\"} 1\n"),
              std::string::npos)
        << m;
    // Label values are route templates, so two ponds are one series.
    EXPECT_NE(m.find("feeder_http_requests_total{route=\"/api/v1/ponds/{pond}\",method=\"GET\",status=\"200\"} 2\n"),
              std::string::npos);
    EXPECT_NE(m.find("route=\"unmatched\",method=\"GET\",status=\"404\"} 1"), std::string::npos);
    EXPECT_NE(m.find("# TYPE feeder_http_request_duration_seconds histogram"), std::string::npos);
    EXPECT_NE(m.find("feeder_http_request_duration_seconds_bucket{route=\"/api/v1/farm\",le=\"+Inf\"} 1\n"),
              std::string::npos);
    EXPECT_NE(m.find("feeder_http_request_duration_seconds_count{route=\"/api/v1/ponds/{pond}\"} 2\n"),
              std::string::npos);
    EXPECT_NE(m.find("feeder_ws_clients 0\n"), std::string::npos);
}

// Issue 17, defect 3: the method label comes from a closed set, so anonymous clients cannot add series.
TEST_F(ApiTest, MetricsMethodLabelIsFromAClosedSet) {
    ApiOptions o;
    auto now = std::chrono::steady_clock::time_point{} + std::chrono::hours(1);
    o.rate_per_s = 1;
    o.rate_burst = 5;  // most of the 300 are answered 429: those must not add series either
    o.clock = [&] { return now; };
    Api limited(fake, o);
    for (int i = 1; i <= 300; ++i) limited.handle(req("M" + std::to_string(i), "/api/v1/farm", "", nullptr));
    limited.handle(req("get", "/nowhere", "", nullptr));
    now += std::chrono::hours(1);
    const std::string m = limited.handle(req("GET", "/metrics", "", nullptr)).body;
    EXPECT_EQ(m.find("method=\"M"), std::string::npos) << m;
    EXPECT_EQ(m.find("method=\"get\""), std::string::npos) << m;
    std::size_t series = 0;
    for (std::size_t at = m.find("feeder_http_requests_total{"); at != std::string::npos;
         at = m.find("feeder_http_requests_total{", at + 1))
        ++series;
    EXPECT_LE(series, 4u) << m;
    EXPECT_EQ(
        limited.metrics().requests("unmatched", "other", 405) + limited.metrics().requests("unmatched", "other", 429),
        301u)
        << m;
    // Every known method keeps its name; anything else (and the server's "?" of unparsed requests) is "other".
    Metrics direct;
    for (const char* known : {"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"}) {
        direct.observe("/r", known, 200, 0);
        EXPECT_EQ(direct.requests("/r", known, 200), 1u) << known;
    }
    for (const char* odd : {"M1", "?", "get", "BREW", ""}) direct.observe("/r", odd, 200, 0);
    EXPECT_EQ(direct.requests("/r", "other", 200), 5u);
}

TEST(MetricsTest, HistogramBucketsAreCumulative) {
    Metrics m;
    m.observe("/r", "GET", 200, 0.0005);
    m.observe("/r", "GET", 200, 0.003);
    m.observe("/r", "GET", 500, 30);
    const std::string t = m.text();
    EXPECT_NE(t.find("le=\"0.001\"} 1\n"), std::string::npos) << t;
    EXPECT_NE(t.find("le=\"0.005\"} 2\n"), std::string::npos);
    EXPECT_NE(t.find("le=\"5\"} 2\n"), std::string::npos);
    EXPECT_NE(t.find("le=\"+Inf\"} 3\n"), std::string::npos);
    EXPECT_EQ(m.requests("/r", "GET", 200), 2u);
}

TEST_F(ApiTest, OpenApiIsServedWithoutAToken) {
    const Response r = api.handle(req("GET", "/api/v1/openapi.json", "", nullptr));
    ASSERT_EQ(r.status, 200);
    EXPECT_EQ(json::parse(r.body)["openapi"], "3.1.0");
}

// ---- stream admission --------------------------------------------------------------------------------
TEST_F(ApiTest, StreamAdmission) {
    auto a = api.admit_stream(Request::make("GET", std::string("/api/v1/stream?access_token=") + FakeService::kViewer));
    ASSERT_TRUE(a.who);
    EXPECT_EQ(a.who->user, "vic");
    a = api.admit_stream(req("GET", "/api/v1/stream", "", FakeService::kIntegration));
    ASSERT_TRUE(a.who);
    EXPECT_EQ(a.who->role, Role::kIntegration);
    a = api.admit_stream(Request::make("GET", "/api/v1/stream?access_token=wrong"));
    EXPECT_FALSE(a.who);
    EXPECT_EQ(a.refusal.status, 401);
    a = api.admit_stream(Request::make("GET", "/api/v1/stream"));
    EXPECT_EQ(a.refusal.status, 401);
    EXPECT_EQ(a.refusal.header("WWW-Authenticate").rfind("Bearer", 0), 0u);
    EXPECT_EQ(api.snapshot_messages().size(), 2u);
    fake.snapshot = {{"type", "pond"}, {"data", json::object()}};
    EXPECT_EQ(api.snapshot_messages().size(), 1u);
}

// ---- tokens -------------------------------------------------------------------------------------------
TEST(Token, HashIsBlake2b256Hex) {
    // BLAKE2b-256("abc"), RFC 7693 test vector family (b2sum -l 256).
    EXPECT_EQ(hash_token("abc"), "bddd813c634239723171ef3fee98579b94964e3bb1cb3e427262c8c068d52319");
    EXPECT_EQ(hash_token("").size(), 64u);
    EXPECT_NE(hash_token("abc"), hash_token("abd"));
}

TEST(Token, NewTokensAreUrlSafeAndDistinct) {
    std::set<std::string> seen;
    for (int i = 0; i < 100; ++i) {
        const std::string t = new_token();
        EXPECT_EQ(t.size(), 43u);  // 32 bytes, unpadded base64
        EXPECT_EQ(t.find_first_not_of("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_"),
                  std::string::npos)
            << t;
        seen.insert(t);
    }
    EXPECT_EQ(seen.size(), 100u);
}

TEST(Token, ConstantTimeCompare) {
    EXPECT_TRUE(tokens_equal("abc", "abc"));
    EXPECT_FALSE(tokens_equal("abc", "abd"));
    EXPECT_FALSE(tokens_equal("abc", "abcd"));
    EXPECT_TRUE(tokens_equal("", ""));
    EXPECT_TRUE(tokens_equal(hash_token("t"), hash_token("t")));
}

TEST(Roles, NamesRoundTrip) {
    for (Role r : {Role::kViewer, Role::kOperator, Role::kAdmin, Role::kIntegration})
        EXPECT_EQ(role_from_string(to_string(r)), r);
    EXPECT_FALSE(role_from_string("root"));
}

TEST(HttpTypes, HeadersIgnoreCaseAndQueryDecodes) {
    Request r = Request::make("GET", "/x?a=1&b=two%20words&c=x+y&d", "", {{"content-TYPE", "text/plain"}});
    EXPECT_EQ(r.header("Content-Type"), "text/plain");
    EXPECT_EQ(r.path, "/x");
    EXPECT_EQ(r.query.find("b")->second, "two words");
    EXPECT_EQ(r.query.find("c")->second, "x y");
    EXPECT_EQ(r.query.find("d")->second, "");
    EXPECT_FALSE(percent_decode("%zz"));
    EXPECT_FALSE(percent_decode("%4"));
    EXPECT_EQ(percent_decode("%41%2f"), "A/");
}

}  // namespace
}  // namespace feeder::api
