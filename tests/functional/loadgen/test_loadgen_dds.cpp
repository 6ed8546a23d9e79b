// feeder-loadgen units as the gateway sees it on DDS: identities, stamped states, each dose id run once, stop-all, the report.
#include <gtest/gtest.h>

#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <map>
#include <string>
#include <utility>

#include "../proc_support.hpp"
#include "feeder/bus/messages.hpp"
#include "feeder/dds/dds.hpp"
#include "feeder/dds/strings.hpp"
#include "feeder/dds/topic_map.hpp"
#include "feeder/loadgen/loadgen.hpp"

namespace fs = std::filesystem;
using feeder::test::Child;
using feeder::test::wait_until;
using std::chrono::seconds;

namespace {

dds_domainid_t run_domain() { return 1 + static_cast<dds_domainid_t>((getpid() * 7919u + time(nullptr)) % 200); }

std::int64_t wall_ms() {
    using namespace std::chrono;
    return duration_cast<milliseconds>(system_clock::now().time_since_epoch()).count();
}

feeder_DoseCommandMsg command(const std::string& bus, int unit, std::uint32_t id, std::int32_t target_mg) {
    feeder::bus::DoseRequest r;
    r.bus = bus;
    r.unit = unit;
    r.dose_id = id;
    r.target_mg = target_mg;
    return feeder::dds::to_dds(r);
}

}  // namespace

TEST(LoadgenDds, AnswersEachDoseOnceHonoursStopAllAndReportsWhatItWasSent) {
    setenv("CYCLONEDDS_URI", "file://" FEEDER_DDS_LOOPBACK_XML, 1);
    const fs::path dir = fs::temp_directory_path() / ("loadgen-dds-" + std::to_string(getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const dds_domainid_t domain = run_domain();
    const std::string bus = "lgtest" + std::to_string(getpid() % 100000) + "-";

    feeder::dds::Participant pp(domain);
    feeder::dds::Writer<feeder_DoseCommandMsg> cmd(pp);
    feeder::dds::Writer<feeder_StopAll> stop(pp);
    feeder::dds::Reader<feeder_UnitIdentity> ids(pp);
    feeder::dds::Reader<feeder_UnitState> states(pp);
    feeder::dds::Reader<feeder_DoseResult> results(pp);

    // 2 bridges of 3 units; a dose of 10 g takes 200 ms + 10 g / 100 g/s = 300 ms
    Child lg(
        {FEEDER_LOADGEN_EXE, "units", "--domain", std::to_string(domain), "--bridges", "2", "--units", "3",
         "--bus-prefix", bus, "--settle-ms", "200", "--flow-g-s", "100", "--report", (dir / "report.json").string()},
        dir / "loadgen.log");

    std::map<std::pair<std::string, int>, bool> seen;
    ASSERT_TRUE(wait_until(
        [&] {
            for (const auto& s : ids.take(64))
                if (s.valid() && s.value.compatible) seen[{feeder::dds::get(s.value.bus), s.value.unit_id}] = true;
            return seen.size() == 6;
        },
        seconds(15)))
        << feeder::test::slurp(dir / "loadgen.log");
    EXPECT_TRUE(seen.count({bus + "01", 3}) && seen.count({bus + "02", 1}));

    // a state sample carries its send time in mass_filtered_mg
    bool stamped = false;
    ASSERT_TRUE(wait_until(
        [&] {
            for (const auto& s : states.take(64))
                if (s.valid() && s.value.online)
                    stamped = stamped || feeder::loadgen::lag_ms(s.value.mass_filtered_mg, wall_ms()) < 60'000;
            return stamped;
        },
        seconds(10)));

    ASSERT_TRUE(cmd.wait_for_readers(2, std::chrono::milliseconds(10'000)));
    std::map<std::uint32_t, std::vector<feeder_DoseResult>> got;
    const auto collect = [&] {
        for (const auto& s : results.take(64))
            if (s.valid()) got[s.value.dose_id].push_back(s.value);
    };
    cmd.write(command(bus + "01", 2, 42, 10'000));
    cmd.write(command(bus + "02", 9, 43, 10'000));  // no such unit on that bridge
    ASSERT_TRUE(wait_until(
        [&] {
            collect();
            return got.count(42) && got.count(43);
        },
        seconds(10)));
    ASSERT_EQ(got[42].size(), 1u);
    EXPECT_EQ(got[42][0].outcome, feeder::bus::dose_outcome::kDelivered);
    EXPECT_NEAR(got[42][0].delivered_mg, 10'000, 100);
    EXPECT_GE(got[42][0].duration_ds, 2u);
    EXPECT_EQ(got[43][0].outcome, feeder::bus::dose_outcome::kRejected);

    // the same id again after its result: not run again, its result answered again
    cmd.write(command(bus + "01", 2, 42, 10'000));
    ASSERT_TRUE(wait_until(
        [&] {
            collect();
            return got[42].size() == 2;
        },
        seconds(10)));
    EXPECT_EQ(got[42][1].delivered_mg, got[42][0].delivered_mg);

    // a long dose (500 g: 5.2 s) stopped by a stop-all for every bus ends aborted
    cmd.write(command(bus + "02", 1, 44, 500'000));
    std::this_thread::sleep_for(std::chrono::milliseconds(1'000));
    feeder_StopAll s{};
    feeder::dds::put(s.reason, "test");
    s.stop_sequence = 1;
    stop.write(s);
    ASSERT_TRUE(wait_until(
        [&] {
            collect();
            return got.count(44) > 0;
        },
        seconds(10)));
    EXPECT_EQ(got[44][0].outcome, feeder::bus::dose_outcome::kAborted);
    EXPECT_LT(got[44][0].delivered_mg, 500'000);

    ASSERT_EQ(lg.stop(), 0) << feeder::test::slurp(dir / "loadgen.log");
    const auto report = nlohmann::json::parse(feeder::test::slurp(dir / "report.json"));
    const auto& t = report.at("totals");
    EXPECT_EQ(t.at("commands"), 4);
    EXPECT_EQ(t.at("doses_received"), 2);  // 42 and 44; 43 was for no unit of the bridge
    EXPECT_EQ(t.at("repeated_ids"), 1);
    EXPECT_EQ(t.at("unknown_unit"), 1);
    EXPECT_EQ(t.at("results_sent"), 4);
    EXPECT_EQ(t.at("delivered"), 1);
    EXPECT_EQ(t.at("aborted"), 1);
    EXPECT_GE(t.at("stops"), 2);  // every bridge took the stop for every bus
    EXPECT_EQ(report.at("per_bridge").size(), 2u);
    fs::remove_all(dir);
}
