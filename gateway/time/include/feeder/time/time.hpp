// The gateway's time vocabulary: civil dates, farm-local times of day, UTC instants, their text forms, and the farm zone.
//
// One module so the planner (meal instants in a plan), the scheduler (when a meal fires) and the store (record
// times) cannot disagree: the local-to-UTC mapping goes through the tz database (Howard Hinnant's date/tz on the
// OS's /usr/share/zoneinfo) for the date in question, never through one UTC offset applied to a whole day.
//
// Local date and time -> instant (Zone::to_utc), the rule every caller gets:
//   - a local time that does not exist that day (spring forward, 02:30 when 02:00 -> 03:00) maps to the
//     transition, the first valid instant after it (03:00 new time);
//   - a local time that exists twice (fall back, 01:30 when 02:00 -> 01:00) maps to its first occurrence.
// The scheduler names each meal occurrence by its local date, so neither case can fire a meal twice.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace date {
class time_zone;
}

namespace feeder::time {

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
// Strict "HH:MM" (two digits each).
std::optional<LocalTime> parse_local_time(const std::string& s);
std::string to_string(const LocalTime& t);

// An instant, whole seconds since the Unix epoch (UTC): the planner's unit (meals and readings are minutes apart).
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

// An instant in milliseconds since the Unix epoch (UTC): the scheduler's and the store's unit.
using TimeMs = std::int64_t;
// Floor to the second (so -1 ms is the second before the epoch), and back.
UtcTime utc_of_ms(TimeMs t_ms);
inline TimeMs ms_of(const UtcTime& t) { return t.unix_s * 1000; }

// RFC 3339 with a zone ("2026-03-01T05:30:00Z", "2026-03-01T12:30:00+07:00", "...00.250Z"; 't'/'z' in either
// case; +0700 without the colon is also taken, as the API always has). No zone, or anything after it, is refused.
std::optional<TimeMs> parse_utc_ms(const std::string& s);
// The same, to the whole second (fractions dropped toward the past).
std::optional<UtcTime> parse_rfc3339(const std::string& s);
// Always UTC with "Z", to the second: "2026-03-01T05:30:00Z" (the planner's and the zone estimator's form).
std::string to_rfc3339(const UtcTime& t);
// Always UTC with "Z" and milliseconds: "2026-12-13T03:22:08.123Z" (records and the API's instants).
std::string format_utc_ms(TimeMs t_ms);

// A time zone of the tz database: the farm's (config "farm.timezone"). Cheap to copy (the database is loaded once).
class Zone {
public:
    // UTC.
    Zone();
    // Throws std::invalid_argument naming the zone when the tz database does not know it.
    explicit Zone(const std::string& iana_name);

    const std::string& name() const { return name_; }
    // The instant of a local date and time of day, by the gap/overlap rule at the top of this file.
    UtcTime to_utc(const Date& d, const LocalTime& t) const;
    // The local date of an instant.
    Date local_date(const UtcTime& t) const;
    Date local_date(TimeMs t_ms) const { return local_date(utc_of_ms(t_ms)); }
    // Minutes east of UTC at an instant (+420 for Asia/Ho_Chi_Minh): for display only, never to convert a day.
    int utc_offset_min(const UtcTime& t) const;

private:
    std::string name_;
    const date::time_zone* zone_ = nullptr;
};

}  // namespace feeder::time
