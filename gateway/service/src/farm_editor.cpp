// FarmEditor: the farm model's load, edits and persistence, the zone model, and the users.
#include "feeder/service/farm_editor.hpp"

#include <spdlog/spdlog.h>

#include "api_support.hpp"
#include "feeder/api/token.hpp"
#include "feeder/store/json.hpp"

namespace feeder::service {

using api::ApiError;
using api::json;

FarmEditor::FarmEditor(store::Store& store, const FarmClock& clock, const std::filesystem::path& config_path,
                       bool reset_farm)
    : store_(store), clock_(clock) {
    Lock lock(mu_);
    // zone estimates survive restarts; loaded first so the model's zones sync them
    if (auto kv = store_.get_kv("zone_estimators")) {
        const auto j = json::parse(kv->value_json);
        for (auto it = j.begin(); it != j.end(); ++it) {
            try {
                estimators_[it.key()] = planner::ZoneEstimator::from_json(*it);
            } catch (const std::exception& e) {
                spdlog::warn("zone estimate of pond {} not loaded ({}); starting from the priors", it.key(), e.what());
            }
        }
    }
    load_locked(config_path, reset_farm);
    // Users of the config are the initial accounts; ones made or revoked through the API stay so.
    const TimeMs now = clock_.now_ms();
    for (const auto& u : farm_->users) {
        if (!u.token_hash) continue;
        if (!store_.get_user(u.name)) store_.add_user(u.name, farm::to_string(u.role), *u.token_hash, now);
    }
}

void FarmEditor::load_locked(const std::filesystem::path& config_path, bool reset_farm) {
    std::optional<farm::Farm> kept;
    if (!reset_farm) {
        if (auto kv = store_.get_kv("farm")) {
            auto r = farm::load_farm(json::parse(kv->value_json));
            if (r.ok())
                kept = std::move(*r.farm);
            else
                spdlog::error("the farm kept in the store is invalid ({} errors); using {}", r.errors.size(),
                              config_path.string());
        }
    }
    if (kept) {
        spdlog::info("farm '{}': the model as last edited through the API (kept in {}; --reset-farm reloads {})",
                     kept->name, store_.path(), config_path.string());
        apply_locked(std::move(*kept), false);
        return;
    }
    auto r = farm::load_farm_file(config_path);
    if (!r.ok()) {
        std::string msg = config_path.string() + ": " + std::to_string(r.errors.size()) + " error(s)";
        for (const auto& e : r.errors) msg += "\n  " + farm::to_string(e);
        throw std::runtime_error(msg);
    }
    const std::string name = r.farm->name;
    apply_locked(std::move(*r.farm), true);
    spdlog::info("farm '{}' loaded from {}", name, config_path.string());
}

void FarmEditor::apply_locked(farm::Farm f, bool persist) {
    std::shared_ptr<const MealCalendar> cal;
    try {
        cal = std::make_shared<const MealCalendar>(f.timezone);
    } catch (const std::exception& e) {
        if (!farm_) throw;  // loading: the caller names the file
        throw ApiError::bad_request("/timezone", e.what());
    }
    if (persist) store_.put_kv("farm", farm::to_json(f).dump(), clock_.now_ms());
    auto next = std::make_shared<const farm::Farm>(std::move(f));
    for (const auto& pond : next->ponds) {
        auto it = estimators_.find(pond.id);
        if (it == estimators_.end())
            estimators_.emplace(pond.id, planner::ZoneEstimator::for_pond(pond, next->policies.zone_model));
        else
            it->second.sync(pond, next->policies.zone_model);
    }
    farm_ = std::move(next);
    calendar_ = std::move(cal);
}

void FarmEditor::persist_estimators_locked() {
    json ze = json::object();
    for (const auto& [id, est] : estimators_) ze[id] = est.to_json();
    store_.put_kv("zone_estimators", ze.dump(), clock_.now_ms());
}

FarmEditor::Snapshot FarmEditor::snapshot() const {
    Lock lock(mu_);
    return {farm_, calendar_};
}

void FarmEditor::patch(farm::PatchScope scope, const std::string& id, const json& merge_patch) {
    Lock lock(mu_);
    auto r = farm::apply_merge_patch(*farm_, scope, id, merge_patch);
    if (!r.ok()) detail::throw_config_errors(r.errors);
    apply_locked(std::move(*r.farm), true);
    if (scope == farm::PatchScope::kPond) persist_estimators_locked();  // its zones may have changed
}

void FarmEditor::add_dispenser(const json& body) {
    Lock lock(mu_);
    auto r = farm::add_dispenser(*farm_, body);
    if (!r.ok()) detail::throw_config_errors(r.errors);
    apply_locked(std::move(*r.farm), true);
}

void FarmEditor::remove_dispenser(const std::string& id) {
    Lock lock(mu_);
    auto r = farm::remove_dispenser(*farm_, id);
    if (!r.ok()) detail::throw_config_errors(r.errors);
    apply_locked(std::move(*r.farm), true);
}

void FarmEditor::set_stock(const std::string& pond, std::int64_t count, double abw_g, const farm::Date& sampled_on) {
    Lock lock(mu_);
    farm::Farm f = *farm_;
    for (auto& p : f.ponds)
        if (p.id == pond) {
            p.stock.count = count;
            p.stock.abw_g = abw_g;
            p.stock.sampled_on = sampled_on;
        }
    apply_locked(std::move(f), true);
}

std::optional<planner::ZoneEstimator> FarmEditor::estimator(const std::string& pond) const {
    Lock lock(mu_);
    auto it = estimators_.find(pond);
    if (it == estimators_.end()) return std::nullopt;
    return it->second;
}

std::map<std::string, planner::ZoneEstimator> FarmEditor::estimators() const {
    Lock lock(mu_);
    return estimators_;
}

void FarmEditor::set_zone_override(const std::string& pond, const std::string& zone, const planner::ZoneOverride& o) {
    Lock lock(mu_);
    estimators_.at(pond).set_override(zone, o);
    persist_estimators_locked();
}

void FarmEditor::clear_zone_override(const std::string& pond, const std::string& zone) {
    Lock lock(mu_);
    estimators_.at(pond).clear_override(zone);
    persist_estimators_locked();
}

std::string FarmEditor::observe(const std::string& pond, planner::ObservationKind kind, TimeMs at_ms,
                                const std::string& zone, double value) {
    Lock lock(mu_);
    auto note = estimators_.at(pond).observe(kind, farm::UtcTime{at_ms / 1000}, {{zone, value}});
    persist_estimators_locked();
    return note;
}

std::optional<api::Principal> FarmEditor::authenticate(const std::string& token) const {
    if (token.empty() || token.size() > 256) return std::nullopt;
    const std::string hash = api::hash_token(token);
    std::uint64_t generation = 0;
    {
        std::lock_guard<std::mutex> lock(users_mu_);
        if (auto it = principals_.find(hash); it != principals_.end()) return it->second;
        generation = users_generation_;
    }
    auto u = store_.user_by_token_hash(hash);
    if (!u) return std::nullopt;
    auto role = api::role_from_string(u->role);
    if (!role) return std::nullopt;
    api::Principal who{u->name, *role};
    std::lock_guard<std::mutex> lock(users_mu_);
    if (generation == users_generation_) {
        if (principals_.size() >= 4096) principals_.clear();  // bounded, whatever the number of tokens
        principals_.emplace(hash, who);
    }
    return who;
}

void FarmEditor::forget_principals() const {
    std::lock_guard<std::mutex> lock(users_mu_);
    ++users_generation_;
    principals_.clear();
}

std::vector<store::UserRecord> FarmEditor::list_users() const { return store_.list_users(1000).items; }

std::string FarmEditor::create_user(const std::string& name, const std::string& role) {
    std::string token = api::new_token();
    detail::guard_store([&] { return store_.add_user(name, role, api::hash_token(token), clock_.now_ms()); });
    forget_principals();
    return token;
}

void FarmEditor::remove_user(const std::string& name) {
    if (!store_.get_user(name)) throw ApiError::not_found("no user '" + name + "'");
    detail::guard_store([&] { return store_.revoke_user(name, clock_.now_ms()); });
    forget_principals();  // after the revocation is stored: a lookup from now on reads it
}

}  // namespace feeder::service
