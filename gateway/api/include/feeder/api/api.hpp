// The API without sockets: a function from Request to Response over the Service port (route, auth, limits, errors).
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "feeder/api/http.hpp"
#include "feeder/api/metrics.hpp"
#include "feeder/api/service.hpp"

namespace feeder::api {

// What a route needs of the caller. Roles map onto these in permits().
enum class Permission {
    kPublic,   // no token: /healthz, /metrics, /api/v1/openapi.json
    kRead,     // any role
    kIngest,   // operator, admin, integration: POST /doses, /observations, /ponds/{pond}/samplings
    kOperate,  // operator, admin: operational writes
    kAdmin,    // admin: farm, ponds, dispensers, users, audit
};
const char* to_string(Permission p);
bool permits(Role role, Permission needed);

// One row of the route table, as the tests and the OpenAPI comparison see it.
struct RouteInfo {
    std::string method;  // "GET", "POST", "PUT", "PATCH", "DELETE"
    std::string path;    // template, e.g. "/api/v1/doses/{id}"
    Permission permission;
    std::vector<std::string> query;  // accepted query parameters; any other is a 400
    bool takes_body;                 // a JSON body is read (maybe optional)
};

struct ApiOptions {
    std::size_t body_limit = 64 * 1024;  // bytes; larger bodies are 413
    double rate_per_s = 20.0;            // token bucket per principal / remote address; <= 0 disables
    double rate_burst = 40.0;
    // Time source of the rate limiter and latency metrics; tests pin it.
    std::function<std::chrono::steady_clock::time_point()> clock;
};

class Api {
public:
    explicit Api(Service& service, ApiOptions options = {});
    ~Api();
    Api(const Api&) = delete;
    Api& operator=(const Api&) = delete;

    // Thread-safe: the server calls it from every io thread.
    Response handle(const Request& req);

    // The WebSocket upgrade of GET /api/v1/stream: who may connect, or the answer to send instead.
    struct StreamAdmission {
        std::optional<Principal> who;
        std::string token;  // the one `who` was authenticated by, for a re-check (see on_user_revoked)
        Response refusal;   // meaningful when !who
    };
    StreamAdmission admit_stream(const Request& req);
    // Service::stream_snapshot() as one serialised message each (an array is split, an object is one).
    std::vector<std::string> snapshot_messages();

    // Called with the user's name after DELETE /api/v1/users/{name} succeeded, so the server can end that
    // user's open streams at once (the REST routes refuse the token from then on by themselves). Set once,
    // by HttpServer; the callback runs on the thread that handled the DELETE.
    using RevokedFn = std::function<void(const std::string& user)>;
    void on_user_revoked(RevokedFn fn);

    Service& service() { return service_; }
    Metrics& metrics() { return metrics_; }
    const ApiOptions& options() const { return options_; }

    static const std::vector<RouteInfo>& routes();
    // The embedded gateway/api/openapi.json.
    static const std::string& openapi_text();
    // An application/problem+json answer (RFC 9457); `errors` is a list of {pointer|parameter, detail}.
    static Response problem(int status, const std::string& title, const std::string& detail,
                            const std::string& instance, const json& errors = nullptr);

private:
    struct Impl;
    Service& service_;
    ApiOptions options_;
    Metrics metrics_;
    std::unique_ptr<Impl> impl_;
};

}  // namespace feeder::api
