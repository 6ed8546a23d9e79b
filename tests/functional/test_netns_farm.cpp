// Bridges on other hosts: two feeder-bridge + feeder-sitl lines and feeder-gateway in three network namespaces, DDS over UDP between them, through a meal.
#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "http_support.hpp"
#include "proc_support.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using feeder::test::Child;
using feeder::test::http;
using feeder::test::slurp;
using feeder::test::wait_until;
using json = nlohmann::json;

// Every namespace this test makes is named so: a run killed before its cleanup leaves names with
// a dead pid in them, which the next run removes. Interfaces are created inside the namespaces,
// never in the host's, so removing a namespace removes its veth ends and the bridge device.
constexpr const char* kPrefix = "feedertest-";
// The farm LAN of the test, inside the namespaces only (the host never sees these addresses).
constexpr const char* kSubnet = "10.213.77.";

std::string ip_exe() {
    for (const char* p : {"/usr/sbin/ip", "/sbin/ip", "/usr/bin/ip", "/bin/ip"})
        if (access(p, X_OK) == 0) return p;
    return "";
}

// Runs a shell command; its exit status and output (stdout and stderr).
std::pair<int, std::string> sh(const std::string& cmd) {
    std::string out;
    FILE* p = popen((cmd + " 2>&1").c_str(), "r");
    if (p == nullptr) return {-1, "popen failed"};
    char buf[512];
    while (fgets(buf, sizeof buf, p) != nullptr) out += buf;
    const int st = pclose(p);
    return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, out};
}

// Namespaces left by runs whose process is gone (killed before their guard ran).
void remove_leftovers(const std::string& ip) {
    std::istringstream in(sh(ip + " netns list").second);
    for (std::string line; std::getline(in, line);) {
        const std::string name = line.substr(0, line.find(' '));
        if (name.rfind(kPrefix, 0) != 0) continue;
        const std::string rest = name.substr(std::string(kPrefix).size());
        const int pid = std::atoi(rest.c_str());
        if (pid > 0 && (pid == getpid() || (::kill(pid, 0) != 0 && errno == ESRCH)))
            (void)sh(ip + " netns del " + name);
    }
}

// Three hosts on one LAN: the gateway's namespace holds a bridge device (the farm's switch) with
// one veth pair to each bridge host's namespace. Removed, with everything in it, on destruction.
class Lab {
public:
    Lab(std::string ip, const std::string& tag)
        : ip_(std::move(ip)), tag_(kPrefix + std::to_string(getpid()) + "-" + tag) {}
    ~Lab() {
        for (const auto& n : made_) (void)sh(ip_ + " netns del " + n);
    }
    Lab(const Lab&) = delete;
    Lab& operator=(const Lab&) = delete;

    std::string ns(const std::string& host) const { return tag_ + "-" + host; }
    // "" when made, else what failed
    std::string make() {
        for (const char* h : {"gw", "a", "b"}) {
            const auto [rc, out] = sh(ip_ + " netns add " + ns(h));
            if (rc != 0) return "ip netns add " + ns(h) + ": " + out;
            made_.push_back(ns(h));
        }
        const std::string gw = ip_ + " -n " + ns("gw") + " ";
        std::vector<std::string> cmds = {gw + "link add br0 type bridge", gw + "link set br0 up",
                                         gw + "addr add " + std::string(kSubnet) + "1/24 dev br0",
                                         gw + "link set lo up"};
        int last = 2;
        for (const char* h : {"a", "b"}) {
            const std::string host = ip_ + " -n " + ns(h) + " ";
            const std::string port = std::string("v") + h;
            cmds.push_back(gw + "link add " + port + " type veth peer name eth0 netns " + ns(h));
            cmds.push_back(gw + "link set " + port + " master br0");
            cmds.push_back(gw + "link set " + port + " up");
            cmds.push_back(host + "addr add " + std::string(kSubnet) + std::to_string(last++) + "/24 dev eth0");
            cmds.push_back(host + "link set eth0 up");
            cmds.push_back(host + "link set lo up");
        }
        for (const auto& c : cmds) {
            const auto [rc, out] = sh(c);
            if (rc != 0) return c + ": " + out;
        }
        return "";
    }
    static std::string addr(const std::string& host) {
        return std::string(kSubnet) + (host == "gw" ? "1" : host == "a" ? "2" : "3");
    }
    // The argv that runs `args` in `host`'s namespace with its Cyclone configuration.
    std::vector<std::string> in(const std::string& host, const fs::path& cyclone, std::vector<std::string> args) const {
        std::vector<std::string> v = {ip_,      "netns",        "exec",
                                      ns(host), "/usr/bin/env", "CYCLONEDDS_URI=file://" + cyclone.string()};
        v.insert(v.end(), args.begin(), args.end());
        return v;
    }
    // f() on a thread that joined `host`'s network namespace (setns moves only the calling thread):
    // its sockets are that host's, e.g. the gateway's loopback.
    template <class F>
    auto on(const std::string& host, F f) const -> decltype(f()) {
        decltype(f()) result{};
        std::string err;
        std::thread t([&] {
            const int fd = open(("/run/netns/" + ns(host)).c_str(), O_RDONLY | O_CLOEXEC);
            if (fd < 0 || setns(fd, CLONE_NEWNET) != 0) {
                err = "setns into " + ns(host) + ": " + std::strerror(errno);
                if (fd >= 0) close(fd);
                return;
            }
            close(fd);
            result = f();
        });
        t.join();
        if (!err.empty()) throw std::runtime_error(err);
        return result;
    }

private:
    std::string ip_, tag_;
    std::vector<std::string> made_;
};

