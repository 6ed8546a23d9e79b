// HttpServer over real sockets on 127.0.0.1: HTTP requests, static files and traversal, the WebSocket
// stream (snapshot, broadcast, slow-client drop). The only test TU with Beast; the client runs its own
// io_context with deadlines so a broken server fails a test instead of hanging it.
#include <gtest/gtest.h>

#include <deque>
#include <map>
#include <thread>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include "fake_service.hpp"
#include "feeder/api/api.hpp"
#include "feeder/api/http_server.hpp"
#include "web_root.hpp"

namespace feeder::api {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using namespace std::chrono_literals;
using testing::FakeService;

// Runs `start(handler)` on the client io_context until the handler ran or 10 s passed.
template <class Start>
beast::error_code await(net::io_context& ioc, Start&& start, std::chrono::milliseconds limit = 10s) {
    auto result = std::make_shared<std::optional<beast::error_code>>();
    start([result](beast::error_code ec, auto&&...) { *result = ec; });
    ioc.restart();
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (!*result && std::chrono::steady_clock::now() < deadline) ioc.run_one_for(50ms);
    return result->value_or(beast::error::timeout);
}

bool eventually(const std::function<bool()>& f, std::chrono::milliseconds limit = 10s) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < deadline) {
        if (f()) return true;
        std::this_thread::sleep_for(10ms);
    }
    return f();
}

class ServerTest : public ::testing::Test {
protected:
    void start(ServerOptions o = {}) {
        o.address = "127.0.0.1";
        o.port = 0;
        o.web_root = web.root().string();
        server = std::make_unique<HttpServer>(ioc, api, o);
        for (int i = 0; i < 2; ++i) threads.emplace_back([this] { ioc.run(); });
    }
    void TearDown() override {
        if (server) server->stop();
        for (auto& t : threads) t.join();
        server.reset();
    }

    struct Reply {
        int status = 0;
        std::string body, content_type;
        http::response<http::string_body> raw;
    };

    // One request on a connection of its own (or on `stream` when given).
    Reply request(http::verb method, const std::string& target, const std::string& body = {},
                  const char* token = FakeService::kViewer, beast::tcp_stream* stream = nullptr) {
        std::unique_ptr<beast::tcp_stream> own;
        if (!stream) {
            own = std::make_unique<beast::tcp_stream>(client);
            EXPECT_FALSE(connect(*own));
            stream = own.get();
        }
        http::request<http::string_body> req{method, target, 11};
        req.set(http::field::host, "127.0.0.1");
        if (token) req.set(http::field::authorization, std::string("Bearer ") + token);
        if (!body.empty()) req.set(http::field::content_type, "application/json");
        req.body() = body;
        req.prepare_payload();
        Reply out;
        beast::flat_buffer buffer;
        stream->expires_after(10s);
        EXPECT_FALSE(await(client, [&](auto h) { http::async_write(*stream, req, h); }));
        const auto ec = await(client, [&](auto h) { http::async_read(*stream, buffer, out.raw, h); });
        EXPECT_FALSE(ec) << ec.message();
        out.status = static_cast<int>(out.raw.result_int());
        out.body = out.raw.body();
        out.content_type = std::string(out.raw[http::field::content_type]);
        return out;
    }

