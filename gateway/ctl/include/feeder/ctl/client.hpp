// The REST API as feederctl sees it: /api/v1 paths, bearer token, JSON in and out, list paging.
#pragma once

#include <chrono>
#include <cstddef>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "feeder/ctl/http_client.hpp"
#include "feeder/ctl/url.hpp"

namespace feeder::ctl {

using json = nlohmann::json;

// Every route of the API is under this prefix (after the --url path, if any).
inline constexpr const char* kApiPrefix = "/api/v1";

// A non-2xx answer; rendered by render_problem, exit code by exit_code_for_status.
class HttpFailure : public std::runtime_error {
public:
    explicit HttpFailure(HttpResult r)
        : std::runtime_error("HTTP " + std::to_string(r.status)), result_(std::move(r)) {}
    const HttpResult& result() const { return result_; }

private:
    HttpResult result_;
};

// A 2xx answer feederctl cannot read (not JSON, not the documented shape): exit code 3.
class BadAnswer : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

struct ClientOptions {
    Endpoint endpoint;
    std::string token;  // "" = anonymous (no Authorization header)
    std::chrono::milliseconds timeout{10000};
};

class ApiClient {
public:
    ApiClient(ClientOptions options, Transport transport)
        : options_(std::move(options)), transport_(std::move(transport)) {}

    // One call: target is the part after /api/v1 ("/doses?pond=p1"). body "" = none.
    // Returns a 2xx answer; throws HttpFailure for any other status, ConnectionError for none.
    HttpResult call(const std::string& method, const std::string& target, const std::string& body = {},
                    const std::string& accept = "application/json") const;

    json get(const Target& target) const;
    json post(const std::string& path, const json& body) const;
    json post(const std::string& path) const;  // no body

    // Follows next_cursor until max_items items are collected or the list ends, asking each page
    // for at most page_max (the API's own ceiling is 500), or, with page_max 0, sending no limit
    // (for /ponds and /dispensers, documented as plain lists). Takes both a list answer
    // {items, next_cursor} and a bare array. Returns a JSON array.
    json list(const Target& filters, std::size_t max_items, std::size_t page_max = 500) const;

    const ClientOptions& options() const { return options_; }

private:
    json parse(const HttpResult& r, const std::string& target) const;

    ClientOptions options_;
    Transport transport_;
};

}  // namespace feeder::ctl