// A host's Cyclone configuration as deploy/cyclonedds-{bridge,gateway}-host.xml has it: the LAN
// interface only, no multicast, the other hosts listed as unicast peers.
void write_cyclone(const fs::path& file, const std::string& interface, const std::vector<std::string>& peers) {
    std::ofstream f(file);
    f << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<CycloneDDS>\n  <Domain id=\"any\">\n    <General>\n"
      << "      <Interfaces><NetworkInterface name=\"" << interface << "\"/></Interfaces>\n"
      << "      <AllowMulticast>false</AllowMulticast>\n    </General>\n    <Discovery>\n"
      << "      <ParticipantIndex>auto</ParticipantIndex>\n      <MaxAutoParticipantIndex>9</MaxAutoParticipantIndex>\n"
      << "      <Peers>\n";
    for (const auto& p : peers) f << "        <Peer Address=\"" << p << "\"/>\n";
    f << "      </Peers>\n    </Discovery>\n    <Tracing><Verbosity>warning</Verbosity><OutputFile>stderr</OutputFile>"
      << "</Tracing>\n  </Domain>\n</CycloneDDS>\n";
}

bool meal_final(const std::vector<json>& meals, const std::string& pond, const std::string& meal) {
    for (const auto& m : meals)
        if (m["pond"] == pond && m["meal"] == meal)
            return m["status"] == "done" || m["status"] == "short" || m["status"] == "stopped" ||
                   m["status"] == "held" || m["status"] == "missed";
    return false;
}

std::string tail(const std::string& s) { return s.size() > 3000 ? s.substr(s.size() - 3000) : s; }

}  // namespace

