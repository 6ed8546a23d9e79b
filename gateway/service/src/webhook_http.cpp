// The webhook sender's HTTP/1.1 POST over Boost.Beast: the only translation unit of the sender that includes Beast.
#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>

#include <chrono>

#include "feeder/service/webhooks.hpp"

namespace feeder::service {

namespace beast = boost::beast;
namespace http = beast::http;
namespace asio = boost::asio;

// Asynchronous operations on a private io_context run to completion here: the tcp_stream's expiry
// bounds connect, write and read together (a blocking socket would have no such limit).
WebhookHttpResult webhook_http_post(const farm::HttpUrl& url, const WebhookHeaders& headers, const std::string& body,
                                    std::int64_t timeout_ms) {
    WebhookHttpResult out;
    asio::io_context io;
    asio::ip::tcp::resolver resolver(io);
    beast::tcp_stream stream(io);
    http::request<http::string_body> req{http::verb::post, url.target, 11};
    req.set(http::field::host, url.host + (url.port == 80 ? "" : ":" + std::to_string(url.port)));
    req.set(http::field::connection, "close");
    for (const auto& [k, v] : headers) req.set(k, v);
    req.body() = body;
    req.prepare_payload();
    beast::flat_buffer buffer;
    http::response_parser<http::string_body> parser;
    parser.body_limit(64 * 1024);  // the answer is not read for anything but its status
    const auto fail = [&](const std::string& what, beast::error_code ec) { out.error = what + ": " + ec.message(); };
    stream.expires_after(std::chrono::milliseconds(timeout_ms));
    resolver.async_resolve(url.host, std::to_string(url.port), [&](beast::error_code ec, auto results) {
        if (ec) return fail("resolve " + url.host, ec);
        stream.async_connect(results, [&](beast::error_code ec2, const auto&) {
            if (ec2) return fail("connect", ec2);
            http::async_write(stream, req, [&](beast::error_code ec3, std::size_t) {
                if (ec3) return fail("send", ec3);
                http::async_read(stream, buffer, parser, [&](beast::error_code ec4, std::size_t) {
                    if (ec4) return fail("answer", ec4);
                    out.status = static_cast<int>(parser.get().result_int());
                    beast::error_code ignored;
                    stream.socket().shutdown(asio::ip::tcp::socket::shutdown_both, ignored);
                });
            });
        });
    });
    // the stream's expiry does not cover a name look-up: the whole exchange gets a bound of its own
    io.run_for(std::chrono::milliseconds(timeout_ms + 1000));
    if (!io.stopped()) {
        io.stop();
        out.status.reset();
        out.error = "no answer within " + std::to_string(timeout_ms) + " ms";
    }
    if (!out.status && out.error.empty()) out.error = "no answer";
    return out;
}

}  // namespace feeder::service
