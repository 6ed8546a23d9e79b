// Where the shrimp of one pond are: a per-zone share estimate updated from observations, with operator overrides.
//
// MODEL. For the zones z of a pond the estimator keeps a share d_z (d_z >= 0, sum_z d_z = 1) as of time t0,
// and priors p_z = prior_weight_z / sum prior_weight (from the config).
//
// 1. Decay toward the prior. Between observations every share relaxes toward its prior with half-life H
//    (policies.zone_model.half_life_h):
//        e_z(t) = p_z + (d_z - p_z) * 2^(-(t - t0) / H)
//    The decay is memoryless and, since both d and p sum to 1, e(t) sums to 1 too. A zone that is observed
//    often stays near its observations; one that is not drifts back to what the config expects.
//
// 2. Observation of one kind k at time t for a set B of zones (one or more). First d := e(t), t0 := t.
//    Other zones whose latest observation of the same kind is at most W = zone_model.window_h old join the
//    normalisation set S = B + {recent others}, with their latest values. Each kind becomes a signal s_z >= 0:
//        tray_leftover_pct  s_z = d_z * (1 - leftover_z / 100)   feed eaten: a tray sees the feed placed in the
//                                                                zone, which follows d_z, so eaten fraction x
//                                                                share is the zone's appetite; low leftover =>
//                                                                more shrimp than fed there
//        shrimp_count       s_z = count_z * area_z               a sample counts density; share = density x area
//        activity_index     s_z = index_z * area_z               an external 0..1 presence index, like a density
//    normalised across S onto the share S currently holds, M_S = sum_{z in S} d_z:
//        q_z = M_S * s_z / sum_{y in S} s_y
//    and blended by exponential smoothing (alpha = zone_model.alpha) for the observed zones only:
//        d_z := (1 - alpha) * d_z + alpha * q_z          for z in B
//    then d is renormalised to sum 1 (a no-op when S = B). If sum s = 0 the batch carries no information about
//    where the shrimp are and only its values are recorded. A single zone with no recent others has S = B and
//    q_z = d_z: one number alone cannot tell one zone from another.
//    Observations older than t0 are applied as if at t0 (no decay backwards).
//
// 3. Weights. weight_z(now) = o_z if zone z has an active override (until unset or now < until), else e_z(now);
//    override weights are on the same scale as the shares (the shares sum to 1), e.g. 0 = never feed there.
//    Zones that cannot be served (the caller says which) get 0, and the rest are normalised to sum 1.
//    density_index_z = e_z / p_z (1 = as many shrimp as the config expects there).
//
// The estimator is a value type; to_json / from_json let the service persist it.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/farm/farm.hpp"

namespace feeder::planner {

enum class ObservationKind { kTrayLeftoverPct, kShrimpCount, kActivityIndex };
const char* to_string(ObservationKind k);  // "tray_leftover_pct", "shrimp_count", "activity_index"
std::optional<ObservationKind> observation_kind_from_string(const std::string& s);

struct ZoneObservation {
    std::string zone;
    double value = 0;  // leftover 0..100 %, count >= 0, index 0..1
};

struct ZoneOverride {
    double weight = 0;                   // >= 0, on the scale of the shares
    std::optional<farm::UtcTime> until;  // none: until cleared
    std::string by;                      // who set it
    bool active_at(const farm::UtcTime& now) const { return !until || now < *until; }
};

bool operator==(const ZoneOverride& a, const ZoneOverride& b);

struct ZoneWeight {
    std::string zone;
    double weight = 0;                              // normalised over the servable zones
    double estimate = 0;                            // e_z(now), before overrides and serving
    double prior = 0;                               // p_z
    double density_index = 1;                       // e_z / p_z
    bool overridden = false;                        // an active override decided the weight
    std::optional<ZoneOverride> operator_override;  // the active override, if any
};

class ZoneEstimator {
public:
    ZoneEstimator() = default;  // no pond: weights() falls back to the priors of the pond asked for
    // Starts at the priors.
    static ZoneEstimator for_pond(const farm::Pond& pond, const farm::ZoneModelPolicy& model);

    // Follows a config change: new zones start at their prior share, removed zones drop out (with their
    // overrides), priors, areas and the model parameters are refreshed; shares are renormalised.
    void sync(const farm::Pond& pond, const farm::ZoneModelPolicy& model);

    // Applies observations of one kind at `at` (section 2 of the model). Throws std::invalid_argument for an
    // unknown zone, a zone given twice or a value out of range. Returns a note for the log when the batch could
    // not move the estimate ("" otherwise).
    std::string observe(ObservationKind kind, const farm::UtcTime& at, const std::vector<ZoneObservation>& values);

    // Throws std::invalid_argument for an unknown zone or a negative weight.
    void set_override(const std::string& zone, const ZoneOverride& o);
    void clear_override(const std::string& zone);
    void drop_expired_overrides(const farm::UtcTime& now);

    // Weights of every zone of the estimator's pond, in pond order. `servable`: the zones that can be served
    // (nullptr = all); the others get weight 0.
    std::vector<ZoneWeight> weights(const farm::UtcTime& now, const std::vector<std::string>* servable = nullptr) const;

    const std::string& pond() const { return pond_; }
    bool empty() const { return zones_.empty(); }
    std::optional<farm::UtcTime> as_of() const { return as_of_; }

    nlohmann::json to_json() const;
    // Throws std::invalid_argument with the offending field for a malformed document.
    static ZoneEstimator from_json(const nlohmann::json& j);

    struct Latest {
        double value = 0;
        farm::UtcTime at;
    };
    struct ZoneState {
        std::string zone;
        double prior = 0;    // p_z
        double area_m2 = 0;  // of the zone's rect, for density-type observations
        double share = 0;    // d_z as of as_of
        std::map<ObservationKind, Latest> latest;
        std::optional<ZoneOverride> operator_override;
    };
    const std::vector<ZoneState>& zones() const { return zones_; }

    friend bool operator==(const ZoneEstimator& a, const ZoneEstimator& b);

private:
    std::vector<double> shares_at(const farm::UtcTime& t) const;  // e(t)
    void advance(const farm::UtcTime& t);
    ZoneState* find(const std::string& zone);

    std::string pond_;
    double alpha_ = 0.3;
    double half_life_h_ = 48;
    double window_h_ = 12;
    std::optional<farm::UtcTime> as_of_;  // t0; none until the first observation
    std::vector<ZoneState> zones_;
};

}  // namespace feeder::planner
