// Beast server, after Beast's websocket/server/chat-multi: a listener accepts, an http_session reads
// requests and answers them through Api, a websocket_session serves /api/v1/stream, and the shared
// state (Hub) knows the stream clients. The only TU of feeder_api that includes Beast.
#include "feeder/api/http_server.hpp"

#include <deque>
#include <mutex>
#include <string_view>
#include <type_traits>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include <spdlog/spdlog.h>
#include <boost/asio/dispatch.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/http/span_body.hpp>
#include <boost/beast/websocket.hpp>

#include "feeder/api/api.hpp"
#include "feeder/api/static_files.hpp"

namespace feeder::api {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

constexpr const char* kServerName = "feeder-gateway";
constexpr const char* kStreamPath = "/api/v1/stream";  // the one path that upgrades to a WebSocket

class WebsocketSession;
class HttpSession;

// The stream's frames (openapi.json StreamFrame): the messages of one coalescing window, in the order of their
// newest versions, as one text built once and shared by every client (an immutable buffer per batch).
using Frame = std::shared_ptr<const std::string>;

// One message's text with its type first ({"type":...,"data":...}), so a reader can find its messages without
// parsing the frame, and its key: "unit_state/<id>" or "dose_progress/<dose_id>", the two messages that are
// a thing's state. A newer state of the same key replaces the older one in the open batch; every other message
// (dose, event, meal, pond, zone) is kept, in order. "" = never replaced.
struct BatchEntry {
    std::string key;
    std::string text;
};

BatchEntry batch_entry(const json& message) {
    BatchEntry e;
    const auto type = message.find("type");
    const auto data = message.find("data");
    if (message.is_object() && type != message.end() && type->is_string() && data != message.end() &&
        message.size() == 2) {
        const std::string& t = type->get_ref<const std::string&>();
        e.text = "{\"type\":" + type->dump() +
                 ",\"data\":" + data->dump(-1, ' ', false, json::error_handler_t::replace) + "}";
        if ((t == "unit_state" || t == "dose_progress") && data->is_object()) {
            const auto v = data->find(t == "dose_progress" ? "dose_id" : "id");
            if (v != data->end() && (v->is_string() || v->is_number_integer()))
                e.key = t + "/" + (v->is_string() ? v->get_ref<const std::string&>() : v->dump());
        }
    } else {
        e.text = message.dump(-1, ' ', false, json::error_handler_t::replace);
    }
    return e;
}

// {"type":"batch","v":2,"snapshot":...,"messages":[...]} from the messages' texts.
Frame batch_frame(const std::vector<const std::string*>& texts, bool snapshot) {
    std::size_t n = 64;
    for (const auto* t : texts) n += t->size() + 1;
    std::string f;
    f.reserve(n);
    f += snapshot ? R"({"type":"batch","v":2,"snapshot":true,"messages":[)"
                  : R"({"type":"batch","v":2,"snapshot":false,"messages":[)";
    for (std::size_t i = 0; i < texts.size(); ++i) {
        if (i) f += ',';
        f += *texts[i];
    }
    f += "]}";
    return std::make_shared<const std::string>(std::move(f));
}

// What every session shares: the Api, the files, the set of live sessions (for broadcast and stop), and the
// open batch of stream messages with the timer that closes it.
struct Hub : std::enable_shared_from_this<Hub> {
    Hub(net::io_context& ioc, Api& a, ServerOptions o)
        : api(a),
          options(std::move(o)),
          files(options.web_root),
          flush_strand(net::make_strand(ioc)),
          flush_timer(flush_strand) {}

    Api& api;
    const ServerOptions options;
    const StaticFiles files;
    std::atomic<bool> stopped{false};

    mutable std::mutex mu;
    std::unordered_set<WebsocketSession*> streams;
    // Accepted sessions waiting for the next batch to close (guarded by mu): they join after it, and only then
    // build their snapshot, so that every message of a batch they miss is in their snapshot.
    std::vector<std::weak_ptr<WebsocketSession>> joining;
    std::unordered_set<HttpSession*> https;
    // Users revoked so far (guarded by mu): a stream admitted before a revocation but joined after it
    // re-checks its token, so no revoked user slips in between the check and the join.
    std::uint64_t revocations = 0;

