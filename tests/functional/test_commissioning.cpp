// Commissioning over the wire, end to end: blank SITL units taken to verified ones through the REST API alone, then dosed.
//
// feeder-sitl plays two blank dispensers (paper-lab and random-sea, one line each) and the hands
// that place the calibration masses; feeder-bridge --dds per line; feeder-gateway runs the jobs.
// The test is the operator: it reads each job's prompt, does what it asks with the hands, and
// answers over the API. Then ten doses each through POST /doses, scored on the plant's truth, and
// compared with what the simulator's own commissioning gives a unit on the same plant seed.
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <unistd.h>
#include <csignal>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/sim/commission_bench.hpp"
#include "feeder/sim/scenario.hpp"
#include "hands_support.hpp"
#include "http_support.hpp"
#include "proc_support.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using feeder::test::Child;
using feeder::test::Hands;
using feeder::test::http;
using feeder::test::slurp;
using json = nlohmann::json;

constexpr const char* kOperator = "demo-operator";
constexpr const char* kViewer = "demo-viewer";
// Simulated time runs this many times real time on the lines: the recorder's ring (36 samples,
// 3.6 s at one a tick) must still be drained by the gateway's pulls through the tunnel.
constexpr int kSpeed = 5;
constexpr uint64_t kSeed = 7;

struct Line {
    std::string letter, scenario, dispenser;
    fs::path sock;
    Child sitl, bridge;
};

// One line per scenario, its unit 1 blank; the gateway on a farm of just those two dispensers.
class CommissioningRig {
public:
    // lines: 2 = paper-lab and random-sea, 1 = paper-lab only
    explicit CommissioningRig(const std::string& name, int lines = 2) : n_(lines) {
        setenv("CYCLONEDDS_URI", "file://" FEEDER_DDS_LOOPBACK_XML, 1);
        domain_ = 1 + static_cast<int>((getpid() * 7919u + time(nullptr) + 29) % 200);
        dir_ = fs::temp_directory_path() / ("feeder-" + name + "-" + std::to_string(getpid()));
        fs::remove_all(dir_);
        fs::create_directories(dir_);
        json farm = json::parse(slurp(std::string(FEEDER_CONFIG_DIR) + "/farm-example.json"));
        json kept = json::array();
        for (const auto& d : farm["dispensers"])
            if (d["unit_id"] == 1) kept.push_back(d);
        farm["dispensers"] = kept;
        std::ofstream(dir_ / "farm.json") << farm.dump(2);
        const char* scen[2] = {"paper-lab", "random-sea"};
        for (size_t i = 0; i < 2; ++i) {
            lines_[i].letter = i == 0 ? "a" : "b";
            lines_[i].scenario = scen[i];
            lines_[i].dispenser = kept[i]["id"].get<std::string>();
            lines_[i].sock = dir_ / ("hands-" + lines_[i].letter + ".sock");
        }
        for (int i = 0; i < n_; ++i) {
            Line& l = lines_[i];
            l.sitl.start(
                {FEEDER_SITL_EXE, "--bus", (dir_ / ("line-" + l.letter)).string(), "--units", "1", "--blank", "1",
                 "--hands", l.sock.string(), "--scenario",
                 std::string(FEEDER_SCENARIO_DIR) + "/" + l.scenario + ".json", "--speed", std::to_string(kSpeed),
                 "--seed", std::to_string(kSeed), "--truth", (dir_ / ("truth-" + l.letter + ".jsonl")).string()},
                dir_ / ("sitl-" + l.letter + ".log"));
        }
        for (int i = 0; i < 600 && !(fs::is_symlink(dir_ / "line-a") && (n_ < 2 || fs::is_symlink(dir_ / "line-b")));
             ++i)
            std::this_thread::sleep_for(50ms);
        for (int i = 0; i < n_; ++i)
            lines_[i].bridge.start({FEEDER_BRIDGE_EXE, "--bus", (dir_ / ("line-" + lines_[i].letter)).string(),
                                    "--units", "1", "--state", (dir_ / ("state-" + lines_[i].letter)).string(), "--dds",
                                    "--domain", std::to_string(domain_), "--bus-name", "line-" + lines_[i].letter},
                                   dir_ / ("bridge-" + lines_[i].letter + ".log"));
        start_gateway();
    }
    ~CommissioningRig() {
        gateway_.stop();
        for (int i = 0; i < n_; ++i) {
            lines_[i].bridge.stop();
            lines_[i].sitl.stop();
        }
        if (!::testing::Test::HasFailure()) fs::remove_all(dir_);
    }

