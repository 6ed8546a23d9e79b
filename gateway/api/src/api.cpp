// Api::handle: match the route, authenticate, rate-limit, authorise, check query and body, call the
// service, and turn every failure into problem+json; every write is audited and every answer counted.
#include "feeder/api/api.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <mutex>
#include <set>

#include <spdlog/spdlog.h>

#include "feeder/api/json_schema.hpp"
#include "feeder/api/rate_limit.hpp"
#include "routes.hpp"

namespace feeder::api {

namespace detail {
// Written at build time from gateway/api/openapi.json (cmake/embed.cmake).
extern const unsigned char kOpenApiJson[];
extern const std::size_t kOpenApiJsonSize;
}  // namespace detail

using detail::Body;
using detail::Ctx;
using detail::ParamError;
using detail::ParamKind;
using detail::Route;

const char* to_string(Permission p) {
    switch (p) {
        case Permission::kPublic: return "public";
        case Permission::kRead: return "read";
        case Permission::kIngest: return "ingest";
        case Permission::kOperate: return "operate";
        case Permission::kAdmin: return "admin";
    }
    return "admin";
}

bool permits(Role role, Permission needed) {
    switch (needed) {
        case Permission::kPublic:
        case Permission::kRead: return true;
        case Permission::kIngest: return role != Role::kViewer;
        case Permission::kOperate: return role == Role::kOperator || role == Role::kAdmin;
        case Permission::kAdmin: return role == Role::kAdmin;
    }
    return false;
}

namespace {

bool is_write(const std::string& method) { return method != "GET" && method != "HEAD" && method != "OPTIONS"; }

std::string slug(int status) {
    switch (status) {
        case 400: return "invalid-request";
        case 401: return "unauthorized";
        case 403: return "forbidden";
        case 404: return "not-found";
        case 405: return "method-not-allowed";
        case 409: return "conflict";
        case 413: return "body-too-large";
        case 415: return "unsupported-media-type";
        case 426: return "upgrade-required";
        case 429: return "too-many-requests";
        case 503: return "unavailable";
        default: return status >= 500 ? "internal-error" : "client-error";
    }
}

std::string lower(std::string s) {
    std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return s;
}

std::string media_type(const std::string& content_type) {
    std::string t = lower(content_type.substr(0, content_type.find(';')));
    const auto b = t.find_first_not_of(" \t"), e = t.find_last_not_of(" \t");
    return b == std::string::npos ? std::string() : t.substr(b, e - b + 1);
}

std::vector<std::string> split_path(const std::string& path) {
    std::vector<std::string> out;
    std::string p = path;
    if (p.size() > 1 && p.back() == '/') p.pop_back();  // "/api/v1/ponds/" is "/api/v1/ponds"
    std::size_t start = 1;
    while (start <= p.size()) {
        std::size_t end = p.find('/', start);
        if (end == std::string::npos) end = p.size();
        out.push_back(p.substr(start, end - start));
        start = end + 1;
    }
    return out;
}

// Path parameters of `r` for these raw segments, or nullopt when the route does not match.
std::optional<std::map<std::string, std::string>> match(const Route& r, const std::vector<std::string>& segs) {
    if (r.segments.size() != segs.size()) return std::nullopt;
    std::map<std::string, std::string> params;
    for (std::size_t i = 0; i < segs.size(); ++i) {
        auto decoded = percent_decode(segs[i]);
        if (!decoded) return std::nullopt;
        const std::string& t = r.segments[i];
        if (t.size() > 2 && t.front() == '{' && t.back() == '}') {
            if (decoded->empty()) return std::nullopt;
            params[t.substr(1, t.size() - 2)] = *decoded;
        } else if (t != *decoded) {
            return std::nullopt;
        }
    }
    return params;
}

// GET /healthz and GET /api/v1/healthz, the routes a load balancer or an orchestrator probes.
bool is_health_probe(const std::string& method, const std::vector<std::string>& segs) {
    static const std::vector<std::string> root{"healthz"}, v1{"api", "v1", "healthz"};
    return method == "GET" && (segs == root || segs == v1);
}

bool is_date(const std::string& s) {
    if (s.size() != 10 || s[4] != '-' || s[7] != '-') return false;
    for (std::size_t i : {0, 1, 2, 3, 5, 6, 8, 9})
        if (!std::isdigit(static_cast<unsigned char>(s[i]))) return false;
    const int m = std::stoi(s.substr(5, 2)), d = std::stoi(s.substr(8, 2));
    return m >= 1 && m <= 12 && d >= 1 && d <= 31;
}

bool is_date_time(const std::string& s) {
    if (s.size() < 20 || !is_date(s.substr(0, 10)) || (s[10] != 'T' && s[10] != 't')) return false;
    const std::string t = s.substr(11);
    if (t.size() < 9 || t[2] != ':' || t[5] != ':') return false;
    for (std::size_t i : {0, 1, 3, 4, 6, 7})
        if (!std::isdigit(static_cast<unsigned char>(t[i]))) return false;
    std::size_t i = 8;
    if (t[i] == '.') {
        ++i;
        const std::size_t digits = i;
        while (i < t.size() && std::isdigit(static_cast<unsigned char>(t[i]))) ++i;
        if (i == digits) return false;
    }
    const std::string zone = t.substr(i);
    if (zone == "Z" || zone == "z") return true;
    return zone.size() == 6 && (zone[0] == '+' || zone[0] == '-') && zone[3] == ':' &&
           std::isdigit(static_cast<unsigned char>(zone[1])) && std::isdigit(static_cast<unsigned char>(zone[2])) &&
           std::isdigit(static_cast<unsigned char>(zone[4])) && std::isdigit(static_cast<unsigned char>(zone[5]));
}

// Checks the query against the route's declared parameters and fills ctx.args and ctx.list.
void parse_query_params(const Route& r, const Request& req, Ctx& ctx) {
    for (const auto& [name, value] : req.query) {
        // a structured binding is not captured by a lambda before C++20: name it
        const std::string& key = name;
        auto spec = std::find_if(r.query.begin(), r.query.end(), [&](const detail::Param& p) { return p.name == key; });
        if (spec == r.query.end()) {
            std::string known;
            for (const auto& p : r.query) known += (known.empty() ? "" : ", ") + p.name;
            throw ParamError{name, "unknown query parameter '" + name + "'" +
                                       (known.empty() ? "; this route takes none" : "; accepted: " + known)};
        }
        if (ctx.args.count(name)) throw ParamError{name, name + " is given more than once"};
        switch (spec->kind) {
            case ParamKind::kLimit: {
                if (value.empty() || value.size() > 9 ||
                    value.find_first_not_of("0123456789", value[0] == '-' ? 1 : 0) != std::string::npos || value == "-")
                    throw ParamError{name, "limit must be an integer from 1 to 500, got '" + value + "'"};
                // Out-of-range limits are clamped (the port promises 1..500), not refused.
                const long n = std::stol(value);
                ctx.list.limit = static_cast<std::size_t>(std::clamp<long>(n, 1, 500));
                break;
            }
            case ParamKind::kCursor:
                if (value.empty() || value.size() > 512)
                    throw ParamError{name, "cursor must be a next_cursor of a previous page"};
                ctx.list.cursor = value;
                break;
            case ParamKind::kText:
                if (value.empty()) throw ParamError{name, name + " must not be empty"};
                break;
            case ParamKind::kDate:
                if (!is_date(value)) throw ParamError{name, name + " must be a date YYYY-MM-DD, got '" + value + "'"};
                break;
            case ParamKind::kDateOrTime:
                if (!is_date(value) && !is_date_time(value))
                    throw ParamError{name, name + " must be YYYY-MM-DD or an RFC 3339 time, got '" + value + "'"};
                break;
            case ParamKind::kBool:
                if (value != "true" && value != "false")
                    throw ParamError{name, name + " must be true or false, got '" + value + "'"};
                (name == "upcoming" ? ctx.list.upcoming : ctx.list.active) = value == "true";
                break;
            case ParamKind::kEnum:
                if (std::find(spec->values.begin(), spec->values.end(), value) == spec->values.end()) {
                    std::string list;
                    for (const auto& v : spec->values) list += (list.empty() ? "" : ", ") + v;
                    throw ParamError{name, name + " must be one of " + list + ", got '" + value + "'"};
                }
                break;
        }
        ctx.args[name] = value;
        if (name == "pond")
            ctx.list.pond = value;
        else if (name == "zone")
            ctx.list.zone = value;
        else if (name == "dispenser")
            ctx.list.dispenser = value;
        else if (name == "status")
            ctx.list.status = value;
        else if (name == "kind")
            ctx.list.kind = value;
        else if (name == "meal")
            ctx.list.meal = value;
        else if (name == "from")
            ctx.list.from = value;
        else if (name == "to")
            ctx.list.to = value;
    }
    for (const auto& p : r.query)
        if (p.required && !ctx.args.count(p.name)) throw ParamError{p.name, p.name + " is required"};
}

std::string summary_of(const Request& req, const Response& res) {
    if (res.status >= 400) {
        std::string s = "refused";
        try {
            const json p = json::parse(res.body);
            s += ": " + p.value("title", std::string()) + ": " + p.value("detail", std::string());
        } catch (const json::exception&) {}
        return s;
    }
    // A firmware image is bytes: the audit keeps what it became (the answer names the image), not the bytes.
    if (media_type(req.header("Content-Type")) == "application/octet-stream") {
        std::string s = std::to_string(req.body.size()) + " B uploaded";
        try {
            const json a = json::parse(res.body);
            s += ": image " + a.value("id", std::string()) + ", version " + a.value("version", std::string());
        } catch (const json::exception&) {}
        return s;
    }
    // A webhook's secret is write-only: it never reaches the audit (the body is re-serialised without it).
    if (req.body.find("\"secret\"") != std::string::npos) {
        try {
            json b = json::parse(req.body);
            if (b.is_object() && b.contains("secret")) b["secret"] = "(hidden)";
            std::string s = b.dump().substr(0, 200);
            return s;
        } catch (const json::exception&) {
            return "(a body with a secret, not shown)";
        }
    }
    // The raw body, not a re-serialisation: cheap and never recursive, whatever was sent.
    std::string s = req.body.substr(0, 200);
    if (req.body.size() > 200) s += "...";
    return s;
}

struct Refusal {
    Response response;
};

// Where a parse callback is in the text: one frame per open object or array, with the current key or index
// and, for objects, the keys seen so far.
struct BodyFrame {
    bool array;
    std::string key;
    std::size_t index = 0;
    std::set<std::string> keys;
};

// The RFC 6901 pointer of the value the frames point at.
std::string pointer_of(const std::vector<BodyFrame>& path) {
    std::string pointer;
    for (const BodyFrame& f : path) {
        std::string token = f.array ? std::to_string(f.index) : f.key;
        for (std::size_t at = 0; (at = token.find_first_of("~/", at)) != std::string::npos; at += 2)
            token.replace(at, 1, token[at] == '~' ? "~0" : "~1");  // RFC 6901 escapes
        pointer += "/" + token;
    }
    return pointer;
}

// How deep a body may nest: objects and arrays, the body itself being level 1. nlohmann copies, compares, dumps
// and merge-patches a value by recursing once per level, so 30,000 nested arrays in a farm patch's free-form
// feeding_table overflowed the stack (found by fuzz_api_http). The bodies the schemas describe nest a few levels,
// the whole farm config 6.
constexpr std::size_t kMaxBodyDepth = 32;

// Follows the parse events of json::parse(text, callback) in `path`; throws DuplicateKey at the first key an
// object has twice (`{"a":1,"\u0061":2}` included: keys are compared decoded), TooDeep at the first object or
// array deeper than kMaxBodyDepth.
struct DuplicateKey {
    std::string pointer, key;
};
struct TooDeep {
    std::string pointer;
};
bool follow(std::vector<BodyFrame>& path, json::parse_event_t event, json& parsed) {
    switch (event) {
        case json::parse_event_t::object_start:
        case json::parse_event_t::array_start:
            if (path.size() >= kMaxBodyDepth) throw TooDeep{pointer_of(path)};
            path.push_back({event == json::parse_event_t::array_start, {}, 0, {}});
            break;
        case json::parse_event_t::key:
            path.back().key = parsed.get<std::string>();
            if (!path.back().keys.insert(path.back().key).second) throw DuplicateKey{pointer_of(path), path.back().key};
            break;
        case json::parse_event_t::object_end:
        case json::parse_event_t::array_end:
            path.pop_back();
            if (!path.empty() && path.back().array) ++path.back().index;
            break;
        case json::parse_event_t::value:
            if (!path.empty() && path.back().array) ++path.back().index;
            break;
    }
    return true;
}

// A request body as JSON. nlohmann keeps the last of two equal keys silently, so {"target_g":5,"target_g":900}
// would reach the core as 900 while a log or a proxy that reads the first sees 5: a duplicate key is refused.
json parse_body(const std::string& text) {
    std::vector<BodyFrame> path;
    return json::parse(text, [&](int, json::parse_event_t event, json& parsed) { return follow(path, event, parsed); });
}

// The JSON pointer of the value at which json::parse(text) throws out_of_range (a number no double can
// hold), found by parsing again with a callback that follows the path; "" when it cannot be placed.
std::string pointer_of_overflow(const std::string& text) {
    std::vector<BodyFrame> path;
    try {
        (void)json::parse(text,
                          [&](int, json::parse_event_t event, json& parsed) { return follow(path, event, parsed); });
    } catch (const json::out_of_range&) {
        return pointer_of(path);
    } catch (const json::exception&) {
    } catch (const DuplicateKey&) {
    } catch (const TooDeep&) {}
    return {};
}

}  // namespace

struct Api::Impl {
    Impl(const ApiOptions& o) : limiter(o.rate_per_s, o.rate_burst) {}
    RateLimiter limiter;
    json openapi;
    std::map<std::pair<std::string, std::string>, const json*> body_schemas;  // (method, path) -> schema
    std::atomic<std::uint64_t> incidents{0};
    std::mutex revoked_mu;
    Api::RevokedFn revoked;  // guarded by revoked_mu