    // The open batch (under batch_mu, a leaf): superseded entries are empty, batch_at finds a key's entry.
    std::mutex batch_mu;
    std::vector<BatchEntry> batch;
    std::unordered_map<std::string, std::size_t> batch_at;
    bool flush_armed = false;
    net::strand<net::io_context::executor_type> flush_strand;
    net::steady_timer flush_timer;  // on flush_strand

    // Returns whether a user was revoked since `revocations_seen`; the session starts after the next batch.
    bool join(const std::shared_ptr<WebsocketSession>& s, std::uint64_t revocations_seen);
    void leave(WebsocketSession* s);
    // Any thread (the core's): the message joins the open batch. Costs one serialisation and a short lock,
    // whatever the number of clients.
    void send(const json& message);
    // Closes every stream of `user` (policy violation, "user revoked").
    void close_user(const std::string& user);
    std::uint64_t revocation_count() const {
        std::lock_guard<std::mutex> lock(mu);
        return revocations;
    }
    std::size_t stream_count() const {
        std::lock_guard<std::mutex> lock(mu);
        return streams.size();
    }

private:
    void arm_locked(const std::shared_ptr<Hub>& self);  // batch_mu held
    void flush();
    friend class WebsocketSession;
};

void log_failure(beast::error_code ec, const char* what) {
    // Closed connections and timeouts are the normal end of a session, not worth a warning.
    if (ec == net::error::operation_aborted || ec == websocket::error::closed || ec == beast::error::timeout ||
        ec == net::error::eof || ec == http::error::end_of_stream || ec == net::error::connection_reset ||
        ec == net::error::broken_pipe)
        return;
    spdlog::debug("http_server: {}: {}", what, ec.message());
}

std::string remote_of(const tcp::socket& s) {
    beast::error_code ec;
    const auto ep = s.remote_endpoint(ec);
    return ec ? std::string() : ep.address().to_string();
}

// Beast request -> plain Request.
Request to_plain(const http::request<http::string_body>& req, const std::string& remote) {
    Headers headers;
    for (const auto& f : req) headers.emplace(std::string(f.name_string()), std::string(f.value()));
    return Request::make(std::string(req.method_string()), std::string(req.target()), req.body(), std::move(headers),
                         remote);
}

// plain Response -> Beast response: the body copied, or for a shared body a view of it (the caller keeps the
// shared bytes alive until the write is done).
template <class Body>
http::response<Body> to_beast(const Response& r, unsigned version, bool keep_alive) {
    http::response<Body> res{static_cast<http::status>(r.status), version};
    res.set(http::field::server, kServerName);
    if (!r.content_type.empty()) res.set(http::field::content_type, r.content_type);
    for (const auto& [k, v] : r.headers) res.insert(k, v);
    if constexpr (std::is_same_v<Body, http::string_body>)
        res.body() = r.body;
    else
        res.body() = typename Body::value_type(r.shared_body->data(), r.shared_body->size());
    res.keep_alive(keep_alive);
    res.prepare_payload();
    return res;
}

bool is_api_path(const std::string& path) {
    return path == "/api" || path.rfind("/api/", 0) == 0 || path == "/healthz" || path == "/metrics";
}

// ---- /api/v1/stream ------------------------------------------------------------------------------
class WebsocketSession : public std::enable_shared_from_this<WebsocketSession> {
public:
    WebsocketSession(tcp::socket&& socket, std::shared_ptr<Hub> hub, Principal who, std::string token,
                     std::uint64_t revocations_seen)
        : ws_(std::move(socket)),
          hub_(std::move(hub)),
          who_(std::move(who)),
          token_(std::move(token)),
          revocations_seen_(revocations_seen),
          drop_timer_(ws_.get_executor()) {}

    ~WebsocketSession() {
        if (joined_) {
            hub_->leave(this);
            hub_->api.metrics().ws_clients_add(-1);
        }
    }

    void run(const http::request<http::string_body>& req) {
        // The websocket stream has its own timeouts (handshake, idle pings); the tcp_stream's would fight them.
        beast::get_lowest_layer(ws_).expires_never();
        // A batch is one frame written whole: no Nagle wait behind the previous one's ACK, no fragments.
        beast::error_code ignored;
        beast::get_lowest_layer(ws_).socket().set_option(tcp::no_delay(true), ignored);
        ws_.auto_fragment(false);
        ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
        ws_.set_option(websocket::stream_base::decorator(
            [](websocket::response_type& res) { res.set(http::field::server, kServerName); }));
        ws_.read_message_max(4096);  // clients have nothing to say; keep what they send small
        ws_.async_accept(req, beast::bind_front_handler(&WebsocketSession::on_accept, shared_from_this()));
    }

