// Test support: a minimal blocking HTTP/1.1 client over a loopback socket (one request per connection).
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstring>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

namespace feeder::test {

struct HttpReply {
    int status = 0;
    std::string body;
    nlohmann::json json() const { return nlohmann::json::parse(body); }
};

// Sends one request to 127.0.0.1:port and reads the answer to the end (Connection: close).
// status 0 = could not connect.
inline HttpReply http(int port, const std::string& method, const std::string& target, const std::string& token = "",
                      const std::string& body = "", const std::string& content_type = "application/json") {
    HttpReply r;
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    if (fd < 0) return r;
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<uint16_t>(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    timeval tv{30, 0};
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
        close(fd);
        return r;
    }
    std::string req = method + " " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n";
    if (!token.empty()) req += "Authorization: Bearer " + token + "\r\n";
    if (!body.empty())
        req += "Content-Type: " + content_type + "\r\nContent-Length: " + std::to_string(body.size()) + "\r\n";
    req += "\r\n" + body;
    for (std::size_t off = 0; off < req.size();) {
        const ssize_t n = send(fd, req.data() + off, req.size() - off, MSG_NOSIGNAL);
        if (n <= 0) {
            close(fd);
            return r;
        }
        off += static_cast<std::size_t>(n);
    }
    std::string raw;
    char buf[8192];
    for (ssize_t n; (n = recv(fd, buf, sizeof buf, 0)) > 0;) raw.append(buf, static_cast<std::size_t>(n));
    close(fd);
    const auto sp = raw.find(' ');
    const auto hdr_end = raw.find("\r\n\r\n");
    if (sp == std::string::npos || hdr_end == std::string::npos) return r;
    r.status = std::atoi(raw.c_str() + sp + 1);
    std::string headers = raw.substr(0, hdr_end);
    r.body = raw.substr(hdr_end + 4);
    // chunked answers (Beast uses them for some bodies): join the chunks
    for (auto& c : headers) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (headers.find("transfer-encoding: chunked") != std::string::npos) {
        std::string out;
        std::size_t pos = 0;
        while (pos < r.body.size()) {
            const auto eol = r.body.find("\r\n", pos);
            if (eol == std::string::npos) break;
            const std::size_t len = std::stoul(r.body.substr(pos, eol - pos), nullptr, 16);
            if (len == 0) break;
            out += r.body.substr(eol + 2, len);
            pos = eol + 2 + len + 2;
        }
        r.body = out;
    }
    return r;
}

}  // namespace feeder::test
