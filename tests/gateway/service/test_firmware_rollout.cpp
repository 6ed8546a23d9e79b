// The firmware client (push_image) against a host unit's real bootloader behind a RegisterPort that loses frames, and the image check's refusals.
#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <vector>

#include "feeder/api/service.hpp"
#include "feeder/board/host_board.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/service/firmware_rollout.hpp"

namespace feeder::service {
namespace {

using namespace std::chrono_literals;
namespace p = feeder::proto;

constexpr uint8_t kAddr = 5;
constexpr uint32_t kCharUs = 96;

// The tunnel as far as the unit: each request framed as RTU, through the unit's own main loop, the answer parsed
// back. drop_every > 0 loses every n-th block write's answer after the unit took it, or the request itself
// (alternately), as a line and a bridge would.
class HostPort final : public bus::RegisterPort {
public:
    board::HostUnit unit{0x5105u, board::HostUnit::Blank{kAddr}};
    int drop_every = 0;
    int block_writes = 0, dropped = 0;
    std::vector<std::uint16_t> block_numbers;  // every block write the unit received

    bus::RegisterReply call(const bus::RegisterRequest& r, std::chrono::milliseconds) override {
        std::vector<uint8_t> f{static_cast<uint8_t>(r.unit), r.function};
        const auto put16 = [&](uint16_t v) {
            f.push_back(static_cast<uint8_t>(v >> 8));
            f.push_back(static_cast<uint8_t>(v & 0xFF));
        };
        put16(r.address);
        if (r.function == bus::kFcWriteSingle) {
            put16(r.words[0]);
        } else {
            put16(r.count);
            if (r.function == bus::kFcWriteMultiple) {
                f.push_back(static_cast<uint8_t>(2 * r.count));
                for (uint16_t i = 0; i < r.count; ++i) put16(r.words[i]);
            }
        }
        const bool block = r.function == bus::kFcWriteMultiple && r.address == p::kRegUpkNumber;
        bool lose_request = false, lose_answer = false;
        if (block) {
            ++block_writes;
            if (drop_every > 0 && block_writes % drop_every == 0) {
                ++dropped;
                (dropped % 2 == 0 ? lose_request : lose_answer) = true;
            }
        }
        bus::RegisterReply out = bus::make_register_reply(r, bus::register_status::kTimeout, "lost");
        if (lose_request) return out;
        if (block) block_numbers.push_back(r.words[0]);
        const uint16_t c = modbus_crc16(f.data(), f.size());
        f.push_back(static_cast<uint8_t>(c & 0xFF));
        f.push_back(static_cast<uint8_t>(c >> 8));
        now_ += 5000;
        unit.tick({}, now_);
        now_ += static_cast<uint32_t>(f.size()) * kCharUs;
        unit.receive(f.data(), f.size(), now_, kCharUs);
        unit.poll(now_);
        now_ += 2000;
        std::vector<uint8_t> a = unit.poll(now_);
        for (int i = 0; i < 4 && !unit.in_application() && a.empty(); ++i) a = unit.poll(now_ += 2000);
        if (lose_answer || a.size() < 5) return out;
        if (a[1] & 0x80) {
            out.status = bus::register_status::kException;
            out.exception_code = a[2];
            return out;
        }
        out.status = bus::register_status::kOk;
        out.reason.clear();
        out.count = r.count;
        if (r.function == bus::kFcReadHolding || r.function == bus::kFcReadInput)
            for (uint16_t i = 0; i < r.count; ++i)
                out.words[i] = static_cast<uint16_t>(a[3 + 2 * i] << 8 | a[4 + 2 * i]);
        return out;
    }
    void settle() {
        for (int i = 0; i < 3; ++i) unit.tick({}, now_ += 100000);
    }

private:
    uint32_t now_ = 1000000;
};

FirmwareImage image(uint8_t minor, uint32_t body = 3000) {
    const auto b = board::make_host_image({0, minor, 0, 0}, body, 21);
    return check_firmware_image(std::string(b.begin(), b.end()));
}

PushOptions quick() {
    PushOptions o;
    o.link_patience = 2s;
    o.reset_wait = 2s;
    return o;
}

TEST(FirmwareClient, PushesAnImageAndVerifiesTheVersionFromIdentify) {
    HostPort port;
    port.settle();
    const FirmwareImage img = image(5);
    std::vector<std::string> steps;
    const PushResult r = push_image(
        port, "line-a", kAddr, img, quick(),
        [&](const PushProgress& pr) {
            if (steps.empty() || steps.back() != pr.step) steps.push_back(pr.step);
        },
        [] { return false; });
    ASSERT_EQ(r.outcome, PushResult::Outcome::kUpdated) << r.error;
    EXPECT_EQ(r.version_after, "0.5.0");
    EXPECT_EQ(r.resumed_from, 0);
    EXPECT_EQ(r.blocks_sent, img.blocks());
    EXPECT_EQ(steps, (std::vector<std::string>{"enter_update", "transfer", "commit", "verify"}));
    EXPECT_TRUE(port.unit.in_application());
    EXPECT_EQ(port.unit.running_image().fw_minor, 5);
}

TEST(FirmwareClient, LostFramesResumeFromTheUnitsNextBlockInOrder) {
    HostPort port;
    port.settle();
    port.drop_every = 7;  // a lost request or a lost answer every seventh block
    const FirmwareImage img = image(6, 5000);
    const PushResult r = push_image(
        port, "line-a", kAddr, img, quick(), [](const PushProgress&) {}, [] { return false; });
    ASSERT_EQ(r.outcome, PushResult::Outcome::kUpdated) << r.error;
    EXPECT_GT(port.dropped, 8);
    EXPECT_GE(r.retries, static_cast<uint32_t>(port.dropped));
    // never a block ahead of the one the unit expects: after each loss the client went on from ups_next_block
    uint16_t expected = 0;
    for (uint16_t k : port.block_numbers) {
        EXPECT_LE(k, expected) << "a block sent ahead of the unit";
        if (k == expected) ++expected;
    }
    EXPECT_EQ(expected, img.blocks());
}

TEST(FirmwareClient, AGatewayRestartResumesWhereTheUnitStands) {
    HostPort port;
    port.settle();
    const FirmwareImage img = image(7, 6000);
    int seen = 0;
    // the first run stops (a gateway going away) after 40 blocks
    PushResult r = push_image(
        port, "line-a", kAddr, img, quick(), [&](const PushProgress& pr) { seen = pr.next_block; },
        [&] { return seen >= 40; });
    ASSERT_EQ(r.outcome, PushResult::Outcome::kCancelled) << r.error;
    ASSERT_TRUE(port.unit.in_update_mode());
    // the next run: the same begin keeps the unit's progress
    r = push_image(
        port, "line-a", kAddr, img, quick(), [](const PushProgress&) {}, [] { return false; });
    ASSERT_EQ(r.outcome, PushResult::Outcome::kUpdated) << r.error;
    EXPECT_EQ(r.resumed_from, 48) << "the unit kept its RAM progress: the first block not yet taken";
    EXPECT_EQ(r.blocks_sent, img.blocks() - 48u);
}

// A unit is updated more than once in its life: a second image after a completed update goes over whole, and a power
// cut in the middle of it resumes at the first page not in flash.
TEST(FirmwareClient, ASecondUpdateAfterACompletedOneGoesOverAndSurvivesAPowerCut) {
    HostPort port;
    port.settle();
    const FirmwareImage first = image(7, 6000), second = image(8, 6000);
    PushResult r = push_image(
        port, "line-a", kAddr, first, quick(), [](const PushProgress&) {}, [] { return false; });
    ASSERT_EQ(r.outcome, PushResult::Outcome::kUpdated) << r.error;
    ASSERT_EQ(r.version_after, "0.7.0");
    // the two images differ only in the header's version: a CRC-32 over the whole image cannot tell them apart
    ASSERT_EQ(first.image_crc32, second.image_crc32);
    // the roll-out's first attempt of an image: a fresh transfer
    PushOptions fresh = quick();
    fresh.may_resume = false;
    int seen = 0;
    r = push_image(
        port, "line-a", kAddr, second, fresh, [&](const PushProgress& pr) { seen = pr.next_block; },
        [&] { return seen >= 40; });
    ASSERT_EQ(r.outcome, PushResult::Outcome::kCancelled) << r.error << " (resumed from " << r.resumed_from << ")";
    EXPECT_EQ(r.resumed_from, 0) << "another image: its transfer starts at block 0";
    port.unit.power_down();
    port.unit.power_up();
    port.settle();
    r = push_image(
        port, "line-a", kAddr, second, quick(), [](const PushProgress&) {}, [] { return false; });
    ASSERT_EQ(r.outcome, PushResult::Outcome::kUpdated) << r.error;
    EXPECT_EQ(r.resumed_from, 48 - 48 % 16);
    EXPECT_EQ(r.version_after, "0.8.0");
}

TEST(FirmwareImageCheck, EveryRefusalSaysWhatIsWrong) {
    const auto good = board::make_host_image({0, 3, 0, 0}, 2000, 9);
    const auto refused = [](std::vector<uint8_t> b) -> std::pair<int, std::string> {
        try {
            check_firmware_image(std::string(b.begin(), b.end()));
        } catch (const api::ApiError& e) {
            return {e.status(), e.detail()};
        }
        return {0, ""};
    };
    EXPECT_EQ(refused(good).first, 0);
    EXPECT_EQ(check_firmware_image(std::string(good.begin(), good.end())).id,
              check_firmware_image(std::string(good.begin(), good.end())).id)
        << "the same bytes, the same id";
    auto b = good;
    b[0] = 'X';
    EXPECT_NE(refused(b).second.find("FDAP"), std::string::npos);
    b = good;
    b[20] ^= 1;  // the schema hash field: the header CRC no longer matches
    EXPECT_NE(refused(b).second.find("header's CRC-32"), std::string::npos);
    b = good;
    b.back() ^= 1;
    EXPECT_NE(refused(b).second.find("body's CRC-32"), std::string::npos);
    b = good;
    b.resize(b.size() - 10);
    EXPECT_NE(refused(b).second.find("upload the whole file"), std::string::npos);
    EXPECT_NE(refused(std::vector<uint8_t>(100, 0xFF)).second.find("264"), std::string::npos);
    const auto other = refused(board::make_host_image({0, 3, 0, 0}, 2000, 9, 0x12345678u));
    EXPECT_EQ(other.first, 422);
    EXPECT_NE(other.second.find("0x12345678"), std::string::npos);
    EXPECT_NE(refused(board::make_host_image({0, 0, 0, 0}, 2000, 9)).second.find("0.0.0"), std::string::npos);
}

}  // namespace
}  // namespace feeder::service
