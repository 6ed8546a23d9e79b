// Meal times in the farm's time zone turned into UTC instants, and which meals fire after downtime.
//
// Meals are local wall-clock times ("06:00" in Asia/Ho_Chi_Minh). The calendar answers "which meal
// occurrences fall in the UTC interval (from, to]" by walking local days and mapping each meal's local
// time on that day through the time module's Zone (gateway/time, on the tz database), the same mapping
// the planner uses for a plan's meal instants, so daylight-saving changes and time-zone edits are
// handled by the tz database, not by adding 24 h:
//   - a local time that does not exist that day (spring forward, 02:30) fires at the transition;
//   - a local time that exists twice (fall back, 01:30) fires once, at the first (earliest);
//   - each occurrence is named by (pond, meal, local date): the store refuses a second run of
//     the same name, so neither a repeated local hour nor a clock set back can fire it twice.
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "feeder/time/time.hpp"

namespace feeder::service {

using TimeMs = time::TimeMs;  // ms since the Unix epoch, UTC

struct MealTime {
    std::string pond;
    std::string meal;
    int minute_of_day = 0;  // local, 0..1439
};

struct MealSlot {
    std::string pond;
    std::string meal;
    std::string local_date;  // YYYY-MM-DD in the farm zone: the meal's day
    int minute_of_day = 0;
    TimeMs scheduled_ms = 0;  // the UTC instant it is due
};

class MealCalendar {
public:
    // Throws std::invalid_argument naming the zone when the tz database does not know it.
    explicit MealCalendar(const std::string& timezone);

    // Occurrences with from_ms < scheduled_ms <= to_ms, in time order (ties: input order).
    std::vector<MealSlot> occurrences(const std::vector<MealTime>& meals, TimeMs from_ms, TimeMs to_ms) const;
    // The local calendar date of an instant, YYYY-MM-DD.
    std::string local_date(TimeMs t_ms) const;
    // The UTC instant of a local date and minute (see the DST rules above).
    TimeMs to_utc(const std::string& local_date, int minute_of_day) const;
    // Minutes east of UTC at t (for display).
    int utc_offset_min(TimeMs t_ms) const;
    const std::string& name() const { return zone_.name(); }
    // The farm zone itself, for the planner (PlanInputs::zone).
    const time::Zone& zone() const { return zone_; }

private:
    time::Zone zone_;
};

// What to do with missed meals after downtime or a clock jump.
struct MissedMealPolicy {
    bool catch_up = false;          // false: skip
    TimeMs catch_up_window_ms = 0;  // catch_up: a meal this late or less still fires
    TimeMs on_time_ms = 120'000;    // lateness that is normal scheduling (tick period, start-up)
    // A meal due after this instant fell while the gateway ran: a late one was only a starved tick, not
    // downtime, and fires up to late_tick_window_ms late whatever the policy. The default: none did.
    TimeMs running_since_ms = std::numeric_limits<TimeMs>::max();
    TimeMs late_tick_window_ms = 0;
};

struct MealDecision {
    MealSlot slot;
    bool fire = false;
    std::string reason;  // why it fires late or why it does not fire
};

// Decides each due occurrence: on time -> fire; late -> catch up within the window, else missed.
std::vector<MealDecision> decide_due(const std::vector<MealSlot>& due, TimeMs now_ms, const MissedMealPolicy& p);

// "HH:MM" -> minute of day; -1 when malformed (time::parse_local_time as the scheduler counts).
int parse_hh_mm(const std::string& s);
std::string format_hh_mm(int minute_of_day);
// RFC 3339 UTC with milliseconds ("2026-12-13T06:00:00.000Z"): time::format_utc_ms.
inline std::string format_utc(TimeMs t_ms) { return time::format_utc_ms(t_ms); }
// time::parse_utc_ms, and a bare YYYY-MM-DD as midnight UTC (the API's ?from= and ?to=); -1 when malformed.
TimeMs parse_utc(const std::string& s);

}  // namespace feeder::service