    // Any thread (the hub's flush, under the hub's lock): the batch joins this client's queue and the strand
    // is woken when it is idle. A pointer copy and a short lock: one batch to hundreds of clients costs little,
    // and each client's writes then go at its own pace.
    void offer(const Frame& frame) {
        bool wake = false;
        {
            std::lock_guard<std::mutex> lock(pending_mu_);
            if (dropped_) return;
            queue_.push_back(frame);
            queued_bytes_ += frame->size();
            const std::int64_t writing_since = write_since_ms_.load(std::memory_order_relaxed);
            if (queue_.size() > std::max<std::size_t>(1, hub_->options.ws_queue_limit) ||
                queued_bytes_ > hub_->options.ws_queue_bytes ||
                (writing_since >= 0 && steady_now_ms() - writing_since > hub_->options.ws_stall_limit.count())) {
                // A client that cannot keep up is dropped rather than let its queue grow without bound or hold
                // it for ever: more batches or bytes queued than the limits, or a write that has not gone out
                // for ws_stall_limit. A client that reads is none of these.
                dropped_ = true;
                clear_pending_locked();
                post_close(websocket::close_reason(websocket::close_code::policy_error, "client too slow"));
                return;
            }
            wake = ready_ && !draining_;
            draining_ = draining_ || wake;
        }
        if (wake)
            if (auto self = weak_from_this().lock())
                net::post(ws_.get_executor(), beast::bind_front_handler(&WebsocketSession::drain, std::move(self)));
    }

    // The hub joined this session after a batch closed: its snapshot now, then the batches that follow.
    void start() {
        net::post(ws_.get_executor(), beast::bind_front_handler(&WebsocketSession::on_joined, shared_from_this()));
    }

    void close(const websocket::close_reason& why) {
        net::post(ws_.get_executor(), beast::bind_front_handler(&WebsocketSession::do_close, shared_from_this(), why));
    }

    const std::string& user() const { return who_.user; }

private:
    void on_accept(beast::error_code ec) {
        if (ec) return log_failure(ec, "websocket accept");
        if (hub_->stopped) {
            do_close(websocket::close_reason(websocket::close_code::going_away, "server stopping"));
            return;
        }
        const bool revoked_since = hub_->join(shared_from_this(), revocations_seen_);
        joined_ = true;
        hub_->api.metrics().ws_clients_add(1);
        if (revoked_since) {
            std::optional<Principal> still;
            try {
                still = hub_->api.service().authenticate(token_);
            } catch (const std::exception& e) {
                spdlog::error("http_server: stream re-check of '{}' failed: {}", who_.user, e.what());
            }
            if (!still || still->user != who_.user) {
                do_close(websocket::close_reason(websocket::close_code::policy_error, "user revoked"));
                return;
            }
        }
        do_read();
    }

    void on_joined() {
        if (closing_) return;
        try {
            // Built after the batch this session missed had closed: every message in it is in the snapshot.
            const json snap = hub_->api.service().stream_snapshot();
            std::vector<BatchEntry> entries;
            if (snap.is_array())
                for (const auto& m : snap) entries.push_back(batch_entry(m));
            else if (!snap.is_null())
                entries.push_back(batch_entry(snap));
            std::vector<const std::string*> texts;
            texts.reserve(entries.size());
            for (const auto& e : entries) texts.push_back(&e.text);
            Frame frame = batch_frame(texts, true);
            bool wake = false;
            {
                std::lock_guard<std::mutex> lock(pending_mu_);
                if (dropped_) return;
                snapshot_ = std::move(frame);  // written before the batches queued meanwhile
                ready_ = true;
                wake = !draining_;
                draining_ = true;
            }
            if (wake) drain();
        } catch (const std::exception& e) {
            spdlog::error("http_server: stream snapshot for '{}' failed: {}", who_.user, e.what());
            do_close(websocket::close_reason(websocket::close_code::internal_error, "snapshot failed"));
        }
    }

    void do_read() {
        ws_.async_read(buffer_, beast::bind_front_handler(&WebsocketSession::on_read, shared_from_this()));
    }

