// libFuzzer target: the bytes a client sends on /api/v1/stream after the upgrade, read as the gateway's server reads
// them (Beast's websocket stream, server role, the session's read_message_max of 4096, async reads that discard).
//
// The gateway parses nothing a client sends on the stream: WebsocketSession::on_read (gateway/api/src/http_server.cpp)
// consumes and drops every message, so the client-frame handling that exists is Beast's frame parser (masking,
// fragmentation, control frames, close codes, UTF-8 of text frames) under the session's settings. This target runs
// that over an in-memory stream: accept a fixed upgrade request, then the input as the client's frames, then eof.
// The upgrade request itself (token, path) is fuzzed in fuzz_api_http through Api::admit_stream.
// Timeouts (stream_base::timeout::suggested) are left off: they act on the clock, not on the bytes, and their timers
// would keep the io_context running after the last read.
// Promises checked: no crash or sanitizer report; every message the server accepts is at most 4096 bytes (a client
// cannot make it hold more); the read loop ends (with an error: eof, a close or a protocol violation).
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include <functional>
#include <string>

#include <boost/asio/io_context.hpp>
#include <boost/beast/_experimental/test/stream.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#define CHECK(c)                                                                               \
    do {                                                                                       \
        if (!(c)) {                                                                            \
            fprintf(stderr, "fuzz_ws_frames: invariant failed: %s (line %d)\n", #c, __LINE__); \
            abort();                                                                           \
        }                                                                                      \
    } while (0)

namespace {

namespace net = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;

constexpr std::size_t kReadMessageMax = 4096;  // WebsocketSession::run's read_message_max

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    net::io_context ioc;
    beast::test::stream client(ioc);
    websocket::stream<beast::test::stream> ws(ioc);
    ws.next_layer().connect(client);

    // The handshake the browser dashboard makes (RFC 6455 4.1); Beast answers 101 into `client`.
    http::request<http::string_body> req{http::verb::get, "/api/v1/stream", 11};
    req.set(http::field::host, "gateway.local");
    req.set(http::field::upgrade, "websocket");
    req.set(http::field::connection, "Upgrade");
    req.set(http::field::sec_websocket_key, "dGhlIHNhbXBsZSBub25jZQ==");
    req.set(http::field::sec_websocket_version, "13");
    ws.set_option(websocket::stream_base::decorator(
        [](websocket::response_type& res) { res.set(http::field::server, "feeder-gateway"); }));
    ws.read_message_max(kReadMessageMax);
    beast::error_code ec;
    ws.accept(req, ec);
    CHECK(!ec);

    // The client's frames, then the client goes away: reads see eof once the bytes are used up.
    ws.next_layer().append(beast::string_view(reinterpret_cast<const char*>(data), size));
    ws.next_layer().close_remote();

    beast::flat_buffer buffer;
    std::size_t messages = 0;
    bool ended = false;
    std::function<void(beast::error_code, std::size_t)> on_read = [&](beast::error_code e, std::size_t) {
        if (e) {
            ended = true;
            return;
        }
        ++messages;
        CHECK(buffer.size() <= kReadMessageMax);
        CHECK(messages <= size);        // a message takes at least two bytes of input: the loop must end
        buffer.consume(buffer.size());  // as the session does: the stream is one-way
        ws.async_read(buffer, on_read);
    };
    ws.async_read(buffer, on_read);
    ioc.run();
    CHECK(ended);
    return 0;
}
