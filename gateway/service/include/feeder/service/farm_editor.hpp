// The farm model and its edits: loaded from the config or the kept model, merge-patched, kept; the zone model; users.
//
// Readers take an immutable snapshot (a shared_ptr to a const Farm and its calendar): a read holds
// the editor's lock only to copy two pointers, and a snapshot stays valid however the model changes
// after. An edit is validated whole, kept in the store, then becomes the model, under the lock, so
// edits are serialised and a failed edit changes nothing.
//
// The zone estimates (observations and operator overrides) follow the model's zones; they are kept
// in the store as well and survive restarts.
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "feeder/api/service.hpp"
#include "feeder/farm/config.hpp"
#include "feeder/planner/zone_estimator.hpp"
#include "feeder/service/farm_clock.hpp"
#include "feeder/service/meal_calendar.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

class FarmEditor {
public:
    struct Snapshot {
        std::shared_ptr<const farm::Farm> farm;
        std::shared_ptr<const MealCalendar> calendar;  // of the farm's time zone
    };

    // The kept model unless `reset_farm` or it is invalid, else the config file (then kept).
    // Throws std::runtime_error with every config error listed (pointer: message).
    FarmEditor(store::Store& store, const FarmClock& clock, const std::filesystem::path& config_path, bool reset_farm);

    Snapshot snapshot() const;
    std::shared_ptr<const farm::Farm> farm() const { return snapshot().farm; }

    // ---- edits: ApiError 400 (with the pointer of the first error) when the result is invalid -------
    void patch(farm::PatchScope scope, const std::string& id, const api::json& merge_patch);
    void add_dispenser(const api::json& body);
    void remove_dispenser(const std::string& id);
    // The stock the planner projects from follows the newest sampling.
    void set_stock(const std::string& pond, std::int64_t count, double abw_g, const farm::Date& sampled_on);

    // ---- the zone model --------------------------------------------------------------------------------
    // A copy of the pond's estimator; none for an unknown pond.
    std::optional<planner::ZoneEstimator> estimator(const std::string& pond) const;
    std::map<std::string, planner::ZoneEstimator> estimators() const;
    // These throw std::invalid_argument as the estimator does (unknown zone, value refused).
    void set_zone_override(const std::string& pond, const std::string& zone, const planner::ZoneOverride& o);
    void clear_zone_override(const std::string& pond, const std::string& zone);
    std::string observe(const std::string& pond, planner::ObservationKind kind, TimeMs at_ms, const std::string& zone,
                        double value);

    // ---- users (kept in the store; the config's are the initial accounts) ------------------------------
    std::optional<api::Principal> authenticate(const std::string& bearer_token) const;
    std::vector<store::UserRecord> list_users() const;
    // Returns the new account's token (shown once).
    std::string create_user(const std::string& name, const std::string& role);
    void remove_user(const std::string& name);

private:
    using Lock = std::unique_lock<std::mutex>;
    void forget_principals() const;
    void load_locked(const std::filesystem::path& config_path, bool reset_farm);
    void apply_locked(farm::Farm f, bool persist);  // the calendar first: an unknown zone changes nothing
    void persist_estimators_locked();

    store::Store& store_;
    const FarmClock& clock_;
    mutable std::mutex mu_;
    // Principals of the token hashes authenticated so far: every request authenticates, and a read of the store
    // per request queued each one behind the store's read lock (issue 16). Emptied when a user is added or
    // revoked; users_generation_ keeps a lookup that raced a revocation from putting its answer back.
    mutable std::mutex users_mu_;
    mutable std::unordered_map<std::string, api::Principal> principals_;
    mutable std::uint64_t users_generation_ = 0;
    std::shared_ptr<const farm::Farm> farm_;
    std::shared_ptr<const MealCalendar> calendar_;
    std::map<std::string, planner::ZoneEstimator> estimators_;  // by pond
};

}  // namespace feeder::service
