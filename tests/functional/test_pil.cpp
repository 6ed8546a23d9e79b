// The firmware image in the loop: feeder-fw-pil under QEMU doses through the bridge and the gateway; tick cost, stack and RAM measured, and the dose compared with the host SITL build on the same seed.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <cctype>
#include <nlohmann/json.hpp>

#include "feeder/modbus_rtu.hpp"
#include "feeder/proto/codec.hpp"
#include "feeder/proto/registers.hpp"

#include "proc_support.hpp"

#include "http_support.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using feeder::test::Child;
using feeder::test::read_json_lines;
using feeder::test::slurp;
using feeder::test::wait_until;
using json = nlohmann::json;

constexpr double kTickCycles = 7.2e6;  // 100 ms at 72 MHz
constexpr double kTickShare = 0.05;    // the budget: under 5 % of a tick
constexpr int kRamBudget = 12 * 1024;  // stack included

// The QEMU image is built only with FEEDER_CROSS=ON: without it a PIL test fails saying so, it does not vanish.
bool pil_image_built() { return std::string(FEEDER_FW_PIL_ELF).size() > 0 && fs::exists(FEEDER_FW_PIL_ELF); }
#define REQUIRE_PIL_IMAGE()                                                                               \
    ASSERT_TRUE(pil_image_built()) << "the QEMU image feeder-fw-pil.elf is missing (\"" FEEDER_FW_PIL_ELF \
                                      "\"): configure with -DFEEDER_CROSS=ON (arm-none-eabi toolchain) and build"

fs::path fresh_dir(const std::string& name) {
    fs::path d = fs::temp_directory_path() / ("feeder-" + name + "-" + std::to_string(getpid()));
    fs::remove_all(d);
    fs::create_directories(d);
    return d;
}

