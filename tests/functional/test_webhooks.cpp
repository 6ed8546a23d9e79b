// Issue 14: the gateway posts a raised and a cleared alarm, HMAC-signed, to a receiver on loopback, retrying after a 500.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sodium.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "farm_rig.hpp"
#include "http_support.hpp"
#include "proc_support.hpp"

namespace {

using namespace std::chrono_literals;
using feeder::test::FarmRig;
using feeder::test::http;
using feeder::test::wait_until;
using json = nlohmann::json;

constexpr const char* kSecret = "receiver-and-gateway-share-this-0123";

// A webhook receiver on 127.0.0.1 (an ephemeral port): reads each request whole (Content-Length), keeps it,
// answers 500 to the first `fail_first` and 200 to the rest, one connection at a time.
class Receiver {
public:
    struct Request {
        std::string method, target, body;
        std::map<std::string, std::string> headers;  // names lower-cased
        int answered = 0;
    };
    explicit Receiver(int fail_first) : fail_first_(fail_first) {
        fd_ = socket(AF_INET, SOCK_STREAM, 0);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        if (bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || listen(fd_, 16) != 0)
            throw std::runtime_error("receiver: bind/listen");
        socklen_t len = sizeof a;
        getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
        port_ = ntohs(a.sin_port);
        thread_ = std::thread([this] { serve(); });
    }
    ~Receiver() {
        stop_ = true;
        thread_.join();
        close(fd_);
    }
    Receiver(const Receiver&) = delete;
    Receiver& operator=(const Receiver&) = delete;
    int port() const { return port_; }
    std::vector<Request> requests() {
        std::lock_guard<std::mutex> g(mu_);
        return got_;
    }

private:
    void serve() {
        while (!stop_) {
            pollfd p{fd_, POLLIN, 0};
            if (poll(&p, 1, 100) <= 0) continue;
            const int c = accept(fd_, nullptr, nullptr);
            if (c < 0) continue;
            timeval tv{5, 0};
            setsockopt(c, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
            std::string raw;
            char buf[4096];
            std::size_t need = std::string::npos;
            while (need == std::string::npos || raw.size() < need) {
                const ssize_t n = recv(c, buf, sizeof buf, 0);
                if (n <= 0) break;
                raw.append(buf, static_cast<std::size_t>(n));
                const auto end = raw.find("\r\n\r\n");
                if (need == std::string::npos && end != std::string::npos) {
                    std::string head = raw.substr(0, end);
                    std::transform(head.begin(), head.end(), head.begin(),
                                   [](unsigned char ch) { return std::tolower(ch); });
                    const auto cl = head.find("content-length:");
                    need = end + 4 + (cl == std::string::npos ? 0 : std::stoul(head.substr(cl + 15)));
                }
            }
            Request r = parse(raw);
            int status = 200;
            {
                std::lock_guard<std::mutex> g(mu_);
                status = static_cast<int>(got_.size()) < fail_first_ ? 500 : 200;
                r.answered = status;
                got_.push_back(r);
            }
            const std::string reply = "HTTP/1.1 " + std::to_string(status) +
                                      (status == 200 ? " OK" : " Internal Server Error") +
                                      "\r\nContent-Length: 0\r\nConnection: close\r\n\r\n";
            send(c, reply.data(), reply.size(), MSG_NOSIGNAL);
            close(c);
        }
    }
    static Request parse(const std::string& raw) {
        Request r;
        const auto end = raw.find("\r\n\r\n");
        if (end == std::string::npos) return r;
        r.body = raw.substr(end + 4);
        std::size_t pos = 0;
        bool first = true;
        while (pos < end) {
            auto eol = raw.find("\r\n", pos);
            if (eol == std::string::npos || eol > end) eol = end;
            const std::string line = raw.substr(pos, eol - pos);
            if (first) {
                const auto sp = line.find(' ');
                r.method = line.substr(0, sp);
                r.target = line.substr(sp + 1, line.find(' ', sp + 1) - sp - 1);
                first = false;
            } else if (const auto colon = line.find(':'); colon != std::string::npos) {
                std::string k = line.substr(0, colon);
                std::transform(k.begin(), k.end(), k.begin(), [](unsigned char ch) { return std::tolower(ch); });
                std::string v = line.substr(colon + 1);
                v.erase(0, v.find_first_not_of(' '));
                r.headers[k] = v;
            }
            pos = eol + 2;
        }
        return r;
    }
    int fd_ = -1, port_ = 0, fail_first_ = 0;
    std::atomic<bool> stop_{false};
    std::mutex mu_;
    std::vector<Request> got_;
    std::thread thread_;
};

// The receiver's side of the contract (openapi.json WebhookPayload), with libsodium and nothing of the gateway's.
bool signature_valid(const Receiver::Request& r) {
    const auto ts = r.headers.find("x-feeder-timestamp");
    const auto sig = r.headers.find("x-feeder-signature");
    if (ts == r.headers.end() || sig == r.headers.end()) return false;
    if (std::llabs(std::atoll(ts->second.c_str()) - static_cast<long long>(std::time(nullptr))) > 300) return false;
    const std::string msg = ts->second + "." + r.body;
    unsigned char mac[crypto_auth_hmacsha256_BYTES];
    crypto_auth_hmacsha256_state st;
    crypto_auth_hmacsha256_init(&st, reinterpret_cast<const unsigned char*>(kSecret), std::strlen(kSecret));
    crypto_auth_hmacsha256_update(&st, reinterpret_cast<const unsigned char*>(msg.data()), msg.size());
    crypto_auth_hmacsha256_final(&st, mac);
    char hex[2 * sizeof mac + 1];
    sodium_bin2hex(hex, sizeof hex, mac, sizeof mac);
    const std::string want = std::string("sha256=") + hex;
    return want.size() == sig->second.size() && sodium_memcmp(want.data(), sig->second.data(), want.size()) == 0;
}

}  // namespace

// A line's simulator stops: its units go offline (an alarm each), then it starts again (each cleared). Every
// alarm change reaches the receiver signed; the first delivery, answered 500, comes again; all are recorded.
TEST(Webhooks, ARaisedAndAClearedAlarmReachALocalReceiverSigned) {
    ASSERT_GE(sodium_init(), 0);
    Receiver rx(1);
    FarmRig rig("webhooks", 600);
    json farm = json::parse(feeder::test::slurp(rig.dir() / "farm.json"));
    farm["webhooks"] = json::array({{{"id", "phone-relay"},
                                     {"url", "http://127.0.0.1:" + std::to_string(rx.port()) + "/alarms"},
                                     {"secret", kSecret},
                                     {"events", {"alarm.*"}},
                                     {"description", "the night shift's SMS relay"}}});
    std::ofstream(rig.dir() / "farm.json") << farm.dump(2);
    rig.start_gateway("2026-12-14T08:00:00+07:00", 1);  // no meal due for hours
    ASSERT_TRUE(wait_until([&] { return rig.all_online(); }, 60s)) << rig.logs();

    const auto has = [&](const std::string& type) {
        for (const auto& r : rx.requests()) {
            if (r.answered != 200) continue;
            const json b = json::parse(r.body, nullptr, false);
            if (!b.is_discarded() && b["type"] == type && b["event"]["kind"] == "unit_offline") return true;
        }
        return false;
    };
    rig.stop_sitl("a");
    ASSERT_TRUE(wait_until([&] { return has("alarm.raised"); }, 60s)) << rig.logs();
    rig.start_sitl("a");
    ASSERT_TRUE(wait_until([&] { return has("alarm.cleared"); }, 90s)) << rig.logs();

    const auto reqs = rx.requests();
    ASSERT_GE(reqs.size(), 3u);
    std::map<std::string, std::vector<int>> attempts;  // delivery id -> the answers it got
    for (const auto& r : reqs) {
        EXPECT_EQ(r.method, "POST");
        EXPECT_EQ(r.target, "/alarms");
        EXPECT_EQ(r.headers.at("content-type"), "application/json");
        EXPECT_TRUE(signature_valid(r)) << r.headers.at("x-feeder-signature") << " over " << r.body;
        const json b = json::parse(r.body);
        EXPECT_EQ(b["id"], r.headers.at("x-feeder-delivery"));
        EXPECT_EQ(b["type"], r.headers.at("x-feeder-event"));
        EXPECT_EQ(b["event"]["severity"], "alarm");
        attempts[b["id"].get<std::string>()].push_back(r.answered);
    }
    // the first delivery was answered 500 and came again, and then was taken
    const auto& first = attempts[json::parse(reqs[0].body)["id"].get<std::string>()];
    ASSERT_GE(first.size(), 2u);
    EXPECT_EQ(first[0], 500);
    EXPECT_EQ(first[1], 200);
    const std::string first_id = reqs[0].headers.at("x-feeder-delivery");
    EXPECT_EQ(reqs[0].headers.at("x-feeder-attempt"), "1");
    for (std::size_t i = 1; i < reqs.size(); ++i)
        if (reqs[i].headers.at("x-feeder-delivery") == first_id) {
            EXPECT_EQ(reqs[i].headers.at("x-feeder-attempt"), "2");
            EXPECT_EQ(reqs[i].body, reqs[0].body) << "every attempt signs the same bytes";
            break;
        }
    // a tampered body does not verify: the check above can fail
    Receiver::Request forged = reqs.back();
    forged.body.replace(forged.body.find("unit_offline"), 12, "unit_onlinex");
    EXPECT_FALSE(signature_valid(forged));

    // the gateway's own record of every attempt, over the API (admin), the 500 among them
    const auto r = http(rig.port(), "GET", "/api/v1/webhooks/phone-relay/deliveries?limit=200", "demo-admin");
    ASSERT_EQ(r.status, 200) << r.body;
    const json items = r.json()["items"];
    int retried = 0, delivered = 0;
    for (const auto& d : items) {
        if (d["outcome"] == "retry" && d["status_code"] == 500) ++retried;
        if (d["outcome"] == "delivered" && d["status_code"] == 200) ++delivered;
    }
    EXPECT_EQ(retried, 1) << items.dump(1);
    EXPECT_EQ(delivered, static_cast<int>(reqs.size()) - 1) << items.dump(1);
    const auto w = http(rig.port(), "GET", "/api/v1/webhooks/phone-relay", "demo-admin");
    ASSERT_EQ(w.status, 200);
    EXPECT_EQ(w.body.find(kSecret), std::string::npos) << "the secret is write-only";
    EXPECT_EQ(http(rig.port(), "GET", "/api/v1/webhooks", "demo-operator").status, 403) << "admin only";
}
