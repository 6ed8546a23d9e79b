// Synchronous HTTP/1.1 on Boost.Beast with one deadline per exchange; the only Beast/Asio TU of feederctl.
#include "feeder/ctl/http_client.hpp"

#include <algorithm>
#include <cctype>
#include <cstdint>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>

namespace feeder::ctl {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using tcp = asio::ip::tcp;

namespace {

// A CSV export of a season is a few MB; Beast's default (8 MB) would cut a long one off.
constexpr std::uint64_t kBodyLimit = 1ull << 30;

bool iequals(const std::string& a, const std::string& b) {
    return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
               return std::tolower(static_cast<unsigned char>(x)) == std::tolower(static_cast<unsigned char>(y));
           });
}

std::string seconds_text(std::chrono::milliseconds t) {
    const auto ms = t.count();
    if (ms % 1000 == 0) return std::to_string(ms / 1000) + " s";
    return std::to_string(ms / 1000) + "." + std::to_string((ms % 1000) / 100) + " s";
}

}  // namespace

std::string Endpoint::authority() const {
    const bool v6 = host.find(':') != std::string::npos;
    return (v6 ? "[" + host + "]" : host) + ":" + port;
}

std::string Endpoint::host_header() const {
    const bool v6 = host.find(':') != std::string::npos;
    const std::string h = v6 ? "[" + host + "]" : host;
    return port == "80" ? h : h + ":" + port;
}

std::string header_value(const Headers& headers, const std::string& name) {
    for (const auto& [k, v] : headers)
        if (iequals(k, name)) return v;
    return {};
}

HttpResult request(const Endpoint& endpoint, const std::string& method, const std::string& target,
                   const std::string& body, const Headers& headers, std::chrono::milliseconds timeout) {
    const http::verb verb = http::string_to_verb(method);
    if (verb == http::verb::unknown) throw std::invalid_argument("unknown HTTP method " + method);

    http::request<http::string_body> req{verb, target, 11};
    req.set(http::field::host, endpoint.host_header());
    req.set(http::field::user_agent, "feederctl/1");
    for (const auto& [k, v] : headers) req.set(k, v);
    if (!body.empty() && header_value(headers, "Content-Type").empty())
        req.set(http::field::content_type, "application/json");
    req.body() = body;
    req.keep_alive(false);
    req.prepare_payload();

    asio::io_context ioc;
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    const std::string where = endpoint.authority();

    // getaddrinfo cannot be cancelled, so name resolution is outside the deadline; on the farm
    // LAN --url is mostly an IP address, which resolves without a query.
    beast::error_code ec;
    tcp::resolver resolver(ioc);
    const auto addresses = resolver.resolve(endpoint.host, endpoint.port, ec);
    if (ec) throw ConnectionError("cannot resolve " + endpoint.host + ": " + ec.message() + " (--url)", false);

    // Beast's timeouts work on asynchronous operations only: each step is started and then run
    // to completion on this thread, which keeps the call synchronous for the caller.
    beast::tcp_stream stream(ioc);
    auto run = [&] {
        ioc.restart();
        ioc.run();
    };

    stream.expires_at(deadline);
    stream.async_connect(addresses, [&](beast::error_code e, const tcp::endpoint&) { ec = e; });
    run();
    if (ec == beast::error::timeout)
        throw ConnectionError("cannot connect to " + where + ": no answer within " + seconds_text(timeout) +
                                  " (--timeout) — is the address right? (--url)",
                              false);
    if (ec)
        throw ConnectionError(
            "cannot connect to " + where + ": " + ec.message() + " — is feeder-gateway running? (--url)", false);

    stream.expires_at(deadline);
    http::async_write(stream, req, [&](beast::error_code e, std::size_t) { ec = e; });
    run();
    if (ec)
        throw ConnectionError("connection to " + where + " failed while sending the request: " +
                                  (ec == beast::error::timeout ? "timed out (--timeout)" : ec.message()),
                              false);

    beast::flat_buffer buffer;
    http::response_parser<http::string_body> parser;
    parser.body_limit(kBodyLimit);
    stream.expires_at(deadline);
    http::async_read(stream, buffer, parser, [&](beast::error_code e, std::size_t) { ec = e; });
    run();
    if (ec == beast::error::timeout)
        throw ConnectionError(
            "no answer from " + where + " within " + seconds_text(timeout) + " (--timeout); the request was sent",
            true);
    if (ec)
        throw ConnectionError("connection to " + where + " broken before the whole answer came: " + ec.message() +
                                  "; the request was sent",
                              true);

    beast::error_code ignored;
    stream.socket().shutdown(tcp::socket::shutdown_both, ignored);

    auto& msg = parser.get();
    HttpResult result;
    result.status = static_cast<int>(msg.result_int());
    result.content_type = std::string(msg[http::field::content_type]);
    for (const auto& field : msg)
        result.headers.emplace_back(std::string(field.name_string()), std::string(field.value()));
    result.body = std::move(msg.body());
    return result;
}

}  // namespace feeder::ctl