    void on_read(beast::error_code ec, std::size_t) {
        if (ec) return log_failure(ec, "websocket read");
        buffer_.consume(buffer_.size());  // the stream is one-way; client messages are ignored
        do_read();
    }

    void clear_pending_locked() {
        queue_.clear();
        queued_bytes_ = 0;
        snapshot_.reset();
    }

    void post_close(const websocket::close_reason& why) {
        if (auto self = weak_from_this().lock()) {
            spdlog::warn("http_server: stream client '{}' is too far behind; dropping it", who_.user);
            net::post(ws_.get_executor(), beast::bind_front_handler(&WebsocketSession::do_close, std::move(self), why));
        }
    }

    // On the strand: writes the snapshot, then the queued batches one frame each, oldest first.
    void drain() {
        {
            std::lock_guard<std::mutex> lock(pending_mu_);
            current_.reset();
            if (!closing_ && !dropped_) {
                if (snapshot_) {
                    current_ = std::move(snapshot_);
                } else if (!queue_.empty()) {
                    current_ = std::move(queue_.front());
                    queue_.pop_front();
                    queued_bytes_ -= current_->size();
                }
            }
            if (!current_) {
                draining_ = false;
                write_since_ms_.store(-1, std::memory_order_relaxed);
                return;
            }
        }
        write_since_ms_.store(steady_now_ms(), std::memory_order_relaxed);
        ws_.text(true);
        ws_.async_write(net::buffer(*current_),
                        beast::bind_front_handler(&WebsocketSession::on_write, shared_from_this()));
    }

    static std::int64_t steady_now_ms() {
        return std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now().time_since_epoch()).count();
    }

    void on_write(beast::error_code ec, std::size_t) {
        if (ec) {
            std::lock_guard<std::mutex> lock(pending_mu_);
            dropped_ = true;
            clear_pending_locked();
            return log_failure(ec, "websocket write");
        }
        if (closing_) return;
        drain();
    }

    void do_close(const websocket::close_reason& why) {
        if (closing_) return;
        closing_ = true;
        {
            std::lock_guard<std::mutex> lock(pending_mu_);  // nothing more is taken for a closing client
            dropped_ = true;
            clear_pending_locked();
        }
        // The close frame waits for a write in flight; a client that reads nothing would hold it forever.
        drop_timer_.expires_after(hub_->options.ws_drop_grace);
        drop_timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
            if (ec) return;
            beast::error_code ignored;
            beast::get_lowest_layer(self->ws_).socket().shutdown(tcp::socket::shutdown_both, ignored);
            beast::get_lowest_layer(self->ws_).socket().close(ignored);
        });
        ws_.async_close(why, [self = shared_from_this()](beast::error_code ec) {
            self->drop_timer_.cancel();
            if (ec) log_failure(ec, "websocket close");
        });
    }

    websocket::stream<beast::tcp_stream> ws_;
    beast::flat_buffer buffer_;
    std::shared_ptr<Hub> hub_;
    const Principal who_;
    const std::string token_;
    const std::uint64_t revocations_seen_;
    net::steady_timer drop_timer_;
    // What is still to be sent (any thread, under pending_mu_): the snapshot, then the batches in order;
    // ready_ says the snapshot was placed (no write before it); draining_ says a drain is posted or a write
    // is in flight.
    std::mutex pending_mu_;
    Frame snapshot_;
    std::deque<Frame> queue_;
    std::size_t queued_bytes_ = 0;
    bool ready_ = false, draining_ = false, dropped_ = false;
    std::atomic<std::int64_t> write_since_ms_{-1};  // steady ms the write in flight began; -1 = none
    Frame current_;                                 // the frame being written (strand only)
    bool joined_ = false;
    bool closing_ = false;
};

bool Hub::join(const std::shared_ptr<WebsocketSession>& s, std::uint64_t revocations_seen) {
    std::lock_guard<std::mutex> lock(mu);
    joining.push_back(s);
    {
        std::lock_guard<std::mutex> b(batch_mu);
        arm_locked(shared_from_this());  // the session starts when the open batch closes, even an empty one
    }
    return revocations != revocations_seen;
}

void Hub::leave(WebsocketSession* s) {
    std::lock_guard<std::mutex> lock(mu);
    streams.erase(s);
}