    enum class Auth { kNone, kValid, kInvalid };
};

Api::Api(Service& service, ApiOptions options)
    : service_(service), options_(std::move(options)), impl_(std::make_unique<Impl>(options_)) {
    if (!options_.clock) options_.clock = [] { return std::chrono::steady_clock::now(); };
    impl_->openapi = json::parse(openapi_text());
    for (const Route& r : detail::route_table()) {
        if (r.body == Body::kNone || r.body == Body::kOctets) continue;  // bytes: the service checks them
        auto path = impl_->openapi["paths"].find(r.path);
        if (path == impl_->openapi["paths"].end()) continue;
        auto op = path->find(lower(r.method));
        if (op == path->end() || !op->contains("requestBody")) continue;
        const json& content = (*op)["requestBody"]["content"];
        auto media = content.find("application/json");
        if (media == content.end()) media = content.begin();
        if (media != content.end() && media->contains("schema"))
            impl_->body_schemas[{r.method, r.path}] = &(*media)["schema"];
    }
}

Api::~Api() = default;

const std::vector<RouteInfo>& Api::routes() {
    static const std::vector<RouteInfo> infos = [] {
        std::vector<RouteInfo> out;
        for (const Route& r : detail::route_table()) {
            RouteInfo i{r.method, r.path, r.permission, {}, r.body != Body::kNone};
            for (const auto& p : r.query) i.query.push_back(p.name);
            out.push_back(std::move(i));
        }
        return out;
    }();
    return infos;
}

const std::string& Api::openapi_text() {
    static const std::string text(reinterpret_cast<const char*>(detail::kOpenApiJson), detail::kOpenApiJsonSize);
    return text;
}

Response Api::problem(int status, const std::string& title, const std::string& detail, const std::string& instance,
                      const json& errors) {
    json p = {{"type", "urn:feeder:problem:" + slug(status)},
              {"title", title},
              {"status", status},
              {"detail", detail},
              {"instance", instance}};
    if (errors.is_array() && !errors.empty()) p["errors"] = errors;
    Response r;
    r.status = status;
    r.content_type = "application/problem+json";
    r.body = p.dump(-1, ' ', false, json::error_handler_t::replace);
    return r;
}

Response Api::handle(const Request& req) {
    const auto t0 = options_.clock();
    std::string route_label = "unmatched";
    Principal who;  // anonymous until the token says otherwise
    bool limited = false;
    const std::string instance = req.path;
    auto refuse = [&](int status, const std::string& title, const std::string& detail, const json& errors = nullptr) {
        return Refusal{problem(status, title, detail, instance, errors)};
    };

    Response res;
    try {
        // 1. Who is calling (only when a token is offered: public routes need none).
        Impl::Auth auth = Impl::Auth::kNone;
        const std::string authz = req.header("Authorization");
        if (!authz.empty()) {
            auth = Impl::Auth::kInvalid;
            if (authz.size() > 7 && lower(authz.substr(0, 7)) == "bearer ") {
                std::string token = authz.substr(7);
                token.erase(0, token.find_first_not_of(' '));
                if (!token.empty())
                    if (auto p = service_.authenticate(token)) {
                        who = *p;
                        auth = Impl::Auth::kValid;
                    }
            }
        }

        // 2. Rate limit per principal, per address for everyone else (bad tokens included: no guessing spree).
        // Health probes are never limited and take no token: a load balancer or proxy probes from the
        // address a flood of failed logins may come from, and a 429 there would take the gateway out of service.
        const auto segs = split_path(req.path);
        const std::string key = auth == Impl::Auth::kValid ? "user:" + who.user : "addr:" + req.remote_addr;
        const bool exempt = is_health_probe(req.method, segs);
        if (auto wait = exempt ? std::nullopt : impl_->limiter.take(key, t0)) {
            limited = true;
            Response r = problem(429, "Too many requests",
                                 "rate limit of " + std::to_string(static_cast<int>(options_.rate_per_s)) +
                                     " requests/s exceeded; retry later",
                                 instance);
            r.headers.emplace("Retry-After", std::to_string(std::max(1, static_cast<int>(std::ceil(*wait)))));
            throw Refusal{r};
        }

        // 3. Route.
        const Route* route = nullptr;
        std::map<std::string, std::string> params;
        std::vector<std::string> allowed;
        for (const Route& r : detail::route_table()) {
            auto m = match(r, segs);
            if (!m) continue;
            if (r.method == req.method) {
                route = &r;
                params = std::move(*m);
                break;
            }
            if (std::find(allowed.begin(), allowed.end(), r.method) == allowed.end()) allowed.push_back(r.method);
        }
        if (!route && allowed.empty()) throw refuse(404, "Not found", "no such resource: " + req.path);
        if (!route) {
            std::string allow;
            for (const auto& m : allowed) allow += (allow.empty() ? "" : ", ") + m;
            Refusal r = refuse(405, "Method not allowed", req.method + " is not allowed here; allowed: " + allow);
            r.response.headers.emplace("Allow", allow);
            throw r;
        }
        route_label = route->path;

        // 4. Authorise.
        if (route->permission != Permission::kPublic) {
            if (auth != Impl::Auth::kValid) {
                const bool offered = auth == Impl::Auth::kInvalid;
                Refusal r = refuse(401, "Unauthorized",
                                   offered ? "the bearer token is not valid" : "this route needs a bearer token");
                r.response.headers.emplace("WWW-Authenticate", offered
                                                                   ? "Bearer realm=\"feeder\", error=\"invalid_token\""
                                                                   : "Bearer realm=\"feeder\"");
                throw r;
            }
            if (!permits(who.role, route->permission))
                throw refuse(403, "Forbidden",
                             std::string("role ") + to_string(who.role) + " may not " + req.method + " " + route->path +
                                 " (needs " + to_string(route->permission) + ")");
        }

        // 5. Query and body.
        Ctx ctx{service_, req, who, std::move(params), {}, {}, json::object()};
        parse_query_params(*route, req, ctx);
        if (route->body != Body::kNone) {
            if (req.body.size() > options_.body_limit)
                throw refuse(413, "Body too large",
                             "the body has " + std::to_string(req.body.size()) + " bytes; the limit is " +
                                 std::to_string(options_.body_limit));
            if (route->body == Body::kOctets) {
                const std::string mt = media_type(req.header("Content-Type"));
                if (mt != "application/octet-stream")
                    throw refuse(415, "Unsupported media type",
                                 "the body must be the file's bytes as application/octet-stream" +
                                     (mt.empty() ? std::string(", and no Content-Type was given") : ", not " + mt));
                if (req.body.empty())
                    throw refuse(400, "Invalid request", "the body is empty: send the image file's bytes",
                                 json::array({{{"pointer", ""}, {"detail", "send the image file's bytes"}}}));
            }
            const bool blank =
                route->body == Body::kOctets || req.body.find_first_not_of(" \t\r\n") == std::string::npos;
            if (blank && route->body == Body::kRequired)
                throw refuse(400, "Invalid request", "a JSON object body is required",
                             json::array({{{"pointer", ""}, {"detail", "a JSON object body is required"}}}));
            if (!blank) {
                const std::string mt = media_type(req.header("Content-Type"));
                const bool json_ok =
                    mt == "application/json" || (req.method == "PATCH" && mt == "application/merge-patch+json");
                if (!json_ok)
                    throw refuse(415, "Unsupported media type",
                                 "the body must be application/json" +
                                     std::string(req.method == "PATCH" ? " or application/merge-patch+json" : "") +
                                     (mt.empty() ? ", and no Content-Type was given" : ", not " + mt));
                try {
                    ctx.body = parse_body(req.body);
                } catch (const DuplicateKey& e) {
                    const std::string key = e.key.size() > 64 ? e.key.substr(0, 64) + "..." : e.key;
                    const std::string detail = "duplicate key '" + key + "': give each field once";
                    throw refuse(400, "Invalid request", e.pointer + " " + detail,
                                 json::array({{{"pointer", e.pointer}, {"detail", detail}}}));
                } catch (const TooDeep& e) {
                    const std::string detail =
                        "nests deeper than " + std::to_string(kMaxBodyDepth) + " levels of objects and arrays";
                    throw refuse(400, "Invalid request", e.pointer + " " + detail,
                                 json::array({{{"pointer", e.pointer}, {"detail", detail}}}));
                } catch (const json::parse_error& e) {
                    std::string msg = e.what();
                    if (auto at = msg.find("] "); at != std::string::npos) msg = msg.substr(at + 2);
                    const std::string detail =
                        "the body is not valid JSON (at byte " + std::to_string(e.byte) + "): " + msg;
                    throw refuse(400, "Invalid request", detail, json::array({{{"pointer", ""}, {"detail", detail}}}));
                } catch (const json::out_of_range& e) {
                    // Valid JSON, but a number beyond a double's range (nlohmann's out_of_range.406).
                    std::string number = e.what();
                    if (auto q = number.find('\''); q != std::string::npos)
                        number = number.substr(q + 1, number.rfind('\'') - q - 1);
                    if (number.size() > 40) number = number.substr(0, 40) + "...";
                    const std::string pointer = pointer_of_overflow(req.body);
                    const std::string detail =
                        "number " + number + " is too large: numbers must lie within +-1.7976931348623157e308";
                    throw refuse(400, "Invalid request", (pointer.empty() ? "body" : pointer) + " " + detail,
                                 json::array({{{"pointer", pointer}, {"detail", detail}}}));
                }
                if (!ctx.body.is_object())
                    throw refuse(400, "Invalid request", "the body must be a JSON object",
                                 json::array({{{"pointer", ""}, {"detail", "must be a JSON object"}}}));
            }
            if (auto s = impl_->body_schemas.find({route->method, route->path}); s != impl_->body_schemas.end()) {
                const auto errors = validate_schema(impl_->openapi, *s->second, ctx.body);
                if (!errors.empty()) {
                    json list = json::array();
                    for (const auto& e : errors) list.push_back({{"pointer", e.pointer}, {"detail", e.detail}});
                    const std::string first =
                        (errors[0].pointer.empty() ? "body" : errors[0].pointer) + " " + errors[0].detail;
                    throw refuse(
                        400, "Invalid request",
                        errors.size() == 1 ? first : first + " (and " + std::to_string(errors.size() - 1) + " more)",
                        list);
                }
            }
        }

        // 6. Answer.
        if (route->handler) {
            res = route->handler(ctx);
            if (route->method == "DELETE" && route->path == "/api/v1/users/{name}" && res.status == 204) {
                std::lock_guard<std::mutex> lock(impl_->revoked_mu);
                if (impl_->revoked) impl_->revoked(ctx.param("name"));
            }
        } else if (route->path == "/healthz" || route->path == "/api/v1/healthz") {
            const json h = service_.health();
            res = detail::json_response(h.value("status", "") == "ok" ? 200 : 503, h);
            res.headers.emplace("Cache-Control", "no-store");
        } else if (route->path == "/metrics") {
            res.content_type = "text/plain; version=0.0.4; charset=utf-8";
            res.body = service_.metrics_text();
            if (!res.body.empty() && res.body.back() != '\n') res.body += '\n';
            res.body += metrics_.text();
        } else if (route->path == "/api/v1/openapi.json") {
            res.content_type = "application/json";
            res.body = openapi_text();
        } else {  // /api/v1/stream without an upgrade
            Refusal r =
                refuse(426, "Upgrade required", "/api/v1/stream is a WebSocket; connect with Upgrade: websocket");
            r.response.headers.emplace("Upgrade", "websocket");
            throw r;
        }
    } catch (const Refusal& r) {
        res = r.response;
    } catch (const ParamError& e) {
        res = problem(400, "Invalid request", e.detail, instance,
                      json::array({{{"parameter", e.parameter}, {"detail", e.detail}}}));
    } catch (const ApiError& e) {
        json errors = nullptr;
        if (!e.field().empty() || e.status() == 400)
            errors = json::array({{{"pointer", e.field()}, {"detail", e.detail()}}});
        res = problem(e.status(), e.title(), e.detail(), instance, errors);
    } catch (const std::exception& e) {
        const auto n = ++impl_->incidents;
        spdlog::error("api: incident {}: {} {} by '{}': {}", n, req.method, req.path, who.user, e.what());
        res = problem(
            500, "Internal error",
            "the gateway could not answer this request; its log has the cause under incident " + std::to_string(n),
            instance);
    }

    // Refused writes are audited too, so the trail shows attempts; 429s are not (a flood would fill it).
    if (is_write(req.method) && !limited) {
        try {
            service_.audit(who, req.method, req.path, res.status, summary_of(req, res), req.remote_addr);
        } catch (const std::exception& e) {
            spdlog::error("api: audit of {} {} failed: {}", req.method, req.path, e.what());
        }
    }
    const double seconds = std::chrono::duration<double>(options_.clock() - t0).count();
    metrics_.observe(route_label, req.method, res.status, seconds);
    return res;
}

void Api::on_user_revoked(RevokedFn fn) {
    std::lock_guard<std::mutex> lock(impl_->revoked_mu);
    impl_->revoked = std::move(fn);
}

Api::StreamAdmission Api::admit_stream(const Request& req) {
    StreamAdmission out;
    std::string token;
    if (auto it = req.query.find("access_token"); it != req.query.end()) {
        token = it->second;
    } else {
        const std::string authz = req.header("Authorization");
        if (authz.size() > 7 && lower(authz.substr(0, 7)) == "bearer ") token = authz.substr(7);
    }
    const auto t0 = options_.clock();
    std::optional<Principal> who;
    try {
        if (!token.empty()) who = service_.authenticate(token);
    } catch (const std::exception& e) {
        spdlog::error("api: stream authentication failed: {}", e.what());
        out.refusal = problem(500, "Internal error", "authentication is not available", req.path);
        return out;
    }
    const std::string key = who ? "user:" + who->user : "addr:" + req.remote_addr;
    if (auto wait = impl_->limiter.take(key, t0)) {
        out.refusal = problem(429, "Too many requests", "rate limit exceeded; retry later", req.path);
        out.refusal.headers.emplace("Retry-After", std::to_string(std::max(1, static_cast<int>(std::ceil(*wait)))));
    } else if (!who) {
        out.refusal = problem(
            401, "Unauthorized",
            token.empty() ? "the stream needs ?access_token= or a bearer token" : "the token is not valid", req.path);
        out.refusal.headers.emplace("WWW-Authenticate", "Bearer realm=\"feeder\"");
    } else {
        out.who = who;
        out.token = token;
    }
    metrics_.observe("/api/v1/stream", "GET", out.who ? 101 : out.refusal.status,
                     std::chrono::duration<double>(options_.clock() - t0).count());
    return out;
}

std::vector<std::string> Api::snapshot_messages() {
    std::vector<std::string> out;
    const json snap = service_.stream_snapshot();
    if (snap.is_array()) {
        for (const auto& m : snap) out.push_back(m.dump(-1, ' ', false, json::error_handler_t::replace));
    } else if (!snap.is_null()) {
        out.push_back(snap.dump(-1, ' ', false, json::error_handler_t::replace));
    }
    return out;
}

}  // namespace feeder::api
