// Plain HTTP request/response types: what the handlers see, so that only the server TU includes Beast.
#pragma once

#include <map>
#include <memory>
#include <optional>
#include <string>

namespace feeder::api {

// Header names compare without case (RFC 9110 5.1).
struct CaseInsensitiveLess {
    bool operator()(const std::string& a, const std::string& b) const;
};
using Headers = std::multimap<std::string, std::string, CaseInsensitiveLess>;
using Query = std::multimap<std::string, std::string>;

struct Request {
    std::string method;  // "GET", "POST", ...
    std::string target;  // as received: path and query, still percent-encoded
    std::string path;    // target up to '?', still percent-encoded (segments are decoded by the router)
    Query query;         // decoded names and values ('+' is a space)
    Headers headers;
    std::string body;
    std::string remote_addr;  // peer IP, the rate-limit key of anonymous callers

    // The first value of a header, or "" when absent.
    std::string header(const std::string& name) const;

    // A request with path and query split out of the target.
    static Request make(std::string method, std::string target, std::string body = {}, Headers headers = {},
                        std::string remote_addr = "127.0.0.1");
};

struct Response {
    int status = 200;
    std::string content_type = "application/json";
    Headers headers;
    std::string body;
    // Set instead of body for an answer whose bytes are kept and shared (a cached list): sent as they are,
    // not copied per request.
    std::shared_ptr<const std::string> shared_body;

    std::string header(const std::string& name) const;
    const std::string& payload() const { return shared_body ? *shared_body : body; }
};

// Whether an If-None-Match header names this strong ETag (or is "*"); weak tags compare by their opaque part.
bool etag_matches(const std::string& if_none_match, const std::string& etag);

// Percent-decoding of one path segment or query component; nullopt for a malformed escape.
std::optional<std::string> percent_decode(const std::string& s, bool plus_is_space = false);
// Percent-encoding of a query value (RFC 3986 unreserved characters stay).
std::string percent_encode(const std::string& s);
// Splits "a=1&b=x%20y" into decoded pairs; malformed escapes are kept verbatim.
Query parse_query(const std::string& query);

// Standard reason phrase of a status code ("Not Found").
const char* reason_phrase(int status);

}  // namespace feeder::api