    beast::error_code connect(beast::tcp_stream& s) {
        s.expires_after(10s);
        return await(client, [&](auto h) {
            s.async_connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), server->port()), h);
        });
    }

    using Ws = websocket::stream<beast::tcp_stream>;
    std::unique_ptr<Ws> open_stream(const std::string& target, beast::error_code& ec,
                                    http::response<http::string_body>* res = nullptr) {
        auto ws = std::make_unique<Ws>(client);
        ec = connect(beast::get_lowest_layer(*ws));
        if (ec) return ws;
        beast::get_lowest_layer(*ws).expires_never();
        ws->set_option(websocket::stream_base::timeout::suggested(beast::role_type::client));
        websocket::response_type r;
        ec = await(client, [&](auto h) { ws->async_handshake(r, "127.0.0.1", target, h); });
        if (res) {
            res->result(r.result());
            res->body() = r.body();
        }
        return ws;
    }

    std::string read_text(Ws& ws, beast::error_code& ec, std::chrono::milliseconds limit = 10s) {
        beast::flat_buffer b;
        ec = await(
            client, [&](auto h) { ws.async_read(b, h); }, limit);
        return beast::buffers_to_string(b.data());
    }

    // One frame's messages (openapi.json StreamFrame: a batch since v2); `snapshot` says whether it was the
    // snapshot. Checks the frame's shape.
    std::vector<json> read_frame(Ws& ws, beast::error_code& ec, bool* snapshot = nullptr,
                                 std::chrono::milliseconds limit = 10s) {
        const std::string text = read_text(ws, ec, limit);
        if (ec) return {};
        const json f = json::parse(text);
        EXPECT_EQ(f.value("type", ""), "batch") << text.substr(0, 200);
        EXPECT_EQ(f.value("v", 0), 2);
        EXPECT_TRUE(f.contains("snapshot") && f["snapshot"].is_boolean());
        if (snapshot) *snapshot = f.value("snapshot", false);
        std::vector<json> out;
        for (const auto& m : f.value("messages", json::array())) out.push_back(m);
        EXPECT_FALSE(out.empty()) << "a frame is sent only with something in it";
        return out;
    }
    // The stream's next message, frame after frame (`q` keeps the rest of a frame).
    json next_message(Ws& ws, std::deque<json>& q, beast::error_code& ec, std::chrono::milliseconds limit = 10s) {
        while (q.empty()) {
            const auto ms = read_frame(ws, ec, nullptr, limit);
            if (ec) return json();
            q.insert(q.end(), ms.begin(), ms.end());
        }
        json m = std::move(q.front());
        q.pop_front();
        return m;
    }
    // Reads the snapshot frame and checks it is one.
    void read_snapshot(Ws& ws, beast::error_code& ec) {
        bool snap = false;
        const auto ms = read_frame(ws, ec, &snap);
        EXPECT_TRUE(snap) << "the first frame is the snapshot";
        EXPECT_EQ(ms.size(), 2u) << "the fake's snapshot: a unit_state and a pond";
    }

    testing::WebRoot web;
    FakeService fake;
    Api api{fake};
    net::io_context ioc;
    net::io_context client;
    std::unique_ptr<HttpServer> server;
    std::vector<std::thread> threads;
};

TEST_F(ServerTest, AnswersHttpThroughTheApi) {
    start();
    ASSERT_NE(server->port(), 0);
    Reply r = request(http::verb::get, "/api/v1/farm");
    EXPECT_EQ(r.status, 200);
    EXPECT_EQ(r.content_type, "application/json");
    EXPECT_EQ(json::parse(r.body)["name"], "Farm");
    EXPECT_EQ(r.raw[http::field::server], "feeder-gateway");
    r = request(http::verb::get, "/healthz", {}, nullptr);
    EXPECT_EQ(r.status, 200);
    r = request(http::verb::get, "/api/v1/farm", {}, nullptr);
    EXPECT_EQ(r.status, 401);
    EXPECT_EQ(r.content_type, "application/problem+json");
    r = request(http::verb::post, "/api/v1/doses", R"({"dispenser":"d1","target_g":5})", FakeService::kOperator);
    EXPECT_EQ(r.status, 201);
    EXPECT_EQ(r.raw[http::field::location], "/api/v1/doses/7");
    r = request(http::verb::get, "/api/v1/nothing");
    EXPECT_EQ(r.status, 404);
    // The remote address reaches the Api (the rate-limit key of anonymous callers).
    EXPECT_GE(fake.authentications(), 3);
}

TEST_F(ServerTest, KeepAliveServesSeveralRequestsOnOneConnection) {
    start();
    beast::tcp_stream s(client);
    ASSERT_FALSE(connect(s));
    for (int i = 0; i < 3; ++i) {
        const Reply r = request(http::verb::get, "/api/v1/ponds/p1", {}, FakeService::kViewer, &s);
        EXPECT_EQ(r.status, 200);
        EXPECT_TRUE(r.raw.keep_alive());
    }
}

