// Round-trip number text, RFC 4180 field quoting and formula defusing for the CSV export.
#include "feeder/store/format.hpp"

#include <charconv>
#include <cmath>

namespace feeder::store {

std::string format_number(double v) {
    char buf[64];
    auto r = std::to_chars(buf, buf + sizeof buf, v);
    return std::string(buf, r.ptr);
}

std::string format_grams(double g) {
    const double mg = std::round(g * 1000.0);
    return format_number(mg == 0.0 ? 0.0 : mg / 1000.0);  // -0.0 == 0.0: written as "0"
}

namespace {

std::string quoted(std::string_view prefix, std::string_view s) {
    std::string out;
    out.reserve(prefix.size() + s.size() + 2);
    out += '"';
    out += prefix;
    for (char c : s) {
        if (c == '"') out += '"';
        out += c;
    }
    out += '"';
    return out;
}

}  // namespace

std::string csv_field(std::string_view s) {
    if (s.find_first_of(",\"\r\n") == std::string_view::npos) return std::string(s);
    return quoted({}, s);
}

std::string csv_text_field(std::string_view s) {
    // The characters OWASP's CSV injection page lists as a formula's start.
    if (!s.empty() && std::string_view("=+-@\t\r").find(s.front()) != std::string_view::npos) return quoted("'", s);
    return csv_field(s);
}

}  // namespace feeder::store
