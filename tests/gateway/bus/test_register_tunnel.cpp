// The register tunnel without a line: the bridge's checks against the remote blocks, its answers without the unit, the port's helpers.
#include <gtest/gtest.h>

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "feeder/bus/bridge.hpp"
#include "feeder/bus/register_port.hpp"
#include "feeder/bus/register_tunnel.hpp"
#include "feeder/proto/registers.hpp"

namespace {

namespace bus = feeder::bus;
namespace p = feeder::proto;
using namespace std::chrono_literals;

bus::RegisterRequest req(uint8_t fc, uint16_t addr, uint16_t count, int unit = 1) {
    return bus::make_register_request("line", unit, fc, addr, count);
}

// Every refusal: a reason that fits RegisterReply::reason (string<96>) and names what to change.
void expect_refused(const bus::RegisterRequest& r, const std::string& needle) {
    const std::string why = bus::check_register_request(r);
    EXPECT_FALSE(why.empty()) << "fc " << int(r.function) << " 0x" << std::hex << r.address << " x " << std::dec
                              << r.count << " was accepted";
    EXPECT_NE(why.find(needle), std::string::npos) << why;
    EXPECT_LE(why.size(), 95u) << why;
}

}  // namespace

TEST(RegisterTunnelCheck, AcceptsTheRemoteBlocksWithTheirFunctions) {
    using bus::kFcReadHolding, bus::kFcReadInput, bus::kFcWriteMultiple, bus::kFcWriteSingle;
    const std::vector<bus::RegisterRequest> ok = {
        req(kFcReadInput, p::kIdentifyAddress, p::kIdentifyWords),
        req(kFcReadInput, p::kLiveStateAddress + 2, 10),  // part of a block
        req(kFcReadHolding, p::kConfigStatusAddress, p::kConfigStatusWords),
        req(kFcReadHolding, p::kConfigControllerAddress, p::kConfigControllerWords),
        req(kFcWriteMultiple, p::kConfigCalibrationAddress, p::kConfigCalibrationWords),
        req(kFcWriteSingle, p::kConfigUnitAddress, 1),  // RW: read and write
        req(kFcReadHolding, p::kConfigUnitAddress, p::kConfigUnitWords),
        req(kFcWriteMultiple, p::kConfigCommitAddress, p::kConfigCommitWords),  // atomic: whole
        req(kFcWriteSingle, p::kUnitControlAddress, 1),
        req(kFcWriteSingle, p::kSampleControlAddress, 1),
        req(kFcWriteMultiple, p::kSampleSelectAddress, p::kSampleSelectWords),
        req(kFcReadHolding, p::kSampleStatusAddress, p::kSampleStatusWords),
    };
    for (const auto& r : ok)
        EXPECT_EQ(bus::check_register_request(r), "")
            << "fc " << int(r.function) << " 0x" << std::hex << r.address << " x " << std::dec << r.count;
}

TEST(RegisterTunnelCheck, RefusesWithAReason) {
    using bus::kFcReadHolding, bus::kFcReadInput, bus::kFcWriteMultiple, bus::kFcWriteSingle;
    // doses only through DoseCommandMsg, whatever the function
    expect_refused(req(kFcWriteMultiple, p::kDoseCommandAddress, p::kDoseCommandWords), "DoseCommandMsg");
    expect_refused(req(kFcWriteSingle, p::kDoseCommandAddress + 6, 1), "DoseCommandMsg");
    // blocks not flagged remote
    expect_refused(req(kFcReadHolding, p::kJournalEntryAddress, p::kJournalEntryWords), "journal_entry");
    expect_refused(req(kFcWriteSingle, p::kJournalSelectAddress, 1), "journal_select");
    expect_refused(req(kFcReadHolding, p::kDoseResultAddress, p::kDoseResultWords), "not remote");
    expect_refused(req(kFcWriteSingle, p::kBroadcastStopAddress, 1), "broadcast_stop");
    // the function must fit the block's table and access
    expect_refused(req(kFcReadHolding, p::kIdentifyAddress, p::kIdentifyWords), "no block of the holding");
    expect_refused(req(kFcReadInput, p::kConfigStatusAddress, 1), "no block of the input");
    expect_refused(req(kFcWriteSingle, p::kConfigStatusAddress, 1), "read-only");
    expect_refused(req(kFcReadHolding, p::kConfigCommitAddress, 2), "write-only");
    expect_refused(req(kFcReadHolding, p::kUnitControlAddress, 1), "write-only");
    // atomic blocks whole, in one function 16
    expect_refused(req(kFcWriteSingle, p::kConfigCommitAddress + 1, 1), "atomic");
    expect_refused(req(kFcWriteMultiple, p::kConfigCommitAddress, 1), "atomic");
    // one block per request, within its used registers
    expect_refused(req(kFcReadInput, p::kIdentifyAddress, p::kIdentifyWords + 1), "past the end of identify");
    expect_refused(req(kFcReadHolding, p::kConfigStatusAddress, p::kConfigStatusWords + 3), "one block");
    expect_refused(req(kFcReadInput, p::kIdentifyAddress + p::kIdentifyWords, 1), "no block");  // reserved
    // counts and functions
    expect_refused(req(kFcReadInput, p::kLiveStateAddress, 0), "count 0");
    expect_refused(req(kFcReadInput, p::kLiveStateAddress, p::kMaxReadWords + 1), "more than one request");
    expect_refused(req(kFcWriteMultiple, p::kConfigUnitAddress, p::kMaxWriteWords + 1), "more than one request");
    expect_refused(req(kFcWriteSingle, p::kConfigUnitAddress, 2), "count 1");
    expect_refused(req(5, p::kUnitControlAddress, 1), "function 5");
    expect_refused(req(8, p::kIdentifyAddress, 1), "not supported");
}

