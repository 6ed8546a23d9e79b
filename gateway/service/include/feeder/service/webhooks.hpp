// Outgoing webhooks (issue 14): alarms and chosen events posted, HMAC-signed, to endpoints, retried with backoff.
//
// The core hands every event change (raised, cleared, acknowledged) to offer() once its locks are
// released. offer() picks the enabled endpoints that ask for it, fixes each delivery's body and
// queues it in the store (webhook_queue: a restart resends what was not delivered), then wakes the
// sender. The sender is its own thread: it posts one delivery at a time (plain HTTP/1.1, Beast, in
// webhook_http.cpp only), records every attempt (webhook_deliveries), and reschedules a failure
// after 1, 2, 4 ... s until max_attempts, when it records that it gave up. Nothing here takes a lock
// of the core, and the core never waits for a receiver.
//
// Signing: X-Feeder-Signature: sha256=<hex HMAC-SHA256(secret, timestamp + "." + body)>, with
// X-Feeder-Timestamp: <Unix seconds> sent beside it. A receiver recomputes the HMAC over the exact
// bytes it received, compares in constant time, refuses a timestamp more than 5 minutes from its own
// clock (a replay), and drops a delivery id it has seen (a retry of one that arrived).
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "feeder/farm/farm.hpp"
#include "feeder/service/stream.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

// Lowercase hex of HMAC-SHA256(key, message) (libsodium's crypto_auth_hmacsha256, any key length).
std::string hmac_sha256_hex(const std::string& key, const std::string& message);
// The X-Feeder-Signature value for a body sent at `timestamp_s`: "sha256=" + hex over "<ts>.<body>".
std::string webhook_signature(const std::string& secret, std::int64_t timestamp_s, const std::string& body);
// How long after its `attempts_made`-th failed attempt (1, 2, ...) a delivery is tried again:
// first_ms, then doubled each time (1 s, 2 s, 4 s ... by default).
std::int64_t webhook_retry_delay_ms(int attempts_made, std::int64_t first_ms);
// The delivery type of an event change ("alarm.raised", "alarm.cleared", "alarm.acknowledged",
// "event"), or "" when none is ever sent (a warning cleared or acknowledged).
std::string webhook_type(const store::EventRecord& e, EventChange change);
// Whether an endpoint asking for `events` (farm::Webhook::events) is sent this change.
bool webhook_matches(const std::vector<std::string>& events, const store::EventRecord& e, EventChange change);

struct WebhookOptions {
    int max_attempts = 8;                       // then the delivery is given up (recorded)
    std::int64_t first_retry_ms = 1000;         // doubled after each failure
    std::int64_t timeout_ms = 5000;             // connect + send + answer, per attempt
    std::size_t queue_cap_per_endpoint = 1000;  // the oldest beyond are dropped (recorded)
    std::string farm_name;
};

// One POST's outcome: an HTTP status, or none and why.
struct WebhookHttpResult {
    std::optional<int> status;
    std::string error;
};
using WebhookHeaders = std::vector<std::pair<std::string, std::string>>;
using WebhookPostFn = std::function<WebhookHttpResult(const farm::HttpUrl& url, const WebhookHeaders& headers,
                                                      const std::string& body, std::int64_t timeout_ms)>;
// The plain HTTP/1.1 POST (Boost.Beast, webhook_http.cpp): connects, sends, reads the status line
// and the answer, all within timeout_ms.
WebhookHttpResult webhook_http_post(const farm::HttpUrl& url, const WebhookHeaders& headers, const std::string& body,
                                    std::int64_t timeout_ms);

class WebhookSender {
public:
    struct Stats {
        std::uint64_t delivered = 0, retried = 0, given_up = 0, queued = 0;
    };

    WebhookSender(store::Store& store, WebhookOptions options, WebhookPostFn post = webhook_http_post);
    ~WebhookSender();  // stops the thread; what is queued stays in the store
    WebhookSender(const WebhookSender&) = delete;
    WebhookSender& operator=(const WebhookSender&) = delete;

    // Starts the sender thread (what an earlier run left queued goes first).
    void start();
    void stop();
    // The endpoints as the store has them now (after an edit through the API).
    void reload();
    // An event change: a delivery queued for each enabled endpoint that asks for it. Returns how many.
    // Call with no component lock held (it writes to the store).
    int offer(const store::EventRecord& e, EventChange change);
    // A "ping" to one endpoint, queued like any delivery; returns its delivery id. Throws
    // std::out_of_range when there is no such endpoint.
    std::string test(const std::string& endpoint, const std::string& by);
    Stats stats() const;

private:
    void loop();
    void attempt(const store::WebhookJob& job);
    bool queue(const store::WebhookEndpoint& ep, const std::string& delivery_id, std::int64_t event_id,
               const std::string& type, const std::string& body);

    store::Store& store_;
    const WebhookOptions opt_;
    WebhookPostFn post_;

    mutable std::mutex mu_;  // leaf: the endpoints, the wake-up, stop_
    std::condition_variable cv_;
    std::map<std::string, store::WebhookEndpoint> endpoints_;
    bool stop_ = false, wake_ = false;
    std::thread thread_;
    std::atomic<std::uint64_t> delivered_{0}, retried_{0}, given_up_{0}, queued_{0};
};

}  // namespace feeder::service
