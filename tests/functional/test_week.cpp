// The long unattended week (issue 17): the example farm through 7 farm days with faults injected; every meal's outcome, the feed report and the alarms against the plants' truth.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "farm_rig.hpp"
#include "hands_support.hpp"
#include "proc_support.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using feeder::test::FarmRig;
using feeder::test::Hands;
using feeder::test::parse_utc;
using feeder::test::rfc3339_utc;
using feeder::test::RigOptions;
using feeder::test::slurp;
using feeder::test::wait_until;
using json = nlohmann::json;

constexpr int kZoneOffsetS = 7 * 3600;  // Asia/Ho_Chi_Minh, no DST
constexpr int kDays = 7;
constexpr double kTruthTolG = 0.5;

long env_long(const char* name, long fallback) {
    const char* v = std::getenv(name);
    return v != nullptr && *v != '\0' ? std::strtol(v, nullptr, 10) : fallback;
}

// Farm-local day `day` after 2026-12-14 at hh:mm, as a UTC instant.
std::time_t local_at(int day, int hh, int mm) {
    std::tm tm{};
    tm.tm_year = 126;
    tm.tm_mon = 11;
    tm.tm_mday = 14 + day;
    return timegm(&tm) + hh * 3600L + mm * 60L - kZoneOffsetS;
}
std::string local_text(std::time_t utc) {
    const std::time_t t = utc + kZoneOffsetS;
    std::tm tm{};
    gmtime_r(&t, &tm);
    char buf[32];
    std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M", &tm);
    return buf;
}

bool final_dose(const std::string& s) { return s == "delivered" || s == "aborted" || s == "failed" || s == "lost"; }

// A fault of the week: at farm time `at` (once), what it does.
struct Injection {
    std::time_t at;
    std::string what;
    std::function<bool()> run;  // false: not yet possible (e.g. no dose running), try again next pass
    bool done = false;
    std::string ran_at;
};

}  // namespace