TEST(RegisterTunnelCheck, LineTimeGrowsWithTheWords) {
    const auto small = bus::register_request_time(req(bus::kFcReadInput, p::kIdentifyAddress, 1), 115200);
    const auto big = bus::register_request_time(req(bus::kFcReadHolding, p::kConfigControllerAddress, 78), 115200);
    // 8 + 7 bytes at 86.8 us, two t3.5 of 1.75 ms, 1.5 ms of latency: about 6.3 ms; 78 words 13 ms more
    EXPECT_GT(small, 5ms);
    EXPECT_LT(small, 8ms);
    const double extra_ms = std::chrono::duration<double, std::milli>(big - small).count();
    EXPECT_NEAR(extra_ms, 77 * 2 * 0.0868, 0.2);
    EXPECT_GT(bus::register_request_time(req(bus::kFcReadInput, 0, 10), 9600),
              bus::register_request_time(req(bus::kFcReadInput, 0, 10), 115200));
}

namespace {

// Records what the bridge reports; only the register replies matter here.
class ReplySink final : public bus::BridgeSink {
public:
    void on_register_reply(const bus::RegisterReply& r) override {
        std::lock_guard<std::mutex> g(mu);
        replies.push_back(r);
    }
    void on_unit_state(const bus::UnitStateMsg&) override {}
    void on_dose_progress(const bus::DoseProgressMsg&) override {}
    void on_dose_result(const bus::DoseResultMsg&) override {}
    void on_bus_health(const bus::BusHealthMsg&) override {}
    void on_event(const bus::BridgeEvent&) override {}
    std::vector<bus::RegisterReply> take() {
        std::lock_guard<std::mutex> g(mu);
        return std::exchange(replies, {});
    }
    std::mutex mu;
    std::vector<bus::RegisterReply> replies;
};

}  // namespace

