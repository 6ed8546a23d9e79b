// The real Beast client against a one-connection POSIX-socket server: bytes on the wire, answers, failures.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <map>
#include <thread>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include "fake_gateway.hpp"
#include "feeder/ctl/http_client.hpp"

using namespace feeder::ctl;
using namespace std::chrono_literals;

namespace {

// Listens on 127.0.0.1 (a free port), accepts one connection, reads one request (headers and
// Content-Length bytes of body), answers with the canned bytes (or not at all) and closes.
class OneShotServer {
public:
    explicit OneShotServer(std::string response, bool answer = true) : response_(std::move(response)), answer_(answer) {
        fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        if (::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(fd_, 1) != 0)
            throw std::runtime_error("test server: bind/listen failed");
        socklen_t len = sizeof a;
        ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
        port_ = ntohs(a.sin_port);
        thread_ = std::thread([this] { serve(); });
    }
    ~OneShotServer() {
        stop_ = true;
        if (thread_.joinable()) thread_.join();
        ::close(fd_);
    }
    int port() const { return port_; }
    Endpoint endpoint() const {
        Endpoint e;
        e.host = "127.0.0.1";
        e.port = std::to_string(port_);
        e.url = "http://127.0.0.1:" + e.port;
        return e;
    }
    // The raw request, once the exchange is over.
    std::string received() {
        if (thread_.joinable()) thread_.join();
        return received_;
    }

private:
    // Waits for fd to be readable, giving up after 5 s or when the test ends.
    bool readable(int fd) {
        for (int waited = 0; waited < 5000 && !stop_; waited += 50) {
            pollfd p{fd, POLLIN, 0};
            if (::poll(&p, 1, 50) > 0) return true;
        }
        return false;
    }
    void serve() {
        if (!readable(fd_)) return;
        const int c = ::accept(fd_, nullptr, nullptr);
        if (c < 0) return;
        std::size_t need = std::string::npos;
        char buf[4096];
        while (readable(c)) {
            const ssize_t n = ::recv(c, buf, sizeof buf, 0);
            if (n <= 0) break;
            received_.append(buf, static_cast<std::size_t>(n));
            const auto end = received_.find("\r\n\r\n");
            if (end != std::string::npos && need == std::string::npos) {
                std::string head = received_.substr(0, end);
                std::transform(head.begin(), head.end(), head.begin(),
                               [](unsigned char ch) { return std::tolower(ch); });
                const auto cl = head.find("\r\ncontent-length:");
                need = end + 4 + (cl == std::string::npos ? 0 : std::stoul(head.substr(cl + 17)));
            }
            if (need != std::string::npos && received_.size() >= need) break;
        }
        if (answer_) {
            ::send(c, response_.data(), response_.size(), MSG_NOSIGNAL);
        } else {
            while (readable(c) && ::recv(c, buf, sizeof buf, 0) > 0) {
            }  // hold the connection open without answering, until the client gives up
        }
        ::close(c);
    }

    std::string response_;
    bool answer_;
    int fd_ = -1;
    int port_ = 0;
    std::atomic<bool> stop_{false};
    std::thread thread_;
    std::string received_;
};

struct Parsed {
    std::string request_line;
    std::map<std::string, std::string> headers;  // lowercase names
    std::string body;
};

Parsed parse(const std::string& raw) {
    Parsed p;
    const auto end = raw.find("\r\n\r\n");
    const std::string head = raw.substr(0, end);
    p.body = end == std::string::npos ? "" : raw.substr(end + 4);
    std::size_t pos = head.find("\r\n");
    p.request_line = head.substr(0, pos);
    while (pos != std::string::npos) {
        const std::size_t next = head.find("\r\n", pos + 2);
        const std::string line = head.substr(pos + 2, next == std::string::npos ? std::string::npos : next - pos - 2);
        const auto colon = line.find(':');
        std::string name = line.substr(0, colon);
        std::transform(name.begin(), name.end(), name.begin(), [](unsigned char ch) { return std::tolower(ch); });
        p.headers[name] = line.substr(line.find_first_not_of(' ', colon + 1));
        pos = next;
    }
    return p;
}

// A port with nothing listening: bound (so nobody else takes it during the test) but not listening.
struct ClosedPort {
    int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    int port = 0;
    ClosedPort() {
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        (void)::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
        socklen_t len = sizeof a;
        ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
        port = ntohs(a.sin_port);
    }
    ~ClosedPort() { ::close(fd); }
};

}  // namespace

