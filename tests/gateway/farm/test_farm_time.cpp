// Dates, local meal times and RFC 3339 instants: strict parsing and the local-to-UTC arithmetic.
#include <gtest/gtest.h>

#include "feeder/farm/time.hpp"

namespace feeder::farm {
namespace {

TEST(FarmTime, DatesAreStrict) {
    ASSERT_TRUE(parse_date("2024-02-29"));  // leap year
    EXPECT_FALSE(parse_date("2025-02-29"));
    EXPECT_FALSE(parse_date("2026-13-01"));
    EXPECT_FALSE(parse_date("2026-3-01"));
    EXPECT_FALSE(parse_date("2026-03-01 "));
    EXPECT_EQ(to_string(*parse_date("2026-03-01")), "2026-03-01");
}

TEST(FarmTime, DayArithmetic) {
    EXPECT_EQ(days_from_civil({1970, 1, 1}), 0);
    EXPECT_EQ(days_between(*parse_date("2026-02-27"), *parse_date("2026-03-02")), 3);  // 28 days in Feb 2026
    EXPECT_EQ(civil_from_days(days_from_civil({2000, 2, 29})), (Date{2000, 2, 29}));
}

TEST(FarmTime, LocalTimes) {
    ASSERT_TRUE(parse_local_time("23:59"));
    EXPECT_EQ(parse_local_time("11:30")->minutes, 11 * 60 + 30);
    EXPECT_FALSE(parse_local_time("25:00"));
    EXPECT_FALSE(parse_local_time("12:60"));
    EXPECT_FALSE(parse_local_time("7:00"));
    EXPECT_EQ(to_string(LocalTime{6 * 60}), "06:00");
}

TEST(FarmTime, Rfc3339WithZones) {
    auto z = parse_rfc3339("2026-03-01T05:30:00Z");
    auto plus7 = parse_rfc3339("2026-03-01T12:30:00+07:00");
    ASSERT_TRUE(z && plus7);
    EXPECT_EQ(*z, *plus7);
    EXPECT_EQ(to_rfc3339(*z), "2026-03-01T05:30:00Z");
    EXPECT_TRUE(parse_rfc3339("2026-03-01T05:30:00.250Z"));
    EXPECT_FALSE(parse_rfc3339("2026-03-01T05:30:00"));  // no zone: ambiguous
    EXPECT_FALSE(parse_rfc3339("2026-03-01 05:30:00Z"));
}

TEST(FarmTime, LocalToUtc) {
    // 06:00 in Ho Chi Minh City (UTC+7) on 1 March is 23:00 UTC on 28 February.
    const UtcTime t = local_to_utc({2026, 3, 1}, LocalTime{6 * 60}, 420);
    EXPECT_EQ(to_rfc3339(t), "2026-02-28T23:00:00Z");
    EXPECT_EQ(local_date_of(t, 420), (Date{2026, 3, 1}));
    EXPECT_EQ(local_date_of(t, 0), (Date{2026, 2, 28}));
    EXPECT_DOUBLE_EQ(hours_between(t, t + 5400), 1.5);
}

}  // namespace
}  // namespace feeder::farm
