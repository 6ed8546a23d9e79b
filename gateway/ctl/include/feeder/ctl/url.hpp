// --url parsing and request-target building (percent-encoded path segments and query values).
#pragma once

#include <optional>
#include <stdexcept>
#include <string>

#include "feeder/ctl/http_client.hpp"

namespace feeder::ctl {

// A mistake on the command line or in the environment: exit code 1, message without "feederctl: ".
class UsageError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

// "http://host[:port][/prefix]"; throws UsageError for anything else, https:// included
// (the message says TLS belongs to a reverse proxy).
Endpoint parse_endpoint(const std::string& url);

// RFC 3986 percent-encoding: unreserved characters stay, every other byte becomes %XX.
std::string percent_encode(const std::string& s);

// "/doses" + "?pond=p%201&limit=50": parameters are added only when they have a value, in the
// order given, so that requests (and tests of them) are deterministic.
class Target {
public:
    explicit Target(std::string path) : s_(std::move(path)) {}
    Target& param(const std::string& name, const std::optional<std::string>& value);
    Target& param(const std::string& name, const std::string& value) { return param(name, std::optional(value)); }
    Target& param(const std::string& name, const char* value) { return param(name, std::string(value)); }
    const std::string& str() const { return s_; }

private:
    std::string s_;
    bool has_query_ = false;
};

// "/ponds/" + percent_encode(id): ids are operator input and may hold '/', '?', spaces.
std::string segment(const std::string& id);

}  // namespace feeder::ctl
