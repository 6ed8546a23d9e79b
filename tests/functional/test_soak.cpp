// Crash soak (issue 17): kill -9 of the gateway mid-meal, of a bridge mid-dose and mid-configuration-commit, unit power cuts; every dose against the plants' truth.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "farm_rig.hpp"
#include "feeder/bus/dds_register_client.hpp"
#include "feeder/commission/register_link.hpp"
#include "feeder/proto/codec.hpp"
#include "feeder/service/commissioning.hpp"
#include "hands_support.hpp"
#include "proc_support.hpp"

namespace {

namespace fs = std::filesystem;
namespace p = feeder::proto;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using feeder::test::FarmRig;
using feeder::test::parse_utc;
using feeder::test::rfc3339_utc;
using feeder::test::RigOptions;
using feeder::test::slurp;
using feeder::test::wait_until;
using json = nlohmann::json;

// The farm clock during a meal: 60 times real time keeps a meal's doses inside the farm's catch-up
// window (60 farm min) across several restarts, and a restart jumps the quiet hours between meals.
constexpr int kScale = 60;
// The example farm's meal times (both ponds), farm-local at +07:00.
constexpr int kMealMinutes[] = {6 * 60, 11 * 60 + 30, 17 * 60 + 30, 22 * 60};
constexpr const char* kMealIds[] = {"early", "midday", "evening", "night"};
constexpr int kZoneOffsetS = 7 * 3600;  // Asia/Ho_Chi_Minh has no DST
// A record against the plant (issue 17): within 0.5 g.
constexpr double kTruthTolG = 0.5;

long env_long(const char* name, long fallback) {
    const char* v = std::getenv(name);
    return v != nullptr && *v != '\0' ? std::strtol(v, nullptr, 10) : fallback;
}
double env_double(const char* name, double fallback) {
    const char* v = std::getenv(name);
    return v != nullptr && *v != '\0' ? std::strtod(v, nullptr) : fallback;
}

// The farm-local date of day `day` after 2026-12-14.
std::string local_date(int day) {
    std::tm tm{};
    tm.tm_year = 126;
    tm.tm_mon = 11;
    tm.tm_mday = 14 + day;
    const std::time_t t = timegm(&tm);
    gmtime_r(&t, &tm);
    char buf[16];
    std::strftime(buf, sizeof buf, "%Y-%m-%d", &tm);
    return buf;
}
// Slot s: meal kMealIds[s % 4] of day s / 4, as a UTC instant.
std::time_t slot_time(int slot) {
    std::tm tm{};
    tm.tm_year = 126;
    tm.tm_mon = 11;
    tm.tm_mday = 14 + slot / 4;
    return timegm(&tm) + 60L * kMealMinutes[slot % 4] - kZoneOffsetS;
}

bool is_final_dose(const std::string& s) { return s == "delivered" || s == "aborted" || s == "failed" || s == "lost"; }
bool is_final_meal(const std::string& s) {
    return s == "done" || s == "short" || s == "stopped" || s == "held" || s == "skipped" || s == "missed";
}

std::string integrity(const fs::path& db) {
    const std::string cmd = "sqlite3 '" + db.string() + "' 'PRAGMA integrity_check' 2>&1";
    FILE* f = popen(cmd.c_str(), "r");
    if (f == nullptr) return "popen failed";
    std::string out;
    char buf[256];
    while (fgets(buf, sizeof buf, f) != nullptr) out += buf;
    pclose(f);
    return out;
}

// The counts of one look at the whole record (cumulative: recomputed from scratch each time).
struct Audit {
    int doses = 0, not_final = 0, lost = 0, repeated = 0, unrecorded = 0, off_truth = 0, status_mismatch = 0,
        compared = 0, power_cut_doses = 0, meals = 0, meals_repeated = 0;
    double worst_err_g = 0;
    std::map<std::string, int> dose_status, meal_status;
    std::vector<std::string> findings;  // the first few, each with its dose id
};

Audit audit(const FarmRig& rig, bool final_look) {
    Audit a;
    const auto doses = rig.all("/api/v1/doses");
    const auto truth = rig.truth_records();
    const auto meals = rig.all("/api/v1/meals");
    const auto note = [&](const std::string& s) {
        if (a.findings.size() < 20) a.findings.push_back(s);
    };
    std::set<std::uint32_t> recorded;
    for (const auto& d : doses) {
        const auto id = d["id"].get<std::uint32_t>();
        const std::string st = d["status"].get<std::string>();
        recorded.insert(id);
        ++a.doses;
        ++a.dose_status[st];
        if (!d["fault"].is_null() && d["fault"].get<std::string>().find("reset") != std::string::npos)
            ++a.power_cut_doses;
        if (!is_final_dose(st)) {
            ++a.not_final;
            if (final_look) {
                ++a.lost;
                note("dose " + std::to_string(id) + " never ended: " + d.dump());
            }
            continue;
        }
        const auto t = truth.find(id);
        if (st == "lost") {
            ++a.lost;
            note("dose " + std::to_string(id) + " lost" + (t != truth.end() ? " but it ran on the plant" : "") + ": " +
                 d.dump());
            continue;
        }
        const double rec_g = d["delivered_g"].is_null() ? 0.0 : d["delivered_g"].get<double>();
        if (t == truth.end()) {
            // ended without ever reaching a unit's journal (refused, cancelled): nothing may be claimed fed
            if (rec_g > kTruthTolG) {
                ++a.off_truth;
                note("dose " + std::to_string(id) + " records " + std::to_string(rec_g) + " g, no plant ran it");
            }
            continue;
        }
        if (t->second.lines > 1 || t->second.executions > 1) {
            ++a.repeated;
            note("dose " + std::to_string(id) + " ran " + std::to_string(t->second.executions) + " times, " +
                 std::to_string(t->second.lines) + " truth lines");
        }
        if (t->second.status != st) {
            ++a.status_mismatch;
            note("dose " + std::to_string(id) + " recorded " + st + ", the unit's journal says " + t->second.status);
        }
        const double err = std::fabs(rec_g - (t->second.true_known ? t->second.true_g : 0.0));
        ++a.compared;
        a.worst_err_g = std::max(a.worst_err_g, err);
        if (err > kTruthTolG) {
            ++a.off_truth;
            note("dose " + std::to_string(id) + " (" + st + ") records " + std::to_string(rec_g) + " g, the plant " +
                 std::to_string(t->second.true_g) + " g");
        }
    }
    for (const auto& [id, t] : truth)
        if (!recorded.count(id)) {
            ++a.unrecorded;
            note("a plant ran dose " + std::to_string(id) + " that the gateway has no record of");
        }
    std::map<std::string, int> occurrences;
    for (const auto& m : meals) {
        ++a.meals;
        ++a.meal_status[m["status"].get<std::string>()];
        const std::string key =
            m["pond"].get<std::string>() + "/" + m["meal"].get<std::string>() + "/" + m.value("date", std::string());
        if (++occurrences[key] == 2) {
            ++a.meals_repeated;
            note("meal " + key + " ran twice");
        }
    }
    return a;
}

// The slot's meals of both ponds are over, each dose of them final.
bool slot_over(const FarmRig& rig, int slot) {
    try {
        int over = 0;
        for (const auto& m : rig.all("/api/v1/meals?date=" + local_date(slot / 4)))
            if (m["meal"] == kMealIds[slot % 4] && is_final_meal(m["status"].get<std::string>())) ++over;
        if (over < 2) return false;
        for (const char* s : {"pending", "sent", "running"})
            if (!rig.all(std::string("/api/v1/doses?status=") + s).empty()) return false;
        return true;
    } catch (const std::exception&) {
        return false;
    }
}

// The slot's meal has doses out (sent or running): the point where a kill is "during a meal".
std::vector<json> doses_out(const FarmRig& rig) {
    std::vector<json> out;
    try {
        for (const char* s : {"sent", "running"})
            for (auto& d : rig.all(std::string("/api/v1/doses?status=") + s)) out.push_back(d);
    } catch (const std::exception&) {}
    return out;
}

bool api_up(const FarmRig& rig) {
    try {
        rig.get("/api/v1/farm");
        return true;
    } catch (const std::exception&) {
        return false;
    }
}

// The sitl's last "faults: N resets, ..." line: the power cuts it made.
long resets_in(const fs::path& log) {
    const std::string s = slurp(log);
    const auto at = s.rfind("faults: ");
    return at == std::string::npos ? -1 : std::atol(s.c_str() + at + 8);
}

}  // namespace

