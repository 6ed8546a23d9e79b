// Fault soak: 1,000 doses to 4 SITL units through corrupted/dropped frames, unit resets and two bridge kills, against ground truth.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "proc_support.hpp"
#include "truth_tolerance.hpp"

namespace fs = std::filesystem;
using feeder::test::read_json_lines;
using Clock = std::chrono::steady_clock;

namespace {

constexpr int kDoses = 1000;
constexpr int kUnits = 4;

// fork + exec with stdout and stderr sent to files (append); returns the child's pid
pid_t spawn(const std::vector<std::string>& args, const fs::path& out, const fs::path& err) {
    const pid_t pid = fork();
    if (pid == 0) {
        const int o = ::open(out.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
        const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
        if (o >= 0) dup2(o, 1);
        if (e >= 0) dup2(e, 2);
        std::vector<char*> argv;
        for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
        argv.push_back(nullptr);
        execv(argv[0], argv.data());
        _exit(127);
    }
    return pid;
}

size_t count_lines(const std::vector<fs::path>& files) {
    size_t n = 0;
    for (const auto& p : files) n += read_json_lines(p).size();
    return n;
}

}  // namespace

TEST(FaultSoak, ThousandDosesThroughFaultsResetsAndBridgeKills) {
    const auto t_start = Clock::now();
    const fs::path dir = fs::temp_directory_path() / ("feeder-soak-" + std::to_string(getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const fs::path bus = dir / "bus", truth = dir / "truth.jsonl", state = dir / "state", sitl_log = dir / "sitl.log";

    const pid_t sitl =
        spawn({FEEDER_SITL_EXE, "--bus", bus.string(), "--units", "1-4", "--scenario",
               std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json", "--seed", "7", "--speed", "20", "--faults",
               "corrupt=0.02,drop=0.05,reset=0.0002", "--truth", truth.string(), "--duration", "900"},
              dir / "sitl.out", sitl_log);
    ASSERT_GT(sitl, 0);
    for (int i = 0; i < 600 && !fs::is_symlink(bus); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    ASSERT_TRUE(fs::is_symlink(bus));

    // ids 1..1000 round-robin over units 1..4, 1000..3000 mg, auto-release
    std::vector<std::string> bridge_args = {
        FEEDER_BRIDGE_EXE, "--bus",          bus.string(),       "--units",     "1-4", "--state",
        state.string(),    "--auto-release", "--exit-when-done", "--log-level", "warn"};
    std::map<int, int> unit_of, target_of;
    for (int id = 1; id <= kDoses; ++id) {
        unit_of[id] = (id - 1) % kUnits + 1;
        target_of[id] = 1000 + (id * 397) % 2001;
        bridge_args.push_back("--dose");
        bridge_args.push_back(std::to_string(unit_of[id]) + ":" + std::to_string(id) + ":" +
                              std::to_string(target_of[id]));
    }

    // three bridge runs on one state directory: the first two killed (-9) at different points
    const auto deadline = t_start + std::chrono::seconds(780);
    std::vector<fs::path> outs;
    const size_t kill_at[] = {120, 520};
    bool finished = false;
    int restarts = 0;
    for (int run = 0; run < 3 && !finished; ++run) {
        outs.push_back(dir / ("bridge-" + std::to_string(run) + ".jsonl"));
        const pid_t b = spawn(bridge_args, outs.back(), dir / "bridge.log");
        ASSERT_GT(b, 0);
        if (run > 0) ++restarts;
        while (true) {
            int st = 0;
            if (waitpid(b, &st, WNOHANG) == b) {
                EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << "bridge run " << run << " status " << st;
                finished = true;
                break;
            }
            if (Clock::now() > deadline || (run < 2 && count_lines(outs) >= kill_at[run])) {
                kill(b, SIGKILL);
                waitpid(b, &st, 0);
                break;
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(200));
        }
    }
    kill(sitl, SIGTERM);
    int st = 0;
    waitpid(sitl, &st, 0);
    EXPECT_TRUE(finished) << "the last bridge run did not finish by the deadline";

    // ---- bridge final records (stdout of every run) and the state directory's final records
    std::map<int, std::vector<nlohmann::json>> finals;
    for (const auto& p : outs)
        for (auto& j : read_json_lines(p)) finals[j["dose_id"].get<int>()].push_back(j);
    std::map<int, nlohmann::json> stored;
    for (auto& j : read_json_lines(state / "doses.jsonl"))
        if (j.value("phase", "") == "final") stored[j["dose_id"].get<int>()] = j;

    std::map<std::string, int> outcomes;
    int missing = 0, duplicated = 0, lost_report = 0;
    for (int id = 1; id <= kDoses; ++id) {
        const auto it = finals.find(id);
        const size_t n = it == finals.end() ? 0 : it->second.size();
        if (n > 1) {
            ++duplicated;
            ADD_FAILURE() << "dose " << id << " has " << n << " final records";
        }
        if (n == 0) {
            // persisted, then killed before it was printed: the bridge's documented window
            if (stored.count(id))
                ++lost_report;
            else {
                ++missing;
                ADD_FAILURE() << "dose " << id << " has no final record";
            }
            continue;
        }
        const auto& j = it->second.front();
        EXPECT_EQ(j["unit"].get<int>(), unit_of[id]) << "dose " << id;
        ++outcomes[j["outcome"].get<std::string>()];
    }
    EXPECT_EQ(lost_report, 0) << "final in the state directory but never printed (kill between persist and report)";

    // ---- ground truth: each id executed at most once; delivered mass against the plant
    std::map<int, nlohmann::json> truth_of;
    int truth_dups = 0, twice = 0, compared = 0, mass_bad = 0;
    double worst_err_mg = 0, worst_share_of_tolerance = 0;
    std::vector<double> errs_mg;
    // The bounds of a record against the plant come from the estimator's benchmark files, not from
    // this test's runs: 95 % of the doses within the scenario's own bound (two steady readings and
    // the scale's error per gram), every dose within the roughest public scenario's (see
    // truth_tolerance.hpp for why the tail needs it).
    const feeder::test::DoseTolerance lab = feeder::test::dose_tolerance_for("paper-lab");
    const feeder::test::DoseTolerance tol = feeder::test::dose_tolerance_worst();
    int beyond_lab = 0;
    for (auto& j : read_json_lines(truth)) {
        const int id = j["dose_id"].get<int>();
        if (truth_of.count(id)) {
            ++truth_dups;
            ADD_FAILURE() << "dose " << id << " finished twice on the units";
        }
        // 0 is legitimate: a reset right after the command was accepted closes the dose as
        // aborted (reset) before it ever ran; what must never happen is a second start
        if (j["executions"].get<int>() > 1) {
            ++twice;
            ADD_FAILURE() << "dose " << id << " started " << j["executions"] << " times";
        }
        if (j["executions"].get<int>() == 0) {
            EXPECT_NE(j["status"].get<std::string>(), "delivered") << "dose " << id << " delivered without starting";
        }
        EXPECT_EQ(j["unit"].get<int>(), unit_of[id]) << "dose " << id;
        truth_of[id] = j;
    }
    for (auto& [id, v] : finals) {
        const auto& j = v.front();
        const std::string outcome = j["outcome"];
        if (outcome != "delivered" && outcome != "aborted" && outcome != "failed") continue;  // bridge-side outcomes
        const auto t = truth_of.find(id);
        if (t == truth_of.end()) {
            ADD_FAILURE() << "dose " << id << " reported " << outcome << " but the units never finished it";
            continue;
        }
        EXPECT_EQ(j["delivered_mg"].get<int>(), t->second["reported_mg"].get<int>()) << "dose " << id;
        if (outcome != "delivered" || t->second["true_delivered_mg"].is_null()) continue;
        const double err = std::fabs(j["delivered_mg"].get<double>() - t->second["true_delivered_mg"].get<double>());
        ++compared;
        worst_err_mg = std::max(worst_err_mg, err);
        errs_mg.push_back(err);
        const double bound_mg = 1e3 * tol.at(1e-3 * target_of[id]);
        if (err > 1e3 * lab.at(1e-3 * target_of[id])) ++beyond_lab;
        worst_share_of_tolerance = std::max(worst_share_of_tolerance, err / bound_mg);
        if (err > bound_mg) {
            ++mass_bad;
            ADD_FAILURE() << "dose " << id << ": reported " << j["delivered_mg"] << " mg, truth "
                          << t->second["true_delivered_mg"] << " mg, bound " << bound_mg << " mg";
        }
    }

    // ---- the simulator's fault counts (its last stderr line)
    std::string sitl_stats;
    {
        std::ifstream f(sitl_log);
        std::string line;
        while (std::getline(f, line))
            if (line.find("stopped") != std::string::npos) sitl_stats = line;
    }
    nlohmann::json c;
    c["doses"] = kDoses;
    c["final_records"] = static_cast<int>(finals.size());
    c["outcomes"] = outcomes;
    c["missing"] = missing;
    c["duplicated"] = duplicated;
    c["report_lost_in_kill_window"] = lost_report;
    c["truth_records"] = static_cast<int>(truth_of.size());
    c["executed_twice"] = twice + truth_dups;
    c["mass_compared"] = compared;
    c["mass_out_of_tolerance"] = mass_bad;
    c["worst_mass_error_mg"] = worst_err_mg;
    std::sort(errs_mg.begin(), errs_mg.end());
    const auto pct = [&](double q) {
        return errs_mg.empty() ? 0.0 : errs_mg[static_cast<size_t>(q * (errs_mg.size() - 1))];
    };
    c["mass_error_p50_mg"] = pct(0.5);
    c["mass_error_p95_mg"] = pct(0.95);
    c["mass_tolerance_mg"] = {{"every_dose_at_3g", 1e3 * tol.at(3)}, {"p95_at_3g", 1e3 * lab.at(3)}};
    c["mass_beyond_scenario_bound"] = beyond_lab;
    EXPECT_LE(beyond_lab, compared / 20) << "more than 5 % of the records beyond paper-lab's bound " << 1e3 * lab.at(3)
                                         << " mg";
    c["worst_share_of_tolerance"] = worst_share_of_tolerance;
    c["bridge_restarts"] = restarts;
    c["sitl"] = sitl_stats;
    c["wall_s"] = std::chrono::duration<double>(Clock::now() - t_start).count();
    std::printf("%s\n", c.dump().c_str());
    if (!HasFailure())
        fs::remove_all(dir);
    else
        std::printf("kept %s\n", dir.c_str());
}
