// The bus bridge against feeder-sitl: identify, live state, exactly-once doses through faults and a restart, line budget.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <modbus.h>
#include <poll.h>
#include <signal.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/bus/bridge.hpp"
#include "feeder/bus/dose_store.hpp"
#include "feeder/bus/line_budget.hpp"
#include "feeder/bus/rtu_line.hpp"
#include "feeder/bus/unit_client.hpp"
#include "feeder/bus/unit_clock.hpp"
#include "proc_support.hpp"
#include "truth_tolerance.hpp"

namespace fs = std::filesystem;
using namespace feeder::bus;
using Clock = std::chrono::steady_clock;

namespace {

// feeder-sitl in a child process; the pty link appears before commissioning ends, the bridge copes
struct SitlLine {
    pid_t pid = -1;
    std::string bus;
    // truth: the plant's own record of each dose (feeder-sitl --truth); log: its stderr (the fault counts)
    SitlLine(const std::string& dir, const std::string& units, const std::string& faults = "", int duration_s = 120,
             const std::string& truth = "", const std::string& log = "", const std::vector<std::string>& extra = {}) {
        bus = dir + "/bus";
        pid = fork();
        if (pid == 0) {
            const std::string scen = std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json";
            const std::string dur = std::to_string(duration_s);
            std::vector<const char*> argv = {FEEDER_SITL_EXE, "--bus",      bus.c_str(),  "--units",  units.c_str(),
                                             "--scenario",    scen.c_str(), "--duration", dur.c_str()};
            if (!faults.empty()) {
                argv.push_back("--faults");
                argv.push_back(faults.c_str());
            }
            if (!truth.empty()) {
                argv.push_back("--truth");
                argv.push_back(truth.c_str());
            }
            for (const auto& x : extra) argv.push_back(x.c_str());
            if (!log.empty()) {
                const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
                if (fd >= 0) dup2(fd, 2);
            }
            argv.push_back(nullptr);
            execv(FEEDER_SITL_EXE, const_cast<char* const*>(argv.data()));
            _exit(127);
        }
        for (int i = 0; i < 600 && !fs::is_symlink(bus); ++i)
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    // SIGTERM and the wait: the truth file is complete and the fault counts written after this
    void stop() {
        if (pid > 0) {
            kill(pid, SIGTERM);
            int st = 0;
            waitpid(pid, &st, 0);
            pid = -1;
        }
    }
    ~SitlLine() { stop(); }
};

struct TempDir {
    fs::path path;
    explicit TempDir(const std::string& tag) {
        path = fs::temp_directory_path() / ("feeder-bridge-" + tag + "-" + std::to_string(getpid()));
        fs::remove_all(path);
        fs::create_directories(path);
    }
    ~TempDir() { fs::remove_all(path); }
};

// Everything the bridge reports, under a lock (the line thread calls in).
class RecordingSink final : public BridgeSink {
public:
    void on_unit_identity(const UnitIdentityMsg& m) override {
        std::lock_guard<std::mutex> g(mu_);
        identity[m.unit] = m;
    }
    void on_unit_state(const UnitStateMsg& m) override {
        std::lock_guard<std::mutex> g(mu_);
        if (m.online) ++states[m.unit];
        last_state[m.unit] = m;
        if (m.online) {
            // the unit's clock as the bridge saw it at the poll, after any clock event so far
            const auto c = check_unit_clock(m.live.time_s, static_cast<int64_t>(m.stamp_ns / 1'000'000));
            ++clock_polls[{m.unit, to_string(c.state)}];
            if (unit_events.count({"unit_clock_wrong", m.unit}) && c.state == UnitClockState::kOk)
                ++clock_ok_after_wrong[m.unit];
        }
    }
    void on_dose_progress(const DoseProgressMsg& m) override {
        std::lock_guard<std::mutex> g(mu_);
        // status none is the bridge's "held" acknowledgement, not a progress of the unit
        if (m.status == feeder::proto::dose_status::kNone)
            ++held[m.dose_id];
        else
            ++progress[m.dose_id];
    }
    void on_dose_result(const DoseResultMsg& m) override {
        std::lock_guard<std::mutex> g(mu_);
        results[m.dose_id].push_back(m);
    }
    void on_bus_health(const BusHealthMsg& h) override {
        std::lock_guard<std::mutex> g(mu_);
        health = h;
        ++health_count;
    }
    void on_event(const BridgeEvent& e) override {
        std::lock_guard<std::mutex> g(mu_);
        ++events[e.kind];
        ++unit_events[{e.kind, e.unit}];
    }
    template <class F>
    auto with(F f) {
        std::lock_guard<std::mutex> g(mu_);
        return f(*this);
    }