TEST_F(ServerTest, BodyOverTheLimitIs413BeforeItIsRead) {
    ServerOptions o;
    o.body_limit = 1024;
    start(o);
    const Reply r = request(http::verb::post, "/api/v1/stop-all", R"({"reason":")" + std::string(4096, 'x') + "\"}",
                            FakeService::kOperator);
    EXPECT_EQ(r.status, 413);
    EXPECT_EQ(r.content_type, "application/problem+json");
    EXPECT_TRUE(fake.calls().empty());
}

TEST_F(ServerTest, ServesTheDashboardAndRefusesTraversal) {
    start();
    Reply r = request(http::verb::get, "/", {}, nullptr);
    EXPECT_EQ(r.status, 200);
    EXPECT_EQ(r.content_type, "text/html; charset=utf-8");
    r = request(http::verb::get, "/assets/app.js", {}, nullptr);
    EXPECT_EQ(r.status, 200);
    EXPECT_EQ(r.content_type, "text/javascript; charset=utf-8");
    EXPECT_EQ(r.body, "console.log('feeder');");
    r = request(http::verb::get, "/ponds/p1", {}, nullptr);
    EXPECT_EQ(r.status, 200);
    EXPECT_NE(r.body.find("<title>Feeder</title>"), std::string::npos);
    for (const char* bad : {"/../../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd", "/..%2f..%2fetc%2fpasswd",
                            "/%2E%2E/secret.txt", "/assets/../../secret.txt", "/leak.txt"}) {
        SCOPED_TRACE(bad);
        r = request(http::verb::get, bad, {}, nullptr);
        EXPECT_EQ(r.status, 400);
        EXPECT_EQ(r.body.find("root:"), std::string::npos);
    }
    // /api paths never fall through to the files.
    r = request(http::verb::get, "/api/v1/index.html", {}, FakeService::kViewer);
    EXPECT_EQ(r.status, 404);
    EXPECT_EQ(r.content_type, "application/problem+json");
}

TEST_F(ServerTest, StreamSendsSnapshotThenBroadcasts) {
    start();
    ASSERT_TRUE(fake.has_stream()) << "the server installs the stream callback";
    beast::error_code ec;
    auto ws = open_stream(std::string("/api/v1/stream?access_token=") + FakeService::kViewer, ec);
    ASSERT_FALSE(ec) << ec.message();
    bool snap = false;
    const auto first = read_frame(*ws, ec, &snap);
    ASSERT_FALSE(ec);
    EXPECT_TRUE(snap);
    ASSERT_EQ(first.size(), 2u);
    EXPECT_EQ(first[0]["type"], "unit_state");
    EXPECT_EQ(first[1]["type"], "pond");
    ASSERT_TRUE(eventually([&] { return server->stream_clients() == 1; }));
    EXPECT_EQ(api.metrics().ws_clients(), 1);

    // The core calls the callback from a thread of its own.
    const json update = {{"type", "dose_progress"}, {"data", {{"dose", 7}, {"progress_pct", 40}}}};
    std::thread core([&] { EXPECT_TRUE(fake.emit(update)); });
    core.join();
    auto frame = read_frame(*ws, ec, &snap);
    ASSERT_FALSE(ec);
    EXPECT_FALSE(snap);
    ASSERT_EQ(frame.size(), 1u);
    EXPECT_EQ(frame[0], update);
    server->broadcast({{"type", "event"}, {"data", json::object()}});
    frame = read_frame(*ws, ec);
    ASSERT_EQ(frame.size(), 1u);
    EXPECT_EQ(frame[0]["type"], "event");

    // A second client with the Authorization header gets its own snapshot and the same broadcasts.
    auto ws2 = std::make_unique<Ws>(client);
    ASSERT_FALSE(connect(beast::get_lowest_layer(*ws2)));
    ws2->set_option(websocket::stream_base::decorator([](websocket::request_type& r) {
        r.set(http::field::authorization, std::string("Bearer ") + FakeService::kIntegration);
    }));
    ASSERT_FALSE(await(client, [&](auto h) { ws2->async_handshake("127.0.0.1", "/api/v1/stream", h); }));
    read_snapshot(*ws2, ec);
    ASSERT_TRUE(eventually([&] { return server->stream_clients() == 2; }));
    fake.emit({{"type", "meal"}, {"data", json::object()}});
    const std::string a = read_text(*ws, ec), b = read_text(*ws2, ec);
    EXPECT_EQ(a, b) << "one batch, the same bytes for every client";
    EXPECT_EQ(json::parse(a)["messages"][0]["type"], "meal");

    ASSERT_FALSE(await(client, [&](auto h) { ws->async_close(websocket::close_code::normal, h); }));
    EXPECT_TRUE(eventually([&] { return server->stream_clients() == 1; }));
}

