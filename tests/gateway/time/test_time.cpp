// The time module: strict dates and meal times, RFC 3339 instants, and the farm zone's local-to-UTC rule.
#include <gtest/gtest.h>

#include <stdexcept>

#include "feeder/time/time.hpp"

namespace feeder::time {
namespace {

TEST(Time, DatesAreStrict) {
    ASSERT_TRUE(parse_date("2024-02-29"));  // leap year
    EXPECT_FALSE(parse_date("2025-02-29"));
    EXPECT_FALSE(parse_date("2026-13-01"));
    EXPECT_FALSE(parse_date("2026-3-01"));
    EXPECT_FALSE(parse_date("2026-03-01 "));
    EXPECT_EQ(to_string(*parse_date("2026-03-01")), "2026-03-01");
}

TEST(Time, DayArithmetic) {
    EXPECT_EQ(days_from_civil({1970, 1, 1}), 0);
    EXPECT_EQ(days_between(*parse_date("2026-02-27"), *parse_date("2026-03-02")), 3);  // 28 days in Feb 2026
    EXPECT_EQ(civil_from_days(days_from_civil({2000, 2, 29})), (Date{2000, 2, 29}));
}

TEST(Time, LocalTimes) {
    ASSERT_TRUE(parse_local_time("23:59"));
    EXPECT_EQ(parse_local_time("11:30")->minutes, 11 * 60 + 30);
    EXPECT_FALSE(parse_local_time("25:00"));
    EXPECT_FALSE(parse_local_time("12:60"));
    EXPECT_FALSE(parse_local_time("7:00"));
    EXPECT_EQ(to_string(LocalTime{6 * 60}), "06:00");
}

TEST(Time, Rfc3339WithZones) {
    auto z = parse_rfc3339("2026-03-01T05:30:00Z");
    auto plus7 = parse_rfc3339("2026-03-01T12:30:00+07:00");
    ASSERT_TRUE(z && plus7);
    EXPECT_EQ(*z, *plus7);
    EXPECT_EQ(to_rfc3339(*z), "2026-03-01T05:30:00Z");
    EXPECT_TRUE(parse_rfc3339("2026-03-01T05:30:00.250Z"));
    EXPECT_FALSE(parse_rfc3339("2026-03-01T05:30:00"));  // no zone: ambiguous
    EXPECT_FALSE(parse_rfc3339("2026-03-01 05:30:00Z"));
}

TEST(Time, LocalToUtc) {
    // 06:00 in Ho Chi Minh City (UTC+7) on 1 March is 23:00 UTC on 28 February.
    const Zone hcm("Asia/Ho_Chi_Minh");
    const UtcTime t = hcm.to_utc({2026, 3, 1}, LocalTime{6 * 60});
    EXPECT_EQ(to_rfc3339(t), "2026-02-28T23:00:00Z");
    EXPECT_EQ(hcm.local_date(t), (Date{2026, 3, 1}));
    EXPECT_EQ(Zone().local_date(t), (Date{2026, 2, 28}));
    EXPECT_EQ(hcm.utc_offset_min(t), 420);
    EXPECT_DOUBLE_EQ(hours_between(t, t + 5400), 1.5);
}

TEST(Time, Rfc3339Forms) {
    // one parser for the API and the planner: both cases of 't'/'z', +hhmm, fractions kept to the millisecond
    EXPECT_EQ(parse_utc_ms("2026-12-13t06:00:00z"), parse_utc_ms("2026-12-13T06:00:00Z"));
    EXPECT_EQ(parse_utc_ms("2026-12-13T06:00:00+0700"), parse_utc_ms("2026-12-12T23:00:00Z"));
    EXPECT_EQ(*parse_utc_ms("1970-01-01T00:00:00.250Z"), 250);
    EXPECT_EQ(*parse_utc_ms("1970-01-01T00:00:00.2509999Z"), 250);  // toward the past
    EXPECT_EQ(parse_rfc3339("1970-01-01T00:00:00.999Z")->unix_s, 0);
    EXPECT_FALSE(parse_utc_ms("2026-12-13"));
    EXPECT_FALSE(parse_utc_ms("2026-12-13T06:00:00Zjunk"));
    EXPECT_FALSE(parse_utc_ms("yesterday"));
    EXPECT_EQ(format_utc_ms(*parse_utc_ms("2026-12-13T06:00:00.250Z")), "2026-12-13T06:00:00.250Z");
    EXPECT_EQ(format_utc_ms(-1), "1969-12-31T23:59:59.999Z");
    EXPECT_EQ(utc_of_ms(-1).unix_s, -1);
    EXPECT_EQ(ms_of(UtcTime{2}), 2000);
}

TEST(Time, UnknownZoneIsRefusedByName) {
    try {
        Zone z("Mars/Olympus_Mons");
        FAIL();
    } catch (const std::invalid_argument& e) {
        EXPECT_NE(std::string(e.what()).find("Mars/Olympus_Mons"), std::string::npos);
    }
}

// Mexico City kept DST until 2022: 2022-04-03 02:00 CST -> 03:00 CDT, 2022-10-30 02:00 CDT -> 01:00 CST.
TEST(Time, SpringForwardGapMovesToTheTransition) {
    const Zone mx("America/Mexico_City");
    const Date day{2022, 4, 3};
    EXPECT_EQ(to_rfc3339(mx.to_utc(day, LocalTime{1 * 60 + 59})), "2022-04-03T07:59:00Z");  // CST, UTC-6
    // 02:00..02:59 do not exist: the first valid instant after is 03:00 CDT
    EXPECT_EQ(to_rfc3339(mx.to_utc(day, LocalTime{2 * 60})), "2022-04-03T08:00:00Z");
    EXPECT_EQ(to_rfc3339(mx.to_utc(day, LocalTime{2 * 60 + 30})), "2022-04-03T08:00:00Z");
    EXPECT_EQ(to_rfc3339(mx.to_utc(day, LocalTime{3 * 60})), "2022-04-03T08:00:00Z");
    EXPECT_EQ(to_rfc3339(mx.to_utc(day, LocalTime{6 * 60})), "2022-04-03T11:00:00Z");  // CDT, UTC-5
}

TEST(Time, FallBackOverlapTakesTheFirstOccurrence) {
    const Zone mx("America/Mexico_City");
    const Date day{2022, 10, 30};
    // 01:30 happens at 06:30Z (CDT) and again at 07:30Z (CST): the first
    EXPECT_EQ(to_rfc3339(mx.to_utc(day, LocalTime{1 * 60 + 30})), "2022-10-30T06:30:00Z");
    EXPECT_EQ(to_rfc3339(mx.to_utc(day, LocalTime{2 * 60})), "2022-10-30T08:00:00Z");  // CST
    EXPECT_EQ(mx.local_date(*parse_rfc3339("2022-10-30T07:30:00Z")), day);
    EXPECT_EQ(mx.utc_offset_min(*parse_rfc3339("2022-10-30T06:30:00Z")), -300);
    EXPECT_EQ(mx.utc_offset_min(*parse_rfc3339("2022-10-30T07:30:00Z")), -360);
}

}  // namespace
}  // namespace feeder::time