TEST(CtlHttpClient, SendsRequestLineHostAuthorizationContentTypeAndBody) {
    const std::string body = R"({"dose":{"id":42,"dispenser":"d1","target_g":120,"status":"pending"},"created":true})";
    const std::string created =
        "HTTP/1.1 201 Created\r\nContent-Type: application/json\r\nContent-Length: " + std::to_string(body.size()) +
        "\r\nConnection: close\r\n\r\n" + body;
    OneShotServer server(created);
    const std::string sent = R"({"dispenser":"d1","target_g":120.0})";
    const HttpResult r = request(server.endpoint(), "POST", "/api/v1/doses", sent,
                                 {{"Authorization", "Bearer tok-123"}, {"Accept", "application/json"}}, 5s);
    EXPECT_EQ(r.status, 201);
    EXPECT_EQ(r.content_type, "application/json");
    EXPECT_EQ(r.body, body);
    EXPECT_EQ(header_value(r.headers, "content-length"), std::to_string(body.size()));

    const Parsed p = parse(server.received());
    EXPECT_EQ(p.request_line, "POST /api/v1/doses HTTP/1.1");
    EXPECT_EQ(p.headers.at("host"), "127.0.0.1:" + std::to_string(server.port()));
    EXPECT_EQ(p.headers.at("authorization"), "Bearer tok-123");
    EXPECT_EQ(p.headers.at("content-type"), "application/json");
    EXPECT_EQ(p.headers.at("content-length"), std::to_string(sent.size()));
    EXPECT_EQ(p.headers.at("accept"), "application/json");
    EXPECT_EQ(p.headers.at("connection"), "close");
    EXPECT_EQ(p.body, sent);
}

TEST(CtlHttpClient, FeederctlEndToEndSendsTheDoseWithToken) {
    const std::string body =
        R"({"dose":{"id":42,"pond":"p1","zone":"z1","dispenser":"d1","target_g":120,"status":"pending"},"created":true})";
    OneShotServer server("HTTP/1.1 201 Created\r\nContent-Type: application/json\r\nContent-Length: " +
                         std::to_string(body.size()) + "\r\n\r\n" + body);
    test::Runner runner;
    const Transport real = &request;
    const int code = runner.run({"--url", "http://127.0.0.1:" + std::to_string(server.port()) + "/gw", "--token", "T0K",
                                 "dose", "--dispenser", "d1", "--grams", "120", "--request-id", "r1"},
                                &real);
    EXPECT_EQ(code, 0) << runner.err;
    EXPECT_EQ(runner.out, "dose 42: dispenser d1 (pond p1, zone z1), target 120.0 g, pending\n");
    const Parsed p = parse(server.received());
    EXPECT_EQ(p.request_line, "POST /gw/api/v1/doses HTTP/1.1");
    EXPECT_EQ(p.headers.at("authorization"), "Bearer T0K");
    EXPECT_EQ(p.headers.at("content-type"), "application/json");
    EXPECT_EQ(nlohmann::json::parse(p.body),
              nlohmann::json({{"dispenser", "d1"}, {"target_g", 120.0}, {"request_id", "r1"}}));
}

TEST(CtlHttpClient, ProblemJson400IsAResultAndRenderedWithExitTwo) {
    const std::string problem =
        R"({"type":"about:blank","title":"Invalid request","status":400,"detail":"target_g is out of range",)"
        R"("errors":[{"pointer":"/target_g","detail":"must be at most 2000"}]})";
    const std::string response =
        "HTTP/1.1 400 Bad Request\r\nContent-Type: application/problem+json\r\nContent-Length: " +
        std::to_string(problem.size()) + "\r\n\r\n" + problem;
    {
        OneShotServer server(response);
        const HttpResult r = request(server.endpoint(), "POST", "/api/v1/doses", "{}", {}, 5s);
        EXPECT_EQ(r.status, 400);
        EXPECT_EQ(r.content_type, "application/problem+json");
        EXPECT_EQ(r.body, problem);
    }
    OneShotServer server(response);
    test::Runner runner;
    const Transport real = &request;
    EXPECT_EQ(runner.run({"--url", "http://127.0.0.1:" + std::to_string(server.port()), "dose", "--dispenser", "d1",
                          "--grams", "5000"},
                         &real),
              2);
    EXPECT_EQ(runner.err, "feederctl: Invalid request: target_g is out of range\n  /target_g: must be at most 2000\n");
}

