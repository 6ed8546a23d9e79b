// The whole system: feeder-gateway + two feeder-bridge --dds + two feeder-sitl lines, a 2-pond farm through a simulated day, and a kill -9 mid-meal.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "http_support.hpp"
#include "proc_support.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using feeder::test::Child;
using feeder::test::http;
using feeder::test::slurp;
using feeder::test::wait_until;
using json = nlohmann::json;

constexpr const char* kOperator = "demo-operator";
constexpr const char* kViewer = "demo-viewer";

// Two RS-485 lines of simulated dispensers (pond-a on paper-lab motion, pond-b on random-sea), a
// bridge per line on a private DDS domain, and the gateway on a simulated farm clock.
class FarmRig {
public:
    FarmRig(const std::string& name, int shrimp_count) {
        setenv("CYCLONEDDS_URI", "file://" FEEDER_DDS_LOOPBACK_XML, 1);
        domain_ = 1 + static_cast<int>((getpid() * 7919u + time(nullptr)) % 200);
        dir_ = fs::temp_directory_path() / ("feeder-" + name + "-" + std::to_string(getpid()));
        fs::remove_all(dir_);
        fs::create_directories(dir_);
        // the example farm with a stock small enough that a meal is tens of grams
        json farm = json::parse(slurp(std::string(FEEDER_CONFIG_DIR) + "/farm-example.json"));
        for (auto& p : farm["ponds"]) {
            p["stock"]["count"] = shrimp_count;
            p["stock"]["sampled_on"] = "2026-12-10";
        }
        std::ofstream(dir_ / "farm.json") << farm.dump(2);
        const std::string scen = FEEDER_SCENARIO_DIR;
        sitl_a_.start(
            {FEEDER_SITL_EXE, "--bus", (dir_ / "line-a").string(), "--units", "1-3", "--scenario",
             scen + "/paper-lab.json", "--speed", "3", "--seed", "11", "--truth", (dir_ / "truth-a.jsonl").string()},
            dir_ / "sitl-a.log");
        sitl_b_.start(
            {FEEDER_SITL_EXE, "--bus", (dir_ / "line-b").string(), "--units", "1-3", "--scenario",
             scen + "/random-sea.json", "--speed", "3", "--seed", "12", "--truth", (dir_ / "truth-b.jsonl").string()},
            dir_ / "sitl-b.log");
        for (int i = 0; i < 1200 && !(fs::is_symlink(dir_ / "line-a") && fs::is_symlink(dir_ / "line-b")); ++i)
            std::this_thread::sleep_for(50ms);
        for (const char* l : {"a", "b"}) {
            auto& b = std::string(l) == "a" ? bridge_a_ : bridge_b_;
            b.start({FEEDER_BRIDGE_EXE, "--bus", (dir_ / ("line-" + std::string(l))).string(), "--units", "1-3",
                     "--state", (dir_ / ("state-" + std::string(l))).string(), "--dds", "--domain",
                     std::to_string(domain_), "--bus-name", "line-" + std::string(l)},
                    dir_ / ("bridge-" + std::string(l) + ".log"));
        }
    }
    ~FarmRig() {
        gateway_.stop();
        bridge_a_.stop();
        bridge_b_.stop();
        sitl_a_.stop();
        sitl_b_.stop();
        if (!::testing::Test::HasFailure()) fs::remove_all(dir_);
    }

    bool lines_up() const { return fs::is_symlink(dir_ / "line-a") && fs::is_symlink(dir_ / "line-b"); }

    // Starts the gateway with its farm clock at `start` (RFC 3339), `scale` times real time.
    void start_gateway(const std::string& start, int scale) {
        fs::remove(dir_ / "port");
        gateway_.start(
            {FEEDER_GATEWAY_EXE, "--config", (dir_ / "farm.json").string(), "--data", (dir_ / "data").string(),
             "--listen", "127.0.0.1:0", "--port-file", (dir_ / "port").string(), "--domain", std::to_string(domain_),
             "--time-scale", std::to_string(scale), "--start-time", start, "--rate-limit", "0"},
            dir_ / "gateway.log");
        for (int i = 0; i < 400 && !fs::exists(dir_ / "port"); ++i) std::this_thread::sleep_for(50ms);
        port_ = std::atoi(slurp(dir_ / "port").c_str());
    }
    int kill_gateway() { return gateway_.kill_hard(); }
    int stop_gateway() { return gateway_.stop(); }

