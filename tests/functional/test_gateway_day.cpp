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
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "farm_rig.hpp"
#include "http_support.hpp"
#include "proc_support.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using feeder::test::http;
using feeder::test::slurp;
using feeder::test::wait_until;
using json = nlohmann::json;

using feeder::test::FarmRig;
using feeder::test::kViewer;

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

// ---- issue 20: the plan travels ahead; the lines feed when the gateway is gone ----------------------

namespace {

constexpr int kOfflineScale = 300;  // 15 farm minutes of grace are 3 s real
const std::vector<std::string> kHandover = {"--handover-ahead-min", "720"};

// The meals of the day of these ponds and names, by "pond/meal".
std::map<std::string, json> meals_by_name(const std::vector<json>& meals) {
    std::map<std::string, json> out;
    for (const auto& m : meals) out[m["pond"].get<std::string>() + "/" + m["meal"].get<std::string>()] = m;
    return out;
}

// "taken by the line (N farm min after its start" in the bridges' logs: N per meal key.
std::map<std::string, int> lateness_min(const fs::path& dir) {
    std::map<std::string, int> out;
    for (const char* f : {"bridge-a.log", "bridge-b.log"}) {
        std::istringstream in(slurp(dir / f));
        for (std::string line; std::getline(in, line);) {
            const auto at = line.find("line plan: meal ");
            const auto taken = line.find(" taken by the line (");
            if (at == std::string::npos || taken == std::string::npos) continue;
            const std::string key = line.substr(at + 16, taken - at - 16);
            out[key] = std::atoi(line.c_str() + taken + 20);
        }
    }
    return out;
}

}  // namespace

