// Meal times across time zones, daylight-saving changes, downtime and clock jumps.
#include <gtest/gtest.h>

#include "feeder/service/meal_calendar.hpp"

using namespace feeder::service;

namespace {
std::vector<MealTime> meals_06_22() { return {{"a", "m1", 6 * 60}, {"a", "m4", 22 * 60}}; }
}  // namespace

TEST(MealCalendar, UnknownZoneIsRefusedByName) {
    try {
        MealCalendar c("Mars/Olympus_Mons");
        FAIL();
    } catch (const std::invalid_argument& e) {
        EXPECT_NE(std::string(e.what()).find("Mars/Olympus_Mons"), std::string::npos);
    }
}

TEST(MealCalendar, FixedOffsetZone) {
    MealCalendar c("Asia/Ho_Chi_Minh");  // UTC+7, no DST
    // 06:00 local on 2026-12-13 = 23:00 UTC on the 12th
    EXPECT_EQ(format_utc(c.to_utc("2026-12-13", 6 * 60)), "2026-12-12T23:00:00.000Z");
    EXPECT_EQ(c.local_date(parse_utc("2026-12-12T23:30:00Z")), "2026-12-13");
    EXPECT_EQ(c.utc_offset_min(parse_utc("2026-12-12T23:30:00Z")), 7 * 60);
    const auto occ = c.occurrences(meals_06_22(), parse_utc("2026-12-12T00:00:00Z"), parse_utc("2026-12-13T00:00:00Z"));
    // in that UTC day: 22:00 local of the 12th (15:00Z) and 06:00 local of the 13th (23:00Z)
    ASSERT_EQ(occ.size(), 2u);
    EXPECT_EQ(occ[0].meal, "m4");
    EXPECT_EQ(occ[0].local_date, "2026-12-12");
    EXPECT_EQ(occ[1].meal, "m1");
    EXPECT_EQ(occ[1].local_date, "2026-12-13");
}

TEST(MealCalendar, IntervalIsOpenBelowClosedAbove) {
    MealCalendar c("UTC");
    const TimeMs t = parse_utc("2026-06-01T06:00:00Z");
    EXPECT_EQ(c.occurrences(meals_06_22(), t - 1, t).size(), 1u);
    EXPECT_EQ(c.occurrences(meals_06_22(), t, t + 1000).size(), 0u);  // already handled at t
}

TEST(MealCalendar, SpringForwardFiresAtTheTransitionOnce) {
    MealCalendar c("Europe/Berlin");  // 2026-03-29 02:00 -> 03:00
    std::vector<MealTime> m{{"a", "night", 2 * 60 + 30}};
    const auto occ = c.occurrences(m, parse_utc("2026-03-28T12:00:00Z"), parse_utc("2026-03-29T12:00:00Z"));
    ASSERT_EQ(occ.size(), 1u);
    EXPECT_EQ(format_utc(occ[0].scheduled_ms), "2026-03-29T01:00:00.000Z");  // 03:00 CEST
}

TEST(MealCalendar, FallBackFiresOnceAtTheFirst) {
    MealCalendar c("Europe/Berlin");  // 2026-10-25 03:00 CEST -> 02:00 CET: 02:30 happens twice
    std::vector<MealTime> m{{"a", "night", 2 * 60 + 30}};
    const auto occ = c.occurrences(m, parse_utc("2026-10-24T12:00:00Z"), parse_utc("2026-10-25T12:00:00Z"));
    ASSERT_EQ(occ.size(), 1u);
    EXPECT_EQ(format_utc(occ[0].scheduled_ms), "2026-10-25T00:30:00.000Z");  // 02:30 CEST
}

TEST(MealCalendar, DayLengthFollowsTheZoneNotTwentyFourHours) {
    MealCalendar c("America/New_York");  // 2026-03-08 spring forward
    std::vector<MealTime> m{{"a", "morning", 6 * 60}};
    const TimeMs d1 = c.to_utc("2026-03-07", 6 * 60);
    const TimeMs d2 = c.to_utc("2026-03-08", 6 * 60);
    EXPECT_EQ(d2 - d1, 23LL * 3600 * 1000);
}

TEST(MissedMeals, OnTimeFiresLateIsSkippedOrCaughtUp) {
    MealSlot s{"a", "m1", "2026-12-13", 360, parse_utc("2026-12-13T06:00:00Z")};
    MissedMealPolicy skip;
    auto d = decide_due({s}, s.scheduled_ms + 30'000, skip);
    EXPECT_TRUE(d[0].fire);
    EXPECT_TRUE(d[0].reason.empty());
    d = decide_due({s}, s.scheduled_ms + 40 * 60'000, skip);
    EXPECT_FALSE(d[0].fire);
    EXPECT_NE(d[0].reason.find("policy skip"), std::string::npos);
    MissedMealPolicy catch_up{true, 60 * 60'000};
    d = decide_due({s}, s.scheduled_ms + 40 * 60'000, catch_up);
    EXPECT_TRUE(d[0].fire);
    EXPECT_NE(d[0].reason.find("40 min late"), std::string::npos);
    d = decide_due({s}, s.scheduled_ms + 61 * 60'000, catch_up);
    EXPECT_FALSE(d[0].fire);
}

// Issue 16 (a): a meal that fell due while the gateway ran, found late by a starved tick, is fed within its
// window whatever the missed-meal policy; one due before the start (downtime) follows the policy still.
TEST(MissedMeals, ALateTickFeedsAMealDueWhileRunningWithinItsWindow) {
    MealSlot s{"a", "m1", "2026-12-13", 360, parse_utc("2026-12-13T06:00:00Z")};
    MissedMealPolicy skip;
    skip.running_since_ms = s.scheduled_ms - 60'000;
    skip.late_tick_window_ms = 60 * 60'000;
    auto d = decide_due({s}, s.scheduled_ms + 40 * 60'000, skip);
    EXPECT_TRUE(d[0].fire);
    EXPECT_NE(d[0].reason.find("40 min late: the scheduler ran late"), std::string::npos) << d[0].reason;
    d = decide_due({s}, s.scheduled_ms + 61 * 60'000, skip);
    EXPECT_FALSE(d[0].fire) << "past its window";
    skip.running_since_ms = s.scheduled_ms + 1;  // started after the meal's time: it was missed while down
    d = decide_due({s}, s.scheduled_ms + 40 * 60'000, skip);
    EXPECT_FALSE(d[0].fire);
    EXPECT_NE(d[0].reason.find("policy skip"), std::string::npos);
}

TEST(TimeText, ParseAndFormat) {
    EXPECT_EQ(parse_hh_mm("06:00"), 360);
    EXPECT_EQ(parse_hh_mm("23:59"), 1439);
    EXPECT_EQ(parse_hh_mm("24:00"), -1);
    EXPECT_EQ(parse_hh_mm("6:00"), -1);
    EXPECT_EQ(format_hh_mm(1439), "23:59");
    EXPECT_EQ(parse_utc("2026-12-13T06:00:00+07:00"), parse_utc("2026-12-12T23:00:00Z"));
    EXPECT_EQ(parse_utc("2026-12-13"), parse_utc("2026-12-13T00:00:00Z"));
    EXPECT_EQ(parse_utc("yesterday"), -1);
    EXPECT_EQ(parse_utc("2026-12-13T06:00:00Zjunk"), -1);
    EXPECT_EQ(format_utc(parse_utc("2026-12-13T06:00:00.250Z")), "2026-12-13T06:00:00.250Z");
}
