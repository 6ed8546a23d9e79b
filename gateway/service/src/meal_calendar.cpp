// MealCalendar and the missed-meal decision, on the time module's farm zone (tz database).
#include "feeder/service/meal_calendar.hpp"

#include <algorithm>
#include <stdexcept>

namespace feeder::service {

MealCalendar::MealCalendar(const std::string& timezone) : zone_(timezone) {}

TimeMs MealCalendar::to_utc(const std::string& local_date, int minute_of_day) const {
    const auto day = time::parse_date(local_date);
    if (!day) throw std::invalid_argument("date '" + local_date + "': expected an existing YYYY-MM-DD");
    return time::ms_of(zone_.to_utc(*day, time::LocalTime{minute_of_day}));
}

std::string MealCalendar::local_date(TimeMs t_ms) const { return time::to_string(zone_.local_date(t_ms)); }

int MealCalendar::utc_offset_min(TimeMs t_ms) const { return zone_.utc_offset_min(time::utc_of_ms(t_ms)); }

std::vector<MealSlot> MealCalendar::occurrences(const std::vector<MealTime>& meals, TimeMs from_ms,
                                                TimeMs to_ms) const {
    std::vector<MealSlot> out;
    if (to_ms <= from_ms) return out;
    // Walk the local days that can hold an instant of (from, to]: one day of margin either side
    // covers any UTC offset (at most ±14 h) and a DST shift.
    const std::int64_t first = time::days_from_civil(zone_.local_date(from_ms)) - 1;
    const std::int64_t last = time::days_from_civil(zone_.local_date(to_ms)) + 1;
    for (std::int64_t n = first; n <= last; ++n) {
        const time::Date day = time::civil_from_days(n);
        const std::string ds = time::to_string(day);
        for (const auto& m : meals) {
            const TimeMs t = time::ms_of(zone_.to_utc(day, time::LocalTime{m.minute_of_day}));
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
        } else if (s.scheduled_ms > p.running_since_ms && late_ms <= p.late_tick_window_ms) {
            // the gateway was up at the meal's time: its tick came late (a loaded machine), it was not down
            d.fire = true;
            d.reason = "started " + std::to_string(late_min) + " min late: the scheduler ran late (window " +
                       std::to_string(p.late_tick_window_ms / 60'000) + " min)";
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
    const auto t = time::parse_local_time(s);
    return t ? t->minutes : -1;
}

std::string format_hh_mm(int minute_of_day) { return time::to_string(time::LocalTime{minute_of_day}); }

TimeMs parse_utc(const std::string& s) {
    if (const auto day = time::parse_date(s)) return time::days_from_civil(*day) * 86'400'000LL;
    return time::parse_utc_ms(s).value_or(-1);
}

}  // namespace feeder::service