    // Farm time 23:00 on a real-time clock: no meal comes in the next hours.
    void start_gateway() {
        fs::remove(dir_ / "port");
        gateway_.start(
            {FEEDER_GATEWAY_EXE, "--config", (dir_ / "farm.json").string(), "--data", (dir_ / "data").string(),
             "--listen", "127.0.0.1:0", "--port-file", (dir_ / "port").string(), "--domain", std::to_string(domain_),
             "--time-scale", "1", "--start-time", "2026-12-14T23:00:00+07:00", "--rate-limit", "0"},
            dir_ / "gateway.log");
        for (int i = 0; i < 400 && !fs::exists(dir_ / "port"); ++i) std::this_thread::sleep_for(50ms);
        port_ = std::atoi(slurp(dir_ / "port").c_str());
    }
    int kill_gateway() { return gateway_.kill_hard(); }

    json get(const std::string& target) const {
        const auto r = http(port_, "GET", target, kViewer);
        if (r.status != 200) throw std::runtime_error("GET " + target + ": " + std::to_string(r.status) + " " + r.body);
        return r.json();
    }
    feeder::test::HttpReply post(const std::string& target, const json& body, const char* token = kOperator) const {
        return http(port_, "POST", target, token, body.dump());
    }
    bool online(const std::string& dispenser) const {
        try {
            return get("/api/v1/dispensers/" + dispenser)["state"]["online"].get<bool>();
        } catch (const std::exception&) {
            return false;
        }
    }
    // dose id -> true delivered g (the plant's truth, tray and pond)
    std::map<std::uint32_t, double> truth(const std::string& letter) const {
        std::map<std::uint32_t, double> t;
        std::ifstream in(dir_ / ("truth-" + letter + ".jsonl"));
        for (std::string line; std::getline(in, line);) {
            if (line.empty()) continue;
            const json j = json::parse(line);
            if (!j["true_delivered_mg"].is_null())
                t[j["dose_id"].get<std::uint32_t>()] = j["true_delivered_mg"].get<double>() / 1000.0;
        }
        return t;
    }
    std::string logs() const {
        const auto tail = [](const std::string& s) { return s.size() > 3000 ? s.substr(s.size() - 3000) : s; };
        return "--- gateway.log\n" + tail(slurp(dir_ / "gateway.log")) + "\n--- bridge-a.log\n" +
               tail(slurp(dir_ / "bridge-a.log"));
    }
    std::array<Line, 2>& lines() { return lines_; }  // both: a rig of two lines
    Line& line(int i) { return lines_[i]; }

private:
    int n_ = 2, domain_ = 0, port_ = 0;
    fs::path dir_;
    std::array<Line, 2> lines_;  // Child is neither copied nor moved: the lines live here
    Child gateway_;
};

// The operator's answer to a job's prompt, after doing with the hands what it asks.
// Returns false when the job waits for nothing the operator can give.
bool answer(CommissioningRig& rig, Hands& hands, const json& job) {
    const json& p = job["prompt"];
    if (p.is_null()) return false;
    const std::string kind = p["kind"];
    std::string action = "next";
    if (kind == "place") {
        hands.ask("remove 1");
        const double m = p["mass_g"].get<double>();
        if (m > 0) hands.ask("place 1 " + std::to_string(m));
    } else if (kind == "fill_hopper") {
        hands.ask("refill 1");
    } else {
        action = "accept";
    }
    const auto r = rig.post("/api/v1/commissioning-jobs/" + std::to_string(job["id"].get<int>()) + "/actions",
                            {{"action", action}});
    return r.status == 200;
}

}  // namespace