// make soak runs this with FEEDER_SOAK_GATEWAY_KILLS=100 FEEDER_SOAK_BRIDGE_KILLS=100 and writes docs/bench/soak.json;
// ctest runs it bounded (a few kills of each kind, under about 90 s).
TEST(Soak, KillsAndPowerCutsLoseAndRepeatNoDose) {
    const auto t0 = Clock::now();
    const long want_gw = env_long("FEEDER_SOAK_GATEWAY_KILLS", 2);
    const long want_br = env_long("FEEDER_SOAK_BRIDGE_KILLS", 3);
    // every third bridge kill lands in a configuration commit through the register tunnel
    const long want_commit = env_long("FEEDER_SOAK_COMMIT_KILLS", (want_br + 2) / 3);
    const auto seed = static_cast<std::uint64_t>(env_long("FEEDER_SOAK_SEED", 17));
    const double max_s = env_double("FEEDER_SOAK_MAX_S", 85);
    const double reset_p = env_double("FEEDER_SOAK_RESET_P", 4e-5);
    const std::string out_path = [] {
        const char* v = std::getenv("FEEDER_SOAK_OUT");
        return v != nullptr && *v != '\0' ? std::string(v) : std::string(FEEDER_BENCH_OUT_DIR) + "/soak-ci.json";
    }();
    std::mt19937_64 rng(seed);
    const auto uniform = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };

    RigOptions o;
    o.shrimp_count = 400;
    o.sitl_speed = 10;
    o.seed_a = static_cast<unsigned>(seed * 2 + 1);
    o.seed_b = static_cast<unsigned>(seed * 2 + 2);
    char faults[64];
    std::snprintf(faults, sizeof faults, "reset=%g", reset_p);
    o.sitl_faults = faults;
    o.bridge_log_level = "warn";
    o.hands = true;  // the hoppers refilled every farm day: the soak is about crashes, not an empty hopper
    FarmRig rig("soak", o);
    ASSERT_TRUE(rig.lines_up());
    const fs::path db = rig.dir() / "data" / "gateway.db";

    // the register tunnel's client, as the gateway's commissioning has it (made after the children started)
    feeder::dds::Participant pp(rig.domain());
    feeder::bus::DdsRegisterClient tunnel(pp);

    long gw_kills = 0, br_kills = 0, commit_kills = 0, gw_kills_dose_out = 0, br_kills_dose_out = 0,
         integrity_checks = 0, integrity_failures = 0, commits_done = 0, commit_config_bad = 0, slots = 0,
         slots_timed_out = 0;
    double commit_s = 0.8;  // until measured by the first commit (none killed)
    double worst_restart_s = 0;
    std::vector<json> commit_log;
    Audit last;
    const auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - t0).count(); };
    const auto check_db = [&] {
        ++integrity_checks;
        const std::string r = integrity(db);
        if (r != "ok\n") {
            ++integrity_failures;
            ADD_FAILURE() << "PRAGMA integrity_check: " << r;
        }
    };
    const auto write_report = [&](bool complete) {
        json j;
        j["seed"] = seed;
        j["complete"] = complete;
        j["targets"] = {{"gateway_kills", want_gw}, {"bridge_kills", want_br}, {"commit_kills", want_commit}};
        j["gateway_kills"] = gw_kills;
        j["gateway_kills_with_doses_out"] = gw_kills_dose_out;
        j["bridge_kills"] = br_kills;
        j["bridge_kills_with_doses_out"] = br_kills_dose_out;
        j["bridge_kills_in_config_commit"] = commit_kills;
        j["config_commits_unkilled"] = commits_done;
        j["config_after_commit_kill_not_old_or_new"] = commit_config_bad;
        j["commit_seconds_measured"] = commit_s;
        j["unit_reset_probability_per_tick"] = reset_p;
        j["doses"] = last.doses;
        j["dose_status"] = last.dose_status;
        j["doses_cut_by_power"] = last.power_cut_doses;
        j["doses_lost"] = last.lost;
        j["doses_repeated"] = last.repeated;
        j["doses_unrecorded"] = last.unrecorded;
        j["records_off_truth"] = last.off_truth;
        j["records_status_unlike_journal"] = last.status_mismatch;
        j["records_compared"] = last.compared;
        j["truth_tolerance_g"] = kTruthTolG;
        j["worst_mass_error_g"] = std::round(last.worst_err_g * 1000) / 1000;
        j["integrity_checks"] = integrity_checks;
        j["integrity_failures"] = integrity_failures;
        j["meals"] = last.meals;
        j["meal_status"] = last.meal_status;
        j["meals_repeated"] = last.meals_repeated;
        j["meal_slots"] = slots;
        j["meal_slots_timed_out"] = slots_timed_out;
        j["worst_gateway_restart_s"] = worst_restart_s;
        j["findings"] = last.findings;
        j["commits"] = commit_log;
        j["wall_s"] = std::round(elapsed());
        fs::create_directories(fs::path(out_path).parent_path());
        std::ofstream(out_path + ".tmp") << j.dump(2) << "\n";
        fs::rename(out_path + ".tmp", out_path);
        return j;
    };
    const auto restart_gateway = [&](std::time_t at) {
        const auto r0 = Clock::now();
        rig.start_gateway(rfc3339_utc(at), kScale);
        const bool up = wait_until([&] { return api_up(rig); }, 30s);
        worst_restart_s = std::max(worst_restart_s, std::chrono::duration<double>(Clock::now() - r0).count());
        return up;
    };

    // One configuration commit through the bridge's tunnel (the commissioning's RegisterLink), the same image
    // with the recorder's period toggled; `kill_after_s` >= 0 kills the line's bridge that long into it. Then
    // the unit holds the old image or the new one, whole, and its active CRC says so.
    const auto commit_through_tunnel = [&](double kill_after_s) {
        const std::string l = uniform(0, 1) < 0.5 ? "a" : "b";
        const int unit = 1 + static_cast<int>(uniform(0, 3)) % 3;
        auto regs = feeder::service::tunnel_registers(tunnel, "line-" + l, unit, 3000ms);
        feeder::commission::LinkHooks hooks;
        hooks.now_s = [] { return std::chrono::duration<double>(Clock::now().time_since_epoch()).count(); };
        hooks.wait_s = [](double s) { std::this_thread::sleep_for(std::chrono::duration<double>(s)); };
        feeder::commission::RegisterLink link(*regs, hooks);
        std::vector<std::uint16_t> before;
        std::uint32_t gen = 0;
        std::string why;
        const bool read_ok = wait_until(
            [&] {
                try {
                    before = link.read_configuration(gen);
                    return true;
                } catch (const std::exception& e) {
                    why = e.what();
                    return false;
                }
            },
            20s);
        if (!read_ok) {
            ADD_FAILURE() << "line " << l << " unit " << unit << ": configuration unreadable before a commit: " << why;
            return;
        }
        std::vector<std::uint16_t> after = before;
        p::ConfigUnit cu;
        if (!p::decode_config_unit(after.data(), p::kConfigUnitWords, cu)) {
            ADD_FAILURE() << "the unit block of the image does not decode";
            return;
        }
        cu.sample_period_ticks = cu.sample_period_ticks == 1 ? 2 : 1;
        if (!p::encode_config_unit(cu, after.data(), p::kConfigUnitWords)) {
            ADD_FAILURE() << "the unit block does not encode";
            return;
        }
        std::atomic<bool> done{false};
        std::string outcome;
        const auto c0 = Clock::now();
        std::thread writer([&] {
            try {
                const auto c = link.write_configuration(after);
                outcome = c.ok ? "committed" : "refused: " + c.reason;
            } catch (const std::exception& e) {
                outcome = std::string("link error: ") + e.what();
            }
            done = true;
        });
        bool killed = false;
        if (kill_after_s >= 0) {
            std::this_thread::sleep_for(std::chrono::duration<double>(kill_after_s));
            killed = !done;  // a kill after the commit's last reply is not one in the commit
            rig.kill_bridge(l);
            ++br_kills;
            if (killed) ++commit_kills;
        }
        writer.join();  // bounded: each tunnelled call times out (3 s, one retry)
        const double took_s = std::chrono::duration<double>(Clock::now() - c0).count();
        if (kill_after_s >= 0) {
            std::this_thread::sleep_for(std::chrono::duration<double>(uniform(0, 1.5)));
            rig.start_bridge(l);
        } else if (outcome == "committed") {
            commit_s = took_s;
            ++commits_done;
        }
        std::vector<std::uint16_t> now;
        const bool now_ok = wait_until(
            [&] {
                try {
                    now = link.read_configuration(gen);
                    return true;
                } catch (const std::exception& e) {
                    why = e.what();
                    return false;
                }
            },
            30s);
        const char* held = !now_ok ? "unreadable" : now == after ? "new" : now == before ? "old" : "neither";
        if (!now_ok || (now != after && now != before)) {
            ++commit_config_bad;
            ADD_FAILURE() << "line " << l << " unit " << unit << " after a commit (" << outcome << "): configuration "
                          << held << " " << why;
        }
        if (kill_after_s < 0) {
            EXPECT_EQ(outcome, "committed") << "line " << l << " unit " << unit;
        }
        commit_log.push_back({{"line", l},
                              {"unit", unit},
                              {"kill_after_s", kill_after_s},
                              {"killed_in_commit", killed},
                              {"outcome", outcome},
                              {"seconds", std::round(took_s * 1000) / 1000},
                              {"unit_holds", held}});
    };

    bool measured_commit = false;
    for (int slot = 0; elapsed() < max_s && (gw_kills < want_gw || br_kills < want_br || commit_kills < want_commit);
         ++slot) {
        ++slots;
        if (slot % 4 == 0)
            for (const char* l : {"a", "b"}) {
                feeder::test::Hands h(rig.hands_path(l));
                for (int u = 1; u <= 3; ++u) h.ask("refill " + std::to_string(u));
            }
        // a minute before the meal, farm time; the restart jumps the hours since the last one
        ASSERT_TRUE(restart_gateway(slot_time(slot) - 60)) << rig.logs();
        if (slot == 0) {
            ASSERT_TRUE(wait_until([&] { return rig.all_online(); }, 30s)) << rig.logs();
        }
        const auto slot_t0 = Clock::now();
        const auto slot_deadline = slot_t0 + 150s;
        // the meal has begun: its doses are out
        wait_until([&] { return !doses_out(rig).empty() || slot_over(rig, slot); }, 30s);
        std::time_t farm_at = parse_utc(rig.farm_now());
        while (!slot_over(rig, slot) && Clock::now() < slot_deadline) {
            const bool gw_left = gw_kills < want_gw, br_left = br_kills_dose_out < want_br - want_commit;
            if (!gw_left && !br_left) break;
            // a random point of the meal: 0.2 to 2.5 s on (at x60, 12 s to 2.5 farm min; a meal's doses take a few s)
            const auto at = Clock::now() + std::chrono::duration<double>(uniform(0.2, 2.5));
            while (Clock::now() < at) {
                try {
                    farm_at = parse_utc(rig.farm_now());
                } catch (const std::exception&) {}
                std::this_thread::sleep_for(100ms);
            }
            const auto out = doses_out(rig);
            if (out.empty()) continue;  // not in a meal's doses at this instant: no kill
            const bool kill_gw = gw_left && (!br_left || uniform(0, 1) < 0.5);
            if (kill_gw) {
                try {
                    farm_at = parse_utc(rig.farm_now());
                } catch (const std::exception&) {}
                const int st = rig.kill_gateway();
                EXPECT_TRUE(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL) << st;
                ++gw_kills;
                ++gw_kills_dose_out;
                check_db();
                // back where it died on the farm clock: the claimed meal goes on, its doses re-asked by id
                ASSERT_TRUE(restart_gateway(farm_at)) << rig.logs();
            } else {
                // the line of one of the doses out
                const auto& d = out[static_cast<std::size_t>(uniform(0, static_cast<double>(out.size()))) % out.size()];
                const std::string l = d["pond"] == "pond-a" ? "a" : "b";
                rig.kill_bridge(l);
                ++br_kills;
                ++br_kills_dose_out;
                std::this_thread::sleep_for(std::chrono::duration<double>(uniform(0, 2.0)));
                rig.start_bridge(l);
            }
        }
        if (!wait_until([&] { return slot_over(rig, slot); },
                        std::chrono::duration_cast<std::chrono::seconds>(
                            std::max(slot_deadline - Clock::now(), Clock::duration(5s))))) {
            ++slots_timed_out;
            ADD_FAILURE() << "slot " << slot << " (" << local_date(slot / 4) << " " << kMealIds[slot % 4]
                          << ") not over within 150 s\n"
                          << rig.logs();
        }
        // between meals, the units idle: configuration commits, one measured, then killed at random points of one
        if (!measured_commit) {
            commit_through_tunnel(-1);
            measured_commit = true;
        }
        for (int k = 0; k < 2 && commit_kills < want_commit && elapsed() < max_s; ++k)
            commit_through_tunnel(uniform(0.05, 0.95) * commit_s);
        last = audit(rig, false);
        write_report(false);
        rig.stop_gateway();
        check_db();
    }
    // the last look: the gateway up once more on the last farm time, every dose final
    ASSERT_TRUE(restart_gateway(slot_time(slots) - 60)) << rig.logs();
    wait_until([&] { return doses_out(rig).empty(); }, 60s);
    last = audit(rig, true);
    rig.stop_gateway();
    check_db();
    rig.stop_sitl("a");
    rig.stop_sitl("b");
    const long cuts_a = resets_in(rig.dir() / "sitl-a.log"), cuts_b = resets_in(rig.dir() / "sitl-b.log");
    json report = write_report(gw_kills >= want_gw && br_kills >= want_br && commit_kills >= want_commit);
    report["power_cuts"] = cuts_a + cuts_b;
    std::ofstream(out_path) << report.dump(2) << "\n";
    std::printf("%s\n", report.dump().c_str());

    EXPECT_GE(gw_kills, want_gw) << "gateway kills reached in " << max_s << " s";
    EXPECT_GE(br_kills, want_br) << "bridge kills reached in " << max_s << " s";
    EXPECT_GE(commit_kills, want_commit) << "bridge kills inside a configuration commit";
    EXPECT_EQ(last.lost, 0);
    EXPECT_EQ(last.repeated, 0);
    EXPECT_EQ(last.unrecorded, 0);
    EXPECT_EQ(last.off_truth, 0);
    EXPECT_EQ(last.meals_repeated, 0);
    EXPECT_EQ(integrity_failures, 0);
    EXPECT_EQ(commit_config_bad, 0);
    EXPECT_GT(last.compared, 0) << "no dose reached a plant";
    for (const auto& f : last.findings) ADD_FAILURE() << f;
}
