// feeder-bridge --dds against feeder-sitl: a DoseCommandMsg doses once, DoseResult and UnitState come back, StopAll is taken.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "feeder/dds/dds.hpp"
#include "proc_support.hpp"

namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using feeder::dds::Participant;
using feeder::dds::Reader;
using feeder::dds::Writer;

template <std::size_t N>
std::string str(const char (&s)[N]) {
    return std::string(s, strnlen(s, N));
}

using feeder::test::Child;
using feeder::test::slurp;

}  // namespace

TEST(FeederBridgeDds, DoseCommandOverDdsGivesExactlyOneDeliveredResult) {
    // own config, domain and bus name: parallel runs (and test_dds) do not see each other's samples
    setenv("CYCLONEDDS_URI", "file://" FEEDER_DDS_LOOPBACK_XML, 1);
    const dds_domainid_t domain = 1 + static_cast<dds_domainid_t>((getpid() * 104729u + time(nullptr) + 97) % 200);
    const std::string bus_name = "bdds-" + std::to_string(getpid());
    SCOPED_TRACE("domain " + std::to_string(domain) + ", bus " + bus_name);

    const fs::path dir = fs::temp_directory_path() / ("feeder-bridge-dds-" + std::to_string(getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string link = (dir / "bus").string();

    // children first, before this process has any DDS entity (they exec at once anyway)
    Child sitl({FEEDER_SITL_EXE, "--bus", link, "--units", "1", "--scenario",
                std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json", "--duration", "120"},
               dir / "sitl.log");
    for (int i = 0; i < 600 && !fs::is_symlink(link); ++i) std::this_thread::sleep_for(50ms);
    ASSERT_TRUE(fs::is_symlink(link)) << slurp(dir / "sitl.log");
    Child bridge({FEEDER_BRIDGE_EXE, "--bus", link, "--units", "1", "--state", (dir / "state").string(), "--dds",
                  "--domain", std::to_string(domain), "--bus-name", bus_name, "--log-level", "debug"},
                 dir / "bridge.log");

    {
        Participant pp(domain);
        Writer<feeder_DoseCommandMsg> commands(pp);
        Reader<feeder_DoseResult> results(pp);
        Reader<feeder_UnitState> states(pp);
        // DoseProgress is keep-last 1 per dose: with the topic's own depth a test thread starved for a
        // moment (CI runs tests beside a build) would see only "running", the held state overwritten
        Reader<feeder_DoseProgress> progress(pp, 64);
        ASSERT_TRUE(commands.wait_for_readers(1, 20s)) << slurp(dir / "bridge.log");

        feeder_DoseCommandMsg cmd{};
        std::snprintf(cmd.bus, sizeof cmd.bus, "%s", bus_name.c_str());
        cmd.unit_id = 1;
        cmd.dose_id = 4242;
        cmd.target_mg = 3000;
        cmd.controller = 1;  // fuzzy
        cmd.flags = 1;       // auto_release
        commands.write(cmd);
        // a command for another bus on the same domain must be ignored
        feeder_DoseCommandMsg other = cmd;
        std::snprintf(other.bus, sizeof other.bus, "%s-other", bus_name.c_str());
        other.dose_id = 4343;
        commands.write(other);
        // a command for a unit this bridge does not serve is refused with a result, not only a log line
        feeder_DoseCommandMsg stray = cmd;
        stray.unit_id = 9;
        stray.dose_id = 4444;
        commands.write(stray);

        std::vector<feeder_DoseResult> mine, refused;
        int foreign = 0, unit_states = 0, online_states = 0, held = 0;
        const auto drain = [&] {
            for (const auto& s : results.take())
                if (s.valid() && str(s.value.bus) == bus_name) {
                    if (s.value.dose_id == cmd.dose_id)
                        mine.push_back(s.value);
                    else if (s.value.dose_id == stray.dose_id)
                        refused.push_back(s.value);
                    else
                        ++foreign;
                }
            for (const auto& s : progress.take(64))
                if (s.valid() && str(s.value.bus) == bus_name && s.value.dose_id == cmd.dose_id && s.value.status == 0)
                    ++held;
            for (const auto& s : states.take())
                if (s.valid() && str(s.value.bus) == bus_name && s.value.unit_id == 1) {
                    ++unit_states;
                    if (s.value.online) ++online_states;
                }
        };
        const auto deadline = Clock::now() + 40s;
        while (mine.empty() && Clock::now() < deadline) {
            results.wait_for_data(200ms);
            drain();
        }
        // a little longer: a second result for the same id would be a double report
        const auto grace = Clock::now() + 2s;
        while (Clock::now() < grace) {
            std::this_thread::sleep_for(100ms);
            drain();
        }

        ASSERT_EQ(mine.size(), 1u) << slurp(dir / "bridge.log");
        const auto& r = mine.front();
        EXPECT_EQ(r.unit_id, 1);
        EXPECT_EQ(r.status, 2) << "dose_status delivered";
        EXPECT_EQ(r.target_mg, 3000);
        EXPECT_NEAR(r.delivered_mg, 3000, 500);
        EXPECT_EQ(r.controller, 1);
        EXPECT_GT(r.journal_sequence, 0u);
        EXPECT_EQ(r.outcome, 1) << "dose_outcome delivered";
        EXPECT_EQ(r.attempts, 1);
        EXPECT_GT(held, 0) << "the bridge acknowledged the command as held before the unit ran it";
        ASSERT_EQ(refused.size(), 1u) << slurp(dir / "bridge.log");
        EXPECT_EQ(refused[0].outcome, 4) << "dose_outcome rejected";
        EXPECT_EQ(refused[0].journal_sequence, 0u);
        EXPECT_NE(str(refused[0].reason).find("unit 9 is not served"), std::string::npos) << str(refused[0].reason);
        EXPECT_EQ(foreign, 0) << "the command for another bus must not have run here";
        EXPECT_GT(unit_states, 5);
        EXPECT_GT(online_states, 0);

        // StopAll is volatile: only a matched reader gets it; the bridge logs and runs it
        Writer<feeder_StopAll> stops(pp);
        ASSERT_TRUE(stops.wait_for_readers(1, 10s));
        feeder_StopAll stop{};
        std::snprintf(stop.bus, sizeof stop.bus, "%s", bus_name.c_str());
        stop.stop_sequence = 1;
        std::snprintf(stop.reason, sizeof stop.reason, "test_bridge_dds");
        stops.write(stop);
        const auto stop_deadline = Clock::now() + 10s;
        while (slurp(dir / "bridge.log").find("stop-all #1") == std::string::npos && Clock::now() < stop_deadline)
            std::this_thread::sleep_for(100ms);
        EXPECT_NE(slurp(dir / "bridge.log").find("stop-all #1"), std::string::npos);
    }

    const int st = bridge.stop();
    EXPECT_TRUE(st >= 0 && WIFEXITED(st) && WEXITSTATUS(st) == 0) << "feeder-bridge exit status " << st;
    sitl.stop();
    const std::string out = slurp(dir / "bridge.log");
    EXPECT_NE(out.find("\"dose_id\":4242"), std::string::npos) << "the log output stays with --dds";
    fs::remove_all(dir);
}