// Both units commissioned at once (two lines), then ten doses each; the figures are printed as JSON.
TEST(Commissioning, BlankUnitsThroughTheApiDoseAsWellAsTheHarnessOnTheSameSeed) {
    CommissioningRig rig("commission");
    for (auto& l : rig.lines()) {
        bool up = false;
        for (const auto until = Clock::now() + 60s; Clock::now() < until && !up; std::this_thread::sleep_for(250ms))
            up = rig.online(l.dispenser);
        ASSERT_TRUE(up) << l.dispenser << " not online" << rig.logs();
        EXPECT_EQ(rig.get("/api/v1/dispensers/" + l.dispenser)["state"]["mode"], "not_configured");
        // a blank unit refuses doses, clearly
        const auto d = rig.post("/api/v1/doses", {{"dispenser", l.dispenser}, {"target_g", 20}});
        EXPECT_EQ(d.status, 409) << d.body;
    }
    // a viewer cannot start one
    EXPECT_EQ(rig.post("/api/v1/commissioning-jobs", {{"dispenser", rig.lines()[0].dispenser}}, kViewer).status, 403);

    std::map<std::string, int> job_of;
    for (auto& l : rig.lines()) {
        const auto r = rig.post("/api/v1/commissioning-jobs", {{"dispenser", l.dispenser}});
        ASSERT_EQ(r.status, 201) << r.body;
        job_of[l.letter] = r.json()["id"].get<int>();
        // one at a time per line
        const auto again = rig.post("/api/v1/commissioning-jobs", {{"dispenser", l.dispenser}});
        EXPECT_EQ(again.status, 409) << again.body;
    }
    std::map<std::string, json> final;
    std::map<std::string, std::unique_ptr<Hands>> hands;
    for (auto& l : rig.lines()) hands[l.letter] = std::make_unique<Hands>(l.sock.string());
    const auto t0 = Clock::now();
    while (final.size() < 2 && Clock::now() - t0 < 900s) {
        for (auto& l : rig.lines()) {
            if (final.count(l.letter)) continue;
            const json j = rig.get("/api/v1/commissioning-jobs/" + std::to_string(job_of[l.letter]));
            const std::string st = j["state"];
            if (st == "done" || st == "failed" || st == "aborted") {
                final[l.letter] = j;
                continue;
            }
            if (st == "waiting") answer(rig, *hands[l.letter], j);
        }
        std::this_thread::sleep_for(200ms);
    }
    const double wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
    json figures;
    for (auto& l : rig.lines()) {
        ASSERT_TRUE(final.count(l.letter)) << l.dispenser << " did not finish in 900 s" << rig.logs();
        ASSERT_EQ(final[l.letter]["state"], "done") << final[l.letter].dump(2) << rig.logs();
        const json rep = rig.get("/api/v1/commissioning-jobs/" + std::to_string(job_of[l.letter]) + "/report");
        std::string mode;
        for (const auto until = Clock::now() + 30s; Clock::now() < until && mode != "ready";
             std::this_thread::sleep_for(250ms))
            mode = rig.get("/api/v1/dispensers/" + l.dispenser)["state"]["mode"].get<std::string>();
        EXPECT_EQ(mode, "ready") << "the last verification dose's release ends, then the unit is ready";
        figures[l.scenario]["report"] = {{"calibration", rep["calibration"]},
                                         {"identification", rep["identification"]},
                                         {"trials", {{"trial_doses", rep["trials"]["trial_doses"]}}},
                                         {"verification", rep["verification"]},
                                         {"step_seconds_real", rep["step_seconds"]},
                                         {"seconds_simulated", rep["seconds"].get<double>() * kSpeed}};
    }
    figures["wall_s_commissioning"] = wall_s;

    // ten doses each through the ordinary API, scored on the plant's truth
    for (auto& l : rig.lines()) {
        std::vector<std::uint32_t> ids;
        std::vector<double> targets;
        for (int i = 0; i < 10; ++i) {
            const double target = i % 2 == 0 ? 25.0 : 100.0;
            if (i % 5 == 0) {  // 625 g in all: the hopper filled before, and topped up halfway
                hands[l.letter]->ask("refill 1");
                const auto f = rig.post("/api/v1/dispensers/" + l.dispenser + "/refill", json::object());
                ASSERT_EQ(f.status, 200) << f.body;
            }
            const auto r = rig.post("/api/v1/doses", {{"dispenser", l.dispenser}, {"target_g", target}});
            ASSERT_EQ(r.status, 201) << r.body;
            const std::uint32_t id = r.json()["id"].get<std::uint32_t>();
            std::string status;
            for (const auto until = Clock::now() + 180s; Clock::now() < until; std::this_thread::sleep_for(250ms)) {
                status = rig.get("/api/v1/doses/" + std::to_string(id))["status"].get<std::string>();
                if (status != "pending" && status != "sent" && status != "running") break;
            }
            ASSERT_EQ(status, "delivered") << l.dispenser << " dose " << i << rig.logs();
            ids.push_back(id);
            targets.push_back(target);
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(2000 / kSpeed + 500));  // the truth line follows
        const auto truth = rig.truth(l.letter);
        double sum = 0;
        for (size_t i = 0; i < ids.size(); ++i) {
            ASSERT_TRUE(truth.count(ids[i])) << "no truth for dose " << ids[i];
            sum += std::fabs(truth.at(ids[i]) - targets[i]);
        }
        figures[l.scenario]["wire_mae_g"] = sum / static_cast<double>(ids.size());
    }

    // the same seed through the simulator's own commissioning: plant seed seed * 1000 + 1, as unit 1's
    for (auto& l : rig.lines()) {
        feeder::sim::CommissionBenchOptions o;
        o.seed = kSeed;
        const json b = feeder::sim::bench_commission(
            feeder::sim::load_scenario(std::string(FEEDER_SCENARIO_DIR) + "/" + l.scenario + ".json"), o);
        const double wire = figures[l.scenario]["wire_mae_g"].get<double>();
        const double harness = b["harness"]["mae_g"].get<double>();
        figures[l.scenario]["harness_mae_g"] = harness;
        figures[l.scenario]["in_process_wire_mae_g"] = b["wire"]["mae_g"];
        // Issue 13's bound, one-sided: the wire is at most 0.1 g worse than the harness. The two
        // are not paired (the harness's ten doses run on a fresh plant, these on the commissioned
        // one, under other waves: a 10-dose MAE moves by some 0.05-0.1 g on random-sea between
        // realizations), and a wire better than the harness by more is no fault; feeder-sim bench
        // commission's "paired" key takes that noise out (docs/commissioning.md).
        EXPECT_LE(wire - harness, 0.1) << l.scenario;
        EXPECT_LE(wire, l.scenario == "paper-lab" ? 0.35 : 0.7) << l.scenario;
        EXPECT_LE(figures[l.scenario]["report"]["seconds_simulated"].get<double>(), 15 * 60.0) << l.scenario;
        // the scale's line is a property of the load cell: the wire's and the harness's agree
        const double a = figures[l.scenario]["report"]["calibration"]["lin_counts_per_g"].get<double>();
        const double h = b["harness"]["coefficients"]["lin_counts_per_g"].get<double>();
        EXPECT_NEAR(a / h, 1.0, 0.01) << l.scenario;
    }
    std::printf("COMMISSIONING %s\n", figures.dump().c_str());
    std::ofstream(fs::path(FEEDER_BENCH_OUT_DIR) / "commissioning-e2e.json") << figures.dump(2) << "\n";
}

