// A commissioning dose through the dispatcher waits for the tray's release before the next step: the unit refuses a commit while it is busy.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "feeder/commission/register_link.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/service/commissioning.hpp"

namespace feeder::service {
namespace {

namespace p = feeder::proto;

// A unit whose live state reads `dosing` for the first `busy_reads` reads, then `ready`.
class ReleasingUnit final : public commission::Registers {
public:
    explicit ReleasingUnit(int busy_reads) : busy_reads_(busy_reads) {}
    void read(uint8_t, uint16_t address, uint16_t count, uint16_t* out) override {
        for (uint16_t i = 0; i < count; ++i) out[i] = 0;
        const uint16_t first = p::kBlocks[p::kBlockLiveState].first;
        if (address == first && count > p::kRegDoseState - first) {
            const bool busy = reads_++ < busy_reads_;
            out[p::kRegMode - first] = busy ? p::unit_mode::kDosing : p::unit_mode::kReady;
            out[p::kRegDoseState - first] = busy ? p::dose_state::kRelease : p::dose_state::kIdle;
        }
    }
    void write(uint16_t, uint16_t, const uint16_t*) override {}
    int reads() const { return reads_; }

private:
    int busy_reads_;
    int reads_ = 0;
};

struct Clock {
    double waited_s = 0;
    commission::LinkHooks hooks() {
        commission::LinkHooks h;
        h.now_s = [this] { return waited_s; };
        h.wait_s = [this](double s) { waited_s += s; };
        return h;
    }
};

TEST(CommissioningRelease, WaitsUntilTheTrayIsBack) {
    ReleasingUnit unit(5);
    Clock clock;
    commission::RegisterLink link(unit, clock.hooks());
    int meanwhile = 0;
    EXPECT_TRUE(wait_until_released(link, [&] { ++meanwhile; }));
    EXPECT_EQ(unit.reads(), 6);  // five busy reads, then the idle one
    EXPECT_EQ(meanwhile, 5);     // the samples keep being pulled meanwhile
    EXPECT_NEAR(clock.waited_s, 1.0, 1e-9);
}

TEST(CommissioningRelease, AnIdleUnitIsNotWaitedFor) {
    ReleasingUnit unit(0);
    Clock clock;
    commission::RegisterLink link(unit, clock.hooks());
    EXPECT_TRUE(wait_until_released(link, nullptr));
    EXPECT_EQ(unit.reads(), 1);
    EXPECT_EQ(clock.waited_s, 0.0);
}

TEST(CommissioningRelease, TheWaitIsBounded) {
    ReleasingUnit unit(1000000);
    Clock clock;
    commission::RegisterLink link(unit, clock.hooks());
    EXPECT_FALSE(wait_until_released(link, nullptr, 2.0));
    EXPECT_NEAR(clock.waited_s, 2.0, 0.21);
}

}  // namespace
}  // namespace feeder::service