// kill -9 of the gateway five farm minutes before the early meal, down through the midday meal:
// both are fed by the lines from the plan handed over ahead, each dose once on the plants, within
// the grace and the caps; bridge a restarts while the gateway is away and still feeds midday from
// its stored plan. The gateway, back before the evening meal, records both as fed by the line and
// feeds the evening meal itself.
TEST(GatewayDay, GatewayGoneForTwoMealsTheLinesFeedThemOnce) {
    FarmRig rig("gwoffline", 600);
    ASSERT_TRUE(rig.lines_up());
    rig.start_gateway("2026-12-14T05:10:00+07:00", kOfflineScale, kHandover);
    ASSERT_TRUE(wait_until([&] { return rig.all_online(); }, 30s)) << rig.logs();
    // the plan travels: early, midday and evening of both ponds, claimed ahead with their doses
    // (listed before their time only with upcoming=true)
    ASSERT_TRUE(wait_until(
        [&] {
            const auto m = meals_by_name(rig.all("/api/v1/meals?date=2026-12-14&upcoming=true"));
            for (const char* k :
                 {"pond-a/early", "pond-b/early", "pond-a/midday", "pond-b/midday", "pond-a/evening", "pond-b/evening"})
                if (!m.count(k) || m.at(k)["doses"].empty()) return false;
            return true;
        },
        20s))
        << rig.logs();
    ASSERT_TRUE(wait_until([&] { return rig.farm_now() >= "2026-12-13T22:55:00"; }, 30s));  // 05:55 local
    const auto handed = meals_by_name(rig.all("/api/v1/meals?date=2026-12-14&upcoming=true"));
    ASSERT_EQ(handed.at("pond-a/early")["status"], "pending") << "killed before the meal";
    EXPECT_TRUE(rig.all("/api/v1/meals?date=2026-12-14").empty()) << "not due yet: not in the default list";
    const int st = rig.kill_gateway();
    EXPECT_TRUE(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL);

    std::set<std::uint32_t> line_ids, early_ids, midday_ids;
    for (const char* pond : {"pond-a", "pond-b"}) {
        for (const auto& id : handed.at(std::string(pond) + "/early")["doses"])
            early_ids.insert(id.get<std::uint32_t>());
        for (const auto& id : handed.at(std::string(pond) + "/midday")["doses"])
            midday_ids.insert(id.get<std::uint32_t>());
    }
    line_ids = early_ids;
    line_ids.insert(midday_ids.begin(), midday_ids.end());
    const auto all_ran = [&](const std::set<std::uint32_t>& ids) {
        const auto t = rig.truth();
        for (auto id : ids)
            if (!t.count(id)) return false;
        return true;
    };
    // early, by the lines (06:15 at the latest: 4 s real after the kill, a meal takes some more)
    ASSERT_TRUE(wait_until([&] { return all_ran(early_ids); }, 60s)) << rig.logs();
    // bridge a restarts while the gateway is away: midday comes from its stored plan
    rig.stop_bridge("a");
    rig.start_bridge("a");
    ASSERT_TRUE(wait_until([&] { return all_ran(midday_ids); }, 150s)) << rig.logs();
    // every doses's result is in (the plants' truth comes before the bridge's word)
    ASSERT_TRUE(wait_until(
        [&] {
            std::set<std::uint32_t> got;
            for (const auto& r : rig.bridge_results()) got.insert(r["dose_id"].get<std::uint32_t>());
            for (auto id : line_ids)
                if (!got.count(id)) return false;
            return true;
        },
        60s))
        << rig.logs();

    // the gateway comes back before the evening meal, on the same data
    rig.start_gateway("2026-12-14T17:00:00+07:00", kOfflineScale, kHandover);
    ASSERT_TRUE(wait_until(
        [&] {
            try {
                const auto m = rig.all("/api/v1/meals?date=2026-12-14");
                for (const char* pond : {"pond-a", "pond-b"})
                    for (const char* meal : {"early", "midday", "evening"})
                        if (!meal_final(m, pond, meal)) return false;
                return true;
            } catch (const std::exception&) {
                return false;
            }
        },
        120s))
        << rig.logs();
    const auto meals = meals_by_name(rig.all("/api/v1/meals?date=2026-12-14"));
    const auto doses = rig.all("/api/v1/doses");
    const auto truth = rig.truth();
    std::map<std::uint32_t, json> dose_of;
    for (const auto& d : doses) dose_of[d["id"].get<std::uint32_t>()] = d;

    int line_doses = 0, gateway_doses = 0;
    double worst_over = 0;
    std::string figures;
    for (const char* pond : {"pond-a", "pond-b"}) {
        for (const char* meal : {"early", "midday", "evening"}) {
            const json& m = meals.at(std::string(pond) + "/" + meal);
            const bool by_line = std::string(meal) != "evening";
            EXPECT_EQ(m["status"], "done") << m.dump();
            if (by_line) {
                EXPECT_NE(m["reason"].get<std::string>().find("fed by the line"), std::string::npos) << m.dump();
            }
            double delivered = 0;
            for (const auto& idj : m["doses"]) {
                const auto id = idj.get<std::uint32_t>();
                const json& d = dose_of.at(id);
                EXPECT_EQ(d["status"], "delivered") << d.dump();
                EXPECT_EQ(d["started_by"], by_line ? "line" : "gateway") << d.dump();
                (by_line ? line_doses : gateway_doses) += 1;
                auto t = truth.find(id);
                ASSERT_NE(t, truth.end()) << "dose " << id << " never ran";
                EXPECT_EQ(t->second.first, 1) << "dose " << id << " ran " << t->second.first << " times";
                delivered += t->second.second;
            }
            const double planned = m["planned_g"].get<double>();
            EXPECT_LE(delivered, 1.10 * planned + 0.5) << "within the meal cap: " << m.dump();
            worst_over = std::max(worst_over, delivered / planned - 1.0);
            char buf[160];
            std::snprintf(buf, sizeof buf, "%s %s: %zu doses, %.1f g of %.1f g planned (%s); ", pond, meal,
                          m["doses"].size(), delivered, planned, by_line ? "line" : "gateway");
            figures += buf;
        }
    }
    // nothing ran that the gateway has no record of, nothing twice
    for (const auto& [id, t] : truth) {
        EXPECT_TRUE(dose_of.count(id)) << "a plant ran dose " << id << " the gateway has no record of";
        EXPECT_EQ(t.first, 1) << "dose " << id;
    }
    // on time: taken by the line once the grace (15 farm min) is over; how much later is a figure
    // (the bridge ticks every 100 ms = 0.5 farm min, more on a loaded machine), bounded loosely
    const auto late = lateness_min(rig.dir());
    int worst_late = 0;
    for (const char* key : {"pond-a/early/2026-12-14", "pond-b/early/2026-12-14", "pond-a/midday/2026-12-14",
                            "pond-b/midday/2026-12-14"}) {
        ASSERT_TRUE(late.count(key)) << key << "\n" << rig.logs();
        EXPECT_LE(late.at(key), 30) << key;
        EXPECT_GE(late.at(key), 15) << key << ": the line waits out the grace";
        worst_late = std::max(worst_late, late.at(key));
    }
    std::printf(
        "gateway away for two meals: %d doses fed by the lines, %d by the gateway after its return, "
        "latest line start %d farm min after the meal, worst meal %+.1f %% of plan; %s\n",
        line_doses, gateway_doses, worst_late, worst_over * 100, figures.c_str());
}