void Hub::send(const json& message) {
    if (stopped) return;
    BatchEntry e = batch_entry(message);  // serialised here, once, whatever the number of clients
    std::lock_guard<std::mutex> lock(batch_mu);
    if (!e.key.empty()) {
        auto [at, fresh] = batch_at.try_emplace(e.key, batch.size());
        if (!fresh) {
            batch[at->second] = BatchEntry{};  // superseded: the newer state goes to the end
            at->second = batch.size();
        }
    }
    batch.push_back(std::move(e));
    arm_locked(shared_from_this());
}

void Hub::arm_locked(const std::shared_ptr<Hub>& self) {
    if (flush_armed) return;
    flush_armed = true;
    net::post(flush_strand, [self] {
        if (self->options.ws_batch_window.count() <= 0) return self->flush();
        self->flush_timer.expires_after(self->options.ws_batch_window);
        self->flush_timer.async_wait([self](beast::error_code ec) {
            if (!ec) self->flush();
        });
    });
}

void Hub::flush() {
    std::vector<BatchEntry> taken;
    {
        std::lock_guard<std::mutex> lock(batch_mu);
        taken.swap(batch);
        batch_at.clear();
        flush_armed = false;
    }
    if (stopped) return;
    std::vector<const std::string*> texts;
    texts.reserve(taken.size());
    for (const auto& e : taken)
        if (!e.text.empty()) texts.push_back(&e.text);
    const Frame frame = texts.empty() ? nullptr : batch_frame(texts, false);
    std::vector<std::shared_ptr<WebsocketSession>> started;
    {
        // Under the lock: a session in the set is alive (its destructor leaves first), and offer() only takes the
        // session's own short lock and maybe posts.
        std::lock_guard<std::mutex> lock(mu);
        if (frame)
            for (auto* s : streams) s->offer(frame);
        for (const auto& w : joining)
            if (auto s = w.lock()) {
                streams.insert(s.get());
                started.push_back(std::move(s));
            }
        joining.clear();
    }
    for (const auto& s : started) s->start();
}

void Hub::close_user(const std::string& user) {
    std::vector<std::weak_ptr<WebsocketSession>> targets;
    {
        std::lock_guard<std::mutex> lock(mu);
        ++revocations;
        for (auto* s : streams)
            if (s->user() == user) targets.push_back(s->weak_from_this());
        for (const auto& w : joining)
            if (auto s = w.lock(); s && s->user() == user) targets.push_back(w);
    }
    for (const auto& w : targets)
        if (auto s = w.lock()) {
            spdlog::info("http_server: closing a stream of revoked user '{}'", user);
            s->close(websocket::close_reason(websocket::close_code::policy_error, "user revoked"));
        }
}

// ---- plain HTTP -------------------------------------------------------------------------------------
class HttpSession : public std::enable_shared_from_this<HttpSession> {
public:
    HttpSession(tcp::socket&& socket, std::shared_ptr<Hub> hub) : stream_(std::move(socket)), hub_(std::move(hub)) {}

    ~HttpSession() {
        std::lock_guard<std::mutex> lock(hub_->mu);
        hub_->https.erase(this);
    }

    void run() {
        {
            std::lock_guard<std::mutex> lock(hub_->mu);
            hub_->https.insert(this);
        }
        remote_ = remote_of(stream_.socket());
        net::dispatch(stream_.get_executor(), beast::bind_front_handler(&HttpSession::do_read, shared_from_this()));
    }

    void shutdown() {
        net::post(stream_.get_executor(), [self = shared_from_this()] { self->do_close(); });
    }

private:
    void do_read() {
        parser_.emplace();
        parser_->body_limit(hub_->options.body_limit);
        parser_->header_limit(16 * 1024);
        stream_.expires_after(hub_->options.read_timeout);
        http::async_read_header(stream_, buffer_, *parser_,
                                beast::bind_front_handler(&HttpSession::on_header, shared_from_this()));
    }

    void on_header(beast::error_code ec, std::size_t) {
        if (ec) return on_read_error(ec);
        auto& req = parser_->get();
        if (websocket::is_upgrade(req)) return upgrade();
        if (auto n = parser_->content_length(); n && *n > hub_->options.body_limit) return too_large();
        if (req[http::field::expect] == "100-continue") {
            // curl and others wait for this before sending a body.
            auto cont = std::make_shared<http::response<http::empty_body>>(http::status::continue_, req.version());
            http::async_write(stream_, *cont, [self = shared_from_this(), cont](beast::error_code ec, std::size_t) {
                if (ec) return log_failure(ec, "write 100-continue");
                self->read_body();
            });
            return;
        }
        read_body();
    }

