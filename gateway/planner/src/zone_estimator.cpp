// Zone share estimate: decay toward the priors, normalised and smoothed observations, overrides, JSON form.
#include "feeder/planner/zone_estimator.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

namespace feeder::planner {

using json = nlohmann::json;

namespace {

constexpr const char* kEstimatorFormat = "feeder-zone-estimator/1";

void normalise(std::vector<double>& v) {
    double sum = 0;
    for (double x : v) sum += x;
    if (sum <= 0) return;
    for (double& x : v) x /= sum;
}

std::vector<double> prior_shares(const farm::Pond& pond) {
    std::vector<double> p;
    for (const auto& z : pond.zones) p.push_back(z.prior_weight);
    normalise(p);
    return p;
}

[[noreturn]] void bad(const std::string& pointer, const std::string& what) {
    throw std::invalid_argument(pointer + ": " + what);
}

double number_at(const json& j, const char* key, const std::string& p) {
    auto it = j.find(key);
    if (it == j.end() || !it->is_number()) bad(p + "/" + key, "must be a number");
    return it->get<double>();
}

farm::UtcTime time_at(const json& j, const std::string& p) {
    if (!j.is_string()) bad(p, "must be an RFC 3339 time");
    auto t = farm::parse_rfc3339(j.get<std::string>());
    if (!t) bad(p, "must be an RFC 3339 time, got " + j.dump());
    return *t;
}

}  // namespace

const char* to_string(ObservationKind k) {
    switch (k) {
        case ObservationKind::kTrayLeftoverPct: return "tray_leftover_pct";
        case ObservationKind::kShrimpCount: return "shrimp_count";
        case ObservationKind::kActivityIndex: return "activity_index";
    }
    return "tray_leftover_pct";
}

std::optional<ObservationKind> observation_kind_from_string(const std::string& s) {
    if (s == "tray_leftover_pct") return ObservationKind::kTrayLeftoverPct;
    if (s == "shrimp_count") return ObservationKind::kShrimpCount;
    if (s == "activity_index") return ObservationKind::kActivityIndex;
    return std::nullopt;
}

ZoneEstimator ZoneEstimator::for_pond(const farm::Pond& pond, const farm::ZoneModelPolicy& model) {
    ZoneEstimator e;
    e.sync(pond, model);
    return e;
}

void ZoneEstimator::sync(const farm::Pond& pond, const farm::ZoneModelPolicy& model) {
    if (pond_ != pond.id) {  // another pond: nothing carries over
        zones_.clear();
        as_of_.reset();
        pond_ = pond.id;
    }
    alpha_ = model.alpha;
    half_life_h_ = model.half_life_h;
    window_h_ = model.window_h;
    const std::vector<double> priors = prior_shares(pond);
    std::vector<ZoneState> next;
    for (std::size_t i = 0; i < pond.zones.size(); ++i) {
        const auto& z = pond.zones[i];
        ZoneState s;
        if (ZoneState* old = find(z.id))
            s = *old;
        else {
            s.zone = z.id;
            s.share = priors[i];  // a new zone starts where the config expects it
        }
        s.prior = priors[i];
        s.area_m2 = z.rect_m.area_m2();
        next.push_back(std::move(s));
    }
    zones_ = std::move(next);
    std::vector<double> d;
    for (const auto& z : zones_) d.push_back(z.share);
    normalise(d);
    for (std::size_t i = 0; i < zones_.size(); ++i) zones_[i].share = d[i];
}

ZoneEstimator::ZoneState* ZoneEstimator::find(const std::string& zone) {
    for (auto& z : zones_)
        if (z.zone == zone) return &z;
    return nullptr;
}

std::vector<double> ZoneEstimator::shares_at(const farm::UtcTime& t) const {
    std::vector<double> e;
    const double dt_h = as_of_ ? std::max(0.0, farm::hours_between(*as_of_, t)) : 0.0;
    const double keep = std::pow(2.0, -dt_h / half_life_h_);
    for (const auto& z : zones_) e.push_back(z.prior + (z.share - z.prior) * keep);
    return e;
}

void ZoneEstimator::advance(const farm::UtcTime& t) {
    if (as_of_ && !(*as_of_ < t)) return;  // late observations apply at t0, never decay backwards
    const std::vector<double> e = shares_at(t);
    for (std::size_t i = 0; i < zones_.size(); ++i) zones_[i].share = e[i];
    as_of_ = t;
}

std::string ZoneEstimator::observe(ObservationKind kind, const farm::UtcTime& at,
                                   const std::vector<ZoneObservation>& values) {
    std::set<std::string> batch;
    for (const auto& v : values) {
        if (!find(v.zone)) throw std::invalid_argument("no zone '" + v.zone + "' in pond '" + pond_ + "'");
        if (!batch.insert(v.zone).second) throw std::invalid_argument("zone '" + v.zone + "' given twice");
        const bool ok = kind == ObservationKind::kTrayLeftoverPct ? v.value >= 0 && v.value <= 100
                        : kind == ObservationKind::kActivityIndex ? v.value >= 0 && v.value <= 1
                                                                  : v.value >= 0;
        if (!ok || !std::isfinite(v.value))
            throw std::invalid_argument(std::string(to_string(kind)) + " of zone '" + v.zone +
                                        "' out of range: " + std::to_string(v.value));
    }
    if (values.empty()) return "no observations";
    advance(at);
    for (const auto& v : values) find(v.zone)->latest[kind] = {v.value, at};

    // S: the batch plus zones with a recent value of the same kind (their latest values).
    std::vector<std::size_t> s_idx;
    for (std::size_t i = 0; i < zones_.size(); ++i) {
        auto it = zones_[i].latest.find(kind);
        if (it == zones_[i].latest.end()) continue;
        if (batch.count(zones_[i].zone) || std::fabs(farm::hours_between(it->second.at, at)) <= window_h_)
            s_idx.push_back(i);
    }
    double mass = 0, signal_sum = 0;
    std::vector<double> signal(zones_.size(), 0.0);
    for (std::size_t i : s_idx) {
        const double v = zones_[i].latest[kind].value;
        switch (kind) {
            case ObservationKind::kTrayLeftoverPct: signal[i] = zones_[i].share * (1.0 - v / 100.0); break;
            case ObservationKind::kShrimpCount:
            case ObservationKind::kActivityIndex: signal[i] = v * zones_[i].area_m2; break;
        }
        mass += zones_[i].share;
        signal_sum += signal[i];
    }
    if (signal_sum <= 0)
        return std::string(to_string(kind)) + ": every zone observed reads zero, nothing to tell the zones apart";
    for (std::size_t i : s_idx) {
        if (!batch.count(zones_[i].zone)) continue;
        const double q = mass * signal[i] / signal_sum;
        zones_[i].share = (1.0 - alpha_) * zones_[i].share + alpha_ * q;
    }
    std::vector<double> d;
    for (const auto& z : zones_) d.push_back(z.share);
    normalise(d);
    for (std::size_t i = 0; i < zones_.size(); ++i) zones_[i].share = d[i];
    if (s_idx.size() < 2)
        return std::string(to_string(kind)) + " of one zone only, with no recent value elsewhere: estimate unchanged";
    return "";
}

void ZoneEstimator::set_override(const std::string& zone, const ZoneOverride& o) {
    ZoneState* z = find(zone);
    if (!z) throw std::invalid_argument("no zone '" + zone + "' in pond '" + pond_ + "'");
    if (!(o.weight >= 0) || !std::isfinite(o.weight))
        throw std::invalid_argument("override weight must be >= 0, got " + std::to_string(o.weight));
    z->operator_override = o;
}

void ZoneEstimator::clear_override(const std::string& zone) {
    if (ZoneState* z = find(zone)) z->operator_override.reset();
}

void ZoneEstimator::drop_expired_overrides(const farm::UtcTime& now) {
    for (auto& z : zones_)
        if (z.operator_override && !z.operator_override->active_at(now)) z.operator_override.reset();
}

std::vector<ZoneWeight> ZoneEstimator::weights(const farm::UtcTime& now,
                                               const std::vector<std::string>* servable) const {
    const std::vector<double> e = shares_at(now);
    std::vector<ZoneWeight> out;
    double sum = 0;
    for (std::size_t i = 0; i < zones_.size(); ++i) {
        const auto& z = zones_[i];
        ZoneWeight w;
        w.zone = z.zone;
        w.estimate = e[i];
        w.prior = z.prior;
        w.density_index = z.prior > 0 ? e[i] / z.prior : 0.0;
        if (z.operator_override && z.operator_override->active_at(now)) {
            w.overridden = true;
            w.operator_override = z.operator_override;
            w.weight = z.operator_override->weight;
        } else {
            w.weight = e[i];
        }
        if (servable && std::find(servable->begin(), servable->end(), z.zone) == servable->end()) w.weight = 0;
        sum += w.weight;
        out.push_back(std::move(w));
    }
    for (auto& w : out) w.weight = sum > 0 ? w.weight / sum : 0.0;
    return out;
}

json ZoneEstimator::to_json() const {
    json zones = json::array();
    for (const auto& z : zones_) {
        json latest = json::object();
        for (const auto& [k, l] : z.latest) latest[to_string(k)] = {{"value", l.value}, {"at", farm::to_rfc3339(l.at)}};
        json ov = nullptr;
        if (z.operator_override) {
            ov = {{"weight", z.operator_override->weight},
                  {"until", z.operator_override->until ? json(farm::to_rfc3339(*z.operator_override->until)) : json()},
                  {"by", z.operator_override->by}};
        }
        zones.push_back({{"zone", z.zone},
                         {"prior", z.prior},
                         {"area_m2", z.area_m2},
                         {"share", z.share},
                         {"latest", latest},
                         {"override", ov}});
    }
    return {{"format", kEstimatorFormat},
            {"pond", pond_},
            {"alpha", alpha_},
            {"half_life_h", half_life_h_},
            {"window_h", window_h_},
            {"as_of", as_of_ ? json(farm::to_rfc3339(*as_of_)) : json()},
            {"zones", zones}};
}

ZoneEstimator ZoneEstimator::from_json(const json& j) {
    if (!j.is_object()) bad("", "must be an object");
    if (j.value("format", std::string()) != kEstimatorFormat)
        bad("/format", std::string("must be \"") + kEstimatorFormat + "\"");
    ZoneEstimator e;
    if (!j.contains("pond") || !j["pond"].is_string()) bad("/pond", "must be a pond id");
    e.pond_ = j["pond"].get<std::string>();
    e.alpha_ = number_at(j, "alpha", "");
    e.half_life_h_ = number_at(j, "half_life_h", "");
    e.window_h_ = number_at(j, "window_h", "");
    if (!(e.alpha_ > 0 && e.alpha_ <= 1)) bad("/alpha", "must be in (0, 1]");
    if (!(e.half_life_h_ > 0)) bad("/half_life_h", "must be > 0");
    if (!(e.window_h_ > 0)) bad("/window_h", "must be > 0");
    if (j.contains("as_of") && !j["as_of"].is_null()) e.as_of_ = time_at(j["as_of"], "/as_of");
    if (!j.contains("zones") || !j["zones"].is_array()) bad("/zones", "must be an array");
    for (std::size_t i = 0; i < j["zones"].size(); ++i) {
        const json& zj = j["zones"][i];
        const std::string p = "/zones/" + std::to_string(i);
        if (!zj.is_object() || !zj.contains("zone") || !zj["zone"].is_string()) bad(p + "/zone", "must be a zone id");
        ZoneState z;
        z.zone = zj["zone"].get<std::string>();
        z.prior = number_at(zj, "prior", p);
        z.area_m2 = number_at(zj, "area_m2", p);
        z.share = number_at(zj, "share", p);
        if (z.share < 0 || z.prior < 0) bad(p + "/share", "shares and priors must be >= 0");
        if (zj.contains("latest")) {
            if (!zj["latest"].is_object()) bad(p + "/latest", "must be an object");
            for (auto it = zj["latest"].begin(); it != zj["latest"].end(); ++it) {
                auto k = observation_kind_from_string(it.key());
                if (!k) bad(p + "/latest/" + it.key(), "unknown observation kind");
                const std::string lp = p + "/latest/" + it.key();
                if (!it->is_object() || !it->contains("at")) bad(lp, "must be {value, at}");
                z.latest[*k] = {number_at(*it, "value", lp), time_at((*it)["at"], lp + "/at")};
            }
        }
        if (zj.contains("override") && !zj["override"].is_null()) {
            const json& oj = zj["override"];
            const std::string op = p + "/override";
            if (!oj.is_object()) bad(op, "must be an object or null");
            ZoneOverride o;
            o.weight = number_at(oj, "weight", op);
            if (o.weight < 0) bad(op + "/weight", "must be >= 0");
            if (oj.contains("until") && !oj["until"].is_null()) o.until = time_at(oj["until"], op + "/until");
            if (oj.contains("by") && oj["by"].is_string()) o.by = oj["by"].get<std::string>();
            z.operator_override = o;
        }
        e.zones_.push_back(std::move(z));
    }
    return e;
}

bool operator==(const ZoneOverride& a, const ZoneOverride& b) {
    return a.weight == b.weight && a.until == b.until && a.by == b.by;
}

bool operator==(const ZoneEstimator::Latest& a, const ZoneEstimator::Latest& b) {
    return a.value == b.value && a.at == b.at;
}

bool operator==(const ZoneEstimator::ZoneState& a, const ZoneEstimator::ZoneState& b) {
    return a.zone == b.zone && a.prior == b.prior && a.area_m2 == b.area_m2 && a.share == b.share &&
           a.latest == b.latest && a.operator_override == b.operator_override;
}

bool operator==(const ZoneEstimator& a, const ZoneEstimator& b) {
    return a.pond_ == b.pond_ && a.alpha_ == b.alpha_ && a.half_life_h_ == b.half_life_h_ &&
           a.window_h_ == b.window_h_ && a.as_of_ == b.as_of_ && a.zones_ == b.zones_;
}

}  // namespace feeder::planner
