// feeder-loadgen ws: K WebSocket clients of /api/v1/stream, the lag of every unit_state they read, and who was dropped.
#include <array>
#include <chrono>
#include <cstdio>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include "feeder/loadgen/run.hpp"

namespace feeder::loadgen {

namespace beast = boost::beast;
namespace net = boost::asio;
namespace websocket = beast::websocket;
using tcp = net::ip::tcp;
using json = nlohmann::json;

namespace {

// What every client adds to; the histogram is lock-free, the rest under one small lock.
struct Shared {
    // the stream's message types (openapi.json StreamMessage), and anything else
    static constexpr std::array<std::string_view, 8> kTypes = {"unit_state", "dose", "dose_progress", "event",
                                                               "meal",       "pond", "zone",          "other"};
    std::array<std::atomic<std::uint64_t>, kTypes.size()> by_type{};
    void count_type(std::string_view t) {
        std::size_t i = 0;
        while (i + 1 < kTypes.size() && kTypes[i] != t) ++i;
        by_type[i].fetch_add(1, std::memory_order_relaxed);
    }
    LagHistogram lag;
    std::atomic<std::uint64_t> frames{0}, messages{0}, bytes{0}, unit_states{0}, snapshot{0};
    std::atomic<int> connected{0}, connect_failed{0}, dropped{0}, reconnects{0};
    std::atomic<bool> stopping{false};
    std::mutex mu;
    std::map<std::string, int> drop_reasons;
    void drop(const std::string& why) {
        ++dropped;
        std::lock_guard<std::mutex> g(mu);
        ++drop_reasons[why];
    }
};

class Client;
// Every client made, reconnected ones included, so that the end of the run closes them all.
struct Registry {
    std::mutex mu;
    std::vector<std::weak_ptr<Client>> all;
    void add(const std::shared_ptr<Client>& c) {
        std::lock_guard<std::mutex> g(mu);
        all.push_back(c);
    }
};

class Client : public std::enable_shared_from_this<Client> {
public:
    Client(net::io_context& ioc, const WsOptions& o, Shared& sh, Registry& reg)
        : ioc_(ioc), ws_(net::make_strand(ioc)), o_(o), sh_(sh), reg_(reg), retry_(ioc) {}

    void start(const tcp::resolver::results_type& addr) {
        addr_ = addr;
        beast::get_lowest_layer(ws_).expires_after(std::chrono::seconds(10));
        beast::get_lowest_layer(ws_).async_connect(addr,
                                                   beast::bind_front_handler(&Client::on_connect, shared_from_this()));
    }

    void close() {
        net::post(ws_.get_executor(), [self = shared_from_this()] {
            beast::error_code ignored;
            beast::get_lowest_layer(self->ws_).socket().shutdown(tcp::socket::shutdown_both, ignored);
            beast::get_lowest_layer(self->ws_).socket().close(ignored);
        });
    }

private:
    void on_connect(beast::error_code ec, const tcp::endpoint&) {
        if (ec) return failed_connect("connect: " + ec.message());
        beast::get_lowest_layer(ws_).expires_never();
        ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::client));
        ws_.read_message_max(4 * 1024 * 1024);
        const std::string host = o_.host + ":" + std::to_string(o_.port);
        ws_.async_handshake(host, "/api/v1/stream?access_token=" + o_.token,
                            beast::bind_front_handler(&Client::on_handshake, shared_from_this()));
    }

    void failed_connect(const std::string& why) {
        ++sh_.connect_failed;
        std::lock_guard<std::mutex> g(sh_.mu);
        ++sh_.drop_reasons[why];
    }

    void on_handshake(beast::error_code ec) {
        if (ec) return failed_connect("handshake: " + ec.message());
        ++sh_.connected;
        connected_ = true;
        read();
    }

    void read() { ws_.async_read(buf_, beast::bind_front_handler(&Client::on_read, shared_from_this())); }

    void on_read(beast::error_code ec, std::size_t n) {
        if (ec) {
            if (!sh_.stopping) {
                const auto reason = ws_.reason();
                sh_.drop(ec == websocket::error::closed
                             ? "closed by the gateway: " + std::to_string(reason.code) + " " +
                                   std::string(reason.reason.data(), reason.reason.size())
                             : "read: " + ec.message());
                if (o_.reconnect) reconnect();
            }
            return;
        }
        const std::int64_t now = wall_clock_ms();
        const auto data = buf_.cdata();
        const std::string_view text(static_cast<const char*>(data.data()), data.size());
        ++sh_.frames;
        sh_.bytes += n;
        // the protocol since v2 (a batch a frame, its snapshot one batch) and the one before (a message a frame,
        // the first snapshot_messages of them the snapshot), so one tool measures gateways of either
        bool snapshot_batch = false;
        const auto each = [&](std::string_view type, std::string_view msg) {
            ++sh_.messages;
            sh_.count_type(type);
            if (snapshot_batch || seen_ < o_.snapshot_messages) {
                if (!snapshot_batch) ++seen_;
                ++sh_.snapshot;
                return;
            }
            if (type != "unit_state") return;
            const auto stamp = batch_ ? batch_unit_state_stamp_mg(msg) : unit_state_stamp_mg(msg);
            if (stamp) {
                ++sh_.unit_states;
                sh_.lag.add(lag_ms(*stamp, now));
            }
        };
        constexpr std::string_view batch_head = R"({"type":"batch",)";
        batch_ = text.substr(0, batch_head.size()) == batch_head;
        if (batch_) {
            constexpr std::string_view snap = R"({"type":"batch","v":2,"snapshot":true)";
            snapshot_batch = text.substr(0, snap.size()) == snap;
            if (snapshot_batch) seen_ = o_.snapshot_messages;  // a batch protocol's snapshot is its first frame
        }
        for_each_message(text, each);
        buf_.consume(buf_.size());
        read();
    }

