// Dates, local times, UTC instants, RFC 3339 text and the farm zone, on Howard Hinnant's date and date/tz.
#include "feeder/time/time.hpp"

#include <cctype>
#include <chrono>
#include <sstream>
#include <stdexcept>
#include <tuple>

#include <date/date.h>
#include <date/tz.h>

namespace feeder::time {
namespace {

using std::chrono::milliseconds;
using std::chrono::minutes;
using std::chrono::seconds;

// The text forms are strict about digit counts ("2026-3-01" and "7:00" are refused), which date::parse is not.
bool digits(const std::string& s, std::size_t from, std::size_t n, int& out) {
    if (from + n > s.size()) return false;
    int v = 0;
    for (std::size_t i = from; i < from + n; ++i) {
        if (s[i] < '0' || s[i] > '9') return false;
        v = v * 10 + (s[i] - '0');
    }
    out = v;
    return true;
}

date::year_month_day ymd_of(const Date& d) {
    return date::year{d.year} / date::month{static_cast<unsigned>(d.month)} / date::day{static_cast<unsigned>(d.day)};
}

Date date_of(const date::year_month_day& ymd) {
    return Date{static_cast<int>(ymd.year()), static_cast<int>(static_cast<unsigned>(ymd.month())),
                static_cast<int>(static_cast<unsigned>(ymd.day()))};
}

date::sys_seconds sys_of(const UtcTime& t) { return date::sys_seconds{seconds{t.unix_s}}; }

}  // namespace

bool operator==(const Date& a, const Date& b) { return a.year == b.year && a.month == b.month && a.day == b.day; }
bool operator!=(const Date& a, const Date& b) { return !(a == b); }
bool operator<(const Date& a, const Date& b) {
    return std::tie(a.year, a.month, a.day) < std::tie(b.year, b.month, b.day);
}

std::optional<Date> parse_date(const std::string& s) {
    Date d;
    if (s.size() != 10 || s[4] != '-' || s[7] != '-') return std::nullopt;
    if (!digits(s, 0, 4, d.year) || !digits(s, 5, 2, d.month) || !digits(s, 8, 2, d.day)) return std::nullopt;
    if (d.month < 1 || d.month > 12 || !ymd_of(d).ok()) return std::nullopt;
    return d;
}

std::string to_string(const Date& d) { return date::format("%F", ymd_of(d)); }

std::int64_t days_from_civil(const Date& d) { return date::sys_days{ymd_of(d)}.time_since_epoch().count(); }

Date civil_from_days(std::int64_t days) { return date_of(date::year_month_day{date::sys_days{date::days{days}}}); }

std::int64_t days_between(const Date& a, const Date& b) { return days_from_civil(b) - days_from_civil(a); }

bool operator==(const LocalTime& a, const LocalTime& b) { return a.minutes == b.minutes; }
bool operator!=(const LocalTime& a, const LocalTime& b) { return !(a == b); }
bool operator<(const LocalTime& a, const LocalTime& b) { return a.minutes < b.minutes; }

std::optional<LocalTime> parse_local_time(const std::string& s) {
    int h = 0, m = 0;
    if (s.size() != 5 || s[2] != ':' || !digits(s, 0, 2, h) || !digits(s, 3, 2, m)) return std::nullopt;
    if (h > 23 || m > 59) return std::nullopt;
    return LocalTime{h * 60 + m};
}

std::string to_string(const LocalTime& t) { return date::format("%R", date::sys_seconds{minutes{t.minutes}}); }

bool operator==(const UtcTime& a, const UtcTime& b) { return a.unix_s == b.unix_s; }
bool operator!=(const UtcTime& a, const UtcTime& b) { return !(a == b); }
bool operator<(const UtcTime& a, const UtcTime& b) { return a.unix_s < b.unix_s; }
bool operator<=(const UtcTime& a, const UtcTime& b) { return a.unix_s <= b.unix_s; }

double hours_between(const UtcTime& from, const UtcTime& to) {
    return static_cast<double>(to.unix_s - from.unix_s) / 3600.0;
}

UtcTime utc_of_ms(TimeMs t_ms) {
    return UtcTime{date::floor<seconds>(date::sys_time<milliseconds>{milliseconds{t_ms}}).time_since_epoch().count()};
}

std::optional<TimeMs> parse_utc_ms(const std::string& text) {
    // RFC 3339 allows a lower-case 't' and 'z', and any number of fraction digits; date::parse takes neither, so
    // both are brought to its form first (a fraction is cut to the milliseconds kept, i.e. toward the past).
    std::string s = text;
    if (s.size() > 10 && s[10] == 't') s[10] = 'T';
    if (!s.empty() && s.back() == 'z') s.back() = 'Z';
    if (s.size() > 20 && s[19] == '.') {
        std::size_t end = 20;
        while (end < s.size() && std::isdigit(static_cast<unsigned char>(s[end]))) ++end;
        if (end > 23) s.erase(23, end - 23);
    }
    for (const char* fmt : {"%FT%TZ", "%FT%T%Ez", "%FT%T%z"}) {
        std::istringstream in(s);
        date::sys_time<milliseconds> t;
        in >> date::parse(fmt, t);
        if (!in.fail()) {
            in.peek();
            if (in.eof()) return t.time_since_epoch().count();
        }
    }
    return std::nullopt;
}

std::optional<UtcTime> parse_rfc3339(const std::string& s) {
    const auto t = parse_utc_ms(s);
    if (!t) return std::nullopt;
    return utc_of_ms(*t);
}

std::string to_rfc3339(const UtcTime& t) { return date::format("%FT%TZ", sys_of(t)); }

std::string format_utc_ms(TimeMs t_ms) {
    return date::format("%FT%TZ", date::sys_time<milliseconds>{milliseconds{t_ms}});
}

Zone::Zone() : Zone("UTC") {}

Zone::Zone(const std::string& iana_name) : name_(iana_name) {
    try {
        zone_ = date::locate_zone(iana_name);
    } catch (const std::exception&) {
        throw std::invalid_argument("time zone '" + iana_name +
                                    "' is not in the tz database (use an IANA name such as Asia/Ho_Chi_Minh)");
    }
}

UtcTime Zone::to_utc(const Date& d, const LocalTime& t) const {
    const date::local_seconds local{date::local_days{ymd_of(d)} + minutes{t.minutes}};
    // choose::earliest: for a local time in a gap both choices give the transition instant; for one in an
    // overlap it is the first occurrence (the rule at the top of time.hpp).
    return UtcTime{zone_->to_sys(local, date::choose::earliest).time_since_epoch().count()};
}

Date Zone::local_date(const UtcTime& t) const {
    return date_of(date::year_month_day{date::floor<date::days>(zone_->to_local(sys_of(t)))});
}

int Zone::utc_offset_min(const UtcTime& t) const {
    return static_cast<int>(std::chrono::duration_cast<minutes>(zone_->get_info(sys_of(t)).offset).count());
}

}  // namespace feeder::time