    json get(const std::string& target, const char* token = kViewer) const {
        const auto r = http(port_, "GET", target, token);
        if (r.status != 200) throw std::runtime_error("GET " + target + ": " + std::to_string(r.status) + " " + r.body);
        return r.json();
    }
    feeder::test::HttpReply post(const std::string& target, const json& body, const char* token = kOperator) const {
        return http(port_, "POST", target, token, body.dump());
    }
    // every item of a paged list
    std::vector<json> all(const std::string& target) const {
        std::vector<json> out;
        std::string cursor;
        for (int guard = 0; guard < 100; ++guard) {
            const std::string sep = target.find('?') == std::string::npos ? "?" : "&";
            json page = get(target + sep + "limit=200" + (cursor.empty() ? "" : "&cursor=" + cursor));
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
        for (const char* f : {"truth-a.jsonl", "truth-b.jsonl"}) {
            std::ifstream in(dir_ / f);
            for (std::string line; std::getline(in, line);) {
                if (line.empty()) continue;
                const json j = json::parse(line);
                auto& e = t[j["dose_id"].get<std::uint32_t>()];
                e.first += j["executions"].get<int>();
                e.second = j["true_delivered_mg"].get<double>() / 1000.0;
            }
        }
        return t;
    }
    std::string logs() const {
        return "--- gateway.log (tail)\n" + tail(slurp(dir_ / "gateway.log")) + "\n--- bridge-a.log (tail)\n" +
               tail(slurp(dir_ / "bridge-a.log"));
    }
    const fs::path& dir() const { return dir_; }

private:
    static std::string tail(const std::string& s) { return s.size() > 4000 ? s.substr(s.size() - 4000) : s; }
    int domain_ = 0;
    int port_ = 0;
    fs::path dir_;
    Child sitl_a_, sitl_b_, bridge_a_, bridge_b_, gateway_;
};

std::map<std::string, double> target_by_zone(const std::vector<json>& doses, const json& meal_ids) {
    std::set<std::uint32_t> ids;
    for (const auto& i : meal_ids) ids.insert(i.get<std::uint32_t>());
    std::map<std::string, double> out;
    for (const auto& d : doses)
        if (ids.count(d["id"].get<std::uint32_t>())) out[d["zone"].get<std::string>()] += d["target_g"].get<double>();
    return out;
}

const json* find_meal(const std::vector<json>& meals, const std::string& pond, const std::string& meal) {
    for (const auto& m : meals)
        if (m["pond"] == pond && m["meal"] == meal) return &m;
    return nullptr;
}

bool meal_final(const std::vector<json>& meals, const std::string& pond, const std::string& meal) {
    const json* m = find_meal(meals, pond, meal);
    return m && ((*m)["status"] == "done" || (*m)["status"] == "short" || (*m)["status"] == "stopped" ||
                 (*m)["status"] == "held" || (*m)["status"] == "missed");
}

}  // namespace

