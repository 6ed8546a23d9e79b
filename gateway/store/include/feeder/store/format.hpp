// Text forms used by the store's exports: shortest round-trip numbers, RFC 4180 fields, defused text fields (RFC 3339 times are
// the time module's, time::format_utc_ms).
#pragma once

#include <string>
#include <string_view>

namespace feeder::store {

// Shortest text that reads back as the same double ("250", "12.5", "0.1").
std::string format_number(double v);
// Grams to the milligram, the units' own resolution: no float noise ("0.12", not "0.12000000000000455")
// and never "-0".
std::string format_grams(double g);
// One CSV field: quoted (with inner quotes doubled) when it holds a comma, quote, CR or LF.
std::string csv_field(std::string_view s);
// One CSV field of text that came from outside (ids, names, request ids, faults): as csv_field, but a value
// that starts with = + - @, tab or CR, which a spreadsheet would evaluate as a formula, is defused as
// OWASP recommends: prefixed with ' and quoted. Numbers the server writes go through csv_field instead,
// so a negative error_g stays a number.
std::string csv_text_field(std::string_view s);

}  // namespace feeder::store