    std::map<int, UnitIdentityMsg> identity;
    std::map<int, int> states;
    std::map<int, UnitStateMsg> last_state;
    std::map<uint32_t, int> progress, held;
    std::map<uint32_t, std::vector<DoseResultMsg>> results;
    std::map<std::string, int> events;
    std::map<std::pair<std::string, int>, int> unit_events;  // (kind, unit)
    std::map<std::pair<int, std::string>, int> clock_polls;  // (unit, ok / wrong / never_synced)
    std::map<int, int> clock_ok_after_wrong;                 // polls in tolerance after the report
    BusHealthMsg health;
    int health_count = 0;

private:
    std::mutex mu_;
};

template <class P>
bool wait_for(P pred, std::chrono::seconds timeout) {
    const auto end = Clock::now() + timeout;
    while (Clock::now() < end) {
        if (pred()) return true;
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return pred();
}

BridgeConfig config_for(const std::string& bus, const fs::path& state, std::vector<int> units) {
    BridgeConfig c;
    c.state_dir = state;
    LineConfig l;
    l.name = "pond-a";
    l.path = bus;
    l.units = std::move(units);
    l.poll_period = std::chrono::milliseconds(200);
    c.lines.push_back(l);
    return c;
}

bool identified(RecordingSink& s, std::vector<int> units) {
    return s.with([&](RecordingSink& r) {
        for (int u : units)
            if (!r.identity.count(u) || !r.identity[u].compatible || r.states[u] == 0) return false;
        return true;
    });
}

std::string counts_json(const char* test, RecordingSink& a, RecordingSink* b, const std::vector<uint32_t>& ids) {
    nlohmann::json j;
    j["test"] = test;
    int finals = 0;
    std::map<std::string, int> outcomes, events;
    for (RecordingSink* s : {&a, b}) {
        if (s == nullptr) continue;
        s->with([&](RecordingSink& r) {
            for (auto& [id, v] : r.results) {
                finals += static_cast<int>(v.size());
                for (auto& m : v) ++outcomes[outcome_name(m)];
            }
            for (auto& [k, n] : r.events) events[k] += n;
        });
    }
    j["doses"] = ids.size();
    j["final_results"] = finals;
    j["outcomes"] = outcomes;
    j["events"] = events;
    return j.dump();
}

// A unit that runs an older register schema: it answers identify (the one block every schema
// keeps at 0x0000) with protocol version 1 and another hash, and nothing else of our map. A
// libmodbus RTU server on the master side of a pseudo-terminal; it counts the writes addressed to it.
class OldSchemaUnit {
public:
    explicit OldSchemaUnit(int address) {
        master_ = posix_openpt(O_RDWR | O_NOCTTY);
        if (master_ < 0 || grantpt(master_) != 0 || unlockpt(master_) != 0) throw std::runtime_error("pty");
        path_ = ptsname(master_);
        namespace p = feeder::proto;
        p::Identify id;
        id.vendor = p::kVendorId;
        id.model = p::kModelId;
        id.fw_major = 0;
        id.fw_minor = 9;
        id.protocol_version = 1;  // the first schema: older than this one (kSchemaVersion)
        id.schema_hash = p::kSchemaHash ^ 0x5A5A5A5Au;
        id.unit_id = static_cast<uint16_t>(address);
        id.serial = 0x01D5C4E3u;
        id.journal_capacity = 16;
        map_ = modbus_mapping_new(0, 0, 0, static_cast<int>(p::kIdentifyWords));
        uint16_t w[p::kIdentifyWords] = {};
        (void)p::encode_identify(id, w, p::kIdentifyWords);
        for (size_t i = 0; i < p::kIdentifyWords; ++i) map_->tab_input_registers[i] = w[i];
        ctx_ = modbus_new_rtu("/dev/null", 115200, 'N', 8, 1);  // the device is never opened: the pty is ours
        modbus_set_slave(ctx_, address);
        modbus_set_socket(ctx_, master_);
        th_ = std::thread([this] { serve(); });
    }
    ~OldSchemaUnit() {
        quit_ = true;
        th_.join();
        modbus_free(ctx_);
        modbus_mapping_free(map_);
        close(master_);
    }
    const std::string& path() const { return path_; }
    int requests() const { return requests_; }
    int writes() const { return writes_; }

private:
    void serve() {
        uint8_t req[MODBUS_RTU_MAX_ADU_LENGTH];
        while (!quit_) {
            pollfd pfd{master_, POLLIN, 0};
            if (poll(&pfd, 1, 50) <= 0 || (pfd.revents & POLLIN) == 0) continue;
            const int n = modbus_receive(ctx_, req);
            if (n <= 0) continue;
            ++requests_;
            const int fc = req[1];
            // addressed to this unit; a broadcast (address 0: the time sync, a stop-all) goes to the whole line
            if (req[0] != 0 && (fc == 0x05 || fc == 0x06 || fc == 0x0F || fc == 0x10 || fc == 0x16 || fc == 0x17))
                ++writes_;
            modbus_reply(ctx_, req, n, map_);  // out of the map: an illegal-address exception
        }
    }
    int master_ = -1;
    std::string path_;
    modbus_t* ctx_ = nullptr;
    modbus_mapping_t* map_ = nullptr;
    std::thread th_;
    std::atomic<bool> quit_{false};
    std::atomic<int> requests_{0}, writes_{0};
};

}  // namespace

// Issue 13 item 5: a unit still on an older schema is identified (and reported incompatible), never
// written to, and a dose for it ends rejected with a reason that says why, instead of waiting forever.
TEST(Bridge, AUnitOnAnOlderSchemaIsIdentifiedAndItsDoseRefusedClearly) {
    TempDir dir("oldschema");
    OldSchemaUnit unit(1);
    RecordingSink sink;
    {
        Bridge bridge(config_for(unit.path(), dir.path / "state", {1}), sink);
        ASSERT_EQ(bridge.submit_dose(DoseRequest{"pond-a", 1, 5001, 3000}), SubmitResult::kQueued);
        ASSERT_TRUE(wait_for([&] { return sink.with([](RecordingSink& r) { return r.results.count(5001) > 0; }); },
                             std::chrono::seconds(15)))
            << "requests served: " << unit.requests();
        ASSERT_TRUE(wait_for([&] { return sink.with([](RecordingSink& r) { return r.health_count > 0; }); },
                             std::chrono::seconds(5)));
    }
    sink.with([&](RecordingSink& r) {
        ASSERT_EQ(r.results[5001].size(), 1u);
        const DoseResultMsg& m = r.results[5001][0];
        EXPECT_EQ(outcome_name(m), "rejected");
        EXPECT_EQ(m.journal_sequence, 0u);
        EXPECT_EQ(m.delivered_mg, 0);
        EXPECT_NE(m.reason.find("incompatible"), std::string::npos) << m.reason;
        EXPECT_NE(m.reason.find("protocol"), std::string::npos) << "says which check failed: " << m.reason;
        ASSERT_TRUE(r.identity.count(1));
        EXPECT_FALSE(r.identity[1].compatible);
        EXPECT_EQ(r.identity[1].id.protocol_version, 1);
        static_assert(feeder::proto::kSchemaVersion > 1, "the unit's schema must be an older one");
        EXPECT_EQ(r.health.units_incompatible, 1);
    });
    EXPECT_GT(unit.requests(), 0);
    EXPECT_EQ(unit.writes(), 0) << "nothing is written to a unit of another map";
}

TEST(DoseStore, KeepsTheLatestRecordAndDropsATornLastLine) {
    TempDir dir("store");
    {
        DoseStore s(dir.path);
        DoseRecord r;
        r.line = "l";
        r.unit = 1;
        r.dose_id = 7;
        r.target_mg = 1000;
        r.order = s.next_order();
        s.put(r);
        r.phase = DosePhase::kSent;
        r.attempts = 1;
        s.put(r);
        // a second bridge on the same state directory is refused
        EXPECT_THROW(DoseStore other(dir.path), std::runtime_error);
    }
    {
        std::ofstream f(dir.path / "doses.jsonl", std::ios::app);
        f << "{\"line\":\"l\",\"unit\":1,\"dose_id\":7,\"phase\":\"fin";  // a crash in the middle of an append
    }
    DoseStore s(dir.path);
    auto r = s.get("l", 1, 7);
    ASSERT_TRUE(r.has_value());
    EXPECT_EQ(r->phase, DosePhase::kSent);
    EXPECT_EQ(r->attempts, 1);
    EXPECT_EQ(s.all().size(), 1u);
}

// The units' clocks against the bridge's (issue 20 item 4): unit 2's oscillator runs 1.5 times its rate
// (feeder-sitl --clock-rate: the simulator plays the board, the firmware does not know), so its time_s
// gains 0.5 s a second after each sync and leaves the 5 s tolerance 10 s after it. The bridge reports
// it once (unit_clock_wrong) and syncs it again: polls within the tolerance follow the report, well
// before the 60 s periodic sync. Unit 1, on its nominal rate, is never reported.
TEST(Bridge, AUnitWhoseClockRunsFastIsReportedAndSyncedAgain) {
    TempDir dir("clock");
    SitlLine sitl(dir.path.string(), "1,2", "", 90, "", "", {"--clock-rate", "2:1.5"});
    ASSERT_TRUE(fs::is_symlink(sitl.bus));
    RecordingSink sink;
    Bridge bridge(config_for(sitl.bus, dir.path / "state", {1, 2}), sink);
    ASSERT_TRUE(wait_for([&] { return identified(sink, {1, 2}); }, std::chrono::seconds(20)));
    const auto t0 = Clock::now();
    ASSERT_TRUE(wait_for(
        [&] { return sink.with([](RecordingSink& r) {
                  return r.unit_events.count({"unit_clock_wrong", 2}) > 0;
              }); },
        std::chrono::seconds(30)))
        << counts_json("clock", sink, nullptr, {});
    const double report_s = std::chrono::duration<double>(Clock::now() - t0).count();
    ASSERT_TRUE(wait_for([&] { return sink.with([](RecordingSink& r) { return r.clock_ok_after_wrong[2] > 0; }); },
                         std::chrono::seconds(15)))
        << "synced again after the report";
    sink.with([&](RecordingSink& r) {
        EXPECT_EQ((r.unit_events[{"unit_clock_wrong", 2}]), 1) << "reported once, not at every poll";
        EXPECT_EQ(r.unit_events.count({"unit_clock_wrong", 1}), 0u) << "unit 1 runs on its nominal rate";
        EXPECT_EQ(r.unit_events.count({"unit_clock_unsynced", 1}), 0u);
        EXPECT_EQ((r.clock_polls[{1, "wrong"}]), 0) << "unit 1's clock within the tolerance at every poll";
        EXPECT_GT((r.clock_polls[{1, "ok"}]), 0);
        std::printf("clock: unit 2 reported wrong %.1f s after identify; polls unit 1 ok %d, unit 2 ok %d wrong %d\n",
                    report_s, r.clock_polls[{1, "ok"}], r.clock_polls[{2, "ok"}], r.clock_polls[{2, "wrong"}]);
    });
}

TEST(Bridge, IdentifiesTwoUnitsAndDeliversSixDosesExactlyOnce) {
    TempDir dir("doses");
    SitlLine sitl(dir.path.string(), "1,2", "", 120);
    ASSERT_TRUE(fs::is_symlink(sitl.bus));
    const auto t0 = Clock::now();
    RecordingSink sink;
    std::vector<uint32_t> ids;
    {
        Bridge bridge(config_for(sitl.bus, dir.path / "state", {1, 2}), sink);
        ASSERT_TRUE(wait_for(
            [&] {
                return identified(sink, {1, 2});
            },
            std::chrono::seconds(20)))
            << "both units identified and polled";
        sink.with([](RecordingSink& r) {
            EXPECT_EQ(r.identity[1].id.serial, 0x5101u);
            EXPECT_EQ(r.identity[2].id.unit_id, 2);
            EXPECT_EQ(r.last_state[1].live.mode, feeder::proto::unit_mode::kReady);
        });
        for (uint32_t i = 0; i < 6; ++i) {
            DoseRequest q;
            q.bus = "pond-a";
            q.unit = 1 + static_cast<int>(i % 2);
            q.dose_id = 1001 + i;
            q.target_mg = 3000;
            ASSERT_EQ(bridge.submit_dose(q), SubmitResult::kQueued);
            ids.push_back(q.dose_id);
        }
        // the same command again is idempotent; the same id with another target is refused
        DoseRequest again{"pond-a", 1, 1001, 3000};
        EXPECT_EQ(bridge.submit_dose(again), SubmitResult::kAlreadyKnown);
        again.target_mg = 4000;
        EXPECT_EQ(bridge.submit_dose(again), SubmitResult::kConflict);
        EXPECT_EQ(bridge.submit_dose(DoseRequest{"pond-a", 9, 5, 3000}), SubmitResult::kUnknownUnit);
        EXPECT_EQ(bridge.submit_dose(DoseRequest{"pond-a", 1, 0, 3000}), SubmitResult::kInvalid);

        ASSERT_TRUE(wait_for([&] { return sink.with([](RecordingSink& r) { return r.results.size() == 6; }); },
                             std::chrono::seconds(55)))
            << counts_json("doses", sink, nullptr, ids);
        std::this_thread::sleep_for(std::chrono::milliseconds(600));  // nothing more may come
    }
    sink.with([&](RecordingSink& r) {
        for (uint32_t id : ids) {
            ASSERT_EQ(r.results[id].size(), 1u) << "dose " << id;
            const DoseResultMsg& m = r.results[id][0];
            EXPECT_EQ(outcome_name(m), "delivered") << "dose " << id << " " << m.reason;
            EXPECT_NEAR(m.delivered_mg, 3000, 450) << "dose " << id;
            EXPECT_EQ(m.attempts, 1);
            EXPECT_GT(r.progress[id], 0) << "progress of dose " << id;
        }
        EXPECT_GT(r.health_count, 0);
        EXPECT_EQ(r.health.units_online, 2);
    });
    // a restarted bridge knows them final: nothing is run or reported again
    RecordingSink after;
    {
        Bridge bridge(config_for(sitl.bus, dir.path / "state", {1, 2}), after);
        EXPECT_EQ(bridge.submit_dose(DoseRequest{"pond-a", 1, 1001, 3000}), SubmitResult::kAlreadyFinal);
        const auto r = bridge.final_result("pond-a", 2, 1002);
        ASSERT_TRUE(r.has_value());
        EXPECT_EQ(outcome_name(*r), "delivered");
        std::this_thread::sleep_for(std::chrono::seconds(1));
    }
    EXPECT_TRUE(after.results.empty());
    const double secs = std::chrono::duration<double>(Clock::now() - t0).count();
    std::printf("%s\n", counts_json("doses", sink, nullptr, ids).c_str());
    std::printf("{\"test\":\"doses\",\"seconds\":%.1f}\n", secs);
}

// Exactly once through a faulty line and a bridge killed with -9 in the middle of a dose: every dose has
// one final record across the two bridge processes, and the plant (feeder-sitl --truth) started it once
// and recorded what reached its tray, within the estimator's stated bound of the mass the unit reported.
TEST(Bridge, FaultyLineAndRestartStillEndEveryDoseExactlyOnce) {
    TempDir dir("faults");
    const fs::path truth = dir.path / "truth.jsonl", sitl_log = dir.path / "sitl.log";
    SitlLine sitl(dir.path.string(), "1,2", "corrupt=0.02,drop=0.05", 150, truth.string(), sitl_log.string());
    ASSERT_TRUE(fs::is_symlink(sitl.bus));
    const auto t0 = Clock::now();
    constexpr int kTargetMg = 2500;
    std::vector<std::string> args = {
        FEEDER_BRIDGE_EXE,  "--bus",       sitl.bus, "--units", "1,2", "--state", (dir.path / "state").string(),
        "--exit-when-done", "--log-level", "warn"};
    std::vector<uint32_t> ids;
    for (uint32_t i = 0; i < 6; ++i) {
        ids.push_back(2001 + i);
        args.push_back("--dose");
        args.push_back(std::to_string(1 + i % 2) + ":" + std::to_string(2001 + i) + ":" + std::to_string(kTargetMg));
    }
    const fs::path out1 = dir.path / "bridge-1.jsonl", out2 = dir.path / "bridge-2.jsonl";
    const auto finals_in = [](const fs::path& p) {
        std::vector<nlohmann::json> v;
        for (auto& j : feeder::test::read_json_lines(p))
            if (j.contains("dose_id") && j.contains("outcome")) v.push_back(j);
        return v;
    };
    {
        // killed as soon as the second result is out: the other unit is then in the middle of its dose
        feeder::test::Child bridge(args, out1);
        ASSERT_TRUE(feeder::test::wait_until([&] { return finals_in(out1).size() >= 2 || !bridge.running(); },
                                             std::chrono::seconds(60)));
        ASSERT_TRUE(bridge.running()) << feeder::test::slurp(out1);
        const int st = bridge.kill_hard();
        EXPECT_TRUE(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL);
    }
    const size_t before = finals_in(out1).size();
    // no bridge for a while: a running dose ends unseen; the unit's journal keeps it
    std::this_thread::sleep_for(std::chrono::seconds(3));
    {
        feeder::test::Child bridge(args, out2);
        ASSERT_TRUE(feeder::test::wait_until([&] { return !bridge.running(); }, std::chrono::seconds(60)))
            << "the restarted bridge did not end every dose: " << feeder::test::slurp(out2);
    }
    sitl.stop();

    std::map<uint32_t, std::vector<nlohmann::json>> finals;
    for (const auto& p : {out1, out2})
        for (auto& j : finals_in(p)) finals[j["dose_id"].get<uint32_t>()].push_back(j);
    std::map<uint32_t, std::vector<nlohmann::json>> plant;
    for (auto& j : feeder::test::read_json_lines(truth))
        if (j.contains("dose_id")) plant[j["dose_id"].get<uint32_t>()].push_back(j);
    const feeder::test::DoseTolerance tol = feeder::test::dose_tolerance_worst();  // per dose: the tail's bound
    const double bound_mg = 1e3 * tol.at(1e-3 * kTargetMg);
    double worst_mg = 0;
    for (uint32_t id : ids) {
        ASSERT_EQ(finals[id].size(), 1u) << "dose " << id << " final records across both bridges";
        const auto& f = finals[id].front();
        EXPECT_EQ(f["outcome"], "delivered") << f.dump();
        ASSERT_EQ(plant[id].size(), 1u) << "dose " << id << ": the plant finished it " << plant[id].size() << " times";
        const auto& t = plant[id].front();
        EXPECT_EQ(t["executions"].get<int>(), 1) << "dose " << id << " started on the unit " << t["executions"];
        EXPECT_EQ(f["delivered_mg"].get<int>(), t["reported_mg"].get<int>()) << "dose " << id;
        ASSERT_FALSE(t["true_delivered_mg"].is_null()) << t.dump();
        const double err = std::fabs(f["delivered_mg"].get<double>() - t["true_delivered_mg"].get<double>());
        worst_mg = std::max(worst_mg, err);
        EXPECT_LE(err, bound_mg) << "dose " << id << ": reported " << f["delivered_mg"] << " mg, truth "
                                 << t["true_delivered_mg"] << " mg";
    }
    // the faults were real: the simulator corrupted and dropped frames of this run
    const std::string log = feeder::test::slurp(sitl_log);
    unsigned long resets = 0, req_c = 0, req_d = 0, rep_c = 0, rep_d = 0;
    const auto at = log.rfind("faults:");
    ASSERT_NE(at, std::string::npos) << log;
    ASSERT_EQ(std::sscanf(log.c_str() + at,
                          "faults: %lu resets, requests %lu corrupted %lu dropped, replies %lu corrupted %lu dropped",
                          &resets, &req_c, &req_d, &rep_c, &rep_d),
              5)
        << log.substr(at);
    EXPECT_GT(req_c + req_d + rep_c + rep_d, 0u) << log.substr(at);
    std::printf(
        "{\"test\":\"faults\",\"final_before_kill\":%zu,\"final_after_restart\":%zu,\"frames_corrupted\":%lu,"
        "\"frames_dropped\":%lu,\"worst_mass_error_mg\":%.1f,\"mass_bound_mg\":%.1f,\"seconds\":%.1f}\n",
        before, finals_in(out2).size(), req_c + rep_c, req_d + rep_d, worst_mg, bound_mg,
        std::chrono::duration<double>(Clock::now() - t0).count());
}

// The two crash windows of a send, made by hand: "sent" on disk but the write never made (must be
// re-sent with the same id), and "sent" on disk with the unit already dosing it (must not be re-sent).
TEST(Bridge, ReconcilesSentDosesFromTheUnitsJournal) {
    TempDir dir("reconcile");
    SitlLine sitl(dir.path.string(), "1", "", 90);
    ASSERT_TRUE(fs::is_symlink(sitl.bus));
    uint32_t seq = 0;
    {
        RtuLineOptions o;
        o.path = sitl.bus;
        RtuLine line(o);
        UnitClient unit(line, 1);
        ASSERT_TRUE(wait_for(
            [&] {
                try {
                    unit.read_identify();
                    return unit.compat() == UnitClient::Compat::kCompatible;
                } catch (const BusError&) {
                    return false;
                }
            },
            std::chrono::seconds(20)));
        seq = unit.read_live_state().journal_sequence;
        // a bridge that died right after its write: the unit runs 3003, the bridge's record says "sent"
        const auto r = unit.send_dose(3003, 2000, feeder::proto::controller::kFuzzy);
        ASSERT_EQ(r.result, feeder::proto::start_result::kAccepted);
        EXPECT_EQ(unit.send_dose(3003, 2000, feeder::proto::controller::kFuzzy).result,
                  feeder::proto::start_result::kDuplicate);
    }
    {
        DoseStore store(dir.path / "state");
        DoseRecord a;
        a.line = "pond-a";
        a.unit = 1;
        a.dose_id = 3003;
        a.target_mg = 2000;
        a.phase = DosePhase::kSent;
        a.attempts = 1;
        a.seq_before = seq;
        a.order = store.next_order();
        store.put(a);
        // a bridge that died between persisting "sent" and the write
        DoseRecord b = a;
        b.dose_id = 3002;
        b.seq_before = seq + 1;
        b.order = store.next_order();
        store.put(b);
    }
    RecordingSink sink;
    {
        Bridge bridge(config_for(sitl.bus, dir.path / "state", {1}), sink);
        ASSERT_TRUE(wait_for([&] { return sink.with([](RecordingSink& r) { return r.results.size() == 2; }); },
                             std::chrono::seconds(45)))
            << counts_json("reconcile", sink, nullptr, {3003, 3002});
        std::this_thread::sleep_for(std::chrono::milliseconds(600));
    }
    ASSERT_EQ(sink.results[3003].size(), 1u);
    ASSERT_EQ(sink.results[3002].size(), 1u);
    EXPECT_EQ(outcome_name(sink.results[3003][0]), "delivered");
    EXPECT_EQ(sink.results[3003][0].attempts, 1) << "the running dose was not sent again";
    EXPECT_EQ(outcome_name(sink.results[3002][0]), "delivered");
    EXPECT_EQ(sink.results[3002][0].attempts, 2) << "the unsent dose was sent, with the same id";
    EXPECT_EQ(sink.events["dose_resend"], 1);
    EXPECT_EQ(sink.events["dose_sent"], 1);
    std::printf("%s\n", counts_json("reconcile", sink, nullptr, {3003, 3002}).c_str());
}

// The broadcast stop: the running dose ends aborted (stopped) by the unit, the queued one is cancelled.
TEST(Bridge, StopAllAbortsTheRunningDoseAndCancelsTheQueue) {
    TempDir dir("stop");
    SitlLine sitl(dir.path.string(), "1", "", 60);
    ASSERT_TRUE(fs::is_symlink(sitl.bus));
    RecordingSink sink;
    {
        Bridge bridge(config_for(sitl.bus, dir.path / "state", {1}), sink);
        ASSERT_EQ(bridge.submit_dose(DoseRequest{"pond-a", 1, 4001, 20000}), SubmitResult::kQueued);
        ASSERT_EQ(bridge.submit_dose(DoseRequest{"pond-a", 1, 4002, 20000}), SubmitResult::kQueued);
        ASSERT_TRUE(wait_for([&] { return sink.with([](RecordingSink& r) { return r.progress[4001] > 10; }); },
                             std::chrono::seconds(25)));
        bridge.stop_all();
        ASSERT_TRUE(wait_for([&] { return sink.with([](RecordingSink& r) { return r.results.size() == 2; }); },
                             std::chrono::seconds(10)));
        std::this_thread::sleep_for(std::chrono::milliseconds(600));
    }
    ASSERT_EQ(sink.results[4001].size(), 1u);
    ASSERT_EQ(sink.results[4002].size(), 1u);
    EXPECT_EQ(outcome_name(sink.results[4001][0]), "aborted");
    EXPECT_EQ(sink.results[4001][0].fault, feeder::proto::fault_code::kStopped);
    EXPECT_LT(sink.results[4001][0].delivered_mg, 20000);
    EXPECT_EQ(outcome_name(sink.results[4002][0]), "cancelled");
    EXPECT_EQ(sink.results[4002][0].reason, "stop_all before it was sent");
    EXPECT_GT(sink.held[4002], 0) << "the queued dose was acknowledged as held while it waited";
    EXPECT_EQ(sink.events["stop_unicast"], 0) << "the broadcast itself stopped the unit";
    std::printf("%s\n", counts_json("stop_all", sink, nullptr, {4001, 4002}).c_str());
}

TEST(LineBudget, ComputedAndMeasuredPollsPerSecondAt115200) {
    LineBudgetInput in;
    in.baud = 115200;
    in.words = static_cast<int>(feeder::proto::kLiveStateWords);
    const LineBudget b = compute_line_budget(in);
    EXPECT_EQ(b.bytes_per_poll, 8 + 5 + 2 * 45);
    EXPECT_GT(b.polls_per_s, 50);
    EXPECT_LT(b.polls_per_s, 100);

    TempDir dir("budget");
    SitlLine sitl(dir.path.string(), "1", "", 30);
    ASSERT_TRUE(fs::is_symlink(sitl.bus));
    RtuLineOptions o;
    o.path = sitl.bus;
    RtuLine line(o);
    UnitClient unit(line, 1);
    ASSERT_TRUE(wait_for(
        [&] {
            try {
                unit.read_identify();
                return true;
            } catch (const BusError&) {
                return false;
            }
        },
        std::chrono::seconds(20)));
    int polls = 0, failed = 0;
    const auto t0 = Clock::now();
    while (Clock::now() - t0 < std::chrono::seconds(3)) {
        try {
            unit.read_live_state();
            ++polls;
        } catch (const BusError&) {
            ++failed;
        }
    }
    const double measured = polls / std::chrono::duration<double>(Clock::now() - t0).count();
    EXPECT_GT(measured, 20.0);
    EXPECT_EQ(failed, 0);
    nlohmann::json j = nlohmann::json::parse(to_json(in, b));
    j["measured_polls_per_s"] = measured;
    j["measured_units_at_rate"] = static_cast<int>(measured / in.rate_hz);
    // the pty has no wire time: add the computed wire time and gaps to the measured round trip
    const double on_wire = 1000.0 / (b.wire_ms + 2 * b.gap_us / 1000.0 + 1000.0 / measured);
    j["modelled_polls_per_s_on_wire"] = on_wire;
    j["modelled_units_at_rate"] = static_cast<int>(on_wire / in.rate_hz);
    j["note"] = "measured on a pty: no wire time, the simulator's 1 ms loop and frame-end detection set the pace";
    std::printf("%s\n", j.dump().c_str());
}

TEST(FeederBridgeCli, DosesFromTheCommandLineAndNeverTwice) {
    TempDir dir("cli");
    SitlLine sitl(dir.path.string(), "3", "", 60);
    ASSERT_TRUE(fs::is_symlink(sitl.bus));
    const std::string cmd = std::string(FEEDER_BRIDGE_EXE) + " --bus " + sitl.bus + " --units 3 --state " +
                            (dir.path / "state").string() +
                            " --dose 3:77:2000:p --exit-when-done --exit-after 40 2>/dev/null";
    auto run = [](const std::string& c) {
        std::string out;
        FILE* p = popen(c.c_str(), "r");
        char buf[1024];
        while (p && fgets(buf, sizeof buf, p)) out += buf;
        if (p) pclose(p);
        return out;
    };
    const std::string out = run(cmd);
    ASSERT_FALSE(out.empty());
    const auto j = nlohmann::json::parse(out.substr(0, out.find('\n')));
    EXPECT_EQ(j["dose_id"], 77);
    EXPECT_EQ(j["outcome"], "delivered");
    EXPECT_EQ(j["controller"], 0);
    EXPECT_NEAR(j["delivered_mg"].get<int>(), 2000, 400);
    // the same command again: already final, so nothing is dosed or printed
    EXPECT_EQ(run(cmd), "");
}