// Issue 16: the messages of one window are one frame: a unit's or a dose's state once (its newest, at the place of
// the newest), every event, dose and meal in the order it came.
TEST_F(ServerTest, ABatchHoldsEachUnitsNewestStateOnceAndEveryEventInOrder) {
    ServerOptions o;
    o.ws_batch_window = 300ms;  // long enough that everything below falls in one window on a loaded machine
    start(o);
    beast::error_code ec;
    auto ws = open_stream(std::string("/api/v1/stream?access_token=") + FakeService::kViewer, ec);
    ASSERT_FALSE(ec) << ec.message();
    read_snapshot(*ws, ec);
    ASSERT_TRUE(eventually([&] { return server->stream_clients() == 1; }));
    std::thread core([&] {
        fake.emit({{"type", "unit_state"}, {"data", {{"id", "d1"}, {"seq", 1}}}});
        fake.emit({{"type", "event"}, {"data", {{"id", 1}}}});
        fake.emit({{"type", "unit_state"}, {"data", {{"id", "d2"}, {"seq", 2}}}});
        fake.emit({{"type", "unit_state"}, {"data", {{"id", "d1"}, {"seq", 3}}}});
        fake.emit({{"type", "dose"}, {"data", {{"id", 9}, {"status", "sent"}}}});
        fake.emit({{"type", "dose"}, {"data", {{"id", 9}, {"status", "running"}}}});
        fake.emit({{"type", "event"}, {"data", {{"id", 1}, {"active", false}}}});
    });
    core.join();
    std::vector<json> got;
    while (got.size() < 6) {
        const auto f = read_frame(*ws, ec);
        ASSERT_FALSE(ec) << ec.message();
        got.insert(got.end(), f.begin(), f.end());
    }
    std::vector<std::string> order;
    for (const auto& m : got)
        order.push_back(m["type"].get<std::string>() + ":" + m["data"].value("status", "") +
                        (m["data"].contains("seq") ? std::to_string(m["data"]["seq"].get<int>()) : ""));
    EXPECT_EQ(order, (std::vector<std::string>{"event:", "unit_state:2", "unit_state:3", "dose:sent", "dose:running",
                                               "event:"}));
    EXPECT_FALSE(got.back()["data"]["active"]) << "the event's second version is kept, after its first";
}

TEST_F(ServerTest, StreamWithoutAValidTokenIs401) {
    start();
    for (const char* target : {"/api/v1/stream", "/api/v1/stream?access_token=wrong"}) {
        SCOPED_TRACE(target);
        beast::error_code ec;
        http::response<http::string_body> res;
        open_stream(target, ec, &res);
        EXPECT_EQ(ec, websocket::error::upgrade_declined);
        EXPECT_EQ(res.result_int(), 401u);
    }
    EXPECT_EQ(server->stream_clients(), 0u);
    // Without an upgrade the stream route says how to use it.
    EXPECT_EQ(request(http::verb::get, "/api/v1/stream").status, 426);
}