// The same kill, with pond-b paused and a DO reading of 2.0 mg/L in pond-a (below the 3 mg/L hold)
// before it: the holds travel to the lines, which end the early meals' doses unstarted.
TEST(GatewayDay, HeldMealsAreNotFedByTheLinesWhileTheGatewayIsGone) {
    FarmRig rig("gwoffhold", 600);
    ASSERT_TRUE(rig.lines_up());
    rig.start_gateway("2026-12-14T05:10:00+07:00", kOfflineScale, kHandover);
    ASSERT_TRUE(wait_until([&] { return rig.all_online(); }, 30s)) << rig.logs();
    ASSERT_TRUE(wait_until(
        [&] {
            const auto m = meals_by_name(rig.all("/api/v1/meals?date=2026-12-14&upcoming=true"));
            return m.count("pond-a/early") && m.count("pond-b/early") && !m.at("pond-a/early")["doses"].empty() &&
                   !m.at("pond-b/early")["doses"].empty();
        },
        20s))
        << rig.logs();
    auto r = rig.post("/api/v1/ponds/pond-b/pause", {{"reason", "harvest netting"}});
    ASSERT_EQ(r.status / 100, 2) << r.body;
    r = rig.post("/api/v1/observations", {{"pond", "pond-a"}, {"kind", "do_mg_l"}, {"value", 2.0}});
    ASSERT_EQ(r.status, 201) << r.body;
    ASSERT_TRUE(wait_until([&] { return rig.farm_now() >= "2026-12-13T22:55:00"; }, 30s));  // 05:55 local
    const auto handed = meals_by_name(rig.all("/api/v1/meals?date=2026-12-14&upcoming=true"));
    const int st = rig.kill_gateway();
    EXPECT_TRUE(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL);
    std::set<std::uint32_t> held;
    for (const char* k : {"pond-a/early", "pond-b/early"})
        for (const auto& id : handed.at(k)["doses"]) held.insert(id.get<std::uint32_t>());
    // every held dose ends at the line, unstarted, with the hold's reason
    std::map<std::uint32_t, std::string> why;
    ASSERT_TRUE(wait_until(
        [&] {
            for (const auto& res : rig.bridge_results())
                if (held.count(res["dose_id"].get<std::uint32_t>()))
                    why[res["dose_id"].get<std::uint32_t>()] = res["reason"].get<std::string>();
            return why.size() == held.size();
        },
        60s))
        << rig.logs();
    const auto truth = rig.truth();
    for (auto id : held) {
        EXPECT_FALSE(truth.count(id)) << "held dose " << id << " ran on a plant";
        EXPECT_NE(why[id].find("held at the line"), std::string::npos) << id << ": " << why[id];
    }
    // the gateway, back, records them as not fed
    rig.start_gateway("2026-12-14T07:00:00+07:00", kOfflineScale, kHandover);
    ASSERT_TRUE(wait_until(
        [&] {
            try {
                const auto m = rig.all("/api/v1/meals?date=2026-12-14");
                return meal_final(m, "pond-a", "early") && meal_final(m, "pond-b", "early");
            } catch (const std::exception&) {
                return false;
            }
        },
        60s))
        << rig.logs();
    for (const auto& d : rig.all("/api/v1/doses"))
        if (held.count(d["id"].get<std::uint32_t>())) {
            EXPECT_NE(d["status"], "delivered") << d.dump();
            EXPECT_EQ(d["delivered_g"].is_null() ? 0.0 : d["delivered_g"].get<double>(), 0.0) << d.dump();
        }
    std::printf("holds while the gateway is away: %zu doses of the two early meals held at the lines, none ran\n",
                held.size());
}
