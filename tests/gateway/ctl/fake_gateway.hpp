// Test support: a recording fake Transport and a runner of feederctl's run() with captured output.
#pragma once

#include <deque>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/ctl/cli.hpp"
#include "feeder/ctl/http_client.hpp"

namespace feeder::ctl::test {

using json = nlohmann::json;

struct Call {
    Endpoint endpoint;
    std::string method, target, body;
    Headers headers;
    std::chrono::milliseconds timeout{};
    json body_json() const { return json::parse(body); }
};

inline HttpResult answer(const json& body, int status = 200) {
    return {status, "application/json", body.dump(), {{"Content-Type", "application/json"}}};
}

inline HttpResult problem(int status, const std::string& title, const std::string& detail,
                          const json& errors = json::array()) {
    json p = {{"type", "about:blank"}, {"title", title}, {"status", status}, {"detail", detail}};
    if (!errors.empty()) p["errors"] = errors;
    return {status, "application/problem+json", p.dump(), {{"Content-Type", "application/problem+json"}}};
}

// Answers calls from a queue (or a handler, when set) and records every call.
class FakeGateway {
public:
    std::vector<Call> calls;
    std::deque<HttpResult> answers;
    std::function<HttpResult(const Call&)> handler;

    Transport transport() {
        return [this](const Endpoint& ep, const std::string& method, const std::string& target, const std::string& body,
                      const Headers& headers, std::chrono::milliseconds timeout) {
            calls.push_back({ep, method, target, body, headers, timeout});
            if (handler) return handler(calls.back());
            if (answers.empty()) return problem(500, "Test", "no canned answer left for " + method + " " + target);
            HttpResult r = answers.front();
            answers.pop_front();
            return r;
        };
    }
};

// Runs feederctl with args (without argv[0]); output, error text and sleeps are kept.
struct Runner {
    FakeGateway gateway;
    std::map<std::string, std::string> env;
    std::string input;
    std::string out, err;
    std::vector<std::chrono::milliseconds> sleeps;
    std::time_t now = 0;  // 0: the real clock

    int run(std::vector<std::string> args, const Transport* transport = nullptr) {
        args.insert(args.begin(), "feederctl");
        std::vector<const char*> argv;
        for (const auto& a : args) argv.push_back(a.c_str());
        std::ostringstream o, e;
        std::istringstream in(input);
        Io io{o, e, in,
              [this](const std::string& name) -> std::optional<std::string> {
                  const auto it = env.find(name);
                  if (it == env.end()) return std::nullopt;
                  return it->second;
              },
              [this](std::chrono::milliseconds d) { sleeps.push_back(d); }};
        if (now != 0) io.now = [this] { return now; };
        const int code = feeder::ctl::run(static_cast<int>(argv.size()), argv.data(), io,
                                          transport ? *transport : gateway.transport());
        out = o.str();
        err = e.str();
        return code;
    }
    const Call& call(std::size_t i = 0) const { return gateway.calls.at(i); }
};

}  // namespace feeder::ctl::test
