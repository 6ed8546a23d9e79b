// feeder-sitl --pace: a poll takes at least its wire time, and the bridge still gets every unit's polls at 2 Hz.
#include <gtest/gtest.h>

#include <unistd.h>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "feeder/bus/bridge.hpp"
#include "feeder/bus/line_budget.hpp"
#include "feeder/bus/rtu_line.hpp"
#include "feeder/bus/unit_client.hpp"
#include "feeder/proto/codec.hpp"
#include "proc_support.hpp"

namespace {

namespace fs = std::filesystem;
using namespace feeder::bus;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using feeder::test::Child;
using feeder::test::slurp;
using feeder::test::wait_until;

struct PacedSitl {
    fs::path dir, bus;
    Child child;
    PacedSitl(const std::string& name, const std::string& units, bool pace) {
        dir = fs::temp_directory_path() / ("feeder-paced-" + name + "-" + std::to_string(getpid()));
        fs::remove_all(dir);
        fs::create_directories(dir);
        bus = dir / "bus";
        std::vector<std::string> args = {FEEDER_SITL_EXE,
                                         "--bus",
                                         bus.string(),
                                         "--units",
                                         units,
                                         "--scenario",
                                         std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json",
                                         "--duration",
                                         "90"};
        if (pace) args.emplace_back("--pace");
        child.start(args, dir / "sitl.log");
    }
    bool up() {
        return wait_until([&] { return fs::is_symlink(bus); }, 120s);
    }
    std::string stop_and_log() {
        child.stop();
        return slurp(dir / "sitl.log");
    }
    ~PacedSitl() {
        child.stop();
        if (!::testing::Test::HasFailure()) fs::remove_all(dir);
    }
};

// The wire time of one live-state poll at 115200 baud, 10 bits a character: the request (8
// characters), the t3.5 before the reply, the reply (5 + 2 x 45 characters), the t3.5 before the
// next request, two 10 us turnarounds.
double poll_wire_ms() {
    const double char_ms = 10.0 / 115200 * 1000.0;
    return (8 + 5 + 2 * static_cast<double>(feeder::proto::kLiveStateWords)) * char_ms + 2 * 1.75 + 2 * 0.01;
}

class CountingSink final : public BridgeSink {
public:
    void on_unit_state(const UnitStateMsg& m) override {
        std::lock_guard<std::mutex> g(mu_);
        if (m.online) ++states_[m.unit];
    }
    void on_dose_progress(const DoseProgressMsg&) override {}
    void on_dose_result(const DoseResultMsg&) override {}
    void on_bus_health(const BusHealthMsg&) override {}
    void on_event(const BridgeEvent& e) override {
        std::lock_guard<std::mutex> g(mu_);
        if (e.kind == "unit_offline") ++offline_;
    }
    std::map<int, int> states() {
        std::lock_guard<std::mutex> g(mu_);
        return states_;
    }
    int offline() {
        std::lock_guard<std::mutex> g(mu_);
        return offline_;
    }

private:
    std::mutex mu_;
    std::map<int, int> states_;
    int offline_ = 0;
};

}  // namespace

// Polled back to back, K live-state polls cannot take less than K wire times on a paced line (a
// lower bound: a loaded machine only makes them slower); the upper bound is generous (the
// response timeout). The SITL's own count says every request and reply went over its wire.
TEST(PacedLine, APollTakesAtLeastItsWireTime) {
    PacedSitl sitl("wire", "1", true);
    ASSERT_TRUE(sitl.up());
    RtuLineOptions o;
    o.path = sitl.bus.string();
    RtuLine line(o);
    UnitClient unit(line, 1);
    ASSERT_TRUE(wait_until(
        [&] {
            try {
                unit.read_identify();
                return true;
            } catch (const BusError&) {
                return false;
            }
        },
        30s));
    constexpr int kPolls = 40;
    int failed = 0;
    const auto t0 = Clock::now();
    for (int i = 0; i < kPolls; ++i) {
        try {
            unit.read_live_state();
        } catch (const BusError&) {
            ++failed;
        }
    }
    const double per_poll_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count() / kPolls;
    EXPECT_EQ(failed, 0);
    // the last poll's closing t3.5 is not waited for by anyone: one less
    EXPECT_GE(per_poll_ms * kPolls, kPolls * poll_wire_ms() - 1.75) << "polls faster than the wire allows";
    EXPECT_LT(per_poll_ms, 100.0) << "a paced poll should take about its wire time, not a timeout";
    const std::string log = sitl.stop_and_log();
    EXPECT_NE(log.find("baud paced"), std::string::npos) << log;
    const auto at = log.find("paced line: ");
    ASSERT_NE(at, std::string::npos) << log;
    int reads = 0, replies = 0;
    ASSERT_EQ(std::sscanf(log.c_str() + at, "paced line: %d reads from the master, %d replies", &reads, &replies), 2)
        << log.substr(at);
    EXPECT_GE(replies, kPolls + 1) << "every answer went over the paced wire";
    std::printf("{\"paced_poll_ms\":%.3f,\"wire_poll_ms\":%.3f,\"sitl_replies\":%d}\n", per_poll_ms, poll_wire_ms(),
                replies);
}

// Eight units at 2 Hz use an eighth of the paced line: the bridge publishes each unit's state at
// its rate. The bound is loose (60 % of nominal) so a loaded machine does not fail it; the bench
// (make bench-line) finds the limit.
TEST(PacedLine, EightUnitsAt2HzGetTheirPolls) {
    PacedSitl sitl("2hz", "1-8", true);
    ASSERT_TRUE(sitl.up());
    CountingSink sink;
    BridgeConfig cfg;
    cfg.state_dir = sitl.dir / "state";
    LineConfig l;
    l.name = "paced";
    l.path = sitl.bus.string();
    l.units = {1, 2, 3, 4, 5, 6, 7, 8};
    l.poll_period = 500ms;
    cfg.lines.push_back(l);
    Bridge bridge(cfg, sink);
    ASSERT_TRUE(wait_until([&] { return sink.states().size() == 8; }, 30s)) << "every unit answered once";
    const auto before = sink.states();
    const auto t0 = Clock::now();
    std::this_thread::sleep_for(6s);
    const auto after = sink.states();
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    bridge.stop();
    std::string figures = "{";
    for (int u = 1; u <= 8; ++u) {
        const double hz = (after.at(u) - before.at(u)) / s;
        EXPECT_GE(hz, 0.6 * 2.0) << "unit " << u;
        figures += (u > 1 ? ",\"" : "\"") + std::to_string(u) + "\":" + std::to_string(hz);
    }
    EXPECT_EQ(sink.offline(), 0);
    std::printf("{\"paced_2hz_unit_rates\":%s}}\n", figures.c_str());
}
