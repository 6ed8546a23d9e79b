// MealCalendar and the missed-meal decision on Howard Hinnant's date/tz (the OS tz database).
#include "feeder/service/meal_calendar.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <sstream>
#include <stdexcept>

#include <date/date.h>
#include <date/tz.h>

namespace feeder::service {

namespace {

using std::chrono::milliseconds;
using std::chrono::minutes;
using sys_ms = date::sys_time<milliseconds>;

date::year_month_day parse_date(const std::string& s) {
    int y = 0;
    unsigned m = 0, d = 0;
    char tail = 0;
    if (std::sscanf(s.c_str(), "%4d-%2u-%2u%c", &y, &m, &d, &tail) != 3)
        throw std::invalid_argument("date '" + s + "': expected YYYY-MM-DD");
    const date::year_month_day ymd{date::year{y}, date::month{m}, date::day{d}};
    if (!ymd.ok()) throw std::invalid_argument("date '" + s + "' does not exist");
    return ymd;
}

std::string format_date(date::year_month_day ymd) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%04d-%02u-%02u", static_cast<int>(ymd.year()), static_cast<unsigned>(ymd.month()),
                  static_cast<unsigned>(ymd.day()));
    return buf;
}

}  // namespace

MealCalendar::MealCalendar(const std::string& timezone) : name_(timezone) {
    try {
        zone_ = date::locate_zone(timezone);
    } catch (const std::exception&) {
        throw std::invalid_argument("time zone '" + timezone +
                                    "' is not in the tz database (use an IANA name such as Asia/Ho_Chi_Minh)");
    }
}

TimeMs MealCalendar::to_utc(const std::string& local_date, int minute_of_day) const {
    const auto day = date::local_days{parse_date(local_date)};
    const auto local = date::local_time<milliseconds>{day + minutes{minute_of_day}};
    // nonexistent: both choices give the transition instant; ambiguous: the first occurrence
    const auto sys = zone_->to_sys(local, date::choose::earliest);
    return sys.time_since_epoch().count();
}

std::string MealCalendar::local_date(TimeMs t_ms) const {
    const auto local = zone_->to_local(sys_ms{milliseconds{t_ms}});
    return format_date(date::year_month_day{date::floor<date::days>(local)});
}

int MealCalendar::utc_offset_min(TimeMs t_ms) const {
    const auto info = zone_->get_info(sys_ms{milliseconds{t_ms}});
    return static_cast<int>(std::chrono::duration_cast<minutes>(info.offset).count());
}

std::vector<MealSlot> MealCalendar::occurrences(const std::vector<MealTime>& meals, TimeMs from_ms,
                                                TimeMs to_ms) const {
    std::vector<MealSlot> out;
    if (to_ms <= from_ms) return out;
    // Walk the local days that can hold an instant of (from, to]: one day of margin either side
    // covers any UTC offset (at most ±14 h) and a DST shift.
    const auto first = date::floor<date::days>(zone_->to_local(sys_ms{milliseconds{from_ms}})) - date::days{1};
    const auto last = date::floor<date::days>(zone_->to_local(sys_ms{milliseconds{to_ms}})) + date::days{1};
    for (auto day = first; day <= last; day += date::days{1}) {
        const std::string ds = format_date(date::year_month_day{day});
        for (const auto& m : meals) {
            const auto local = date::local_time<milliseconds>{day + minutes{m.minute_of_day}};
            const TimeMs t = zone_->to_sys(local, date::choose::earliest).time_since_epoch().count();
            if (t > from_ms && t <= to_ms) out.push_back({m.pond, m.meal, ds, m.minute_of_day, t});
        }
    }
    std::stable_sort(out.begin(), out.end(),
                     [](const MealSlot& a, const MealSlot& b) { return a.scheduled_ms < b.scheduled_ms; });
    return out;
}

std::vector<MealDecision> decide_due(const std::vector<MealSlot>& due, TimeMs now_ms, const MissedMealPolicy& p) {
    std::vector<MealDecision> out;
    out.reserve(due.size());
    for (const auto& s : due) {
        MealDecision d{s, false, {}};
        const TimeMs late_ms = now_ms - s.scheduled_ms;
        const long late_min = static_cast<long>(late_ms / 60'000);
        if (late_ms <= p.on_time_ms) {
            d.fire = true;
        } else if (p.catch_up && late_ms <= p.catch_up_window_ms) {
            d.fire = true;
            d.reason = "caught up " + std::to_string(late_min) + " min late (policy catch_up, window " +
                       std::to_string(p.catch_up_window_ms / 60'000) + " min)";
        } else {
            d.reason = "missed: the gateway was not running at " + format_hh_mm(s.minute_of_day) + " (" +
                       std::to_string(late_min) + " min ago; policy " +
                       (p.catch_up ? "catch_up, window " + std::to_string(p.catch_up_window_ms / 60'000) + " min"
                                   : std::string("skip")) +
                       ")";
        }
        out.push_back(std::move(d));
    }
    return out;
}

int parse_hh_mm(const std::string& s) {
    if (s.size() != 5 || s[2] != ':') return -1;
    for (int i : {0, 1, 3, 4})
        if (s[i] < '0' || s[i] > '9') return -1;
    const int h = (s[0] - '0') * 10 + (s[1] - '0');
    const int m = (s[3] - '0') * 10 + (s[4] - '0');
    if (h > 23 || m > 59) return -1;
    return h * 60 + m;
}

std::string format_hh_mm(int minute_of_day) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%02d:%02d", minute_of_day / 60, minute_of_day % 60);
    return buf;
}

std::string format_utc(TimeMs t_ms) {
    return date::format("%FT%TZ", sys_ms{milliseconds{t_ms}});
}

TimeMs parse_utc(const std::string& s) {
    if (s.size() == 10) {
        try {
            return date::sys_days{parse_date(s)}.time_since_epoch().count() * 86'400'000LL;
        } catch (const std::exception&) {
            return -1;
        }
    }
    for (const char* fmt : {"%FT%TZ", "%FT%T%Ez", "%FT%T%z"}) {
        std::istringstream in(s);
        sys_ms t;
        in >> date::parse(fmt, t);
        if (!in.fail()) {
            in.peek();
            if (in.eof()) return t.time_since_epoch().count();
        }
    }
    return -1;
}

}  // namespace feeder::service
