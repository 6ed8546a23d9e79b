// The register tunnel end to end: DdsRegisterClient -> feeder-bridge --dds -> feeder-sitl, a configuration staged, committed and read back.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "feeder/bus/dds_register_client.hpp"
#include "feeder/proto/codec.hpp"
#include "proc_support.hpp"

namespace {

namespace fs = std::filesystem;
namespace p = feeder::proto;
namespace bus = feeder::bus;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using feeder::test::Child;
using feeder::test::slurp;

constexpr auto kCallTimeout = 3s;

// A block's words as the reply carries them.
std::vector<uint16_t> words_of(const bus::RegisterReply& r) { return {r.words.begin(), r.words.begin() + r.count}; }

}  // namespace

// One test, one sitl and one bridge (start-up dominates): identify through the tunnel, a
// configuration written and committed with its CRC and read back, the refusals, an absent unit.
TEST(RegisterTunnel, ConfigurationCommitThroughTheBridgeAndRefusals) {
    setenv("CYCLONEDDS_URI", "file://" FEEDER_DDS_LOOPBACK_XML, 1);
    const dds_domainid_t domain = 1 + static_cast<dds_domainid_t>((getpid() * 7919u + time(nullptr) + 13) % 200);
    const std::string name = "tun-" + std::to_string(getpid());
    SCOPED_TRACE("domain " + std::to_string(domain) + ", bus " + name);
    const fs::path dir = fs::temp_directory_path() / ("feeder-tunnel-" + std::to_string(getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string link = (dir / "bus").string();

    // children before this process has any DDS entity
    Child sitl({FEEDER_SITL_EXE, "--bus", link, "--units", "1", "--scenario",
                std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json", "--duration", "60"},
               dir / "sitl.log");
    for (int i = 0; i < 600 && !fs::is_symlink(link); ++i) std::this_thread::sleep_for(50ms);
    ASSERT_TRUE(fs::is_symlink(link)) << slurp(dir / "sitl.log");
    // unit 2 is configured on the bridge but absent from the line: it never answers
    Child bridge({FEEDER_BRIDGE_EXE, "--bus", link, "--units", "1,2", "--state", (dir / "state").string(), "--dds",
                  "--domain", std::to_string(domain), "--bus-name", name, "--log-level", "debug"},
                 dir / "bridge.log");
    const auto t0 = Clock::now();
    {
        feeder::dds::Participant pp(domain);
        bus::DdsRegisterClient client(pp);
        ASSERT_TRUE(client.wait_for_bridges(1, 15s)) << slurp(dir / "bridge.log");

        // identify: offline until the bridge has identified the unit (its first poll)
        bus::RegisterReply id;
        for (const auto until = Clock::now() + 10s; Clock::now() < until; std::this_thread::sleep_for(100ms)) {
            id = client.read_input(name, 1, p::kIdentifyAddress, p::kIdentifyWords, kCallTimeout);
            if (id.status != bus::register_status::kOffline) break;
        }
        ASSERT_EQ(id.status, bus::register_status::kOk) << bus::describe(id) << slurp(dir / "bridge.log");
        EXPECT_EQ(id.bus, name);
        EXPECT_EQ(id.unit, 1);
        ASSERT_EQ(id.count, p::kIdentifyWords);
        p::Identify ident;
        ASSERT_TRUE(p::decode_identify(id.words.data(), id.count, ident));
        EXPECT_EQ(ident.vendor, p::kVendorId);
        EXPECT_EQ(ident.unit_id, 1);
        EXPECT_EQ(ident.schema_hash, p::kSchemaHash);
        // replies are matched by id: a second call gets its own, a later id
        const bus::RegisterReply live =
            client.read_input(name, 1, p::kLiveStateAddress, p::kLiveStateWords, kCallTimeout);
        ASSERT_TRUE(bus::ok(live)) << bus::describe(live);
        EXPECT_GT(live.request_id, id.request_id);

        // the configuration as staged now, and its status
        const auto read = [&](uint16_t addr, uint16_t n) {
            const bus::RegisterReply r = client.read_holding(name, 1, addr, n, kCallTimeout);
            EXPECT_TRUE(bus::ok(r)) << std::hex << addr << ": " << bus::describe(r);
            EXPECT_EQ(r.count, n);
            return words_of(r);
        };
        p::ConfigStatus st0;
        ASSERT_TRUE(p::decode_config_status(read(p::kConfigStatusAddress, p::kConfigStatusWords).data(),
                                            p::kConfigStatusWords, st0));
        p::ConfigUnit cu;
        p::ConfigDose cd;
        p::ConfigController cc;
        p::ConfigCalibration cal;
        ASSERT_TRUE(
            p::decode_config_unit(read(p::kConfigUnitAddress, p::kConfigUnitWords).data(), p::kConfigUnitWords, cu));
        ASSERT_TRUE(
            p::decode_config_dose(read(p::kConfigDoseAddress, p::kConfigDoseWords).data(), p::kConfigDoseWords, cd));
        ASSERT_TRUE(p::decode_config_controller(read(p::kConfigControllerAddress, p::kConfigControllerWords).data(),
                                                p::kConfigControllerWords, cc));
        ASSERT_TRUE(p::decode_config_calibration(read(p::kConfigCalibrationAddress, p::kConfigCalibrationWords).data(),
                                                 p::kConfigCalibrationWords, cal));

        // stage a changed image (every staged block written whole), then commit it with its CRC
        cd.dribble = cd.dribble + 0.03f;
        const auto write_block = [&](uint16_t addr, const std::vector<uint16_t>& w) {
            const bus::RegisterReply r = client.write_multiple(name, 1, addr, w, kCallTimeout);
            EXPECT_TRUE(bus::ok(r)) << std::hex << addr << ": " << bus::describe(r);
        };
        std::vector<uint16_t> wu(p::kConfigUnitWords), wd(p::kConfigDoseWords), wc(p::kConfigControllerWords),
            wk(p::kConfigCalibrationWords);
        ASSERT_TRUE(p::encode_config_unit(cu, wu.data(), wu.size()));
        ASSERT_TRUE(p::encode_config_dose(cd, wd.data(), wd.size()));
        ASSERT_TRUE(p::encode_config_controller(cc, wc.data(), wc.size()));
        ASSERT_TRUE(p::encode_config_calibration(cal, wk.data(), wk.size()));
        write_block(p::kConfigUnitAddress, wu);
        write_block(p::kConfigDoseAddress, wd);
        write_block(p::kConfigControllerAddress, wc);
        write_block(p::kConfigCalibrationAddress, wk);
        uint16_t crc = 0;
        ASSERT_TRUE(p::config_crc(cu, cd, cc, cal, crc));
        ASSERT_NE(crc, st0.active_crc) << "the staged change must change the image";

        // a wrong CRC: the unit's own answer (exception 03) comes back through the tunnel
        bus::RegisterReply bad =
            client.write_multiple(name, 1, p::kConfigCommitAddress,
                                  {static_cast<uint16_t>(crc ^ 1u), p::config_command::kCommit}, kCallTimeout);
        EXPECT_EQ(bad.status, bus::register_status::kException) << bus::describe(bad);
        EXPECT_EQ(bad.exception_code, p::kExIllegalDataValue);

        const bus::RegisterReply commit =
            client.write_multiple(name, 1, p::kConfigCommitAddress, {crc, p::config_command::kCommit}, kCallTimeout);
        ASSERT_TRUE(bus::ok(commit)) << bus::describe(commit);
        p::ConfigStatus st;
        ASSERT_TRUE(p::decode_config_status(read(p::kConfigStatusAddress, p::kConfigStatusWords).data(),
                                            p::kConfigStatusWords, st));
        EXPECT_EQ(st.state, p::config_state::kActive);
        EXPECT_EQ(st.active_crc, crc);
        EXPECT_EQ(st.staged_crc, crc);
        EXPECT_EQ(st.generation, st0.generation + 1);
        p::ConfigDose back;
        ASSERT_TRUE(
            p::decode_config_dose(read(p::kConfigDoseAddress, p::kConfigDoseWords).data(), p::kConfigDoseWords, back));
        EXPECT_FLOAT_EQ(back.dribble, cd.dribble);

        // refusals, each with a reason an operator can act on; nothing reaches the unit
        std::vector<uint16_t> dose(p::kDoseCommandWords);
        p::DoseCommand dc;
        dc.dose_id = 77;
        dc.target_mg = 5000;
        ASSERT_TRUE(p::encode_dose_command(dc, dose.data(), dose.size()));
        const bus::RegisterReply d = client.write_multiple(name, 1, p::kDoseCommandAddress, dose, kCallTimeout);
        EXPECT_EQ(d.status, bus::register_status::kRefused) << bus::describe(d);
        EXPECT_NE(d.reason.find("DoseCommandMsg"), std::string::npos) << d.reason;
        const bus::RegisterReply j =
            client.read_holding(name, 1, p::kJournalEntryAddress, p::kJournalEntryWords, kCallTimeout);
        EXPECT_EQ(j.status, bus::register_status::kRefused) << bus::describe(j);
        EXPECT_NE(j.reason.find("journal_entry"), std::string::npos) << j.reason;
        const bus::RegisterReply u9 = client.read_input(name, 9, p::kIdentifyAddress, p::kIdentifyWords, kCallTimeout);
        EXPECT_EQ(u9.status, bus::register_status::kRefused) << bus::describe(u9);
        EXPECT_NE(u9.reason.find("unit 9"), std::string::npos) << u9.reason;
        const bus::RegisterReply u2 = client.read_input(name, 2, p::kIdentifyAddress, p::kIdentifyWords, kCallTimeout);
        EXPECT_EQ(u2.status, bus::register_status::kOffline) << bus::describe(u2);
        EXPECT_NE(u2.reason.find("unit 2"), std::string::npos) << u2.reason;
        // another bus: no bridge answers for it, the client times out
        const bus::RegisterReply other =
            client.read_input(name + "-other", 1, p::kIdentifyAddress, p::kIdentifyWords, 300ms);
        EXPECT_EQ(other.status, bus::register_status::kTimeout) << bus::describe(other);

        // the unit was never dosed: its journal is as the factory left it, and no dose ran
        p::LiveState ls;
        const bus::RegisterReply after =
            client.read_input(name, 1, p::kLiveStateAddress, p::kLiveStateWords, kCallTimeout);
        ASSERT_TRUE(bus::ok(after)) << bus::describe(after);
        ASSERT_TRUE(p::decode_live_state(after.words.data(), after.count, ls));
        EXPECT_NE(ls.dose_id, dc.dose_id);
        EXPECT_NE(ls.mode, p::unit_mode::kDosing);
    }
    EXPECT_LT(Clock::now() - t0, 30s);
    const int status = bridge.stop();
    EXPECT_TRUE(status >= 0 && WIFEXITED(status) && WEXITSTATUS(status) == 0) << "feeder-bridge exit status " << status;
    sitl.stop();
    fs::remove_all(dir);
}

// The line is shared, not taken: three units polled every 200 ms while three callers keep the
// tunnel busy (one request in flight per unit, as the client allows). Each unit keeps most of its
// poll rate, and the tunnel still gets its requests through (it never starves).
TEST(RegisterTunnel, PollsKeepTheirRateWhileTheTunnelIsBusy) {
    setenv("CYCLONEDDS_URI", "file://" FEEDER_DDS_LOOPBACK_XML, 1);
    const dds_domainid_t domain = 1 + static_cast<dds_domainid_t>((getpid() * 6007u + time(nullptr) + 29) % 200);
    const std::string name = "tunl-" + std::to_string(getpid());
    SCOPED_TRACE("domain " + std::to_string(domain) + ", bus " + name);
    const fs::path dir = fs::temp_directory_path() / ("feeder-tunnel-load-" + std::to_string(getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string link = (dir / "bus").string();
    Child sitl({FEEDER_SITL_EXE, "--bus", link, "--units", "1,2,3", "--scenario",
                std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json", "--duration", "60"},
               dir / "sitl.log");
    for (int i = 0; i < 600 && !fs::is_symlink(link); ++i) std::this_thread::sleep_for(50ms);
    ASSERT_TRUE(fs::is_symlink(link)) << slurp(dir / "sitl.log");
    Child bridge({FEEDER_BRIDGE_EXE, "--bus", link, "--units", "1-3", "--poll-ms", "200", "--state",
                  (dir / "state").string(), "--dds", "--domain", std::to_string(domain), "--bus-name", name},
                 dir / "bridge.log");
    {
        feeder::dds::Participant pp(domain);
        bus::DdsRegisterClient client(pp);
        feeder::dds::Reader<feeder_UnitState> states(pp);
        ASSERT_TRUE(client.wait_for_bridges(1, 15s)) << slurp(dir / "bridge.log");
        for (int unit = 1; unit <= 3; ++unit) {
            bus::RegisterReply id;
            for (const auto until = Clock::now() + 10s; Clock::now() < until; std::this_thread::sleep_for(100ms)) {
                id = client.read_input(name, unit, p::kIdentifyAddress, p::kIdentifyWords, kCallTimeout);
                if (id.status != bus::register_status::kOffline) break;
            }
            ASSERT_TRUE(bus::ok(id)) << "unit " << unit << ": " << bus::describe(id) << slurp(dir / "bridge.log");
        }
        (void)states.take(1000);  // count from here

        constexpr auto kWindow = 4s;
        std::atomic<int> replies{0}, failures{0};
        std::vector<std::thread> callers;
        const auto end = Clock::now() + kWindow;
        for (int unit = 1; unit <= 3; ++unit)
            callers.emplace_back([&, unit] {
                while (Clock::now() < end) {
                    const bus::RegisterReply r = client.read_holding(name, unit, p::kConfigControllerAddress,
                                                                     p::kConfigControllerWords, kCallTimeout);
                    ++(bus::ok(r) ? replies : failures);
                }
            });
        std::map<int, int> polls;
        while (Clock::now() < end) {
            states.wait_for_data(100ms);
            for (const auto& st : states.take(1000))
                if (st.valid() && std::string(st.value.bus, strnlen(st.value.bus, sizeof st.value.bus)) == name &&
                    st.value.online)
                    ++polls[st.value.unit_id];
        }
        for (auto& t : callers) t.join();
        std::printf("tunnel under load: %d replies in 4 s, polls per unit %d / %d / %d\n", replies.load(), polls[1],
                    polls[2], polls[3]);
        // 4 s at 200 ms: 20 polls per unit undisturbed; UnitState is best-effort, but on loopback
        // hardly a sample is lost
        for (int unit = 1; unit <= 3; ++unit)
            EXPECT_GE(polls[unit], 15) << "unit " << unit << slurp(dir / "bridge.log");
        EXPECT_EQ(failures.load(), 0);
        // the rule guarantees one tunnelled request per poll period; the slots' idle time carries
        // many more (two 78-word reads fit beside each 66 ms slot's poll at 115200 baud)
        EXPECT_GE(replies.load(), 3 * 20) << "tunnel replies in " << kWindow.count() << " s";
    }
    const int status = bridge.stop();
    EXPECT_TRUE(status >= 0 && WIFEXITED(status) && WEXITSTATUS(status) == 0) << "feeder-bridge exit status " << status;
    sitl.stop();
    fs::remove_all(dir);
}