// A gateway killed with kill -9 in the middle of a commissioning (after it committed the unit's
// new calibration, while the unit runs its step test): on restart the job is ended aborted, the
// unit stopped and put back as it was (a blank unit: its factory state, not configured), and the
// line takes a new job.
TEST(Commissioning, AGatewayKilledMidwayEndsTheJobAndPutsTheUnitBackAsItWas) {
    CommissioningRig rig("commission-kill", 1);
    Line& l = rig.line(0);
    bool up = false;
    for (const auto until = Clock::now() + 60s; Clock::now() < until && !up; std::this_thread::sleep_for(250ms))
        up = rig.online(l.dispenser);
    ASSERT_TRUE(up) << rig.logs();
    const auto r = rig.post("/api/v1/commissioning-jobs", {{"dispenser", l.dispenser}});
    ASSERT_EQ(r.status, 201) << r.body;
    const int id = r.json()["id"].get<int>();
    Hands hands(l.sock.string());
    std::string step;
    for (const auto until = Clock::now() + 300s; Clock::now() < until && step != "identification";
         std::this_thread::sleep_for(200ms)) {
        const json j = rig.get("/api/v1/commissioning-jobs/" + std::to_string(id));
        ASSERT_NE(j["state"], "failed") << j.dump(2);
        step = j["step"].get<std::string>();
        if (j["state"] == "waiting" && step == "calibration") answer(rig, hands, j);
    }
    ASSERT_EQ(step, "identification") << rig.logs();
    std::this_thread::sleep_for(3s);  // the step test runs on the unit: the belt moves
    EXPECT_EQ(rig.get("/api/v1/dispensers/" + l.dispenser)["state"]["mode"], "recording");
    const int st = rig.kill_gateway();
    EXPECT_TRUE(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL) << st;

    rig.start_gateway();
    json j;
    for (const auto until = Clock::now() + 60s; Clock::now() < until; std::this_thread::sleep_for(250ms)) {
        try {
            j = rig.get("/api/v1/commissioning-jobs/" + std::to_string(id));
        } catch (const std::exception&) {
            continue;  // not listening yet
        }
        if (j.contains("cleanup")) break;
    }
    ASSERT_TRUE(j.contains("cleanup")) << j.dump(2) << rig.logs();
    EXPECT_EQ(j["state"], "aborted");
    EXPECT_NE(j["error"].get<std::string>().find("gateway stopped during identification"), std::string::npos)
        << j["error"];
    EXPECT_NE(j["cleanup"].get<std::string>().find("factory state"), std::string::npos) << j["cleanup"];
    // the unit: stopped and not configured, as it arrived
    json unit;
    for (const auto until = Clock::now() + 20s; Clock::now() < until; std::this_thread::sleep_for(250ms)) {
        unit = rig.get("/api/v1/dispensers/" + l.dispenser)["state"];
        if (unit["mode"] == "not_configured" && unit["dose_state"] == "idle") break;
    }
    EXPECT_EQ(unit["mode"], "not_configured") << unit.dump();
    EXPECT_EQ(unit["dose_state"], "idle") << unit.dump();
    // and the line is free for the next attempt
    const auto again = rig.post("/api/v1/commissioning-jobs", {{"dispenser", l.dispenser}});
    EXPECT_EQ(again.status, 201) << again.body;
    if (again.status == 201)
        rig.post("/api/v1/commissioning-jobs/" + std::to_string(again.json()["id"].get<int>()) + "/actions",
                 {{"action", "abort"}});
}