// Issue 17, defect 5: only /api/v1/stream upgrades; an upgrade elsewhere is a plain HTTP refusal.
TEST_F(ServerTest, UpgradeOnAnyOtherPathIsRefusedAsPlainHttp) {
    start();
    for (const char* path :
         {"/index.html", "/api/v1/users", "/does/not/exist", "/api/v1/streams", "/api/v1/stream/x"}) {
        SCOPED_TRACE(path);
        beast::error_code ec;
        http::response<http::string_body> res;
        auto ws = open_stream(std::string(path) + "?access_token=" + FakeService::kAdmin, ec, &res);
        EXPECT_EQ(ec, websocket::error::upgrade_declined);
        EXPECT_EQ(res.result_int(), 400u);
        EXPECT_NE(res.body().find("/api/v1/stream"), std::string::npos) << res.body();
    }
    EXPECT_EQ(server->stream_clients(), 0u);
    EXPECT_EQ(api.metrics().ws_clients(), 0);
}

// Issue 17, defect 1: DELETE /api/v1/users/X closes X's open streams at once; other users keep theirs.
TEST_F(ServerTest, RevokedUserLosesTheStreamAtOnce) {
    start();
    beast::error_code ec;
    auto vic = open_stream(std::string("/api/v1/stream?access_token=") + FakeService::kViewer, ec);
    ASSERT_FALSE(ec) << ec.message();
    auto olga = open_stream(std::string("/api/v1/stream?access_token=") + FakeService::kOperator, ec);
    ASSERT_FALSE(ec) << ec.message();
    ASSERT_TRUE(eventually([&] { return server->stream_clients() == 2; }));
    for (auto* ws : {vic.get(), olga.get()}) read_snapshot(*ws, ec);

    EXPECT_EQ(request(http::verb::delete_, "/api/v1/users/vic", {}, FakeService::kAdmin).status, 204);
    // vic's next read ends with the close frame, at once (well within the 5 s drop grace), not a message.
    const std::string got = read_text(*vic, ec, 2s);
    EXPECT_EQ(ec, websocket::error::closed) << ec.message() << ": " << got;
    EXPECT_EQ(vic->reason().code, websocket::close_code::policy_error);
    EXPECT_EQ(vic->reason().reason, "user revoked");
    EXPECT_TRUE(eventually([&] { return server->stream_clients() == 1; }));
    // olga's stream goes on.
    fake.emit({{"type", "event"}, {"data", json::object()}});
    const auto f = read_frame(*olga, ec);
    ASSERT_FALSE(f.empty());
    EXPECT_EQ(f[0]["type"], "event");
    EXPECT_FALSE(ec);
    // And vic cannot come back with the same token.
    http::response<http::string_body> res;
    open_stream(std::string("/api/v1/stream?access_token=") + FakeService::kViewer, ec, &res);
    EXPECT_EQ(res.result_int(), 401u);
}

TEST_F(ServerTest, SlowStreamClientIsDropped) {
    ServerOptions o;
    o.ws_queue_limit = 8;
    o.ws_drop_grace = 300ms;
    start(o);
    beast::error_code ec;
    auto ws = open_stream(std::string("/api/v1/stream?access_token=") + FakeService::kViewer, ec);
    ASSERT_FALSE(ec);
    ASSERT_TRUE(eventually([&] { return server->stream_clients() == 1; }));
    // The client reads nothing while far more than the socket buffers can hold is broadcast.
    const json big = {{"type", "unit_state"}, {"data", {{"blob", std::string(256 * 1024, 'x')}}}};
    for (int i = 0; i < 400 && server->stream_clients() == 1; ++i) fake.emit(big);
    EXPECT_TRUE(eventually([&] { return server->stream_clients() == 0; }))
        << "the slow client should have been dropped";
    EXPECT_TRUE(eventually([&] { return api.metrics().ws_clients() == 0; }));
    // The client sees its stream end (the close frame, or the socket closed after the grace period).
    bool ended = false;
    for (int i = 0; i < 1000 && !ended; ++i) {
        read_text(*ws, ec, 5s);
        ended = ec.failed();
    }
    EXPECT_TRUE(ended);
}

