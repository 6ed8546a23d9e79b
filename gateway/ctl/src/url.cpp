// --url parsing and percent-encoding of request targets.
#include "feeder/ctl/url.hpp"

#include "feeder/api/http.hpp"

#include <algorithm>
#include <cctype>

namespace feeder::ctl {

namespace {

std::string lower(std::string s) {
    std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return s;
}

bool ends_with(const std::string& s, const std::string& tail) {
    return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

}  // namespace

Endpoint parse_endpoint(const std::string& url) {
    auto bad = [&](const std::string& why) { return UsageError("bad --url '" + url + "': " + why); };
    std::string rest;
    const auto scheme_end = url.find("://");
    if (scheme_end == std::string::npos) {
        rest = url;  // "10.0.0.5:8080" is what operators type; http is the only choice anyway
    } else {
        const std::string scheme = lower(url.substr(0, scheme_end));
        if (scheme == "https")
            throw bad(
                "https is not supported: feederctl speaks plain http to the gateway on the farm LAN, "
                "TLS is expected from a reverse proxy in front of it; give an http:// address");
        if (scheme != "http") throw bad("only http:// addresses are supported");
        rest = url.substr(scheme_end + 3);
    }
    if (rest.find_first_of("?#") != std::string::npos) throw bad("a query or fragment has no meaning here");

    const auto slash = rest.find('/');
    std::string authority = rest.substr(0, slash);
    std::string path = slash == std::string::npos ? "" : rest.substr(slash);
    if (authority.find('@') != std::string::npos)
        throw bad("credentials in the URL are not used; give the token with --token-file or $FEEDER_TOKEN");

    Endpoint ep;
    ep.url = url;
    std::string port;
    if (!authority.empty() && authority.front() == '[') {
        const auto close = authority.find(']');
        if (close == std::string::npos) throw bad("unclosed '[' in an IPv6 address");
        ep.host = authority.substr(1, close - 1);
        const std::string after = authority.substr(close + 1);
        if (!after.empty()) {
            if (after.front() != ':') throw bad("expected ':port' after the IPv6 address");
            port = after.substr(1);
        }
    } else {
        const auto colon = authority.find(':');
        ep.host = authority.substr(0, colon);
        if (colon != std::string::npos) port = authority.substr(colon + 1);
    }
    if (ep.host.empty()) throw bad("no host");
    if (!port.empty()) {
        if (port.size() > 5 ||
            !std::all_of(port.begin(), port.end(), [](unsigned char c) { return std::isdigit(c); }) ||
            std::stoi(port) < 1 || std::stoi(port) > 65535)
            throw bad("the port must be a number from 1 to 65535");
        ep.port = std::to_string(std::stoi(port));
    }

    while (!path.empty() && path.back() == '/') path.pop_back();
    // Someone who pastes the API's own base must not get /api/v1/api/v1/...
    if (ends_with(path, "/api/v1")) path.resize(path.size() - 7);
    ep.base_path = path;
    return ep;
}

// RFC 3986 unreserved characters kept, everything else %XX: the very encoding the gateway's
// router decodes (feeder::api), not a second copy of it.
std::string percent_encode(const std::string& s) { return api::percent_encode(s); }

Target& Target::param(const std::string& name, const std::optional<std::string>& value) {
    if (!value) return *this;
    s_ += has_query_ ? '&' : '?';
    has_query_ = true;
    s_ += percent_encode(name) + "=" + percent_encode(*value);
    return *this;
}

std::string segment(const std::string& id) { return "/" + percent_encode(id); }

}  // namespace feeder::ctl
