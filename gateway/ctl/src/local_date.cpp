// Farm-local date of an instant through TZ and localtime_r: feederctl needs no tz library for one date.
#include "feeder/ctl/local_date.hpp"

#include <cctype>
#include <cstdlib>
#include <filesystem>

namespace feeder::ctl {

std::optional<std::string> local_date(const std::string& iana_zone, std::time_t t) {
    // Only zone names: no absolute paths, no "..", no POSIX TZ rules like "UTC-7" (sign inverted).
    if (iana_zone.empty() || iana_zone.front() == '/' || iana_zone.find("..") != std::string::npos) return std::nullopt;
    for (unsigned char c : iana_zone)
        if (!(std::isalnum(c) || c == '/' || c == '_' || c == '-' || c == '+')) return std::nullopt;
    const char* tzdir = std::getenv("TZDIR");
    const std::filesystem::path db = tzdir && *tzdir ? tzdir : "/usr/share/zoneinfo";
    std::error_code ec;
    if (!std::filesystem::is_regular_file(db / iana_zone, ec)) return std::nullopt;

    const char* old = std::getenv("TZ");
    const std::optional<std::string> saved = old ? std::optional<std::string>(old) : std::nullopt;
    ::setenv("TZ", iana_zone.c_str(), 1);
    ::tzset();
    std::tm tm{};
    const bool ok = ::localtime_r(&t, &tm) != nullptr;
    if (saved)
        ::setenv("TZ", saved->c_str(), 1);
    else
        ::unsetenv("TZ");
    ::tzset();
    if (!ok) return std::nullopt;
    char buf[16];
    std::strftime(buf, sizeof buf, "%Y-%m-%d", &tm);
    return std::string(buf);
}

}  // namespace feeder::ctl