TEST(CtlHttpClient, ChunkedAnswerWithoutBodyLimitTrouble) {
    // 10 MB: above Beast's default body limit of 8 MB, which would cut a long export off
    const std::string chunk(1 << 20, 'x');
    std::string response = "HTTP/1.1 200 OK\r\nContent-Type: text/csv\r\nTransfer-Encoding: chunked\r\n\r\n";
    for (int i = 0; i < 10; ++i) response += "100000\r\n" + chunk + "\r\n";
    response += "0\r\n\r\n";
    OneShotServer server(response);
    const HttpResult r = request(server.endpoint(), "GET", "/api/v1/export/doses.csv?from=a", "", {}, 10s);
    EXPECT_EQ(r.status, 200);
    EXPECT_EQ(r.body.size(), 10u << 20);
    const Parsed p = parse(server.received());
    EXPECT_EQ(p.request_line, "GET /api/v1/export/doses.csv?from=a HTTP/1.1");
    EXPECT_EQ(p.headers.count("content-type"), 0u);  // a GET without body says nothing about one
    EXPECT_EQ(p.body, "");
}

TEST(CtlHttpClient, ConnectionRefusedNamesTheAddressAndTheOsError) {
    ClosedPort closed;
    Endpoint e;
    e.host = "127.0.0.1";
    e.port = std::to_string(closed.port);
    try {
        request(e, "GET", "/api/v1/farm", "", {}, 2s);
        FAIL() << "no error";
    } catch (const ConnectionError& err) {
        EXPECT_EQ(std::string(err.what()), "cannot connect to 127.0.0.1:" + e.port +
                                               ": Connection refused — is feeder-gateway running? (--url)");
        EXPECT_FALSE(err.sent());
    }
    test::Runner runner;
    const Transport real = &request;
    EXPECT_EQ(runner.run({"--url", "http://127.0.0.1:" + e.port, "status"}, &real), 4);
    EXPECT_NE(runner.err.find("Connection refused"), std::string::npos) << runner.err;
}

TEST(CtlHttpClient, SilentServerTimesOutWithinTheTimeout) {
    OneShotServer server("", /*answer=*/false);
    const auto t0 = std::chrono::steady_clock::now();
    try {
        request(server.endpoint(), "GET", "/api/v1/healthz", "", {}, 300ms);
        FAIL() << "no error";
    } catch (const ConnectionError& err) {
        EXPECT_NE(std::string(err.what()).find("no answer from 127.0.0.1:"), std::string::npos) << err.what();
        EXPECT_NE(std::string(err.what()).find("--timeout"), std::string::npos) << err.what();
        EXPECT_TRUE(err.sent());
    }
    const auto took = std::chrono::steady_clock::now() - t0;
    EXPECT_GE(took, 250ms);
    EXPECT_LT(took, 3s);
}

TEST(CtlHttpClient, ConnectionClosedBeforeTheAnswerIsAFailureNotAResult) {
    OneShotServer server("HTTP/1.1 200 OK\r\nContent-Length: 100\r\n\r\nshort");
    EXPECT_THROW(request(server.endpoint(), "GET", "/api/v1/farm", "", {}, 5s), ConnectionError);
}

TEST(CtlHttpClient, UnresolvableHostIsAConnectionError) {
    Endpoint e;
    e.host = "no-such-host.invalid";  // RFC 6761: never resolves
    e.port = "8080";
    EXPECT_THROW(request(e, "GET", "/api/v1/farm", "", {}, 2s), ConnectionError);
}
