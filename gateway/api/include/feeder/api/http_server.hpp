// The HTTP/WebSocket server on Boost.Beast: sockets only; every answer comes from Api (or StaticFiles).
// Beast stays inside src/http_server.cpp: this header forward-declares the io_context and is cheap to include.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

namespace boost::asio {
class io_context;
}

namespace feeder::api {

class Api;

struct ServerOptions {
    std::string address = "0.0.0.0";
    std::uint16_t port = 8080;                       // 0 = an ephemeral port; HttpServer::port() says which
    std::string web_root;                            // built dashboard; "" = no static files
    std::chrono::milliseconds read_timeout{30'000};  // per request (headers and body) and idle keep-alive
    bool keep_alive = true;
    std::size_t body_limit = 64 * 1024;  // bytes; larger is 413 before the body is read
    // The stream's messages are sent in batches (openapi.json StreamFrame): those of one window, a unit's or a
    // dose's newest state once, every other message in order; each batch serialised once for all clients.
    std::chrono::milliseconds ws_batch_window{20};
    // A /stream client is dropped when more batches than this are queued for it (beyond its snapshot; at the
    // default window, 256 batches are about 5 s behind), or more bytes than ws_queue_bytes ...
    std::size_t ws_queue_limit = 256;
    std::size_t ws_queue_bytes = 32u * 1024 * 1024;
    std::chrono::milliseconds ws_stall_limit{10'000};  // ... or when one write to it has not gone out this long
    std::chrono::milliseconds ws_drop_grace{5'000};    // wait for the close handshake of a dropped client
};

// Construct after the Api and the io_context, destroy before them (sessions refer to both). The
// constructor binds and listens (throws std::system_error when it cannot), installs the stream callback
// with Service::set_stream, and queues the first accept: the caller then runs the io_context on as many
// threads as it likes. Each connection has its own strand.
class HttpServer {
public:
    HttpServer(boost::asio::io_context& ioc, Api& api, ServerOptions options);
    ~HttpServer();
    HttpServer(const HttpServer&) = delete;
    HttpServer& operator=(const HttpServer&) = delete;

    std::uint16_t port() const;  // the bound port
    // Stops accepting and closes every connection (WebSocket clients get "going away"); run() then returns.
    void stop();
    // Sends a message to every /stream client; what the stream callback does. Any thread.
    void broadcast(const nlohmann::json& message);
    std::size_t stream_clients() const;

private:
    struct Impl;
    std::shared_ptr<Impl> impl_;
};

}  // namespace feeder::api