// make week: 7 farm days at 600 times real time (about 20 min of wall time); not in ctest.
TEST(Week, SevenFarmDaysUnattendedWithFaults) {
    const auto t0 = Clock::now();
    const auto seed = static_cast<unsigned>(env_long("FEEDER_WEEK_SEED", 5));
    const int scale = static_cast<int>(env_long("FEEDER_WEEK_SCALE", 600));
    const std::string out_path = [] {
        const char* v = std::getenv("FEEDER_WEEK_OUT");
        return v != nullptr && *v != '\0' ? std::string(v) : std::string(FEEDER_BENCH_OUT_DIR) + "/week.json";
    }();
    RigOptions o;
    o.shrimp_count = 0;  // the example farm's stock: meals of tens of grams a unit, the hoppers last days
    o.sitl_speed = 10;
    o.seed_a = seed * 2 + 1;
    o.seed_b = seed * 2 + 2;
    o.sitl_faults = "corrupt=0.01,drop=0.02";  // line noise, all week on both lines
    o.hands = true;
    o.bridge_log_level = "warn";
    FarmRig rig("week", o);
    ASSERT_TRUE(rig.lines_up());
    const json farm = json::parse(slurp(rig.dir() / "farm.json"));
    std::map<std::string, std::pair<std::string, int>> where;  // dispenser -> (line a/b, unit)
    for (const auto& d : farm["dispensers"])
        where[d["id"].get<std::string>()] = {d["bus"] == "line-a" ? "a" : "b", d["unit_id"].get<int>()};
    Hands hands_a(rig.hands_path("a")), hands_b(rig.hands_path("b"));
    const auto hand = [&](const std::string& l, const std::string& cmd) {
        return (l == "a" ? hands_a : hands_b).ask(cmd);
    };

    const std::time_t start = local_at(0, 5, 0), end = local_at(kDays, 4, 0);
    rig.start_gateway(rfc3339_utc(start), scale);
    ASSERT_TRUE(wait_until([&] { return rig.all_online(); }, 30s)) << rig.logs();
    // every hopper full, the plant's and the gateway's word for it
    for (const auto& [id, w] : where) {
        EXPECT_TRUE(hand(w.first, "refill " + std::to_string(w.second)).value("ok", false));
        EXPECT_EQ(rig.post("/api/v1/dispensers/" + id + "/refill", json::object()).status / 100, 2);
    }

    // ---- the faults, at farm times
    std::vector<Injection> inj;
    std::string reset_dose;
    std::time_t farm_at = start;
    int gateway_kills = 0, gateway_restarts = 0, refills = 0;
    const auto running_on = [&](const std::string& line) -> json {
        try {
            for (auto& d : rig.all("/api/v1/doses?status=running"))
                if (where[d["dispenser"].get<std::string>()].first == line) return d;
        } catch (const std::exception&) {}
        return json();
    };
    // day 1, 11:31: line b's cable pulled for an hour, its midday doses running
    inj.push_back({local_at(1, 11, 31), "line b unplugged (its 3 units) for one farm hour, mid-meal", [&] {
                       for (int u = 1; u <= 3; ++u) hand("b", "unplug " + std::to_string(u));
                       return true;
                   }});
    inj.push_back({local_at(1, 12, 31), "line b plugged back", [&] {
                       for (int u = 1; u <= 3; ++u) hand("b", "plug " + std::to_string(u));
                       return true;
                   }});
    // day 2, the early meal: a unit's power cut while it doses
    inj.push_back({local_at(2, 6, 0), "a unit's power cut mid-dose (line a)", [&] {
                       const json d = running_on("a");
                       if (d.is_null()) return local_at(2, 7, 0) < farm_at;  // give up an hour later
                       reset_dose =
                           std::to_string(d["id"].get<std::uint32_t>()) + " on " + d["dispenser"].get<std::string>();
                       hand("a", "reset " + std::to_string(where[d["dispenser"].get<std::string>()].second));
                       return true;
                   }});
    // day 3, the evening meal: kill -9 of the gateway mid-meal, back on the same farm time
    inj.push_back({local_at(3, 17, 31), "kill -9 of the gateway mid-meal, restarted", [&] {
                       try {
                           farm_at = parse_utc(rig.farm_now());
                       } catch (const std::exception&) {}
                       rig.kill_gateway();
                       ++gateway_kills;
                       rig.start_gateway(rfc3339_utc(farm_at), scale);
                       return true;
                   }});
    // day 5, 03:00: an ordinary restart (SIGTERM), as an upgrade would
    inj.push_back({local_at(5, 3, 0), "gateway restarted (SIGTERM)", [&] {
                       try {
                           farm_at = parse_utc(rig.farm_now());
                       } catch (const std::exception&) {}
                       rig.stop_gateway();
                       ++gateway_restarts;
                       rig.start_gateway(rfc3339_utc(farm_at), scale);
                       return true;
                   }});
    // the operator's rounds, 07:00 and 15:00: a hopper under 30 % is filled; d-a-drain is forgotten from
    // day 2 to day 4, so it runs dry (pond-a eats about 280 g a unit a day from 1000 g)
    constexpr const char* kForgotten = "d-a-drain";
    for (int day = 0; day < kDays; ++day)
        for (int hh : {7, 15})
            inj.push_back({local_at(day, hh, 0), "operator's round", [&, day] {
                               json ds;
                               try {
                                   ds = rig.get("/api/v1/dispensers");
                               } catch (const std::exception&) {
                                   return false;
                               }
                               for (const auto& d : ds) {
                                   const std::string id = d["id"].get<std::string>();
                                   if (id == kForgotten && day >= 2 && day <= 4) continue;
                                   const auto& h = d["state"]["hopper_g"];
                                   if (h.is_null() || h.get<double>() >= 300) continue;
                                   hand(where[id].first, "refill " + std::to_string(where[id].second));
                                   rig.post("/api/v1/dispensers/" + id + "/refill", json::object());
                                   ++refills;
                               }
                               return true;
                           }});
    std::sort(inj.begin(), inj.end(), [](const Injection& a, const Injection& b) { return a.at < b.at; });

    // ---- the week, unattended but for the above
    const auto wall_limit = std::chrono::seconds(env_long("FEEDER_WEEK_MAX_S", 3000));
    bool reached_end = false;
    while (Clock::now() - t0 < wall_limit) {
        try {
            farm_at = parse_utc(rig.farm_now());
        } catch (const std::exception&) {
            std::this_thread::sleep_for(200ms);
            continue;
        }
        if (farm_at >= end) {
            reached_end = true;
            break;
        }
        for (auto& i : inj)
            if (!i.done && i.at <= farm_at && i.run()) {
                i.done = true;
                i.ran_at = local_text(farm_at);
                std::printf("week: %s at %s\n", i.what.c_str(), i.ran_at.c_str());
                std::fflush(stdout);
            }
        std::this_thread::sleep_for(200ms);
    }
    EXPECT_TRUE(reached_end) << "the week did not reach its end within " << wall_limit.count() << " s";
    // the last doses end
    wait_until(
        [&] {
            try {
                for (const char* s : {"pending", "sent", "running"})
                    if (!rig.all(std::string("/api/v1/doses?status=") + s).empty()) return false;
                return true;
            } catch (const std::exception&) {
                return false;
            }
        },
        120s);

    // ---- the record against the plants
    const auto meals = rig.all("/api/v1/meals");
    const auto doses = rig.all("/api/v1/doses");
    const auto truth = rig.truth_records();
    const auto events = rig.all("/api/v1/events");
    std::map<std::string, int> meal_status;
    int meals_in_week = 0, without_reason = 0, meals_repeated = 0;
    std::set<std::string> keys;
    json unexplained = json::array();
    for (const auto& m : meals) {
        const std::string date = m.value("date", std::string());
        if (date < "2026-12-14" || date > "2026-12-20") continue;
        ++meals_in_week;
        const std::string st = m["status"].get<std::string>();
        ++meal_status[st];
        if (!keys.insert(m["pond"].get<std::string>() + "/" + m["meal"].get<std::string>() + "/" + date).second)
            ++meals_repeated;
        const bool has_reason = m["reason"].is_string() && !m["reason"].get<std::string>().empty();
        if (st != "done" && !has_reason) {
            ++without_reason;
            unexplained.push_back(m);
        }
    }
    json outcomes = json::array();
    for (const auto& m : meals)
        if (m["status"] != "done")
            outcomes.push_back({{"pond", m["pond"]},
                                {"meal", m["meal"]},
                                {"date", m.value("date", "")},
                                {"status", m["status"]},
                                {"reason", m["reason"]}});
    int lost = 0, repeated = 0, off_truth = 0, not_final = 0, unrecorded = 0;
    double worst_err_g = 0, records_g = 0;
    std::set<std::uint32_t> recorded;
    for (const auto& d : doses) {
        const auto id = d["id"].get<std::uint32_t>();
        recorded.insert(id);
        const std::string st = d["status"].get<std::string>();
        if (!final_dose(st)) ++not_final;
        if (st == "lost") ++lost;
        const double rec_g = d["delivered_g"].is_null() ? 0.0 : d["delivered_g"].get<double>();
        records_g += rec_g;
        const auto t = truth.find(id);
        if (t != truth.end() && (t->second.lines > 1 || t->second.executions > 1)) ++repeated;
        const double true_g = t != truth.end() && t->second.true_known ? t->second.true_g : 0.0;
        const double err = std::fabs(rec_g - true_g);
        worst_err_g = std::max(worst_err_g, err);
        if (err > kTruthTolG) {
            ++off_truth;
            ADD_FAILURE() << "dose " << id << " records " << rec_g << " g, the plant " << true_g << " g: " << d.dump();
        }
    }
    double truth_g = 0;
    for (const auto& [id, t] : truth) {
        if (t.true_known) truth_g += t.true_g;
        if (!recorded.count(id)) ++unrecorded;
    }
    const json feed = rig.get("/api/v1/reports/feed?from=2026-12-14&to=2026-12-21");
    double report_g = 0;
    for (const auto& r : feed["items"]) report_g += r["delivered_g"].get<double>();
    std::map<std::string, std::map<std::string, int>> alarms;  // kind -> raised / cleared / active
    int raised = 0, cleared = 0, active = 0;
    for (const auto& e : events) {
        if (e["severity"] != "alarm") continue;
        const std::string k = e["kind"].get<std::string>();
        ++raised;
        ++alarms[k]["raised"];
        if (e.value("active", false)) {
            ++active;
            ++alarms[k]["active"];
        } else {
            ++cleared;
            ++alarms[k]["cleared"];
        }
    }
    std::map<std::string, int> event_kinds;
    for (const auto& e : events) ++event_kinds[e["kind"].get<std::string>()];
    rig.stop_gateway();
    rig.stop_sitl("a");
    rig.stop_sitl("b");

    json inj_log = json::array();
    for (const auto& i : inj)
        if (i.what != "operator's round" || i.done)
            inj_log.push_back({{"what", i.what}, {"planned", local_text(i.at)}, {"ran_at", i.ran_at}});
    json j;
    j["seed"] = seed;
    j["time_scale"] = scale;
    j["farm_days"] = kDays;
    j["reached_end"] = reached_end;
    j["meals_expected"] = 2 * 4 * kDays;
    j["meals_recorded"] = meals_in_week;
    j["meals_fed"] = meal_status["done"] + meal_status["short"];
    j["meals_done"] = meal_status["done"];
    j["meals_short"] = meal_status["short"];
    j["meals_held"] = meal_status["held"];
    j["meals_missed"] = meal_status["missed"];
    j["meals_skipped"] = meal_status["skipped"];
    j["meals_stopped"] = meal_status["stopped"];
    j["meal_status"] = meal_status;
    j["meals_without_reason"] = without_reason;
    j["meals_repeated"] = meals_repeated;
    j["meals_not_done"] = outcomes;
    j["doses"] = static_cast<int>(doses.size());
    j["doses_not_final"] = not_final;
    j["doses_lost"] = lost;
    j["doses_repeated"] = repeated;
    j["doses_unrecorded"] = unrecorded;
    j["records_off_truth"] = off_truth;
    j["worst_mass_error_g"] = std::round(worst_err_g * 1000) / 1000;
    j["feed_report_g"] = std::round(report_g * 10) / 10;
    j["records_g"] = std::round(records_g * 10) / 10;
    j["truth_g"] = std::round(truth_g * 10) / 10;
    j["feed_report_minus_truth_g"] = std::round((report_g - truth_g) * 100) / 100;
    j["alarms_raised"] = raised;
    j["alarms_cleared"] = cleared;
    j["alarms_active_at_end"] = active;
    j["alarms"] = alarms;
    j["event_kinds"] = event_kinds;
    j["faults"] = inj_log;
    j["reset_dose"] = reset_dose;
    j["refills"] = refills;
    j["gateway_kills"] = gateway_kills;
    j["gateway_restarts"] = gateway_restarts;
    j["sitl_a"] = [&] {
        const std::string s = slurp(rig.dir() / "sitl-a.log");
        const auto at = s.rfind("faults: ");
        return at == std::string::npos ? std::string() : s.substr(at, s.find('\n', at) - at);
    }();
    j["sitl_b"] = [&] {
        const std::string s = slurp(rig.dir() / "sitl-b.log");
        const auto at = s.rfind("faults: ");
        return at == std::string::npos ? std::string() : s.substr(at, s.find('\n', at) - at);
    }();
    j["wall_s"] = std::round(std::chrono::duration<double>(Clock::now() - t0).count());
    fs::create_directories(fs::path(out_path).parent_path());
    std::ofstream(out_path) << j.dump(2) << "\n";
    std::printf("%s\n", j.dump().c_str());

    EXPECT_EQ(meals_in_week, 2 * 4 * kDays) << "every meal of the week has its record";
    EXPECT_EQ(without_reason, 0) << unexplained.dump();
    EXPECT_EQ(meals_repeated, 0);
    EXPECT_EQ(not_final, 0);
    EXPECT_EQ(lost, 0);
    EXPECT_EQ(repeated, 0);
    EXPECT_EQ(unrecorded, 0);
    EXPECT_EQ(off_truth, 0);
    EXPECT_NEAR(report_g, truth_g, kTruthTolG * std::max<double>(1.0, std::sqrt(static_cast<double>(doses.size()))))
        << "the feed report against the plants";
    EXPECT_GT(raised, 0) << "the faults raised no alarm";
    for (const auto& i : inj)
        if (i.what != "operator's round") {
            EXPECT_TRUE(i.done) << i.what;
        }
}
