// Issue 18's functional Done-when: an update rolled out over the 3 SITL units of a line during a fed farm day, the gateway killed -9 mid-transfer.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <chrono>
#include <cstdio>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "farm_rig.hpp"
#include "feeder/board/host_board.hpp"
#include "http_support.hpp"
#include "proc_support.hpp"

namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using feeder::test::FarmRig;
using feeder::test::http;
using feeder::test::HttpReply;
using feeder::test::RigOptions;
using feeder::test::slurp;
using feeder::test::wait_until;
using json = nlohmann::json;

constexpr const char* kAdmin = "demo-admin";
const std::vector<std::string> kLineA = {"d-a-inlet", "d-a-centre", "d-a-drain"};

HttpReply upload(const FarmRig& rig, const std::vector<std::uint8_t>& img) {
    return http(rig.port(), "POST", "/api/v1/firmware", kAdmin, std::string(img.begin(), img.end()),
                "application/octet-stream");
}

json rollout(const FarmRig& rig, std::int64_t id) {
    const auto r = http(rig.port(), "GET", "/api/v1/firmware/rollouts/" + std::to_string(id), kAdmin);
    return r.status == 200 ? r.json() : json();
}

const json* unit_of(const json& r, const std::string& dispenser) {
    if (!r.is_object()) return nullptr;
    for (const auto& u : r["units"])
        if (u["dispenser"] == dispenser) return &u;
    return nullptr;
}

bool meal_final(const json& m) {
    return m["status"] == "done" || m["status"] == "short" || m["status"] == "stopped" || m["status"] == "held" ||
           m["status"] == "missed" || m["status"] == "skipped";
}

}  // namespace