// A day on a clock 600 times real time: 06:00, 11:30, 17:30 and 22:00 in two ponds. Every planned
// dose runs once (the simulated plant counts physical executions), is recorded with its result,
// and the zone weights follow the tray observations posted between meals.
TEST(GatewayDay, TwoPondsThroughASimulatedDay) {
    FarmRig rig("gwday", 600);
    ASSERT_TRUE(rig.lines_up());
    // 05:30 local: the units are online before the first meal (3 s real at x600)
    rig.start_gateway("2026-12-14T05:30:00+07:00", 600);
    ASSERT_TRUE(wait_until([&] { return rig.all_online(); }, 30s)) << rig.logs();

    // the first meal of both ponds, then tray checks: the inlet ate everything, the drain left most
    ASSERT_TRUE(wait_until(
        [&] {
            const auto m = rig.all("/api/v1/meals");
            return meal_final(m, "pond-a", "early") && meal_final(m, "pond-b", "early");
        },
        90s))
        << rig.logs();
    const json zones_before = rig.get("/api/v1/zones?pond=pond-a");
    for (auto [zone, left] :
         std::vector<std::pair<std::string, double>>{{"a-inlet", 0}, {"a-centre", 30}, {"a-drain", 85}}) {
        const auto r = rig.post("/api/v1/observations",
                                {{"pond", "pond-a"}, {"zone", zone}, {"kind", "tray_leftover_pct"}, {"value", left}});
        ASSERT_EQ(r.status, 201) << r.body;
    }
    // a bad observation is refused with a pointer to the field, and nothing is recorded
    const auto bad = rig.post("/api/v1/observations",
                              {{"pond", "pond-a"}, {"zone", "a-inlet"}, {"kind", "tray_leftover_pct"}, {"value", 140}});
    EXPECT_EQ(bad.status, 400);
    EXPECT_NE(bad.body.find("/value"), std::string::npos) << bad.body;
    const json zones_after = rig.get("/api/v1/zones?pond=pond-a");
    std::map<std::string, double> wb, wa;
    for (const auto& z : zones_before) wb[z["id"]] = z["weight"];
    for (const auto& z : zones_after) wa[z["id"]] = z["weight"];
    EXPECT_GT(wa["a-inlet"], wb["a-inlet"]) << zones_after.dump();
    EXPECT_LT(wa["a-drain"], wb["a-drain"]) << zones_after.dump();

    // the rest of the day
    ASSERT_TRUE(wait_until(
        [&] {
            const auto m = rig.all("/api/v1/meals");
            for (const char* pond : {"pond-a", "pond-b"})
                for (const char* meal : {"early", "midday", "evening", "night"})
                    if (!meal_final(m, pond, meal)) return false;
            return true;
        },
        240s))
        << rig.logs();
    const auto meals = rig.all("/api/v1/meals");
    const auto doses = rig.all("/api/v1/doses");
    const auto truth = rig.truth();

    ASSERT_EQ(meals.size(), 8u);
    std::set<std::uint32_t> meal_dose_ids;
    for (const auto& m : meals) {
        EXPECT_EQ(m["status"], "done") << m.dump();
        double planned_targets = 0;
        for (const auto& id : m["doses"]) {
            EXPECT_TRUE(meal_dose_ids.insert(id.get<std::uint32_t>()).second) << "dose in two meals: " << id;
            for (const auto& d : doses)
                if (d["id"] == id) planned_targets += d["target_g"].get<double>();
        }
        EXPECT_NEAR(planned_targets, m["planned_g"].get<double>(), 0.05)
            << "the meal's doses are its plan: " << m.dump();
        EXPECT_GT(m["doses"].size(), 0u) << m.dump();
    }
    EXPECT_EQ(doses.size(), meal_dose_ids.size()) << "no dose outside the meals";
    int delivered = 0;
    for (const auto& d : doses) {
        const auto id = d["id"].get<std::uint32_t>();
        EXPECT_EQ(d["status"], "delivered") << d.dump();
        delivered += d["status"] == "delivered";
        auto t = truth.find(id);
        ASSERT_NE(t, truth.end()) << "dose " << id << " never ran on a plant";
        EXPECT_EQ(t->second.first, 1) << "dose " << id << " ran " << t->second.first << " times";
        EXPECT_NEAR(d["delivered_g"].get<double>(), t->second.second, 0.5) << "recorded mass vs the plant's truth";
    }
    EXPECT_EQ(truth.size(), doses.size()) << "a plant ran a dose the gateway has no record of";

    // the zone weights moved the next meal: the inlet's share grew against the drain's
    const auto early = target_by_zone(doses, (*find_meal(meals, "pond-a", "early"))["doses"]);
    const auto midday = target_by_zone(doses, (*find_meal(meals, "pond-a", "midday"))["doses"]);
    auto share = [](const std::map<std::string, double>& m, const std::string& z) {
        double tot = 0;
        for (const auto& [k, v] : m) tot += v;
        auto it = m.find(z);
        return tot > 0 && it != m.end() ? it->second / tot : 0.0;
    };
    EXPECT_GT(share(midday, "a-inlet") - share(midday, "a-drain"), share(early, "a-inlet") - share(early, "a-drain"))
        << "early " << json(early).dump() << " midday " << json(midday).dump();

    // the record: feed per zone and day, and the CSV with one line per dose
    const json feed = rig.get("/api/v1/reports/feed?group=zone&from=2026-12-14&to=2026-12-14");
    double fed = 0, recorded = 0;
    for (const auto& r : feed["items"]) fed += r["delivered_g"].get<double>();
    for (const auto& d : doses) recorded += d["delivered_g"].get<double>();
    EXPECT_NEAR(fed, recorded, 0.01);
    const auto csv = http(std::atoi(slurp(rig.dir() / "port").c_str()), "GET", "/api/v1/export/doses.csv", kViewer);
    EXPECT_EQ(csv.status, 200);
    std::size_t lines = 0;
    for (char c : csv.body) lines += c == '\n';
    EXPECT_EQ(lines, doses.size() + 1) << csv.body.substr(0, 400);
    const int st = rig.stop_gateway();
    EXPECT_TRUE(st >= 0 && WIFEXITED(st) && WEXITSTATUS(st) == 0) << "feeder-gateway exit status " << st;
    RecordProperty("doses", static_cast<int>(doses.size()));
    RecordProperty("delivered", delivered);
    double worst_g = 0;
    for (const auto& d : doses)
        worst_g =
            std::max(worst_g, std::abs(d["delivered_g"].get<double>() - truth.at(d["id"].get<std::uint32_t>()).second));
    std::printf(
        "gateway day: %zu meals, %zu doses, %d delivered, %.1f g fed, worst recorded-vs-true %.3f g; "
        "pond-a inlet-drain share early %.3f -> midday %.3f\n",
        meals.size(), doses.size(), delivered, recorded, worst_g, share(early, "a-inlet") - share(early, "a-drain"),
        share(midday, "a-inlet") - share(midday, "a-drain"));
}

