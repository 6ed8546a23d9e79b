// Test support: child processes with their output in a log file, reading a file whole or as JSON lines, waiting for a condition.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace feeder::test {

// A child process from argv, stdout and stderr appended to `log`; SIGTERM and a bounded wait at the end.
struct Child {
    pid_t pid = -1;
    Child() = default;
    Child(std::vector<std::string> args, const std::filesystem::path& log) { start(std::move(args), log); }
    void start(std::vector<std::string> args, const std::filesystem::path& log) {
        // Everything the child needs is made before the fork: between fork and exec only async-signal-safe
        // calls are allowed (a malloc there can hang for good if another thread held the heap's lock).
        std::vector<char*> argv;
        for (auto& a : args) argv.push_back(a.data());
        argv.push_back(nullptr);
        const std::string log_path = log.string();
        pid = fork();
        if (pid == 0) {
            const int fd = open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
            if (fd >= 0) {
                dup2(fd, 1);
                dup2(fd, 2);
            }
            execv(argv[0], argv.data());
            _exit(127);
        }
    }
    Child(const Child&) = delete;
    Child& operator=(const Child&) = delete;
    bool running() const {
        if (pid <= 0) return false;
        int st = 0;
        return waitpid(pid, &st, WNOHANG) == 0;
    }
    // SIGKILL now (a crash, a power cut of the process); the wait status.
    int kill_hard() {
        if (pid <= 0) return 0;
        ::kill(pid, SIGKILL);
        int st = 0;
        waitpid(pid, &st, 0);
        pid = -1;
        return st;
    }
    // SIGTERM, then up to 15 s for the exit (SIGKILL after that); the wait status, -1 if killed.
    int stop() {
        if (pid <= 0) return 0;
        ::kill(pid, SIGTERM);
        int st = 0;
        for (int i = 0; i < 300; ++i) {
            if (waitpid(pid, &st, WNOHANG) == pid) {
                pid = -1;
                return st;
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
        }
        ::kill(pid, SIGKILL);
        waitpid(pid, &st, 0);
        pid = -1;
        return -1;
    }
    ~Child() { stop(); }
};

// Polls f every `period` (200 ms) until it holds or `timeout` passes; f's last answer.
template <class F>
bool wait_until(F f, std::chrono::seconds timeout, std::chrono::milliseconds period = std::chrono::milliseconds(200)) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
        if (f()) return true;
        std::this_thread::sleep_for(period);
    }
    return f();
}

// The JSON objects of a file, a line each; other lines (log text, a line torn by kill -9) skipped.
inline std::vector<nlohmann::json> read_json_lines(const std::filesystem::path& p) {
    std::vector<nlohmann::json> out;
    std::ifstream f(p);
    for (std::string line; std::getline(f, line);) {
        if (line.empty() || line[0] != '{') continue;
        try {
            out.push_back(nlohmann::json::parse(line));
        } catch (const std::exception&) {}
    }
    return out;
}

inline std::string slurp(const std::filesystem::path& p) {
    std::ifstream f(p);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
}

}  // namespace feeder::test
