// Text forms used by the store's exports: RFC 3339 UTC times, shortest round-trip numbers, RFC 4180 fields.
#pragma once

#include <string>
#include <string_view>

#include "feeder/store/types.hpp"

namespace feeder::store {

// "2026-12-13T03:22:08.123Z" (always milliseconds, always Z).
std::string format_utc_ms(TimeMs t);
// Shortest text that reads back as the same double ("250", "12.5", "0.1").
std::string format_number(double v);
// One CSV field: quoted (with inner quotes doubled) when it holds a comma, quote, CR or LF.
std::string csv_field(std::string_view s);

}  // namespace feeder::store
