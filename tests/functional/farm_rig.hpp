// Test support: the example farm as processes (gateway, a bridge per line, two feeder-sitl lines) with kills, restarts and the plants' truth.
#pragma once

#include <gtest/gtest.h>
#include <sys/types.h>
#include <unistd.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "http_support.hpp"
#include "proc_support.hpp"

namespace feeder::test {

constexpr const char* kOperator = "demo-operator";
constexpr const char* kViewer = "demo-viewer";

// What the rig's plants run: the defaults are the day test's (speed 3, no faults, all of the stock's
// shrimp replaced by `shrimp_count`); a soak asks for a faster plant and the simulator's faults.
struct RigOptions {
    int shrimp_count = 600;  // 0: the example farm's own stock
    bool hands = false;      // feeder-sitl --hands at hands-<line> (Hands in hands_support.hpp)
    int sitl_speed = 3;
    std::string sitl_faults;  // feeder-sitl --faults, the same on both lines ("" = none)
    unsigned seed_a = 11, seed_b = 12;
    std::string bridge_log_level;  // "" = the bridge's default
    bool flash = false;            // feeder-sitl --flash-dir flash-<line>: the units' program flash kept in files
};

// The plants' ground truth of one dose (feeder-sitl --truth): summed over lines and repeated lines.
struct DoseTruth {
    int lines = 0;       // truth lines written for this id (more than one: it ended twice)
    int executions = 0;  // physical starts counted by the plant
    double true_g = 0;   // what really left the belt (tray + pond), the last line's
    bool true_known = false;
    double reported_g = 0;  // what the unit's journal said
    std::string status;     // delivered, aborted, failed
    int unit = 0;
    std::string line;  // "a" or "b"
};

// Two RS-485 lines of simulated dispensers (pond-a on paper-lab motion, pond-b on random-sea), a
// bridge per line on a private DDS domain, and the gateway on a simulated farm clock.
class FarmRig {
public:
    FarmRig(const std::string& name, int shrimp_count)
        : FarmRig(name, [&] {
              RigOptions o;
              o.shrimp_count = shrimp_count;
              return o;
          }()) {}
    FarmRig(const std::string& name, const RigOptions& o) : opt_(o) {
        setenv("CYCLONEDDS_URI", "file://" FEEDER_DDS_LOOPBACK_XML, 1);
        domain_ = 1 + static_cast<int>((getpid() * 7919u + time(nullptr)) % 200);
        dir_ = std::filesystem::temp_directory_path() / ("feeder-" + name + "-" + std::to_string(getpid()));
        std::filesystem::remove_all(dir_);
        std::filesystem::create_directories(dir_);
        // the example farm with a stock small enough that a meal is tens of grams
        nlohmann::json farm = nlohmann::json::parse(slurp(std::string(FEEDER_CONFIG_DIR) + "/farm-example.json"));
        if (o.shrimp_count > 0)
            for (auto& p : farm["ponds"]) {
                p["stock"]["count"] = o.shrimp_count;
                p["stock"]["sampled_on"] = "2026-12-10";
            }
        std::ofstream(dir_ / "farm.json") << farm.dump(2);
        start_sitl("a");
        start_sitl("b");
        for (int i = 0; i < 1200 && !lines_up(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
        for (const char* l : {"a", "b"}) start_bridge(l);
    }
    // The simulated line "a" or "b": its units answer on the pty linked at line-<l>.
    void start_sitl(const std::string& l) {
        const std::string scen = FEEDER_SCENARIO_DIR;
        std::vector<std::string> args = {FEEDER_SITL_EXE,
                                         "--bus",
                                         (dir_ / ("line-" + l)).string(),
                                         "--units",
                                         "1-3",
                                         "--scenario",
                                         scen + (l == "a" ? "/paper-lab.json" : "/random-sea.json"),
                                         "--speed",
                                         std::to_string(opt_.sitl_speed),
                                         "--seed",
                                         std::to_string(l == "a" ? opt_.seed_a : opt_.seed_b),
                                         "--truth",
                                         (dir_ / ("truth-" + l + ".jsonl")).string()};
        if (!opt_.sitl_faults.empty()) {
            args.emplace_back("--faults");
            args.push_back(opt_.sitl_faults);
        }
        if (opt_.flash) {
            std::filesystem::create_directories(dir_ / ("flash-" + l));
            args.emplace_back("--flash-dir");
            args.push_back((dir_ / ("flash-" + l)).string());
        }
        if (opt_.hands) {
            args.emplace_back("--hands");
            args.push_back(hands_path(l));
        }
        (l == "a" ? sitl_a_ : sitl_b_).start(args, dir_ / ("sitl-" + l + ".log"));
    }
    std::string hands_path(const std::string& l) const { return (dir_ / ("hands-" + l)).string(); }
    // SIGTERM to line l's simulator: it prints its fault counts ("faults: N resets, ...") as it stops.
    int stop_sitl(const std::string& l) { return (l == "a" ? sitl_a_ : sitl_b_).stop(); }
    // The bridge of line "a" or "b" on its state folder (again, after stop_bridge: a restart).
    void start_bridge(const std::string& l) {
        auto& b = l == "a" ? bridge_a_ : bridge_b_;
        std::vector<std::string> args = {FEEDER_BRIDGE_EXE,
                                         "--bus",
                                         (dir_ / ("line-" + l)).string(),
                                         "--units",
                                         "1-3",
                                         "--state",
                                         (dir_ / ("state-" + l)).string(),
                                         "--dds",
                                         "--domain",
                                         std::to_string(domain_),
                                         "--bus-name",
                                         "line-" + l};
        if (!opt_.bridge_log_level.empty()) {
            args.emplace_back("--log-level");
            args.push_back(opt_.bridge_log_level);
        }
        b.start(args, dir_ / ("bridge-" + l + ".log"));
    }
    int stop_bridge(const std::string& l) { return (l == "a" ? bridge_a_ : bridge_b_).stop(); }
    int kill_bridge(const std::string& l) { return (l == "a" ? bridge_a_ : bridge_b_).kill_hard(); }
    ~FarmRig() {
        gateway_.stop();
        bridge_a_.stop();
        bridge_b_.stop();
        sitl_a_.stop();
        sitl_b_.stop();
        if (!::testing::Test::HasFailure()) std::filesystem::remove_all(dir_);
    }
    FarmRig(const FarmRig&) = delete;
    FarmRig& operator=(const FarmRig&) = delete;

    bool lines_up() const {
        return std::filesystem::is_symlink(dir_ / "line-a") && std::filesystem::is_symlink(dir_ / "line-b");
    }
    int domain() const { return domain_; }

    // Starts the gateway with its farm clock at `start` (RFC 3339), `scale` times real time.
    void start_gateway(const std::string& start, int scale, const std::vector<std::string>& extra = {}) {
        std::filesystem::remove(dir_ / "port");
        std::vector<std::string> args = {FEEDER_GATEWAY_EXE,
                                         "--config",
                                         (dir_ / "farm.json").string(),
                                         "--data",
                                         (dir_ / "data").string(),
                                         "--listen",
                                         "127.0.0.1:0",
                                         "--port-file",
                                         (dir_ / "port").string(),
                                         "--domain",
                                         std::to_string(domain_),
                                         "--time-scale",
                                         std::to_string(scale),
                                         "--start-time",
                                         start,
                                         "--rate-limit",
                                         "0"};
        args.insert(args.end(), extra.begin(), extra.end());
        gateway_.start(args, dir_ / "gateway.log");
        for (int i = 0; i < 400 && !std::filesystem::exists(dir_ / "port"); ++i)
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
        port_ = std::atoi(slurp(dir_ / "port").c_str());
    }
    int kill_gateway() { return gateway_.kill_hard(); }
    int stop_gateway() { return gateway_.stop(); }
    bool gateway_running() const { return gateway_.running(); }
    int port() const { return port_; }

    nlohmann::json get(const std::string& target, const char* token = kViewer) const {
        const auto r = http(port_, "GET", target, token);
        if (r.status != 200) throw std::runtime_error("GET " + target + ": " + std::to_string(r.status) + " " + r.body);
        return r.json();
    }
    HttpReply post(const std::string& target, const nlohmann::json& body, const char* token = kOperator) const {
        return http(port_, "POST", target, token, body.dump());
    }
    // every item of a paged list
    std::vector<nlohmann::json> all(const std::string& target) const {
        std::vector<nlohmann::json> out;
        std::string cursor;
        for (int guard = 0; guard < 100; ++guard) {
            const std::string sep = target.find('?') == std::string::npos ? "?" : "&";
            nlohmann::json page = get(target + sep + "limit=200" + (cursor.empty() ? "" : "&cursor=" + cursor));
            for (auto& x : page["items"]) out.push_back(x);
            if (page["next_cursor"].is_null()) break;
            cursor = page["next_cursor"].get<std::string>();
        }
        return out;
    }
    bool all_online() const {
        try {
            int n = 0;
            for (const auto& d : get("/api/v1/dispensers")) n += d["state"]["online"].get<bool>();
            return n == 6;
        } catch (const std::exception&) {
            return false;
        }
    }
    // truth lines of both lines: dose id -> (physical executions, true delivered g)
    std::map<std::uint32_t, std::pair<int, double>> truth() const {
        std::map<std::uint32_t, std::pair<int, double>> t;
        for (const auto& [id, d] : truth_records()) t[id] = {d.executions, d.true_g};
        return t;
    }
    // Every truth line of both lines by dose id (a line torn by a kill of the simulator is skipped).
    std::map<std::uint32_t, DoseTruth> truth_records() const {
        std::map<std::uint32_t, DoseTruth> t;
        for (const char* l : {"a", "b"}) {
            for (const auto& j : read_json_lines(dir_ / ("truth-" + std::string(l) + ".jsonl"))) {
                auto& e = t[j["dose_id"].get<std::uint32_t>()];
                ++e.lines;
                e.executions += j["executions"].get<int>();
                e.true_known = !j["true_delivered_mg"].is_null();
                e.true_g = e.true_known ? j["true_delivered_mg"].get<double>() / 1000.0 : 0.0;
                e.reported_g = j["reported_mg"].get<double>() / 1000.0;
                e.status = j["status"].get<std::string>();
                e.unit = j["unit"].get<int>();
                e.line = l;
            }
        }
        return t;
    }
    std::string logs() const {
        return "--- gateway.log (tail)\n" + tail(slurp(dir_ / "gateway.log")) + "\n--- bridge-a.log (tail)\n" +
               tail(slurp(dir_ / "bridge-a.log")) + "\n--- bridge-b.log (tail)\n" + tail(slurp(dir_ / "bridge-b.log"));
    }
    // The farm clock as the gateway's API says it (RFC 3339 UTC, compared as text: one format).
    std::string farm_now() const { return get("/api/v1/farm")["now"].get<std::string>(); }
    // The dose results both bridges printed (a JSON line each on their stdout, in their logs).
    std::vector<nlohmann::json> bridge_results() const {
        std::vector<nlohmann::json> out;
        for (const char* f : {"bridge-a.log", "bridge-b.log"}) {
            std::istringstream in(slurp(dir_ / f));
            for (std::string line; std::getline(in, line);)
                if (!line.empty() && line.front() == '{') out.push_back(nlohmann::json::parse(line));
        }
        return out;
    }
    const std::filesystem::path& dir() const { return dir_; }

private:
    static std::string tail(const std::string& s) { return s.size() > 4000 ? s.substr(s.size() - 4000) : s; }
    RigOptions opt_;
    int domain_ = 0;
    int port_ = 0;
    std::filesystem::path dir_;
    Child sitl_a_, sitl_b_, bridge_a_, bridge_b_, gateway_;
};

// A farm instant as the gateway's --start takes it, and the gateway's farm clock (GET /healthz) read
// back: UTC, whole seconds (the soak and the week restart the gateway where its farm clock stood).
inline std::string rfc3339_utc(std::time_t t) {
    std::tm tm{};
    gmtime_r(&t, &tm);
    char buf[32];
    std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
    return buf;
}
inline std::time_t parse_utc(const std::string& s) {
    std::tm tm{};
    if (std::sscanf(s.c_str(), "%d-%d-%dT%d:%d:%d", &tm.tm_year, &tm.tm_mon, &tm.tm_mday, &tm.tm_hour, &tm.tm_min,
                    &tm.tm_sec) != 6)
        throw std::runtime_error("not an RFC 3339 time: " + s);
    tm.tm_year -= 1900;
    tm.tm_mon -= 1;
    return timegm(&tm);
}

}  // namespace feeder::test
