// libFuzzer target: HTTP requests of any shape, and every write route's JSON body, into the API's pure handler.
//
// Api::handle runs over the API tests' FakeService, so what is fuzzed is the API layer itself: routing and path
// decoding, authentication and roles, query parameters, body limits, media types, the JSON body parser (duplicate
// keys, numbers beyond a double) and the openapi.json schema validation of each POST/PUT/PATCH body. The core's own
// checks behind the Service port are not reached (the fake accepts whatever passed the schema).
//
// Input: "METHOD TARGET\n", header lines "Name: value\n" up to an empty line, then the body (api_input.hpp); a
// missing part is empty. Seeds use the example farm's ids, so that the corpus replay on the real core
// (tests/gateway/service/test_api_corpus.cpp) reaches past its lookups. Tokens the fake knows: viewer-token,
// operator-token, admin-token, integration-token.
// Promises checked:
//  - Api::handle never throws, and never answers 5xx: the fake is healthy and never fails, so any 5xx comes from
//    the client's input (a 500 is an exception the handler did not map, as `{"target_g": 1e400}` once was);
//  - every status is a real one (100..499 here), with a content type;
//  - a JSON or problem+json answer parses as JSON; a problem has the answer's status, a title, and errors whose
//    pointers are RFC 6901 pointers ("" or "/...") or named parameters;
//  - no header name or value carries CR or LF (what the client sent never splits the answer's headers);
//  - 401 says how to authenticate (WWW-Authenticate), 405 what is allowed (Allow);
//  - the metrics' request series stay bounded (closed label sets), however many inputs ran.
// A GET with "Upgrade: websocket" on /api/v1/stream goes to Api::admit_stream instead, as HttpSession::upgrade sends
// it (the upgrade on any other path is refused by the server before the Api sees it): an admitted client has a user
// and the token it came with, a refused one a 401 problem; the frames after the upgrade are fuzz_ws_frames'.
// The rate limiter is off (its limits are a unit test's): one input must not change the next one's answer.
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include <cctype>
#include <string>

#include <spdlog/spdlog.h>

#include "../gateway/api/fake_service.hpp"
#include "api_input.hpp"
#include "feeder/api/api.hpp"

#define CHECK(c)                                                                              \
    do {                                                                                      \
        if (!(c)) {                                                                           \
            fprintf(stderr, "fuzz_api_http: invariant failed: %s (line %d)\n", #c, __LINE__); \
            abort();                                                                          \
        }                                                                                     \
    } while (0)

namespace {

using namespace feeder::api;

// The fake with no memory across inputs: its DELETE /users/{name} would kill that user's token for every later
// input (the fake, like the core, refuses a removed user), which makes a crash depend on the inputs before it.
class StatelessFake : public testing::FakeService {
public:
    void remove_user(const std::string&, const Principal&) override {}
};

void check_problem(const Response& res, const json& p) {
    CHECK(p.is_object());
    CHECK(p.value("status", 0) == res.status);
    CHECK(p.contains("title") && p["title"].is_string());
    if (!p.contains("errors")) return;
    CHECK(p["errors"].is_array());
    for (const json& e : p["errors"]) {
        CHECK(e.is_object());
        if (e.contains("pointer")) {
            CHECK(e["pointer"].is_string());
            const std::string ptr = e["pointer"].get<std::string>();
            CHECK(ptr.empty() || ptr[0] == '/');
        } else {
            CHECK(e.contains("parameter") && e["parameter"].is_string());
        }
    }
}

std::string lower(std::string s) {
    for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return s;
}

void check_answer(const Response& res) {
    CHECK(res.status >= 100 && res.status < 500);
    CHECK(!res.content_type.empty() || res.status == 204);
    if (res.status == 401) CHECK(!res.header("WWW-Authenticate").empty());
    if (res.status == 405) CHECK(!res.header("Allow").empty());
    for (const auto& [name, value] : res.headers)  // no header splitting: the server copies these verbatim
        CHECK(name.find_first_of("\r\n") == std::string::npos && value.find_first_of("\r\n") == std::string::npos);
    const bool json_answer = res.content_type.find("json") != std::string::npos;
    if (json_answer && !res.body.empty()) {
        const json j = json::parse(res.body, nullptr, false);
        CHECK(!j.is_discarded());
        if (res.content_type.find("problem") != std::string::npos) check_problem(res, j);
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    // One Api for the whole run: its constructor parses the 140 KB openapi.json, which would be most of each run.
    static StatelessFake* fake = [] {
        spdlog::set_level(spdlog::level::off);  // the handler logs every refusal; the fuzzer needs none of it
        return new StatelessFake;
    }();
    static Api* api = [] {
        ApiOptions o;
        o.rate_per_s = 0;
        return new Api(*fake, o);
    }();
    fake->clear();  // the calls and audit rows it records would grow without bound

    const Request req = fuzz::parse_request(std::string(reinterpret_cast<const char*>(data), size));
    if (req.method == "GET" && lower(req.header("Upgrade")).find("websocket") != std::string::npos) {
        if (req.path != "/api/v1/stream") return 0;
        const Api::StreamAdmission a = api->admit_stream(req);
        if (a.who) {
            CHECK(!a.who->user.empty() && !a.token.empty());
            CHECK(fake->authenticate(a.token).has_value());
        } else {
            CHECK(a.refusal.status == 401);
            check_answer(a.refusal);
        }
        return 0;
    }
    check_answer(api->handle(req));

    // Metrics labels come from a closed set (issue 17, defect 3: a method per request once made a series each): the
    // request series stay within routes x methods x statuses however many inputs ran. Checked now and then: the
    // text is long.
    static std::size_t runs = 0;
    if (++runs % 4096 == 0) {
        const std::string text = api->metrics().text();
        std::size_t series = 0;
        for (std::size_t at = 0; (at = text.find("\nfeeder_http_requests_total{", at)) != std::string::npos; ++at)
            ++series;
        CHECK(series <= (Api::routes().size() + 1) * 10 * 20);
    }
    return 0;
}
