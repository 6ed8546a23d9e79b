// Date, local time and UTC instant arithmetic and their strict text forms.
#include "feeder/farm/time.hpp"

#include <cstdio>
#include <tuple>

namespace feeder::farm {
namespace {

bool is_leap(int y) { return (y % 4 == 0 && y % 100 != 0) || y % 400 == 0; }

int days_in_month(int y, int m) {
    static const int kDays[12] = {31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
    return m == 2 && is_leap(y) ? 29 : kDays[m - 1];
}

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

}  // namespace

bool operator==(const Date& a, const Date& b) {
    return a.year == b.year && a.month == b.month && a.day == b.day;
}
bool operator!=(const Date& a, const Date& b) { return !(a == b); }
bool operator<(const Date& a, const Date& b) {
    return std::tie(a.year, a.month, a.day) < std::tie(b.year, b.month, b.day);
}

std::optional<Date> parse_date(const std::string& s) {
    Date d;
    if (s.size() != 10 || s[4] != '-' || s[7] != '-') return std::nullopt;
    if (!digits(s, 0, 4, d.year) || !digits(s, 5, 2, d.month) || !digits(s, 8, 2, d.day)) return std::nullopt;
    if (d.month < 1 || d.month > 12 || d.day < 1 || d.day > days_in_month(d.year, d.month)) return std::nullopt;
    return d;
}

std::string to_string(const Date& d) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%04d-%02d-%02d", d.year, d.month, d.day);
    return buf;
}

// Howard Hinnant's days_from_civil / civil_from_days (public domain algorithms).
std::int64_t days_from_civil(const Date& d) {
    const std::int64_t y = d.month <= 2 ? d.year - 1 : d.year;
    const std::int64_t era = (y >= 0 ? y : y - 399) / 400;
    const std::int64_t yoe = y - era * 400;
    const std::int64_t mp = d.month > 2 ? d.month - 3 : d.month + 9;
    const std::int64_t doy = (153 * mp + 2) / 5 + d.day - 1;
    const std::int64_t doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    return era * 146097 + doe - 719468;
}

Date civil_from_days(std::int64_t z) {
    z += 719468;
    const std::int64_t era = (z >= 0 ? z : z - 146096) / 146097;
    const std::int64_t doe = z - era * 146097;
    const std::int64_t yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    const std::int64_t doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    const std::int64_t mp = (5 * doy + 2) / 153;
    Date d;
    d.day = static_cast<int>(doy - (153 * mp + 2) / 5 + 1);
    d.month = static_cast<int>(mp < 10 ? mp + 3 : mp - 9);
    d.year = static_cast<int>(yoe + era * 400 + (d.month <= 2 ? 1 : 0));
    return d;
}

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

std::string to_string(const LocalTime& t) {
    char buf[24];
    std::snprintf(buf, sizeof buf, "%02d:%02d", t.minutes / 60, t.minutes % 60);
    return buf;
}

bool operator==(const UtcTime& a, const UtcTime& b) { return a.unix_s == b.unix_s; }
bool operator!=(const UtcTime& a, const UtcTime& b) { return !(a == b); }
bool operator<(const UtcTime& a, const UtcTime& b) { return a.unix_s < b.unix_s; }
bool operator<=(const UtcTime& a, const UtcTime& b) { return a.unix_s <= b.unix_s; }

double hours_between(const UtcTime& from, const UtcTime& to) {
    return static_cast<double>(to.unix_s - from.unix_s) / 3600.0;
}

std::optional<UtcTime> parse_rfc3339(const std::string& s) {
    // YYYY-MM-DDTHH:MM:SS[.frac](Z|+HH:MM|-HH:MM)
    if (s.size() < 20) return std::nullopt;
    auto date = parse_date(s.substr(0, 10));
    if (!date) return std::nullopt;
    if (s[10] != 'T' && s[10] != 't') return std::nullopt;
    int h = 0, m = 0, sec = 0;
    if (!digits(s, 11, 2, h) || s[13] != ':' || !digits(s, 14, 2, m) || s[16] != ':' || !digits(s, 17, 2, sec))
        return std::nullopt;
    if (h > 23 || m > 59 || sec > 60) return std::nullopt;  // 60: a leap second, folded onto the next
    std::size_t i = 19;
    if (i < s.size() && s[i] == '.') {
        ++i;
        const std::size_t start = i;
        while (i < s.size() && s[i] >= '0' && s[i] <= '9') ++i;
        if (i == start) return std::nullopt;
    }
    int offset_min = 0;
    if (i == s.size()) return std::nullopt;
    if (s[i] == 'Z' || s[i] == 'z') {
        ++i;
    } else if (s[i] == '+' || s[i] == '-') {
        int oh = 0, om = 0;
        if (!digits(s, i + 1, 2, oh) || i + 3 >= s.size() || s[i + 3] != ':' || !digits(s, i + 4, 2, om))
            return std::nullopt;
        if (oh > 23 || om > 59) return std::nullopt;
        offset_min = (s[i] == '-' ? -1 : 1) * (oh * 60 + om);
        i += 6;
    } else {
        return std::nullopt;
    }
    if (i != s.size()) return std::nullopt;
    const std::int64_t local_s = days_from_civil(*date) * 86400 + h * 3600 + m * 60 + sec;
    return UtcTime{local_s - static_cast<std::int64_t>(offset_min) * 60};
}

std::string to_rfc3339(const UtcTime& t) {
    std::int64_t days = t.unix_s / 86400;
    std::int64_t rem = t.unix_s % 86400;
    if (rem < 0) {
        rem += 86400;
        days -= 1;
    }
    const Date d = civil_from_days(days);
    char buf[32];
    std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02dZ", d.year, d.month, d.day,
                  static_cast<int>(rem / 3600), static_cast<int>(rem % 3600 / 60), static_cast<int>(rem % 60));
    return buf;
}

UtcTime local_to_utc(const Date& d, const LocalTime& t, int utc_offset_min) {
    return UtcTime{days_from_civil(d) * 86400 + static_cast<std::int64_t>(t.minutes - utc_offset_min) * 60};
}

Date local_date_of(const UtcTime& t, int utc_offset_min) {
    std::int64_t local_s = t.unix_s + static_cast<std::int64_t>(utc_offset_min) * 60;
    std::int64_t days = local_s / 86400;
    if (local_s % 86400 < 0) days -= 1;
    return civil_from_days(days);
}

}  // namespace feeder::farm
