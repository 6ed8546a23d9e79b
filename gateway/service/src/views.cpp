// JSON views of dispensers, zones and ponds for the API and the stream.
#include "feeder/service/views.hpp"

#include "feeder/bus/unit_clock.hpp"
#include "feeder/farm/config.hpp"
#include "feeder/planner/allocation.hpp"
#include "feeder/proto/registers.hpp"

namespace feeder::service {

namespace p = feeder::proto;
using api::json;

json dispenser_json(const farm::Dispenser& d, const UnitView* unit) {
    json j = farm::dispenser_json(d);
    json st = {{"online", false},         {"seen", false},
               {"mode", "unknown"},       {"dose_state", "unknown"},
               {"faults", json::array()}, {"hopper_g", nullptr},
               {"mass_g", nullptr},       {"flow_g_s", nullptr},
               {"dose_id", nullptr},      {"progress_pct", nullptr},
               {"duty_pct", nullptr},     {"updated_at", nullptr},
               {"clock", "unknown"},      {"clock_offset_s", nullptr}};
    if (unit && unit->seen) {
        const auto& u = *unit;
        const auto& l = u.last.live;
        const char* mode = p::unit_mode::name(l.mode);
        const char* ds = p::dose_state::name(l.dose_state);
        json faults = json::array();
        for (std::uint32_t b = 0; b < 16; ++b)
            if (l.fault_bits & (1u << b)) {
                const char* n = p::fault_bits::name(b);
                faults.push_back(n ? n : "bit" + std::to_string(b));
            }
        // the unit's clock against its bridge's at the poll (the bridge stamps the poll with its own clock)
        const auto clk = bus::check_unit_clock(l.time_s, static_cast<std::int64_t>(u.last.stamp_ns / 1'000'000));
        st = {{"online", u.online},
              {"seen", true},
              {"compatible", u.compatible},
              {"mode", mode ? mode : "?"},
              {"dose_state", ds ? ds : "?"},
              {"faults", faults},
              {"hopper_g", u.hopper_g ? json(*u.hopper_g) : json(nullptr)},
              {"mass_g", l.mass_filtered_mg / 1000.0},
              {"flow_g_s", l.flow_mg_s / 1000.0},
              {"duty_pct", l.duty},
              {"dose_id", u.dose_id ? json(u.dose_id) : (l.dose_id ? json(l.dose_id) : json(nullptr))},
              {"dose_status", u.dose_status.empty() ? json(nullptr) : json(u.dose_status)},
              {"progress_pct", u.dose_id ? json(u.progress_pct) : json(nullptr)},
              {"updated_at", format_utc(u.updated_ms)},
              {"clock", bus::to_string(clk.state)},
              {"clock_offset_s", clk.state == bus::UnitClockState::kNeverSynced ? json(nullptr) : json(clk.offset_s)}};
    }
    j["state"] = st;
    return j;
}

json zone_json(const farm::Farm& farm, const farm::Pond& pond, const farm::Zone& z,
               const planner::ZoneEstimator* estimator, TimeMs now_ms) {
    json j = {{"id", z.id},
              {"pond", pond.id},
              {"name", z.name},
              {"rect_m", {{"x", z.rect_m.x}, {"y", z.rect_m.y}, {"w", z.rect_m.w}, {"h", z.rect_m.h}}},
              {"neighbours", z.neighbours},
              {"prior_weight", z.prior_weight},
              {"weight", 0.0},
              {"estimate", 0.0},
              {"weight_source", "estimate"},
              {"override", nullptr},
              {"density_index", 1.0}};
    if (!estimator) return j;
    const auto servable = planner::servable_zones(farm, pond);
    for (const auto& zw : estimator->weights(farm::UtcTime{now_ms / 1000}, &servable)) {
        if (zw.zone != z.id) continue;
        j["weight"] = zw.weight;
        j["estimate"] = zw.estimate;
        j["density_index"] = zw.density_index;
        if (zw.overridden && zw.operator_override) {
            j["weight_source"] = "override";
            j["override"] = {
                {"weight", zw.operator_override->weight},
                {"until",
                 zw.operator_override->until ? json(farm::to_rfc3339(*zw.operator_override->until)) : json(nullptr)},
                {"by", zw.operator_override->by}};
        }
    }
    for (const auto& zs : estimator->zones()) {
        if (zs.zone != z.id) continue;
        json latest = json::object();
        for (const auto& [kind, l] : zs.latest)
            latest[planner::to_string(kind)] = {{"value", l.value}, {"at", farm::to_rfc3339(l.at)}};
        j["observations"] = latest;
    }
    return j;
}

json pond_json(const farm::Farm& farm, const farm::Pond& pond, const PondRuntime& rt,
               const planner::ZoneEstimator* estimator, store::Store& store, TimeMs now_ms) {
    // The pond's own config: to_json of a farm holding only this pond. The whole farm's, once per pond, made a
    // stream snapshot of 50 ponds and 500 dispensers 50 serialisations of the farm per client (issue 16).
    farm::Farm only;
    only.ponds.push_back(pond);
    json j = farm::to_json(only).at("ponds").at(0);
    j["paused"] = rt.paused;
    j["paused_reason"] = rt.paused_reason;
    j["paused_until"] = rt.paused && rt.paused_until_ms ? json(format_utc(*rt.paused_until_ms)) : json(nullptr);
    json zones = json::array();
    for (const auto& z : pond.zones) zones.push_back(zone_json(farm, pond, z, estimator, now_ms));
    j["zones"] = zones;
    json cond = {{"do_mg_l", nullptr}, {"temperature_c", nullptr}, {"do_at", nullptr}, {"temperature_at", nullptr}};
    for (const char* kind : {"do_mg_l", "temperature_c"}) {
        store::ObservationFilter f;
        f.pond = pond.id;
        f.kind = kind;
        const auto page = store.list_observations(f, 1);
        if (!page.items.empty()) {
            cond[kind] = page.items.front().value;
            cond[std::string(kind) == "do_mg_l" ? "do_at" : "temperature_at"] = format_utc(page.items.front().at_ms);
        }
    }
    j["conditions"] = cond;
    return j;
}

}  // namespace feeder::service