// A line whose port never opens: nothing runs, so the queue fills and its bound answers busy; the
// unknown unit, another bus and a non-remote block are answered at once, each with its request id.
TEST(RegisterTunnelBridge, AnswersUnknownUnitsAndBusesAndAFullQueueAtOnce) {
    const auto dir = std::filesystem::temp_directory_path() / ("feeder-tunnel-q-" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir);
    bus::BridgeConfig cfg;
    cfg.state_dir = dir;
    bus::LineConfig line;
    line.name = "line";
    line.path = (dir / "no-such-port").string();
    line.units = {1, 2};
    line.tunnel_queue = 2;
    cfg.lines.push_back(line);
    ReplySink sink;
    {
        bus::Bridge bridge(cfg, sink);
        auto r = req(bus::kFcReadInput, p::kIdentifyAddress, p::kIdentifyWords);
        r.request_id = 10;
        EXPECT_TRUE(bridge.submit_register(r));
        r.request_id = 11;
        r.unit = 2;
        EXPECT_TRUE(bridge.submit_register(r));
        EXPECT_TRUE(sink.take().empty()) << "queued requests are answered by the line thread";
        r.request_id = 12;
        EXPECT_FALSE(bridge.submit_register(r));
        r.request_id = 13;
        r.unit = 3;
        EXPECT_FALSE(bridge.submit_register(r));
        r.request_id = 14;
        r.unit = 1;
        r.bus = "elsewhere";
        EXPECT_FALSE(bridge.submit_register(r));
        auto bad = req(bus::kFcWriteMultiple, p::kDoseCommandAddress, p::kDoseCommandWords);
        bad.request_id = 15;
        EXPECT_FALSE(bridge.submit_register(bad));
        const auto got = sink.take();
        ASSERT_EQ(got.size(), 4u);
        EXPECT_EQ(got[0].request_id, 12u);
        EXPECT_EQ(got[0].status, bus::register_status::kBusy) << bus::describe(got[0]);
        EXPECT_NE(got[0].reason.find("full"), std::string::npos);
        EXPECT_EQ(got[1].request_id, 13u);
        EXPECT_EQ(got[1].status, bus::register_status::kRefused);
        EXPECT_NE(got[1].reason.find("unit 3 is not configured"), std::string::npos) << got[1].reason;
        EXPECT_EQ(got[2].request_id, 14u);
        EXPECT_EQ(got[2].bus, "elsewhere");
        EXPECT_NE(got[2].reason.find("not served"), std::string::npos) << got[2].reason;
        EXPECT_EQ(got[3].request_id, 15u);
        EXPECT_EQ(got[3].unit, 1);
        EXPECT_NE(got[3].reason.find("DoseCommandMsg"), std::string::npos) << got[3].reason;
    }
    // the two queued requests were never sent: stopping the bridge answers them
    const auto left = sink.take();
    ASSERT_EQ(left.size(), 2u);
    EXPECT_EQ(left[0].request_id, 10u);
    EXPECT_EQ(left[1].request_id, 11u);
    EXPECT_EQ(left[1].unit, 2);
    for (const auto& r : left) EXPECT_EQ(r.status, bus::register_status::kOffline) << bus::describe(r);
    std::filesystem::remove_all(dir);
}

namespace {

// A port over a function, as a commissioning test would have one over a simulated unit.
class FakePort final : public bus::RegisterPort {
public:
    bus::RegisterReply call(const bus::RegisterRequest& r, std::chrono::milliseconds timeout) override {
        seen.push_back(r);
        last_timeout = timeout;
        bus::RegisterReply m = bus::make_register_reply(r, bus::register_status::kOk, "");
        m.count = r.count;
        return m;
    }
    std::vector<bus::RegisterRequest> seen;
    std::chrono::milliseconds last_timeout{0};
};

}  // namespace

TEST(RegisterPort, HelpersBuildTheRequestsAndRefuseAnOversizedWrite) {
    FakePort port;
    EXPECT_TRUE(bus::ok(port.read_input("b", 3, p::kIdentifyAddress, 14, 250ms)));
    EXPECT_TRUE(bus::ok(port.read_holding("b", 3, p::kConfigStatusAddress, 5, 250ms)));
    EXPECT_TRUE(bus::ok(port.write_single("b", 3, p::kSampleControlAddress, 1, 250ms)));
    EXPECT_TRUE(bus::ok(port.write_multiple("b", 3, p::kConfigCommitAddress, {0xBEEF, 0x5A01}, 250ms)));
    ASSERT_EQ(port.seen.size(), 4u);
    EXPECT_EQ(port.last_timeout, 250ms);
    EXPECT_EQ(port.seen[0].function, bus::kFcReadInput);
    EXPECT_EQ(port.seen[1].function, bus::kFcReadHolding);
    EXPECT_EQ(port.seen[1].count, 5);
    EXPECT_EQ(port.seen[2].function, bus::kFcWriteSingle);
    EXPECT_EQ(port.seen[2].words[0], 1);
    EXPECT_EQ(port.seen[3].function, bus::kFcWriteMultiple);
    EXPECT_EQ(port.seen[3].count, 2);
    EXPECT_EQ(port.seen[3].words[0], 0xBEEF);
    EXPECT_EQ(port.seen[3].words[1], 0x5A01);
    for (const auto& r : port.seen) {
        EXPECT_EQ(r.bus, "b");
        EXPECT_EQ(r.unit, 3);
        EXPECT_EQ(r.request_id, 0u) << "the port picks the id";
        EXPECT_EQ(bus::check_register_request(r), "");
    }
    // more than one request carries: refused without a call (never sent cut to 123 words)
    const auto big = port.write_multiple("b", 3, p::kConfigControllerAddress, std::vector<uint16_t>(124, 7), 250ms);
    EXPECT_EQ(big.status, bus::register_status::kRefused);
    EXPECT_EQ(port.seen.size(), 4u);
    EXPECT_EQ(bus::describe(big).rfind("refused: ", 0), 0u) << bus::describe(big);
}
