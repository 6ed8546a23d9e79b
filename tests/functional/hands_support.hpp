// A client of feeder-sitl's --hands socket for the functional tests: a command out, its JSON line back.
#pragma once
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <string>

#include <nlohmann/json.hpp>

namespace feeder::test {

// One client of the hands socket: a command out, its one JSON line back.
struct Hands {
    int fd = -1;
    std::string buf;
    explicit Hands(const std::string& path) {
        fd = socket(AF_UNIX, SOCK_STREAM, 0);
        sockaddr_un a{};
        a.sun_family = AF_UNIX;
        std::snprintf(a.sun_path, sizeof a.sun_path, "%s", path.c_str());
        if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
            close(fd);
            fd = -1;
        }
    }
    ~Hands() {
        if (fd >= 0) close(fd);
    }
    nlohmann::json ask(const std::string& line) {
        const std::string l = line + "\n";
        if (fd < 0 || write(fd, l.data(), l.size()) != static_cast<ssize_t>(l.size())) return nlohmann::json();
        const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
        for (;;) {
            const auto nl = buf.find('\n');
            if (nl != std::string::npos) {
                const std::string got = buf.substr(0, nl);
                buf.erase(0, nl + 1);
                return nlohmann::json::parse(got);
            }
            if (std::chrono::steady_clock::now() > deadline) return nlohmann::json();
            pollfd p{fd, POLLIN, 0};
            if (poll(&p, 1, 50) <= 0) continue;
            char b[512];
            const ssize_t k = read(fd, b, sizeof b);
            if (k <= 0) return nlohmann::json();
            buf.append(b, static_cast<size_t>(k));
        }
    }
};

}  // namespace feeder::test