    void read_body() {
        http::async_read(stream_, buffer_, *parser_,
                         beast::bind_front_handler(&HttpSession::on_read, shared_from_this()));
    }

    void on_read_error(beast::error_code ec) {
        if (ec == http::error::body_limit) return too_large();
        if (ec == http::error::end_of_stream || ec == beast::error::timeout || ec == net::error::operation_aborted)
            return do_close();
        if (ec.category() == beast::error_code(http::error::bad_method).category()) {
            // A malformed request still gets an answer before the connection is closed.
            const int status = ec == http::error::header_limit ? 431 : 400;
            return reply(Api::problem(status, "Bad request", "the request could not be parsed: " + ec.message(), ""),
                         11, false, "unparsed");
        }
        log_failure(ec, "read");
        do_close();
    }

    void too_large() {
        const std::string limit = std::to_string(hub_->options.body_limit);
        reply(Api::problem(413, "Body too large", "the body is larger than the limit of " + limit + " bytes",
                           std::string(parser_->get().target())),
              parser_->get().version(), false, "body_limit");
    }

    void on_read(beast::error_code ec, std::size_t) {
        if (ec) return on_read_error(ec);
        auto& req = parser_->get();
        const bool keep = req.keep_alive() && hub_->options.keep_alive && !hub_->stopped;
        const Request plain = to_plain(req, remote_);
        const auto t0 = Clock::now();
        Response res;
        std::string label;
        if (is_api_path(plain.path) || hub_->options.web_root.empty()) {
            res = hub_->api.handle(plain);  // Api counts its own metrics
        } else {
            res = hub_->files.serve(plain);
            label = "static";
        }
        if (!label.empty())
            hub_->api.metrics().observe(label, plain.method, res.status,
                                        std::chrono::duration<double>(Clock::now() - t0).count());
        reply(res, req.version(), keep, {});
    }

    void reply(const Response& r, unsigned version, bool keep_alive, const std::string& metric_label) {
        if (!metric_label.empty()) hub_->api.metrics().observe(metric_label, "?", r.status, 0);
        stream_.expires_after(hub_->options.read_timeout);  // a slow handler must not eat the write's time
        if (r.shared_body)
            write(std::make_shared<http::response<http::span_body<const char>>>(
                      to_beast<http::span_body<const char>>(r, version, keep_alive)),
                  r.shared_body);
        else
            write(std::make_shared<http::response<http::string_body>>(
                      to_beast<http::string_body>(r, version, keep_alive)),
                  nullptr);
    }

    // `keep` holds the bytes a span body points into until the write is done.
    template <class Message>
    void write(std::shared_ptr<Message> res, std::shared_ptr<const std::string> keep) {
        http::async_write(stream_, *res,
                          [self = shared_from_this(), res, keep = std::move(keep)](beast::error_code ec, std::size_t) {
                              if (ec) return log_failure(ec, "write");
                              if (!res->keep_alive()) return self->do_close();
                              self->do_read();
                          });
    }

    void upgrade() {
        auto req = parser_->release();
        const Request plain = to_plain(req, remote_);
        if (plain.path != kStreamPath) {
            // Only the stream is a WebSocket; an upgrade elsewhere is refused as plain HTTP.
            return reply(Api::problem(400, "Bad request",
                                      "a WebSocket upgrade is only served on " + std::string(kStreamPath) + ", not " +
                                          plain.path,
                                      plain.path),
                         req.version(), false, "upgrade_refused");
        }
        // Read before the token is checked: a revocation from here on makes the session check it again.
        const std::uint64_t revocations_seen = hub_->revocation_count();
        auto admission = hub_->api.admit_stream(plain);
        if (!admission.who) return reply(admission.refusal, req.version(), false, {});
        std::make_shared<WebsocketSession>(stream_.release_socket(), hub_, *admission.who, std::move(admission.token),
                                           revocations_seen)
            ->run(req);  // the handshake builds its response from req at once: no copy kept
    }

    void do_close() {
        beast::error_code ec;
        stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
        stream_.socket().close(ec);
    }