// The midday meal of both ponds, the gateway in one namespace and each line's bridge in its own,
// DDS between them over UDP through a bridge device: every dose delivered, recorded once, and run
// once on its plant.
TEST(NetnsFarm, TwoBridgeHostsAndTheGatewayHostThroughAMeal) {
    if (geteuid() != 0) GTEST_SKIP() << "NetnsFarm needs root for ip netns and veth pairs (CI runs it as root)";
    const std::string ip = ip_exe();
    if (ip.empty()) GTEST_SKIP() << "NetnsFarm needs iproute2's ip (apt-get install iproute2)";
    if (const auto [rc, out] = sh(ip + " netns list"); rc != 0)
        GTEST_SKIP() << "NetnsFarm: ip netns is unavailable here: " << out;
    remove_leftovers(ip);
    Lab lab(ip, "meal");
    {
        // a namespace that cannot be made (no CAP_SYS_ADMIN in a container run as root) is a skip,
        // anything after that a failure
        const auto [rc, out] = sh(ip + " netns add " + lab.ns("probe"));
        if (rc != 0) GTEST_SKIP() << "NetnsFarm: cannot create a network namespace: " << out;
        (void)sh(ip + " netns del " + lab.ns("probe"));
    }
    const std::string made = lab.make();
    ASSERT_EQ(made, "") << "building the test's network";

    const fs::path dir = fs::temp_directory_path() / ("feeder-netns-" + std::to_string(getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    write_cyclone(dir / "cyclone-gw.xml", "br0", {Lab::addr("a"), Lab::addr("b")});
    write_cyclone(dir / "cyclone-a.xml", "eth0", {Lab::addr("gw")});
    write_cyclone(dir / "cyclone-b.xml", "eth0", {Lab::addr("gw")});
    json farm = json::parse(slurp(std::string(FEEDER_CONFIG_DIR) + "/farm-example.json"));
    for (auto& p : farm["ponds"]) {
        p["stock"]["count"] = 900;  // a meal of tens of grams
        p["stock"]["sampled_on"] = "2026-12-10";
    }
    std::ofstream(dir / "farm.json") << farm.dump(2);
    const int domain = 1 + static_cast<int>((getpid() * 7919u + time(nullptr)) % 200);
    const std::string scen = FEEDER_SCENARIO_DIR;
    bool ok = false;
    {
        Child sitl_a(lab.in("a", dir / "cyclone-a.xml",
                            {FEEDER_SITL_EXE, "--bus", (dir / "line-a").string(), "--units", "1-3", "--scenario",
                             scen + "/paper-lab.json", "--speed", "3", "--seed", "21", "--truth",
                             (dir / "truth-a.jsonl").string()}),
                     dir / "sitl-a.log");
        Child sitl_b(lab.in("b", dir / "cyclone-b.xml",
                            {FEEDER_SITL_EXE, "--bus", (dir / "line-b").string(), "--units", "1-3", "--scenario",
                             scen + "/random-sea.json", "--speed", "3", "--seed", "22", "--truth",
                             (dir / "truth-b.jsonl").string()}),
                     dir / "sitl-b.log");
        ASSERT_TRUE(wait_until([&] { return fs::is_symlink(dir / "line-a") && fs::is_symlink(dir / "line-b"); }, 120s))
            << tail(slurp(dir / "sitl-a.log"));
        Child bridge_a(
            lab.in("a", dir / "cyclone-a.xml",
                   {FEEDER_BRIDGE_EXE, "--bus", (dir / "line-a").string(), "--units", "1-3", "--state",
                    (dir / "state-a").string(), "--dds", "--domain", std::to_string(domain), "--bus-name", "line-a"}),
            dir / "bridge-a.log");
        Child bridge_b(
            lab.in("b", dir / "cyclone-b.xml",
                   {FEEDER_BRIDGE_EXE, "--bus", (dir / "line-b").string(), "--units", "1-3", "--state",
                    (dir / "state-b").string(), "--dds", "--domain", std::to_string(domain), "--bus-name", "line-b"}),
            dir / "bridge-b.log");
        // 11:20 local at x60: ten real seconds for discovery before the 11:30 meal
        Child gateway(lab.in("gw", dir / "cyclone-gw.xml",
                             {FEEDER_GATEWAY_EXE, "--config", (dir / "farm.json").string(), "--data",
                              (dir / "data").string(), "--listen", "127.0.0.1:0", "--port-file",
                              (dir / "port").string(), "--domain", std::to_string(domain), "--time-scale", "60",
                              "--start-time", "2026-12-14T11:20:00+07:00", "--rate-limit", "0"}),
                      dir / "gateway.log");
        ASSERT_TRUE(wait_until([&] { return fs::exists(dir / "port") && fs::file_size(dir / "port") > 0; }, 30s))
            << tail(slurp(dir / "gateway.log"));
        const int port = std::atoi(slurp(dir / "port").c_str());
        const auto logs = [&] {
            return "--- gateway.log\n" + tail(slurp(dir / "gateway.log")) + "\n--- bridge-a.log\n" +
                   tail(slurp(dir / "bridge-a.log")) + "\n--- bridge-b.log\n" + tail(slurp(dir / "bridge-b.log"));
        };
        // the API answers on the gateway host's own loopback, so the test asks from there
        const auto get = [&](const std::string& target) {
            return lab.on("gw", [&] { return http(port, "GET", target, "demo-viewer"); });
        };
        const auto all = [&](const std::string& target) {
            std::vector<json> out;
            const auto r = get(target + "?limit=200");
            if (r.status != 200) return out;
            const json page = r.json();  // kept: a range over r.json()["items"] would outlive its temporary
            for (const auto& x : page["items"]) out.push_back(x);
            return out;
        };
        // the host's loopback is not the gateway's: nothing answers there on that port from a bridge host
        EXPECT_NE(lab.on("a", [&] { return http(port, "GET", "/healthz").status; }), 200);

        // every unit online at the gateway: identity and state crossed the LAN from both bridge hosts
        ASSERT_TRUE(wait_until(
            [&] {
                const auto r = get("/api/v1/dispensers");
                if (r.status != 200) return false;
                int n = 0;
                for (const auto& d : r.json()) n += d["state"]["online"].get<bool>();
                return n == 6;
            },
            60s))
            << logs();
        ASSERT_TRUE(wait_until(
            [&] {
                const auto m = all("/api/v1/meals");
                return meal_final(m, "pond-a", "midday") && meal_final(m, "pond-b", "midday");
            },
            120s))
            << "meals " << get("/api/v1/meals?limit=200").body << "\ndoses " << get("/api/v1/doses?limit=200").body
            << "\n"
            << logs();
        const auto meals = all("/api/v1/meals");
        const auto doses = all("/api/v1/doses");
        // the lines stop first, so every truth line is written and flushed
        const int gw_status = gateway.stop();
        bridge_a.stop();
        bridge_b.stop();
        sitl_a.stop();
        sitl_b.stop();
        EXPECT_TRUE(gw_status >= 0 && WIFEXITED(gw_status) && WEXITSTATUS(gw_status) == 0)
            << "feeder-gateway exit status " << gw_status;

        std::map<std::uint32_t, std::pair<int, double>> truth;  // dose id -> (executions, true g)
        std::set<std::string> lines_used;
        for (const char* f : {"truth-a.jsonl", "truth-b.jsonl"}) {
            std::ifstream in(dir / f);
            for (std::string line; std::getline(in, line);) {
                if (line.empty()) continue;
                const json j = json::parse(line);
                auto& e = truth[j["dose_id"].get<std::uint32_t>()];
                e.first += j["executions"].get<int>();
                e.second = j["true_delivered_mg"].get<double>() / 1000.0;
                lines_used.insert(f);
            }
        }
        // the morning meal, long past at 11:20, may be on record as skipped: without doses
        std::set<std::uint32_t> meal_doses;
        int middays = 0;
        for (const auto& m : meals) {
            for (const auto& id : m["doses"]) EXPECT_TRUE(meal_doses.insert(id.get<std::uint32_t>()).second) << id;
            if (m["meal"] != "midday") {
                EXPECT_EQ(m["doses"].size(), 0u) << m.dump();
                continue;
            }
            ++middays;
            EXPECT_EQ(m["status"], "done") << m.dump();
            EXPECT_GT(m["doses"].size(), 0u) << m.dump();
        }
        EXPECT_EQ(middays, 2) << "each pond's midday meal ran once";
        EXPECT_EQ(doses.size(), meal_doses.size()) << "no dose outside the meals";
        EXPECT_EQ(lines_used.size(), 2u) << "both bridge hosts dosed";
        for (const auto& d : doses) {
            const auto id = d["id"].get<std::uint32_t>();
            EXPECT_EQ(d["status"], "delivered") << d.dump();
            const auto t = truth.find(id);
            ASSERT_NE(t, truth.end()) << "dose " << id << " never ran on a plant";
            EXPECT_EQ(t->second.first, 1) << "dose " << id << " ran " << t->second.first << " times";
            EXPECT_NEAR(d["delivered_g"].get<double>(), t->second.second, 0.5) << "recorded mass vs the plant's truth";
        }
        EXPECT_EQ(truth.size(), doses.size()) << "a plant ran a dose the gateway has no record of";
        std::printf("netns farm: %d meals, %zu doses over UDP from 2 bridge hosts (%s, %s) to the gateway host (%s)\n",
                    middays, doses.size(), Lab::addr("a").c_str(), Lab::addr("b").c_str(), Lab::addr("gw").c_str());
        ok = !::testing::Test::HasFailure();
    }
    if (ok) fs::remove_all(dir);
}

// The guard removes what it made, and a run's leftovers (a name with a dead pid) are found by prefix.
TEST(NetnsFarm, TheLabLeavesNoNamespaceBehind) {
    if (geteuid() != 0) GTEST_SKIP() << "NetnsFarm needs root for ip netns and veth pairs (CI runs it as root)";
    const std::string ip = ip_exe();
    if (ip.empty()) GTEST_SKIP() << "NetnsFarm needs iproute2's ip (apt-get install iproute2)";
    if (const auto [rc, out] = sh(ip + " netns list"); rc != 0)
        GTEST_SKIP() << "NetnsFarm: ip netns is unavailable here: " << out;
    const auto count_ours = [&] {
        const std::string mine = std::string(kPrefix) + std::to_string(getpid()) + "-";
        int n = 0;
        std::istringstream in(sh(ip + " netns list").second);
        for (std::string line; std::getline(in, line);) n += line.rfind(mine, 0) == 0;
        return n;
    };
    {
        Lab lab(ip, "guard");
        const std::string made = lab.make();
        if (made.find("netns add") != std::string::npos && count_ours() == 0)
            GTEST_SKIP() << "NetnsFarm: cannot create a network namespace: " << made;
        ASSERT_EQ(made, "");
        EXPECT_EQ(count_ours(), 3);
        // the veth ends and the bridge live in the namespaces, not in the host's
        EXPECT_EQ(sh(ip + " link show vA").first == 0 || sh(ip + " link show va").first == 0, false);
        EXPECT_EQ(sh(ip + " -n " + lab.ns("gw") + " link show br0").first, 0);
    }
    EXPECT_EQ(count_ours(), 0) << "the guard removed its namespaces";
    // a leftover of a dead run: the name carries a pid that no process has
    const std::string stale = std::string(kPrefix) + "2147483646-stale-gw";
    ASSERT_EQ(sh(ip + " netns add " + stale).first, 0);
    remove_leftovers(ip);
    EXPECT_EQ(sh(ip + " netns list").second.find(stale), std::string::npos) << "a dead run's namespace removed";
}
