// RFC 3339 times, round-trip number text and RFC 4180 field quoting for the CSV export.
#include "feeder/store/format.hpp"

#include <charconv>
#include <cstdio>
#include <ctime>

namespace feeder::store {

std::string format_utc_ms(TimeMs t) {
    // floor division, so times before 1970 keep a positive millisecond part
    TimeMs s = t / 1000, ms = t % 1000;
    if (ms < 0) {
        ms += 1000;
        s -= 1;
    }
    std::time_t tt = static_cast<std::time_t>(s);
    std::tm tm{};
    gmtime_r(&tt, &tm);
    char buf[96];  // room for any int the compiler thinks tm may hold
    std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1,
                  tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(ms));
    return buf;
}

std::string format_number(double v) {
    char buf[64];
    auto r = std::to_chars(buf, buf + sizeof buf, v);
    return std::string(buf, r.ptr);
}

std::string csv_field(std::string_view s) {
    if (s.find_first_of(",\"\r\n") == std::string_view::npos) return std::string(s);
    std::string out;
    out.reserve(s.size() + 2);
    out += '"';
    for (char c : s) {
        if (c == '"') out += '"';
        out += c;
    }
    out += '"';
    return out;
}

}  // namespace feeder::store
