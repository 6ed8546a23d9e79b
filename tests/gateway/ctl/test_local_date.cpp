// Farm-local dates from the system tz database (plan's default --date).
#include <gtest/gtest.h>

#include <cstdlib>

#include "feeder/ctl/local_date.hpp"

using namespace feeder::ctl;

TEST(CtlLocalDate, DateInTheFarmsZoneNotTheMachines) {
    const std::time_t t = 1797117600;  // 2026-12-12T23:20:00Z
    EXPECT_EQ(local_date("Asia/Ho_Chi_Minh", t), "2026-12-13");
    EXPECT_EQ(local_date("America/Guayaquil", t), "2026-12-12");
    EXPECT_EQ(local_date("UTC", t), "2026-12-12");
}

TEST(CtlLocalDate, UnknownOrUnsafeZonesAreRefusedNotTakenAsUtc) {
    EXPECT_EQ(local_date("Mars/Olympus_Mons", 0), std::nullopt);
    EXPECT_EQ(local_date("", 0), std::nullopt);
    EXPECT_EQ(local_date("/etc/passwd", 0), std::nullopt);
    EXPECT_EQ(local_date("../../etc/localtime", 0), std::nullopt);
    EXPECT_EQ(local_date("UTC-7", 0), std::nullopt);  // a POSIX rule, not a zone name
}

TEST(CtlLocalDate, TzOfTheProcessIsRestored) {
    ::setenv("TZ", "Europe/Paris", 1);
    (void)local_date("Asia/Ho_Chi_Minh", 0);
    ASSERT_NE(std::getenv("TZ"), nullptr);
    EXPECT_STREQ(std::getenv("TZ"), "Europe/Paris");
    ::unsetenv("TZ");
    (void)local_date("Asia/Ho_Chi_Minh", 0);
    EXPECT_EQ(std::getenv("TZ"), nullptr);
}
