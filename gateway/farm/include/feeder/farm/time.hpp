// Calendar dates, farm-local wall-clock times and UTC instants as plain values (no time zone database here).
//
// The farm library only checks the shape of a time zone name; turning a farm-local date and time into UTC
// needs the zone's offset for that day, which the caller (the service, with the tz database) supplies as
// `utc_offset_min`. Keeping the database out makes the model and the planner pure and testable.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace feeder::farm {

// A civil (proleptic Gregorian) date, "YYYY-MM-DD".
struct Date {
    int year = 1970;
    int month = 1;  // 1..12
    int day = 1;    // 1..31
};
bool operator==(const Date& a, const Date& b);
bool operator!=(const Date& a, const Date& b);
bool operator<(const Date& a, const Date& b);

// Strict "YYYY-MM-DD" of a day that exists (2025-02-29 is refused).
std::optional<Date> parse_date(const std::string& s);
std::string to_string(const Date& d);
// Days since 1970-01-01 (negative before), and back.
std::int64_t days_from_civil(const Date& d);
Date civil_from_days(std::int64_t days);
// b - a in days.
std::int64_t days_between(const Date& a, const Date& b);

// A farm-local wall-clock time of day, "HH:MM", 00:00..23:59.
struct LocalTime {
    int minutes = 0;  // since local midnight
};
bool operator==(const LocalTime& a, const LocalTime& b);
bool operator!=(const LocalTime& a, const LocalTime& b);
bool operator<(const LocalTime& a, const LocalTime& b);
std::optional<LocalTime> parse_local_time(const std::string& s);
std::string to_string(const LocalTime& t);

// An instant, whole seconds since the Unix epoch (UTC). Doses and meals are minutes apart, so seconds suffice.
struct UtcTime {
    std::int64_t unix_s = 0;
};
bool operator==(const UtcTime& a, const UtcTime& b);
bool operator!=(const UtcTime& a, const UtcTime& b);
bool operator<(const UtcTime& a, const UtcTime& b);
bool operator<=(const UtcTime& a, const UtcTime& b);
inline UtcTime operator+(UtcTime t, std::int64_t seconds) { return UtcTime{t.unix_s + seconds}; }
// to - from, in hours.
double hours_between(const UtcTime& from, const UtcTime& to);

// RFC 3339 with seconds and a zone: "2026-03-01T05:30:00Z", "2026-03-01T12:30:00+07:00", fractions ignored.
std::optional<UtcTime> parse_rfc3339(const std::string& s);
// Always UTC with "Z": "2026-03-01T05:30:00Z".
std::string to_rfc3339(const UtcTime& t);

// The instant of a farm-local date and time, given the zone's UTC offset on that day (+420 for UTC+7).
UtcTime local_to_utc(const Date& d, const LocalTime& t, int utc_offset_min);
// The farm-local date of an instant.
Date local_date_of(const UtcTime& t, int utc_offset_min);

}  // namespace feeder::farm