// Issue 16 (b): a burst of unit states far beyond the queue limit drops no client that reads: a unit's newer
// state replaces its unsent one in the open batch, and every unit's newest state arrives. Then a client that reads
// nothing is dropped while the one that reads keeps receiving every message.
TEST_F(ServerTest, FastStreamClientKeepsUpAndOnlyTheSlowOneIsDropped) {
    ServerOptions o;
    o.ws_queue_limit = 16;
    o.ws_drop_grace = 300ms;
    start(o);
    beast::error_code ec;
    auto fast = open_stream(std::string("/api/v1/stream?access_token=") + FakeService::kViewer, ec);
    ASSERT_FALSE(ec) << ec.message();
    auto slow = open_stream(std::string("/api/v1/stream?access_token=") + FakeService::kOperator, ec);
    ASSERT_FALSE(ec) << ec.message();
    ASSERT_TRUE(eventually([&] { return server->stream_clients() == 2; }));
    for (auto* ws : {fast.get(), slow.get()}) read_snapshot(*ws, ec);

    constexpr int kUnits = 10, kStates = 2000;
    for (int i = 0; i < kStates; ++i)
        fake.emit({{"type", "unit_state"}, {"data", {{"id", "d" + std::to_string(i % kUnits)}, {"seq", i}}}});
    std::map<std::string, int> newest;
    std::deque<json> q;
    int read = 0;
    auto complete = [&] {
        if (newest.size() < kUnits) return false;
        for (const auto& [id, seq] : newest)
            if (seq < kStates - kUnits) return false;
        return true;
    };
    while (!complete() && read < kStates) {
        const json m = next_message(*fast, q, ec);
        ASSERT_FALSE(ec) << "the fast client was dropped: " << ec.message() << " " << fast->reason().reason;
        ++read;
        const std::string id = m["data"]["id"];
        const int seq = m["data"]["seq"];
        if (const auto it = newest.find(id); it != newest.end()) EXPECT_GT(seq, it->second) << "never an older state";
        newest[id] = seq;
    }
    EXPECT_TRUE(complete()) << "every unit's newest state reaches the client";
    EXPECT_EQ(server->stream_clients(), 2u) << "neither client is dropped by a burst of unit states";

    // Events are never replaced: the one that reads nothing falls behind and is dropped, the other reads each.
    q.clear();
    int events = 0;
    for (; events < 400 && server->stream_clients() == 2; ++events) {
        fake.emit({{"type", "event"}, {"data", {{"n", events}, {"blob", std::string(64 * 1024, 'x')}}}});
        const json m = next_message(*fast, q, ec);
        ASSERT_FALSE(ec) << "the fast client was dropped: " << ec.message();
        EXPECT_EQ(m["data"]["n"], events);
    }
    EXPECT_TRUE(eventually([&] { return server->stream_clients() == 1; })) << "the slow client is dropped";
    fake.emit({{"type", "event"}, {"data", {{"n", -1}}}});
    EXPECT_EQ(next_message(*fast, q, ec)["data"]["n"], -1) << "the fast client goes on";
    EXPECT_FALSE(ec);
}

TEST_F(ServerTest, StopEndsRunWithClientsConnected) {
    start();
    beast::error_code ec;
    auto ws = open_stream(std::string("/api/v1/stream?access_token=") + FakeService::kViewer, ec);
    ASSERT_FALSE(ec);
    beast::tcp_stream idle(client);
    ASSERT_FALSE(connect(idle));
    ASSERT_TRUE(eventually([&] { return server->stream_clients() == 1; }));
    server->stop();
    // Keep the client side reading so the close handshake can finish.
    std::string got;
    for (int i = 0; i < 10 && !ec; ++i) got = read_text(*ws, ec, 2s);
    for (auto& t : threads) t.join();
    threads.clear();
    EXPECT_EQ(ws->reason().code, websocket::close_code::going_away);
}

}  // namespace
}  // namespace feeder::api
