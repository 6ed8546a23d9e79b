// The farm-local date of an instant, from the system's tz database (for plan's default --date).
#pragma once

#include <ctime>
#include <optional>
#include <string>

namespace feeder::ctl {

// "YYYY-MM-DD" of t in the IANA zone (e.g. "Asia/Ho_Chi_Minh"); nullopt when the name is not a
// zone of the system's tz database (glibc would silently take UTC for it). Sets TZ while it
// converts and restores it: not for multi-threaded callers (feederctl has one thread).
std::optional<std::string> local_date(const std::string& iana_zone, std::time_t t);

}  // namespace feeder::ctl