// kill -9 of the gateway while a meal is being dosed, then a restart on the same data: every dose
// of the meal ends delivered exactly once (the plants count executions), none is lost, and the
// database passes PRAGMA integrity_check.
TEST(GatewayDay, KillNineDuringAMealLosesAndRepeatsNothing) {
    FarmRig rig("gwkill", 900);
    ASSERT_TRUE(rig.lines_up());
    // 11:25 local at x60: the units are online (5 s real) before the 11:30 meal
    rig.start_gateway("2026-12-14T11:25:00+07:00", 60);
    ASSERT_TRUE(wait_until([&] { return rig.all_online(); }, 30s)) << rig.logs();
    std::uint32_t killed_at_dose = 0;
    ASSERT_TRUE(wait_until(
        [&] {
            for (const auto& d : rig.all("/api/v1/doses?status=running")) {
                killed_at_dose = d["id"].get<std::uint32_t>();
                return true;
            }
            return false;
        },
        60s))
        << rig.logs();
    const auto before = rig.all("/api/v1/doses");
    const int st = rig.kill_gateway();
    EXPECT_TRUE(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL);
    // restart a little later in farm time (the simulated clock restarts from --start-time)
    rig.start_gateway("2026-12-14T11:33:00+07:00", 60);
    ASSERT_TRUE(wait_until(
        [&] {
            try {
                const auto m = rig.all("/api/v1/meals");
                return meal_final(m, "pond-a", "midday") && meal_final(m, "pond-b", "midday");
            } catch (const std::exception&) {
                return false;
            }
        },
        120s))
        << rig.logs();
    const auto doses = rig.all("/api/v1/doses");
    const auto truth = rig.truth();
    EXPECT_GE(doses.size(), before.size());
    std::set<std::uint32_t> ids;
    for (const auto& d : doses) {
        const auto id = d["id"].get<std::uint32_t>();
        ids.insert(id);
        EXPECT_EQ(d["status"], "delivered") << d.dump();
        auto t = truth.find(id);
        ASSERT_NE(t, truth.end()) << "dose " << id << " lost";
        EXPECT_EQ(t->second.first, 1) << "dose " << id << " ran " << t->second.first << " times";
    }
    EXPECT_TRUE(ids.count(killed_at_dose)) << "the dose running at the kill is in the record";
    EXPECT_NE(slurp(rig.dir() / "gateway.log").find("asked again"), std::string::npos)
        << "the restarted gateway re-sent the unfinished doses with their ids";
    EXPECT_EQ(truth.size(), doses.size()) << "a plant ran a dose the gateway has no record of";
    const auto meals = rig.all("/api/v1/meals");
    int midday_runs = 0;
    for (const auto& m : meals) midday_runs += m["meal"] == "midday";
    EXPECT_EQ(midday_runs, 2) << "each pond's midday meal ran once";
    std::printf("kill -9: killed while dose %u ran; %zu doses before the kill, %zu after, all delivered once\n",
                killed_at_dose, before.size(), doses.size());
    rig.stop_gateway();
    // the database after the crash
    const std::string cmd = "sqlite3 " + (rig.dir() / "data" / "gateway.db").string() + " 'PRAGMA integrity_check'";
    FILE* f = popen(cmd.c_str(), "r");
    ASSERT_NE(f, nullptr);
    char buf[256] = {};
    const std::string out = fgets(buf, sizeof buf, f) ? buf : "";
    pclose(f);
    EXPECT_EQ(out, "ok\n");
}
