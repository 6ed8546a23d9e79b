// Shared by the core's API files: store and config errors as ApiErrors, query parameters, pages.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "feeder/api/service.hpp"
#include "feeder/farm/config.hpp"
#include "feeder/service/meal_calendar.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service::detail {

using api::ApiError;
using api::json;

[[noreturn]] inline void rethrow_store(const store::StoreError& e) {
    switch (e.code()) {
        case store::ErrorCode::kInvalid: throw ApiError::bad_request("", e.what());
        case store::ErrorCode::kNotFound: throw ApiError::not_found(e.what());
        case store::ErrorCode::kConflict: throw ApiError::conflict(e.what());
        case store::ErrorCode::kBusy: throw ApiError::unavailable(e.what());
        default: throw;
    }
}

// Runs f, turning a StoreError into the ApiError of its kind.
template <class F>
auto guard_store(F&& f) -> decltype(f()) {
    try {
        return f();
    } catch (const store::StoreError& e) {
        rethrow_store(e);
    }
}

[[noreturn]] inline void throw_config_errors(const std::vector<farm::ConfigError>& errors) {
    std::string detail;
    for (const auto& e : errors) {
        if (!detail.empty()) detail += "; ";
        detail += (e.pointer.empty() ? std::string("(whole)") : e.pointer) + ": " + e.message;
    }
    throw ApiError::bad_request(errors.empty() ? "" : errors.front().pointer, detail.empty() ? "invalid" : detail);
}

// A query's time (RFC 3339 or YYYY-MM-DD); 400 naming the parameter when malformed.
inline std::optional<TimeMs> time_param(const std::optional<std::string>& s, const char* name) {
    if (!s) return std::nullopt;
    const TimeMs t = parse_utc(*s);
    if (t < 0)
        throw ApiError::bad_request(name, std::string(name) + " must be RFC 3339 (2026-12-13T06:00:00Z) or YYYY-MM-DD");
    return t;
}

inline bool is_day(const std::string& s) { return s.size() == 10 && farm::parse_date(s).has_value(); }

template <class T>
json page_json(const store::Page<T>& page, const std::function<json(const T&)>& f) {
    json items = json::array();
    for (const auto& x : page.items) items.push_back(f(x));
    return {{"items", items}, {"next_cursor", page.next_cursor ? json(*page.next_cursor) : json(nullptr)}};
}

}  // namespace feeder::service::detail