// One dose per controller on a unit commissioned for `pipeline`, straight from the bridge:
// the figures of every tick class come back in feeder-pil's report.
void budget_run(const std::string& pipeline) {
    REQUIRE_PIL_IMAGE();
    const fs::path dir = fresh_dir("pil-" + pipeline);
    const std::string scen = std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json";
    Child pil({FEEDER_PIL_EXE, "--firmware", FEEDER_FW_PIL_ELF, "--bus", (dir / "line").string(), "--scenario", scen,
               "--seed", "5", "--address", "1", "--pipeline", pipeline, "--report", (dir / "report.json").string(),
               "--truth", (dir / "truth.jsonl").string()},
              dir / "pil.log");
    ASSERT_TRUE(wait_until([&] { return fs::is_symlink(dir / "line"); }, 60s)) << slurp(dir / "pil.log");
    // the paper pipeline doses only above its reference offset (about 14 g on this rig)
    const std::string mg = pipeline == "paper" ? "30000" : "12000";
    Child bridge({FEEDER_BRIDGE_EXE, "--bus", (dir / "line").string(), "--units", "1", "--state",
                  (dir / "state").string(), "--dose", "1:11:" + mg + ":p", "--dose", "1:12:" + mg + ":fuzzy", "--dose",
                  "1:13:" + mg + ":str", "--auto-release", "--exit-when-done", "--exit-after", "480"},
                 dir / "bridge.log");
    // The image runs in lockstep with the plant, as fast as the host allows: three paper doses take about 190 s
    // on a quiet 2-core machine and over 240 s beside other tests. What is measured (instructions) does not
    // depend on it, so the limits leave room for a loaded machine.
    ASSERT_TRUE(wait_until([&] { return !bridge.running(); }, 500s)) << slurp(dir / "bridge.log");
    // the last dose's release and re-tare finish on the unit after its result was read
    ASSERT_TRUE(wait_until([&] { return read_json_lines(dir / "truth.jsonl").size() >= 3; }, 30s))
        << slurp(dir / "pil.log");
    pil.stop();
    const json r = json::parse(slurp(dir / "report.json"));
    const std::vector<json> results = read_json_lines(dir / "bridge.log");
    int delivered = 0;
    for (const auto& d : results) delivered += d.value("outcome", "") == "delivered";
    EXPECT_EQ(delivered, 3) << slurp(dir / "bridge.log");
    for (const auto& t : read_json_lines(dir / "truth.jsonl"))
        EXPECT_GT(t["true_delivered_mg"].get<double>(), 5000.0) << "the belt ran: " << t.dump();
    EXPECT_TRUE(r["booted"].get<bool>());
    EXPECT_TRUE(r["configured"].get<bool>()) << "the configuration came from the preloaded flash journal";
    EXPECT_EQ(r["tick_gaps"], 0) << "every tick reached the plant, in order";
    EXPECT_EQ(r["bad_frames"], 0);
    for (const char* c : {"p", "fuzzy", "str"}) {
        const std::string key = pipeline + "/" + c;
        ASSERT_TRUE(r["dosing"].contains(key)) << r.dump(2);
        const json& k = r["dosing"][key];
        EXPECT_GT(k["ticks"].get<int>(), 20);
        EXPECT_LT(k["max_instructions"].get<double>(), kTickShare * kTickCycles) << key;
        std::printf("PIL %-14s %4d ticks: mean %8.0f  p99 %8.0f  max %8.0f instructions (%.2f %% of a tick)\n",
                    key.c_str(), k["ticks"].get<int>(), k["mean_instructions"].get<double>(),
                    k["p99_instructions"].get<double>(), k["max_instructions"].get<double>(),
                    100.0 * k["max_share_of_tick"].get<double>());
    }
    const json& idle = r["idle"];
    EXPECT_LT(idle["max_instructions"].get<double>(), kTickShare * kTickCycles);
    EXPECT_LT(r["stack_used_max_bytes"].get<int>(), r["stack_region_bytes"].get<int>())
        << "the fill pattern survived at the bottom of the stack";
    EXPECT_LE(r["ram_used_bytes"].get<int>(), kRamBudget);
    EXPECT_LE(r["static_ram_bytes"].get<int>(), kRamBudget);
    std::printf(
        "PIL %s idle: max %.0f instructions; stack high-water %d of %d B; RAM used %d B "
        "(.data+.bss+stack peak), allocated %d B\n",
        pipeline.c_str(), idle["max_instructions"].get<double>(), r["stack_used_max_bytes"].get<int>(),
        r["stack_region_bytes"].get<int>(), r["ram_used_bytes"].get<int>(), r["static_ram_bytes"].get<int>());
    // kept for the closing figures (docs/bench/README.md): the build tree's copy of the report
    fs::copy_file(dir / "report.json", fs::path(FEEDER_BENCH_OUT_DIR) / ("pil-budget-" + pipeline + ".json"),
                  fs::copy_options::overwrite_existing);
    if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

TEST(Pil, TickBudgetBestPipeline) { budget_run("best"); }
TEST(Pil, TickBudgetPaperPipeline) { budget_run("paper"); }

// The motor dead-man (board::MotorLease) on the image itself: mid-dose, with the belt driven, the
// plant tells the firmware to hang its main loop (a PIL-link frame only the QEMU board knows; the
// loop then spins in read_sensors() with interrupts on). The tick interrupt keeps sending the motor
// driver's output, so the plant sees what the motor would: the duty must be gone within two
// ticks and stay gone. QEMU models no IWDG, so nothing resets the image: on the chip the watchdog
// would act at 0.33 s at the earliest (625 counts of LSI/32 at the LSI's fastest, 60 kHz), after
// the dead-man's two ticks.
TEST(Pil, HungLoopLosesTheMotorWithinTwoTicks) {
    REQUIRE_PIL_IMAGE();
    constexpr double kTickS = 0.1;
    constexpr int kLeaseTicks = 2;                                 // the claim: lost within two control ticks
    constexpr double kWatchdogEarliestS = 625.0 * 32.0 / 60000.0;  // hal_stm32f103.cpp: kIwdgReload, DIV32
    const fs::path dir = fresh_dir("pil-hang");
    const std::string scen = std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json";
    Child pil(
        {FEEDER_PIL_EXE, "--firmware", FEEDER_FW_PIL_ELF, "--bus", (dir / "line").string(), "--scenario", scen,
         "--seed", "5", "--address", "1", "--report", (dir / "report.json").string(), "--hang-after-motor-ticks", "5"},
        dir / "pil.log");
    ASSERT_TRUE(wait_until([&] { return fs::is_symlink(dir / "line"); }, 60s)) << slurp(dir / "pil.log");
    // a dose big enough to still be filling five ticks after the belt started
    Child bridge({FEEDER_BRIDGE_EXE, "--bus", (dir / "line").string(), "--units", "1", "--state",
                  (dir / "state").string(), "--dose", "1:11:30000:p", "--exit-after", "120"},
                 dir / "bridge.log");
    ASSERT_TRUE(wait_until([&] { return slurp(dir / "pil.log").find("hang recorded") != std::string::npos; }, 180s))
        << slurp(dir / "pil.log");
    bridge.stop();
    pil.stop();
    const json r = json::parse(slurp(dir / "report.json"));
    ASSERT_TRUE(r.contains("hang")) << r.dump(2);
    const json& h = r["hang"];
    ASSERT_GT(h["motor_duty"].get<double>(), 0.0) << "the belt was driven when the loop hung";
    const json& after = h["after"];
    ASSERT_EQ(after.size(), 30u);
    int first_cut = -1;
    for (size_t i = 0; i < after.size(); ++i) {
        const json& a = after[i];
        // one entry per timer period: the tick interrupt kept going, the loop did not (its report is stale)
        EXPECT_EQ(a["exchange"].get<uint32_t>(), h["exchange"].get<uint32_t>() + i + 1) << a.dump();
        EXPECT_EQ(a["tick"], h["tick"]) << "the loop ticked again: " << a.dump();
        if (first_cut < 0 && a["motor_duty"].get<double>() == 0.0) first_cut = static_cast<int>(i);
        if (first_cut >= 0) {
            EXPECT_EQ(a["motor_duty"].get<double>(), 0.0) << "the motor came back: " << a.dump();
        }
    }
    ASSERT_GE(first_cut, 0) << "the plant kept the motor driven for " << after.size() << " ticks: " << h.dump();
    // Counted from the timer edge that began the last tick that drove (and kicked the watchdog),
    // edge h["exchange"] - 1: that tick's report went out at the next edge, h["exchange"], and the
    // loop hung in the tick that edge began. after[i] is that edge + i + 2, so a lease one period
    // longer would cut at + 3 and fail.
    const int ticks_to_cut = first_cut + 2;
    EXPECT_LE(ticks_to_cut, kLeaseTicks) << h.dump();
    EXPECT_LT(ticks_to_cut * kTickS, kWatchdogEarliestS) << "the dead-man, not the watchdog, stops the belt";
    const double belt_end = after.back()["belt_speed"].get<double>();
    EXPECT_LT(belt_end, 0.01) << "the belt itself stopped";
    std::printf(
        "PIL hang: loop hung at exchange %u with duty %.3f; the plant got duty 0 %d tick(s) after the last "
        "tick that drove began (%.1f s; watchdog earliest %.2f s); belt speed %.4f after %zu ticks\n",
        h["exchange"].get<uint32_t>(), h["motor_duty"].get<double>(), ticks_to_cut, ticks_to_cut * kTickS,
        kWatchdogEarliestS, belt_end, after.size());
    if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// The example farm with line-a's unit 1 the QEMU firmware and line-b's unit 1 the host SITL
// build, on the same scenario, seed and address, so that their plants and commissioning are the
// same. A manual dose to each through the REST API, the bridges and DDS.
TEST(Pil, GatewayDoseMatchesSitlOnTheSameSeed) {
    REQUIRE_PIL_IMAGE();
    setenv("CYCLONEDDS_URI", "file://" FEEDER_DDS_LOOPBACK_XML, 1);
    const int domain = 1 + static_cast<int>((getpid() * 7919u + time(nullptr)) % 200);
    const fs::path dir = fresh_dir("pil-gw");
    json farm = json::parse(slurp(std::string(FEEDER_CONFIG_DIR) + "/farm-example.json"));
    std::ofstream(dir / "farm.json") << farm.dump(2);
    const std::string scen = std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json";
    const std::string seed = "21";
    Child pil({FEEDER_PIL_EXE, "--firmware", FEEDER_FW_PIL_ELF, "--bus", (dir / "line-a").string(), "--scenario", scen,
               "--seed", seed, "--address", "1", "--truth", (dir / "truth-pil.jsonl").string(), "--report",
               (dir / "report.json").string()},
              dir / "pil.log");
    Child sitl({FEEDER_SITL_EXE, "--bus", (dir / "line-b").string(), "--units", "1", "--scenario", scen, "--seed", seed,
                "--truth", (dir / "truth-sitl.jsonl").string()},
               dir / "sitl.log");
    ASSERT_TRUE(wait_until([&] { return fs::is_symlink(dir / "line-a") && fs::is_symlink(dir / "line-b"); }, 90s))
        << slurp(dir / "pil.log") << slurp(dir / "sitl.log");
    std::vector<std::unique_ptr<Child>> bridges;
    for (const char* l : {"a", "b"}) {
        const std::string line = std::string("line-") + l;
        bridges.push_back(std::make_unique<Child>(
            std::vector<std::string>{FEEDER_BRIDGE_EXE, "--bus", (dir / line).string(), "--units", "1", "--state",
                                     (dir / ("state-" + std::string(l))).string(), "--dds", "--domain",
                                     std::to_string(domain), "--bus-name", line},
            dir / ("bridge-" + std::string(l) + ".log")));
    }
    // 23:00 local: no meal for seven hours, only the manual doses run
    Child gateway({FEEDER_GATEWAY_EXE, "--config", (dir / "farm.json").string(), "--data", (dir / "data").string(),
                   "--listen", "127.0.0.1:0", "--port-file", (dir / "port").string(), "--domain",
                   std::to_string(domain), "--start-time", "2026-12-14T23:00:00+07:00", "--rate-limit", "0"},
                  dir / "gateway.log");
    ASSERT_TRUE(wait_until([&] { return fs::exists(dir / "port") && !slurp(dir / "port").empty(); }, 30s));
    const int port = std::atoi(slurp(dir / "port").c_str());
    auto dispenser_online = [&](const std::string& id) {
        const auto r = feeder::test::http(port, "GET", "/api/v1/dispensers/" + id, "demo-viewer");
        if (r.status != 200) return false;
        const json j = r.json();
        return j.contains("state") && j["state"].is_object() && j["state"].value("online", false);
    };
    ASSERT_TRUE(wait_until([&] { return dispenser_online("d-a-inlet") && dispenser_online("d-b-inlet"); }, 60s))
        << slurp(dir / "gateway.log");

    std::map<std::string, std::uint32_t> dose_of;
    for (const char* d : {"d-a-inlet", "d-b-inlet"}) {
        const json body = {{"dispenser", d}, {"target_g", 25.0}, {"controller", "fuzzy"}};
        const auto r = feeder::test::http(port, "POST", "/api/v1/doses", "demo-operator", body.dump());
        ASSERT_EQ(r.status, 201) << r.body;
        dose_of[d] = r.json()["id"].get<std::uint32_t>();
    }
    std::map<std::string, json> final_of;
    ASSERT_TRUE(wait_until(
        [&] {
            for (const auto& [d, id] : dose_of) {
                const auto r = feeder::test::http(port, "GET", "/api/v1/doses/" + std::to_string(id), "demo-viewer");
                if (r.status != 200) return false;
                const json j = r.json();
                const std::string st = j["status"];
                if (st == "pending" || st == "sent" || st == "running") return false;
                final_of[d] = j;
            }
            return true;
        },
        180s))
        << slurp(dir / "gateway.log");
    ASSERT_TRUE(wait_until(
        [&] {
            return !read_json_lines(dir / "truth-pil.jsonl").empty() &&
                   !read_json_lines(dir / "truth-sitl.jsonl").empty();
        },
        30s));
    gateway.stop();
    for (auto& b : bridges) b->stop();
    pil.stop();
    sitl.stop();

    auto truth_of = [&](const fs::path& f, std::uint32_t id) {
        for (const auto& j : read_json_lines(f))
            if (j["dose_id"].get<std::uint32_t>() == id) return j;
        return json::object();
    };
    const json pil_line = truth_of(dir / "truth-pil.jsonl", dose_of["d-a-inlet"]);
    const json sitl_line = truth_of(dir / "truth-sitl.jsonl", dose_of["d-b-inlet"]);
    auto truth_g = [](const json& line) { return line.value("true_delivered_mg", -1000.0) / 1000.0; };
    const json& pil_dose = final_of["d-a-inlet"];
    const json& sitl_dose = final_of["d-b-inlet"];
    EXPECT_EQ(pil_dose["status"], "delivered") << pil_dose.dump();
    EXPECT_EQ(sitl_dose["status"], "delivered") << sitl_dose.dump();
    const double pil_true = truth_g(pil_line);
    const double sitl_true = truth_g(sitl_line);
    const double pil_rec = pil_dose["delivered_g"].get<double>(), sitl_rec = sitl_dose["delivered_g"].get<double>();
    ASSERT_GT(pil_true, 0) << "the PIL plant saw the dose " << dose_of["d-a-inlet"];
    ASSERT_GT(sitl_true, 0) << "the SITL plant saw the dose " << dose_of["d-b-inlet"];
    // What each unit records against its plant: a tare and a verify, two still-tray readings, each
    // within the best pipeline's worst steady-state error on the motionless public scenarios
    // (docs/bench/estimator-{paper-lab,still}.json: 0.053 g and 0.092 g).
    constexpr double kTwoSteadyReadingsG = 2 * 0.092;
    EXPECT_LT(std::fabs(pil_rec - pil_true), kTwoSteadyReadingsG);
    EXPECT_LT(std::fabs(sitl_rec - sitl_true), kTwoSteadyReadingsG);
    // The premise of the match: both fills began on the same plant tick. The plants are the same
    // (seed, address) and step once per firmware tick from boot, and the tare waits for the
    // estimator to converge after boot (the fills begin at 5.8 s of plant time), so doses that
    // reach both units before then start their fills on the same tick whenever the gateway sent
    // them (checked: a 0.35 s gap between the two requests changes nothing; 3 s moves the SITL
    // fill and its dose by 0.15 g).
    ASSERT_GE(pil_line.value("fill_t_s", -1.0), 0.0) << pil_line.dump();
    EXPECT_EQ(pil_line["fill_t_s"], sitl_line["fill_t_s"])
        << "the fills began on different plant ticks (the doses reached a unit after it could tare), so the "
           "plants were in different states: PIL "
        << pil_line.dump() << ", SITL " << sitl_line.dump();
    // From there it is the same computation: the same firmware code on the same plant stream, in
    // IEEE-754 single precision both (soft-float on the Cortex-M3, SSE on the host, no FMA
    // contraction under -std=c++17, the firmware's own sin/cos). Only an ulp of a libm function
    // (newlib against glibc) could differ, far below the 1 mg resolution of the recorded mass
    // on the wire; measured: equal to the 0.1 mg of the truth lines.
    constexpr double kSameComputationG = 0.001;
    EXPECT_LE(std::fabs(pil_true - sitl_true), kSameComputationG)
        << "PIL " << pil_true << " g, SITL " << sitl_true << " g";
    EXPECT_LE(std::fabs(pil_rec - sitl_rec), kSameComputationG) << "PIL " << pil_rec << " g, SITL " << sitl_rec << " g";
    std::printf(
        "gateway dose of 25 g: PIL (QEMU firmware) recorded %.3f g, plant %.3f g; SITL recorded %.3f g, "
        "plant %.3f g; PIL - SITL = %+.4f g (fills began at plant %.1f s and %.1f s; the PIL unit got the dose "
        "at %.1f s)\n",
        pil_rec, pil_true, sitl_rec, sitl_true, pil_true - sitl_true, pil_line.value("fill_t_s", -1.0),
        sitl_line.value("fill_t_s", -1.0), pil_line.value("start_t_s", -1.0));
    if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// ---------------------------------------------------------------- the board image itself
// One Modbus RTU transaction on a raw pseudo-terminal: the frame (CRC appended) out, then
// whatever comes back within `wait`; empty when nothing does.
std::vector<uint8_t> rtu_transact(int fd, std::vector<uint8_t> f, std::chrono::milliseconds wait) {
    const uint16_t c = feeder::modbus_crc16(f.data(), f.size());
    f.push_back(static_cast<uint8_t>(c & 0xFF));
    f.push_back(static_cast<uint8_t>(c >> 8));
    tcflush(fd, TCIFLUSH);
    if (write(fd, f.data(), f.size()) != static_cast<ssize_t>(f.size())) return {};
    std::vector<uint8_t> got;
    const auto end = std::chrono::steady_clock::now() + wait;
    while (std::chrono::steady_clock::now() < end) {
        pollfd p{fd, POLLIN, 0};
        if (poll(&p, 1, 20) == 1) {
            uint8_t b[256];
            const ssize_t n = read(fd, b, sizeof b);
            if (n > 0) got.insert(got.end(), b, b + n);
        } else if (!got.empty()) {
            break;  // a quiet line after bytes: the frame is over
        }
    }
    return got;
}

// The board image (feeder-fw.elf: the chip's hal, not the PIL one) under QEMU's netduino2
// answers Modbus reads of its identify block on USART2, more than once (the receiver is back on
// after each reply). QEMU 7.2's stm32f2xx USART raises its interrupt for received bytes only,
// never for TXE or TC, so the transmitter runs from the main loop's poll there (on the chip the
// same code runs from the interrupt). The netduino2 flash is read-only and has no F103 flash
// controller, so the journal does not mount: the unit boots blank, on the default address 247.
// Not every request is answered there, and that is the emulator's: without an RCC the board
// believes it runs at 8 MHz while the model's SysTick counts 120 MHz, so the board's clock runs
// 15 times fast, and the model hands received bytes over one per QEMU main-loop pass; a pass
// slower than the board's t1.5 (50 us of real time then) splits the frame, which the slave
// drops as RTU says. So the test asks until two answers came, and reports how many it asked.
// Runs QEMU with `image` (the arguments that load the board image and anything else) and asks
// for the identify block at `address` until two answers came, checking each.
void board_image_identify(const std::string& name, const std::vector<std::string>& image, uint8_t address) {
    ASSERT_TRUE(std::string(FEEDER_FW_ELF).size() > 0 && fs::exists(FEEDER_FW_ELF))
        << "the board image feeder-fw.elf is missing (\"" FEEDER_FW_ELF "\"): configure with -DFEEDER_CROSS=ON";
    // Child execs a path: qemu-system-arm from PATH, as feeder-pil takes it
    std::string qemu_exe;
    for (std::string path = std::getenv("PATH") != nullptr ? std::getenv("PATH") : ""; qemu_exe.empty();) {
        const size_t colon = path.find(':');
        const fs::path cand = fs::path(path.substr(0, colon)) / "qemu-system-arm";
        if (!path.empty() && fs::exists(cand)) qemu_exe = cand.string();
        if (colon == std::string::npos) break;
        path = path.substr(colon + 1);
    }
    ASSERT_FALSE(qemu_exe.empty()) << "qemu-system-arm is not on PATH (apt-get install qemu-system-arm)";
    const fs::path dir = fresh_dir(name);
    std::vector<std::string> args{qemu_exe, "-M", "netduino2", "-nographic", "-monitor", "none"};
    args.insert(args.end(), image.begin(), image.end());
    for (const char* a : {"-serial", "null", "-serial", "pty", "-serial", "null"}) args.emplace_back(a);
    Child qemu(args, dir / "qemu.log");
    std::string pty;
    ASSERT_TRUE(wait_until(
        [&] {
            const std::string log = slurp(dir / "qemu.log");
            const size_t at = log.find("/dev/pts/");
            if (at == std::string::npos) return false;
            size_t e = at + 9;
            while (e < log.size() && std::isdigit(static_cast<unsigned char>(log[e]))) ++e;
            pty = log.substr(at, e - at);
            return e > at + 9;
        },
        30s))
        << slurp(dir / "qemu.log");
    const int fd = open(pty.c_str(), O_RDWR | O_NOCTTY);
    ASSERT_GE(fd, 0) << pty;
    termios t{};
    ASSERT_EQ(tcgetattr(fd, &t), 0);
    cfmakeraw(&t);
    ASSERT_EQ(tcsetattr(fd, TCSANOW, &t), 0);
    const std::vector<uint8_t> read_identify{247,  0x04,
                                             0x00, static_cast<uint8_t>(feeder::proto::kIdentifyAddress),
                                             0x00, static_cast<uint8_t>(feeder::proto::kIdentifyWords)};
    int asked = 0, answered = 0, wrong = 0;
    for (; asked < 120 && answered < 2; ++asked) {
        const std::vector<uint8_t> r = rtu_transact(fd, read_identify, 500ms);
        if (r.empty()) continue;
        // whatever comes back is a whole, correct answer: a split request is dropped, never
        // answered wrongly
        EXPECT_EQ(r.size(), 5 + 2 * feeder::proto::kIdentifyWords);
        if (r.size() != 5 + 2 * feeder::proto::kIdentifyWords || feeder::modbus_crc16(r.data(), r.size()) != 0) {
            ++wrong;
            continue;
        }
        EXPECT_EQ(r[0], address);
        EXPECT_EQ(r[1], 0x04);
        EXPECT_EQ(r[2], 2 * feeder::proto::kIdentifyWords);
        std::vector<uint16_t> w;
        for (size_t i = 0; i < feeder::proto::kIdentifyWords; ++i)
            w.push_back(static_cast<uint16_t>((r[3 + 2 * i] << 8) | r[4 + 2 * i]));
        feeder::proto::Identify id;
        ASSERT_TRUE(feeder::proto::decode_identify(w.data(), w.size(), id));
        EXPECT_EQ(id.vendor, 0x5346);
        EXPECT_EQ(id.model, 1);
        EXPECT_EQ(id.schema_hash, feeder::proto::kSchemaHash);
        EXPECT_EQ(id.protocol_version, feeder::proto::kSchemaVersion);
        EXPECT_EQ(id.unit_id, address);
        EXPECT_EQ(id.fw_major, 0);
        EXPECT_EQ(id.fw_minor, 2);  // firmware/board/stm32f103/main.cpp
        EXPECT_EQ(id.journal_capacity, 16);
        ++answered;
    }
    printf("{\"%s\": {\"asked\": %d, \"answered\": %d, \"wrong\": %d}}\n", name.c_str(), asked, answered, wrong);
    EXPECT_EQ(answered, 2) << "the board image never answered (or once only) in " << asked << " requests";
    EXPECT_EQ(wrong, 0);
    close(fd);
    qemu.stop();
    if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

TEST(Pil, BoardImageAnswersIdentifyUnderQemu) {
    // The board's layout: the bootloader (feeder-boot.elf) at 0x08000000, where the core takes
    // its reset vector, and the application's update image (feeder-fw.img: header, then the
    // vectors at 0x08002500) at the slot. The bootloader checks the header and body CRCs and
    // jumps; what answers is the application (its identify: firmware 0.2, a 16-entry journal;
    // the bootloader's says firmware 1.0 and no journal). The netduino2 flash reads 0 where
    // nothing was loaded (update record, journal), so no transfer is open and the journal does
    // not mount: a blank unit on 247. The boot count cannot be kept there (no F103 flash
    // controller: the bootloader's programs read back wrong), which the bootloader takes as
    // "cannot count" and starts the application, as it does on a chip whose record page failed.
    ASSERT_TRUE(std::string(FEEDER_BOOT_ELF).size() > 0 && fs::exists(FEEDER_BOOT_ELF))
        << "the bootloader feeder-boot.elf is missing (\"" FEEDER_BOOT_ELF "\"): configure with -DFEEDER_CROSS=ON";
    std::string img = FEEDER_FW_ELF;
    img.replace(img.size() - 4, 4, ".img");
    ASSERT_TRUE(fs::exists(img)) << img << " missing: scripts/fw_image.py writes it after feeder-fw's link";
    board_image_identify(
        "board-qemu", {"-kernel", FEEDER_BOOT_ELF, "-device", "loader,file=" + img + ",addr=0x08002400,force-raw=on"},
        247);
}

}  // namespace