    // A dashboard that was dropped connects again a second later, with a new stream (and its snapshot).
    void reconnect() {
        retry_.expires_after(std::chrono::seconds(1));
        retry_.async_wait([self = shared_from_this()](beast::error_code ec) {
            if (ec || self->sh_.stopping) return;
            ++self->sh_.reconnects;
            auto c = std::make_shared<Client>(self->ioc_, self->o_, self->sh_, self->reg_);
            self->reg_.add(c);
            c->start(self->addr_);
        });
    }

    net::io_context& ioc_;
    websocket::stream<beast::tcp_stream> ws_;
    beast::flat_buffer buf_;
    const WsOptions& o_;
    Shared& sh_;
    Registry& reg_;
    net::steady_timer retry_;
    tcp::resolver::results_type addr_;
    int seen_ = 0;
    bool batch_ = false;  // the frame being read is a batch (type first in its messages)
    bool connected_ = false;
};

}  // namespace

json run_ws(const WsOptions& o, Signals& sig) {
    if (o.port == 0) throw std::invalid_argument("--port is required: the gateway's HTTP port (its --port-file)");
    if (o.clients < 1 || o.clients > 5000)
        throw std::invalid_argument("--clients must be 1..5000, got " + std::to_string(o.clients));
    if (!(o.duration_s > 0)) throw std::invalid_argument("--duration-s must be > 0");
    if (o.threads < 1 || o.threads > 16) throw std::invalid_argument("--threads must be 1..16");
    const double cpu0 = process_cpu_s();
    net::io_context ioc(o.threads);
    auto guard = net::make_work_guard(ioc);
    Shared sh;
    tcp::resolver resolver(ioc);
    const auto addr = resolver.resolve(o.host, std::to_string(o.port));
    std::vector<std::thread> threads;
    for (int i = 0; i < o.threads; ++i) threads.emplace_back([&ioc] { ioc.run(); });

    Registry reg;
    std::vector<std::shared_ptr<Client>> clients;
    const auto t0 = std::chrono::steady_clock::now();
    const auto gap = std::chrono::microseconds(static_cast<std::int64_t>(1e6 / std::max(1.0, o.connect_per_s)));
    for (int i = 0; i < o.clients && !sig.stop; ++i) {
        auto c = std::make_shared<Client>(ioc, o, sh, reg);
        reg.add(c);
        c->start(addr);
        clients.push_back(std::move(c));
        std::this_thread::sleep_until(t0 + gap * (i + 1));
    }
    const auto connected_at = std::chrono::steady_clock::now();
    const auto end = t0 + std::chrono::milliseconds(static_cast<std::int64_t>(o.duration_s * 1000));
    while (!sig.stop && std::chrono::steady_clock::now() < end) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        if (sig.report.exchange(false)) write_report(o.report, {{"tool", "feeder-loadgen ws"}, {"partial", true}});
    }
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double measured = std::chrono::duration<double>(std::chrono::steady_clock::now() - connected_at).count();
    sh.stopping = true;
    {
        std::lock_guard<std::mutex> g(reg.mu);
        for (auto& w : reg.all)
            if (auto c = w.lock()) c->close();
    }
    guard.reset();
    // the sessions end on their own once their sockets close; do not wait for a gateway that hangs
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    ioc.stop();
    for (auto& t : threads) t.join();
    clients.clear();

    json reasons = json::object();
    for (const auto& [k, v] : sh.drop_reasons) reasons[k] = v;
    const auto q = [&](double x) { return sh.lag.quantile(x); };
    json types = json::object();
    for (std::size_t i = 0; i < Shared::kTypes.size(); ++i)
        types[std::string(Shared::kTypes[i])] = sh.by_type[i].load();
    json r = {{"tool", "feeder-loadgen ws"},
              {"clients", o.clients},
              {"connected", sh.connected.load()},
              {"connect_failed", sh.connect_failed.load()},
              {"dropped", sh.dropped.load()},
              {"still_connected", sh.connected.load() - sh.dropped.load()},
              {"reconnects", sh.reconnects.load()},
              {"reasons", reasons},
              {"elapsed_s", elapsed},
              {"frames", sh.frames.load()},
              {"messages", sh.messages.load()},
              {"bytes", sh.bytes.load()},
              {"snapshot_messages", sh.snapshot.load()},
              {"messages_by_type", types},
              {"unit_state_messages", sh.unit_states.load()},
              {"unit_states_per_s_per_client",
               measured > 0 ? static_cast<double>(sh.unit_states.load()) / measured / o.clients : 0.0},
              {"lag_ms",
               {{"samples", sh.lag.count()},
                {"p50", q(0.50)},
                {"p90", q(0.90)},
                {"p99", q(0.99)},
                {"max", sh.lag.max()},
                {"mean", sh.lag.mean()},
                {"over_60s", sh.lag.over()},
                {"resolution_ms", 1}}},
              {"cpu_s", process_cpu_s() - cpu0}};
    write_report(o.report, r);
    return r;
}

}  // namespace feeder::loadgen
