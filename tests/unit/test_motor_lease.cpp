// The motor dead-man's rule (board::MotorLease, used by the chip's and the QEMU board's tick interrupts): a drive holds the motor for two periods.
#include <gtest/gtest.h>

#include "feeder/board/motor_lease.hpp"

namespace {

using feeder::board::MotorLease;

TEST(MotorLease, NothingHeldBeforeTheFirstDrive) {
    MotorLease l;
    EXPECT_TRUE(l.spend());
}

TEST(MotorLease, ALoopThatDrivesEveryPeriodKeepsTheMotor) {
    MotorLease l;
    for (int tick = 0; tick < 1000; ++tick) {
        l.renew();               // the control tick drives just after the timer edge...
        ASSERT_FALSE(l.spend())  // ...and the next edge finds the lease alive
            << "tick " << tick;
    }
}

TEST(MotorLease, ALoopThatStopsLosesTheMotorAtTheSecondPeriodAndForGood) {
    MotorLease l;
    l.renew();
    EXPECT_FALSE(l.spend());  // one period without a drive: a late loop, not yet a hung one
    EXPECT_TRUE(l.spend());   // the second: cut
    for (int i = 0; i < 10; ++i) EXPECT_TRUE(l.spend());
    l.renew();  // the loop came back: its next drive holds the motor again
    EXPECT_FALSE(l.spend());
}

}  // namespace
