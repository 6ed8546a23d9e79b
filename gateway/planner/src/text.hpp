// Private: number formatting for the plan's reason strings (fixed decimals, so reasons read the same every time).
#pragma once

#include <cstdio>
#include <string>

namespace feeder::planner::detail {

inline std::string fixed(double v, int decimals) {
    char buf[48];
    std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
    std::string s = buf;
    if (s == "-0" || s.rfind("-0.", 0) == 0) {
        // "-0.0" for a tiny negative reads as a sign error
        bool all_zero = true;
        for (char c : s)
            if (c >= '1' && c <= '9') all_zero = false;
        if (all_zero) s.erase(0, 1);
    }
    return s;
}

// Grams: one decimal (the plan's resolution).
inline std::string grams(double g) { return fixed(g, 1) + " g"; }

inline std::string signed_pct(double pct) { return (pct > 0 ? "+" : "") + fixed(pct, 0) + " %"; }

}  // namespace feeder::planner::detail
