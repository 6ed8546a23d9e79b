// The store's rows in the API's JSON shapes (gateway/api service.hpp): `json j = dose;` and the like.
#pragma once

#include <nlohmann/json.hpp>

#include "feeder/store/types.hpp"

namespace feeder::store {

// Times become RFC 3339 UTC strings, absent values null. UserRecord leaves out token_hash.
void to_json(nlohmann::json& j, const DoseRecord& d);         // Dose
void to_json(nlohmann::json& j, const MealRunRecord& m);      // MealRun (without plan_json)
void to_json(nlohmann::json& j, const ObservationRecord& o);  // Observation
void to_json(nlohmann::json& j, const SamplingRecord& s);     // Sampling
void to_json(nlohmann::json& j, const EventRecord& e);        // Event
void to_json(nlohmann::json& j, const AuditRecord& a);        // audit entry
void to_json(nlohmann::json& j, const UserRecord& u);         // {name, role, created_at}
void to_json(nlohmann::json& j, const FeedRow& r);            // feed report item
void to_json(nlohmann::json& j, const FcrRow& r);             // FCR report item

// {"items": [...], "next_cursor": "..." | null}
template <class T>
nlohmann::json page_json(const Page<T>& p) {
    nlohmann::json j = {{"items", p.items}, {"next_cursor", nullptr}};
    if (p.next_cursor) j["next_cursor"] = *p.next_cursor;
    return j;
}

}  // namespace feeder::store
