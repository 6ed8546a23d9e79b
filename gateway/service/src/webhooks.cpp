// WebhookSender: which endpoints an event change goes to, the signed body, the queue in the store, the sender thread.
#include "feeder/service/webhooks.hpp"

#include <sodium.h>

#include <algorithm>
#include <chrono>
#include <stdexcept>

#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include "feeder/service/farm_clock.hpp"
#include "feeder/store/json.hpp"
#include "feeder/time/time.hpp"

namespace feeder::service {

using json = nlohmann::json;

std::string hmac_sha256_hex(const std::string& key, const std::string& message) {
    crypto_auth_hmacsha256_state st;
    unsigned char mac[crypto_auth_hmacsha256_BYTES];
    crypto_auth_hmacsha256_init(&st, reinterpret_cast<const unsigned char*>(key.data()), key.size());
    crypto_auth_hmacsha256_update(&st, reinterpret_cast<const unsigned char*>(message.data()), message.size());
    crypto_auth_hmacsha256_final(&st, mac);
    char hex[2 * crypto_auth_hmacsha256_BYTES + 1];
    sodium_bin2hex(hex, sizeof hex, mac, sizeof mac);
    return hex;
}

std::string webhook_signature(const std::string& secret, std::int64_t timestamp_s, const std::string& body) {
    return "sha256=" + hmac_sha256_hex(secret, std::to_string(timestamp_s) + "." + body);
}

std::int64_t webhook_retry_delay_ms(int attempts_made, std::int64_t first_ms) {
    const int doublings = std::clamp(attempts_made - 1, 0, 20);  // 2^20 s is far past any sane max_attempts
    return first_ms << doublings;
}

std::string webhook_type(const store::EventRecord& e, EventChange change) {
    const bool alarm = e.severity == store::Severity::kAlarm;
    switch (change) {
        case EventChange::kRaised: return alarm ? "alarm.raised" : "event";
        case EventChange::kCleared: return alarm ? "alarm.cleared" : "";
        case EventChange::kAcked: return alarm ? "alarm.acknowledged" : "";
        case EventChange::kUnchanged: return "";
    }
    return "";
}

bool webhook_matches(const std::vector<std::string>& events, const store::EventRecord& e, EventChange change) {
    const std::string type = webhook_type(e, change);
    if (type.empty()) return false;
    const auto has = [&](const std::string& s) { return std::find(events.begin(), events.end(), s) != events.end(); };
    if (type == "event") return has(e.kind);
    // an alarm's change: by its type, any alarm change, or (when raised) its kind
    return has(type) || has("alarm.*") || (change == EventChange::kRaised && has(e.kind));
}

namespace {

const char* change_name(EventChange c) {
    switch (c) {
        case EventChange::kRaised: return "raised";
        case EventChange::kCleared: return "cleared";
        case EventChange::kAcked: return "acknowledged";
        case EventChange::kUnchanged: return "unchanged";
    }
    return "";
}

TimeMs occurred_ms(const store::EventRecord& e, EventChange c) {
    if (c == EventChange::kCleared && e.cleared_at_ms) return *e.cleared_at_ms;
    if (c == EventChange::kAcked && e.acked_at_ms) return *e.acked_at_ms;
    return e.at_ms;
}

}  // namespace

WebhookSender::WebhookSender(store::Store& store, WebhookOptions options, WebhookPostFn post)
    : store_(store), opt_(std::move(options)), post_(std::move(post)) {
    if (sodium_init() < 0) throw std::runtime_error("libsodium could not be initialised");
    reload();
}

WebhookSender::~WebhookSender() { stop(); }

void WebhookSender::start() {
    std::lock_guard<std::mutex> lock(mu_);
    if (thread_.joinable()) return;
    stop_ = false;
    thread_ = std::thread([this] { loop(); });
}

void WebhookSender::stop() {
    {
        std::lock_guard<std::mutex> lock(mu_);
        stop_ = true;
    }
    cv_.notify_all();
    if (thread_.joinable()) thread_.join();
}

void WebhookSender::reload() {
    std::map<std::string, store::WebhookEndpoint> fresh;
    for (auto& e : store_.list_webhooks()) fresh.emplace(e.id, std::move(e));
    std::lock_guard<std::mutex> lock(mu_);
    endpoints_ = std::move(fresh);
}

bool WebhookSender::queue(const store::WebhookEndpoint& ep, const std::string& delivery_id, std::int64_t event_id,
                          const std::string& type, const std::string& body) {
    store::WebhookJob j;
    j.endpoint = ep.id;
    j.delivery_id = delivery_id;
    j.event_id = event_id;
    j.type = type;
    j.body = body;
    const TimeMs now = system_ms();
    j.next_at_ms = now;
    const bool added = store_.enqueue_webhook(j, opt_.queue_cap_per_endpoint, now);
    if (added) ++queued_;
    return added;
}

int WebhookSender::offer(const store::EventRecord& e, EventChange change) {
    std::vector<store::WebhookEndpoint> to;
    {
        std::lock_guard<std::mutex> lock(mu_);
        for (const auto& [id, ep] : endpoints_)
            if (ep.enabled && webhook_matches(ep.events, e, change)) to.push_back(ep);
    }
    if (to.empty()) return 0;
    const std::string type = webhook_type(e, change);
    const std::string delivery_id = "evt-" + std::to_string(e.id) + "-" + change_name(change);
    // one body for every endpoint: the bytes each signs are the bytes it is sent, on every attempt
    const json payload = {{"id", delivery_id},
                          {"type", type},
                          {"farm", opt_.farm_name},
                          {"occurred_at", time::format_utc_ms(occurred_ms(e, change))},
                          {"event", json(e)}};
    const std::string body = payload.dump(-1, ' ', false, json::error_handler_t::replace);
    int n = 0;
    for (const auto& ep : to) {
        try {
            n += queue(ep, delivery_id, e.id, type, body) ? 1 : 0;
        } catch (const std::exception& ex) {
            spdlog::error("webhook {}: {} not queued: {}", ep.id, delivery_id, ex.what());
        }
    }
    if (n > 0) {
        {
            std::lock_guard<std::mutex> lock(mu_);
            wake_ = true;
        }
        cv_.notify_all();
    }
    return n;
}

std::string WebhookSender::test(const std::string& endpoint, const std::string& by) {
    store::WebhookEndpoint ep;
    {
        std::lock_guard<std::mutex> lock(mu_);
        auto it = endpoints_.find(endpoint);
        if (it == endpoints_.end()) throw std::out_of_range("no webhook endpoint '" + endpoint + "'");
        ep = it->second;
    }
    const TimeMs now = system_ms();
    std::string delivery_id = "ping-" + std::to_string(now);
    const json payload = {{"id", delivery_id},      {"type", "ping"},
                          {"farm", opt_.farm_name}, {"occurred_at", time::format_utc_ms(now)},
                          {"event", nullptr},       {"text", "test send by " + by}};
    queue(ep, delivery_id, 0, "ping", payload.dump());
    {
        std::lock_guard<std::mutex> lock(mu_);
        wake_ = true;
    }
    cv_.notify_all();
    return delivery_id;
}

WebhookSender::Stats WebhookSender::stats() const {
    return {delivered_.load(), retried_.load(), given_up_.load(), queued_.load()};
}

void WebhookSender::loop() {
    while (true) {
        {
            std::lock_guard<std::mutex> lock(mu_);
            if (stop_) return;
            wake_ = false;
        }
        std::vector<store::WebhookJob> due;
        std::optional<TimeMs> next;
        try {
            due = store_.due_webhooks(system_ms(), 16);  // a few at a time: the queue stays in the store
            if (due.empty()) next = store_.next_webhook_due();
        } catch (const std::exception& e) {
            spdlog::error("webhook queue: {}", e.what());
        }
        for (const auto& job : due) {
            {
                std::lock_guard<std::mutex> lock(mu_);
                if (stop_) return;
            }
            attempt(job);
        }
        if (!due.empty()) continue;
        std::unique_lock<std::mutex> lock(mu_);
        const TimeMs wait_ms = next ? std::clamp<TimeMs>(*next - system_ms(), 0, 30'000) : 30'000;
        cv_.wait_for(lock, std::chrono::milliseconds(wait_ms), [this] { return stop_ || wake_; });
    }
}

void WebhookSender::attempt(const store::WebhookJob& job) {
    store::WebhookEndpoint ep;
    bool known = false;
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (auto it = endpoints_.find(job.endpoint); it != endpoints_.end()) {
            ep = it->second;
            known = true;
        }
    }
    store::WebhookDelivery d;
    d.endpoint = job.endpoint;
    d.delivery_id = job.delivery_id;
    d.event_id = job.event_id;
    d.type = job.type;
    d.attempt = job.attempts + 1;
    const TimeMs t0 = system_ms();
    d.at_ms = t0;
    std::string why;
    const auto url = known ? farm::parse_http_url(ep.url, why) : std::nullopt;
    if (!known || !ep.enabled || !url) {
        // nothing to send it to: the end of this delivery, said in its history
        d.outcome = "dropped";
        d.attempt = job.attempts;
        d.error = !known        ? "the endpoint was removed"
                  : !ep.enabled ? "the endpoint is disabled"
                                : "the endpoint's URL " + why;
        try {
            store_.record_webhook_attempt(job.id, d, std::nullopt);
        } catch (const std::exception& e) {
            spdlog::error("webhook {}: {}", job.endpoint, e.what());
        }
        return;
    }
    const std::int64_t ts = t0 / 1000;
    const WebhookHeaders headers = {{"Content-Type", "application/json"},
                                    {"User-Agent", "feeder-gateway"},
                                    {"X-Feeder-Event", job.type},
                                    {"X-Feeder-Delivery", job.delivery_id},
                                    {"X-Feeder-Attempt", std::to_string(d.attempt)},
                                    {"X-Feeder-Timestamp", std::to_string(ts)},
                                    {"X-Feeder-Signature", webhook_signature(ep.secret, ts, job.body)}};
    WebhookHttpResult r;
    try {
        r = post_(*url, headers, job.body, opt_.timeout_ms);
    } catch (const std::exception& e) {
        r.error = e.what();
    }
    d.duration_ms = std::max<std::int64_t>(0, system_ms() - t0);
    d.status_code = r.status;
    d.error = r.error;
    std::optional<TimeMs> retry_at;
    if (r.status && *r.status >= 200 && *r.status < 300) {
        d.outcome = "delivered";
        ++delivered_;
    } else if (d.attempt < opt_.max_attempts) {
        d.outcome = "retry";
        retry_at = system_ms() + webhook_retry_delay_ms(d.attempt, opt_.first_retry_ms);
        if (d.error.empty()) d.error = "the receiver answered " + std::to_string(r.status.value_or(0));
        ++retried_;
    } else {
        d.outcome = "gave_up";
        if (d.error.empty()) d.error = "the receiver answered " + std::to_string(r.status.value_or(0));
        d.error +=
            " (attempt " + std::to_string(d.attempt) + " of " + std::to_string(opt_.max_attempts) + ": given up)";
        ++given_up_;
        spdlog::warn("webhook {}: {} given up after {} attempts", job.endpoint, job.delivery_id, d.attempt);
    }
    try {
        store_.record_webhook_attempt(job.id, d, retry_at);
    } catch (const std::exception& e) {
        spdlog::error("webhook {}: attempt not recorded: {}", job.endpoint, e.what());
    }
}

}  // namespace feeder::service
