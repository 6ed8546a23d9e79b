// Plain-type HTTP/1.1 client of feederctl; only src/http_client.cpp includes Beast and Asio.
#pragma once

#include <chrono>
#include <functional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace feeder::ctl {

// Where the gateway is: parsed from --url (see url.hpp). http only: TLS, where wanted, is the
// job of a reverse proxy in front of the gateway.
struct Endpoint {
    std::string host;  // name or IP; an IPv6 literal without brackets
    std::string port = "80";
    std::string base_path;  // "" or "/prefix" (no trailing slash) when a proxy maps the API under a path
    std::string url;        // as the operator gave it, for messages

    // The Host header value (RFC 9110 7.2): brackets for IPv6, port left out when it is 80.
    std::string host_header() const;
    // "host:port", as named in connection errors.
    std::string authority() const;
};

using Headers = std::vector<std::pair<std::string, std::string>>;
// The first value of a header, names compared without case; "" when absent.
std::string header_value(const Headers& headers, const std::string& name);

struct HttpResult {
    int status = 0;
    std::string content_type;  // as sent, parameters included ("application/json; charset=utf-8")
    std::string body;
    Headers headers;
};

// No answer: name resolution, connection, send or receive failed, or the timeout passed.
// what() is a complete sentence for the operator, naming the address and the OS error.
class ConnectionError : public std::runtime_error {
public:
    // sent: the request may have reached the gateway (the failure came after it was written),
    // so a write may have been done; callers say so instead of suggesting a blind retry.
    ConnectionError(const std::string& message, bool sent) : std::runtime_error(message), sent_(sent) {}
    bool sent() const { return sent_; }

private:
    bool sent_;
};

// One request on a fresh connection (Connection: close). Sets Host, User-Agent and, when body is
// not empty and headers have none, Content-Type: application/json; headers are sent as given.
// The timeout bounds the whole exchange (resolve, connect, send, answer). Any HTTP status is a
// result; throws ConnectionError when there is no complete answer.
HttpResult request(const Endpoint& endpoint, const std::string& method, const std::string& target,
                   const std::string& body, const Headers& headers, std::chrono::milliseconds timeout);

// The same, as a replaceable function: the CLI takes one so that it can be tested without a network.
using Transport =
    std::function<HttpResult(const Endpoint&, const std::string& method, const std::string& target,
                             const std::string& body, const Headers& headers, std::chrono::milliseconds timeout)>;

}  // namespace feeder::ctl