    beast::tcp_stream stream_;
    beast::flat_buffer buffer_;
    std::shared_ptr<Hub> hub_;
    std::optional<http::request_parser<http::string_body>> parser_;
    std::string remote_;
};

// ---- accepting ----------------------------------------------------------------------------------------
class Listener : public std::enable_shared_from_this<Listener> {
public:
    Listener(net::io_context& ioc, const tcp::endpoint& endpoint, std::shared_ptr<Hub> hub)
        : ioc_(ioc), acceptor_(net::make_strand(ioc)), hub_(std::move(hub)) {
        acceptor_.open(endpoint.protocol());
        acceptor_.set_option(net::socket_base::reuse_address(true));
        acceptor_.bind(endpoint);
        acceptor_.listen(net::socket_base::max_listen_connections);
    }

    std::uint16_t port() const { return acceptor_.local_endpoint().port(); }

    void run() { do_accept(); }

    void stop() {
        net::post(acceptor_.get_executor(), [self = shared_from_this()] {
            beast::error_code ec;
            self->acceptor_.close(ec);
        });
    }

private:
    void do_accept() {
        // Each connection gets its own strand: handlers of one session never run concurrently.
        acceptor_.async_accept(net::make_strand(ioc_),
                               beast::bind_front_handler(&Listener::on_accept, shared_from_this()));
    }

    void on_accept(beast::error_code ec, tcp::socket socket) {
        if (ec == net::error::operation_aborted || !acceptor_.is_open()) return;
        if (ec) {
            log_failure(ec, "accept");
        } else {
            std::make_shared<HttpSession>(std::move(socket), hub_)->run();
        }
        do_accept();
    }

    net::io_context& ioc_;
    tcp::acceptor acceptor_;
    std::shared_ptr<Hub> hub_;
};

}  // namespace

struct HttpServer::Impl {
    std::shared_ptr<Hub> hub;
    std::shared_ptr<Listener> listener;
    std::uint16_t port = 0;
};

HttpServer::HttpServer(boost::asio::io_context& ioc, Api& api, ServerOptions options)
    : impl_(std::make_shared<Impl>()) {
    const auto address = net::ip::make_address(options.address);
    const tcp::endpoint endpoint{address, options.port};
    impl_->hub = std::make_shared<Hub>(ioc, api, std::move(options));
    try {
        impl_->listener = std::make_shared<Listener>(ioc, endpoint, impl_->hub);
    } catch (const boost::system::system_error& e) {
        throw std::system_error(
            e.code(), "http_server: cannot listen on " + address.to_string() + ":" + std::to_string(endpoint.port()));
    }
    impl_->port = impl_->listener->port();
    // The callback may be called from any thread, and after this server is gone: it holds the hub weakly.
    std::weak_ptr<Hub> weak = impl_->hub;
    api.on_user_revoked([weak](const std::string& user) {
        if (auto hub = weak.lock()) hub->close_user(user);
    });
    api.service().set_stream([weak](const json& message) {
        if (auto hub = weak.lock()) hub->send(message);
    });
    impl_->listener->run();
    spdlog::info("http_server: listening on {}:{}", address.to_string(), impl_->port);
}

HttpServer::~HttpServer() { stop(); }

std::uint16_t HttpServer::port() const { return impl_->port; }

void HttpServer::stop() {
    if (impl_->hub->stopped.exchange(true)) return;
    impl_->listener->stop();
    std::vector<std::weak_ptr<WebsocketSession>> streams;
    std::vector<std::weak_ptr<HttpSession>> https;
    {
        std::lock_guard<std::mutex> lock(impl_->hub->mu);
        for (auto* s : impl_->hub->streams) streams.push_back(s->weak_from_this());
        for (const auto& w : impl_->hub->joining) streams.push_back(w);
        for (auto* s : impl_->hub->https) https.push_back(s->weak_from_this());
    }
    for (auto& w : streams)
        if (auto s = w.lock()) s->close(websocket::close_reason(websocket::close_code::going_away, "server stopping"));
    for (auto& w : https)
        if (auto s = w.lock()) s->shutdown();
}

void HttpServer::broadcast(const nlohmann::json& message) { impl_->hub->send(message); }

std::size_t HttpServer::stream_clients() const { return impl_->hub->stream_count(); }

}  // namespace feeder::api