// The fed day: the gateway's farm clock 60 times real time from 11:24, the midday meal of both ponds at 11:30. The
// roll-out is asked for before it: pond-a's units wait for the meal (the transfer would not end before it), then go
// one at a time; the gateway is killed -9 in the middle of the second unit's transfer and started again on the same
// data: the roll-out resumes from the store and the unit from the block it reports (it kept its progress: only the
// gateway died), and every unit ends reporting the new version from identify. The meal's doses are all delivered,
// each run once on its plant.
TEST(FirmwareRollout, ThreeUnitsOfALineDuringAFedDayGatewayKilledMidTransfer) {
    RigOptions o;
    o.flash = true;
    FarmRig rig("fwroll", o);
    ASSERT_TRUE(rig.lines_up());
    rig.start_gateway("2026-12-14T11:24:00+07:00", 60);
    ASSERT_TRUE(wait_until([&] { return rig.all_online(); }, 30s)) << rig.logs();

    // the image: version 0.3.0, 24 KB (384 blocks), as the SITL units run it (a valid header, any body)
    const std::vector<std::uint8_t> img = feeder::board::make_host_image({0, 3, 0, 0}, 24 * 1024, 5);
    // refusals first: each says what is wrong, nothing is kept
    std::vector<std::uint8_t> damaged = img;
    damaged[1000] ^= 0x10;
    HttpReply r = upload(rig, damaged);
    EXPECT_EQ(r.status, 400) << r.body;
    EXPECT_NE(r.body.find("body's CRC-32"), std::string::npos) << r.body;
    r = upload(rig, feeder::board::make_host_image({0, 3, 0, 0}, 2048, 5, 0x12345678u));
    EXPECT_EQ(r.status, 422) << r.body;
    EXPECT_NE(r.body.find("register map"), std::string::npos) << r.body;
    r = http(rig.port(), "POST", "/api/v1/firmware", kAdmin, std::string(img.begin(), img.end()), "application/json");
    EXPECT_EQ(r.status, 415) << r.body;
    r = http(rig.port(), "POST", "/api/v1/firmware", feeder::test::kOperator, std::string(img.begin(), img.end()),
             "application/octet-stream");
    EXPECT_EQ(r.status, 403) << r.body;
    EXPECT_EQ(http(rig.port(), "GET", "/api/v1/firmware", kAdmin).json()["items"].size(), 0u);
    // the image, twice: the same resource
    r = upload(rig, img);
    ASSERT_EQ(r.status, 201) << r.body;
    const std::string image_id = r.json()["id"].get<std::string>();
    EXPECT_EQ(r.json()["version"], "0.3.0");
    EXPECT_EQ(r.json()["blocks"], 388);
    r = upload(rig, img);
    EXPECT_EQ(r.status, 200) << r.body;
    EXPECT_EQ(r.json()["id"], image_id);

    // the roll-out to line-a's three units
    r = http(rig.port(), "POST", "/api/v1/firmware/rollouts", kAdmin,
             json{{"image", image_id}, {"dispensers", kLineA}}.dump());
    ASSERT_EQ(r.status, 201) << r.body;
    const std::int64_t id = r.json()["id"].get<std::int64_t>();
    EXPECT_EQ(http(rig.port(), "POST", "/api/v1/firmware/rollouts", kAdmin, json{{"image", image_id}}.dump()).status,
              409)
        << "one roll-out at a time";

    // the midday meal keeps pond-a's units waiting
    ASSERT_TRUE(wait_until(
        [&] {
            const json rr = rollout(rig, id);
            const json* u = unit_of(rr, kLineA[0]);
            return u && (*u)["state"] == "waiting" &&
                   (*u)["reason"].get<std::string>().find("midday") != std::string::npos;
        },
        20s))
        << rollout(rig, id).dump(1) << rig.logs();
    // ... until it is over; then the units go one at a time: the gateway is killed in the second one's transfer
    std::string farm_at_kill;
    std::uint16_t killed_at_block = 0;
    const auto t_wait = Clock::now();
    ASSERT_TRUE(wait_until(
        [&] {
            const json rr = rollout(rig, id);
            int updating = 0;
            for (const auto& u : rr["units"]) updating += u["state"] == "updating";
            EXPECT_LE(updating, 1) << "two units at once: " << rr.dump();
            const json* u = unit_of(rr, kLineA[1]);
            if (!u || (*u)["state"] != "updating" || (*u).value("step", "") != "transfer") return false;
            const int next = (*u)["next_block"].get<int>();
            if (next < 64 || next > 300) return false;
            killed_at_block = static_cast<std::uint16_t>(next);
            farm_at_kill = rig.farm_now();
            return true;
        },
        100s, 20ms))
        << rollout(rig, id).dump(1) << rig.logs();
    const double waited_s = std::chrono::duration<double>(Clock::now() - t_wait).count();
    {
        // the first unit was done, and after the meal
        const json rr = rollout(rig, id);
        EXPECT_EQ((*unit_of(rr, kLineA[0]))["state"], "done") << rr.dump(1);
        const auto meals = rig.all("/api/v1/meals");
        for (const auto& m : meals)
            if (m["pond"] == "pond-a" && m["meal"] == "midday") EXPECT_TRUE(meal_final(m)) << m.dump();
    }
    rig.kill_gateway();
    rig.start_gateway(farm_at_kill, 60);

    ASSERT_TRUE(wait_until([&] { return rollout(rig, id).value("state", "") != "running"; }, 90s))
        << rollout(rig, id).dump(1) << rig.logs();
    const json done = rollout(rig, id);
    ASSERT_EQ(done["state"], "done") << done.dump(1) << rig.logs();
    double transfer_s = 0;
    for (const auto& d : kLineA) {
        const json& u = *unit_of(done, d);
        EXPECT_EQ(u["state"], "done") << u.dump();
        EXPECT_EQ(u["version_after"], "0.3.0") << "identify after the update: " << u.dump();
        transfer_s += u.value("transfer_s", 0.0);
    }
    const json& cut = *unit_of(done, kLineA[1]);
    // the cut attempt and the one after the restart (and any the unit refused while its last meal dose ended)
    EXPECT_GE(cut["attempts"].get<int>(), 2) << cut.dump();
    // the unit kept its progress (it never lost power): the second attempt began where it stood, not at block 0
    EXPECT_GE(cut["resumed_from"].get<int>(), static_cast<int>(killed_at_block) - 16) << cut.dump();
    EXPECT_GT(cut["resumed_from"].get<int>(), 0) << cut.dump();
    EXPECT_EQ((*unit_of(done, kLineA[0]))["resumed_from"], 0);

    // the bridge saw each unit come back with the new version (its own identify)
    std::string blog;
    const auto identified = [&](int unit) {
        return blog.find("line-a unit " + std::to_string(unit) + ": unit_identified: fw 0.3.0") != std::string::npos;
    };
    wait_until(
        [&] {
            blog = slurp(rig.dir() / "bridge-a.log");
            return identified(1) && identified(2) && identified(3);
        },
        15s);
    for (int unit = 1; unit <= 3; ++unit)
        EXPECT_NE(blog.find("line-a unit " + std::to_string(unit) + ": unit_identified: fw 0.3.0"), std::string::npos)
            << "unit " << unit << "\n"
            << blog.substr(blog.size() > 6000 ? blog.size() - 6000 : 0);

    // no meal disturbed: the midday meals of both ponds done, every dose delivered and run once on its plant
    ASSERT_TRUE(wait_until(
        [&] {
            int final = 0;
            for (const auto& m : rig.all("/api/v1/meals")) final += meal_final(m);
            return final >= 2;
        },
        30s));
    const auto meals = rig.all("/api/v1/meals");
    const auto doses = rig.all("/api/v1/doses");
    const auto truth = rig.truth();
    int midday = 0;
    for (const auto& m : meals) {
        if (m["meal"] != "midday") continue;
        ++midday;
        EXPECT_EQ(m["status"], "done") << m.dump();
    }
    EXPECT_EQ(midday, 2);
    for (const auto& d : doses) {
        EXPECT_EQ(d["status"], "delivered") << d.dump();
        const auto t = truth.find(d["id"].get<std::uint32_t>());
        ASSERT_NE(t, truth.end()) << d.dump();
        EXPECT_EQ(t->second.first, 1) << "dose " << d["id"] << " ran " << t->second.first << " times";
    }
    EXPECT_GT(doses.size(), 0u);

    // the audit: the upload, the roll-out's start, each unit's outcome and its end
    const auto audit = http(rig.port(), "GET", "/api/v1/audit?limit=200", kAdmin).json()["items"];
    std::string rows;
    for (const auto& a : audit) rows += a["method"].get<std::string>() + " " + a["summary"].get<std::string>() + "\n";
    EXPECT_NE(rows.find("POST " + std::to_string(img.size()) + " B uploaded: image " + image_id), std::string::npos)
        << rows;
    EXPECT_NE(rows.find("started"), std::string::npos) << rows;
    for (const auto& d : kLineA) EXPECT_NE(rows.find(d + " updated to 0.3.0"), std::string::npos) << rows;
    EXPECT_NE(rows.find("roll-out done"), std::string::npos) << rows;
    std::printf(
        "firmware roll-out: 3 units x %zu B (%d blocks), transfers %.1f s in all (%.3f s a block), %.1f s waiting for "
        "the midday meal and the first unit, gateway killed at block %u of unit 2, resumed from block %d\n",
        img.size(), static_cast<int>((img.size() + 63) / 64), transfer_s, transfer_s / (3.0 * 388.0), waited_s,
        killed_at_block, cut["resumed_from"].get<int>());
    const int st = rig.stop_gateway();
    EXPECT_TRUE(st >= 0 && WIFEXITED(st) && WEXITSTATUS(st) == 0) << "feeder-gateway exit status " << st;
}
