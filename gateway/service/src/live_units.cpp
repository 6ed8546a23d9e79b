// LiveUnits: the bridges' unit reports into live state, alarms, the trend history and unit_state messages.
#include "feeder/service/live_units.hpp"

#include <algorithm>

#include "feeder/proto/registers.hpp"

namespace feeder::service {

namespace p = feeder::proto;

namespace {

const farm::Dispenser* by_address(const farm::Farm& farm, const std::string& bus, int unit) {
    for (const auto& d : farm.dispensers)
        if (d.bus == bus && d.unit_id == unit) return &d;
    return nullptr;
}

}  // namespace

std::uint32_t blocking_faults(std::uint32_t bits) {
    return bits & p::fault_bits::kMask & ~p::fault_bits::kTimeUnsynced;
}

std::string fault_list(std::uint32_t bits) {
    std::string names;
    for (std::uint32_t b = 0; b < 16; ++b)
        if (bits & (1u << b)) {
            const char* n = p::fault_bits::name(b);
            names += (names.empty() ? "" : ", ") + (n ? std::string(n) : "bit" + std::to_string(b));
        }
    return names;
}

void LiveUnits::on_identity(const farm::Farm& farm, const bus::UnitIdentityMsg& m, Outbox& out) {
    const auto* d = by_address(farm, m.bus, m.unit);
    if (!d) return;
    Lock lock(mu_);
    auto& lu = units_[d->id];
    auto& u = lu.view;
    if (u.compatible != m.compatible) touch(lu);
    if (u.compatible && !m.compatible)
        raise_event(store_, clock_.now_ms(), store::Severity::kAlarm, "unit_incompatible",
                    d->id + " (" + m.bus + " unit " + std::to_string(m.unit) +
                        ") runs firmware of another protocol: it is not dosed; update its firmware",
                    d->pond, d->id, std::nullopt, out);
    u.compatible = m.compatible;
}

void LiveUnits::on_state(const farm::Farm& farm, const bus::UnitStateMsg& m, Outbox& out) {
    ++reports_;
    const auto* d = by_address(farm, m.bus, m.unit);
    if (!d) return;
    Lock lock(mu_);
    auto& lu = units_[d->id];
    auto& u = lu.view;
    const TimeMs now = clock_.now_ms();
    touch(lu);
    const bool was_online = u.online, was_seen = u.seen;
    // The first report since this gateway started: the unit's alarms still active in the store (raised before a
    // restart, when the ids lived only in the last process's memory) are this unit's, to be cleared as usual;
    // without this an offline or fault alarm raised before a kill -9 stayed active for good (the week run).
    if (!was_seen) {
        store::EventFilter f;
        f.dispenser = d->id;
        f.active = true;
        for (const auto& e : store_.list_events(f, 100).items) {
            std::optional<std::int64_t>* slot = e.kind == "unit_offline" ? &lu.offline_event
                                                : e.kind == "unit_fault" ? &lu.fault_event
                                                                         : nullptr;
            if (slot == nullptr) continue;
            if (*slot) {
                // newest first: an older one of the same kind is a leftover
                store_.clear_event(e.id, now);
                continue;
            }
            *slot = e.id;
        }
        // an adopted fault alarm whose faults are gone: cleared now (the bits below compare with none known)
        if (lu.fault_event && m.online && blocking_faults(m.live.fault_bits) == 0) {
            store_.clear_event(*lu.fault_event, now);
            if (auto e = store_.get_event(*lu.fault_event)) out.push(EventMessage{*e, EventChange::kCleared});
            lu.fault_event.reset();
        }
    }
    u.seen = true;
    u.online = m.online;
    u.last = m;
    u.updated_ms = now;
    if (m.online && m.live.hopper_mg >= 0) u.hopper_g = m.live.hopper_mg / 1000.0;
    if (was_seen && was_online && !m.online && !lu.offline_event)
        lu.offline_event = raise_event(store_, now, store::Severity::kAlarm, "unit_offline",
                                       d->id + " stopped answering on " + m.bus + " (unit " + std::to_string(m.unit) +
                                           "): check its power and the RS-485 line",
                                       d->pond, d->id, std::nullopt, out);
    if (m.online && lu.offline_event) {
        store_.clear_event(*lu.offline_event, now);
        if (auto e = store_.get_event(*lu.offline_event)) out.push(EventMessage{*e, EventChange::kCleared});
        lu.offline_event.reset();
        raise_event(store_, now, store::Severity::kInfo, "unit_online", d->id + " answers again", d->pond, d->id,
                    std::nullopt, out);
    }
    if (m.online) {
        const std::uint32_t bits = blocking_faults(m.live.fault_bits);
        if (bits != blocking_faults(u.fault_bits)) {
            if (lu.fault_event) {
                store_.clear_event(*lu.fault_event, now);
                if (auto e = store_.get_event(*lu.fault_event)) out.push(EventMessage{*e, EventChange::kCleared});
                lu.fault_event.reset();
            }
            if (bits) {
                const std::string text = d->id + " reports " + fault_list(bits) + ": it will not dose until cleared";
                lu.fault_event = raise_event(store_, now, store::Severity::kAlarm, "unit_fault", text, d->pond, d->id,
                                             std::nullopt, out);
            } else
                raise_event(store_, now, store::Severity::kInfo, "unit_fault_cleared", d->id + ": faults cleared",
                            d->pond, d->id, std::nullopt, out);
        }
        u.fault_bits = m.live.fault_bits;
    }
    // The trend history: every sample, queued for the store's next batch (it returns at once; the store
    // rolls old samples up into minutes and hours). A full queue drops the sample and counts it.
    const std::int64_t st = steady_ms();
    store_.record_state({d->id, now, u.hopper_g,
                         m.online ? std::optional<double>(m.live.mass_filtered_mg / 1000.0) : std::nullopt, m.online});
    // Live stream: at once when something an operator sees changes, else at most 2 per second
    // per unit (the mass of a running dose moves smoothly; 5 Hz per unit to every browser is waste).
    const bool changed = m.online != lu.streamed_online || m.live.mode != lu.streamed_mode ||
                         m.live.dose_state != lu.streamed_dose_state || m.live.fault_bits != lu.streamed_faults;
    if (changed || st - lu.streamed_steady_ms >= 500) {
        lu.streamed_steady_ms = st;
        lu.streamed_online = m.online;
        lu.streamed_mode = m.live.mode;
        lu.streamed_dose_state = m.live.dose_state;
        lu.streamed_faults = m.live.fault_bits;
        out.push(UnitStateMessage{*d, u});
    }
}

void LiveUnits::on_bus_health(const bus::BusHealthMsg& m) {
    Lock lock(mu_);
    bus_health_[m.bus] = m;
}

void LiveUnits::note_progress(const std::string& dispenser, std::uint32_t dose_id, double progress_pct) {
    Lock lock(mu_);
    auto& lu = units_[dispenser];
    touch(lu);
    auto& u = lu.view;
    u.dose_id = dose_id;
    u.progress_pct = progress_pct;
    u.dose_status = "running";
}

void LiveUnits::note_result(const farm::Dispenser* d, const std::string& dispenser, std::uint32_t dose_id,
                            const std::string& status, std::optional<double> delivered_g, double target_g,
                            Outbox& out) {
    Lock lock(mu_);
    // the hopper lost what was delivered; the unit's own figure replaces this at its next poll
    auto& lu = units_[dispenser];
    touch(lu);
    auto& u = lu.view;
    if (u.hopper_g && delivered_g) u.hopper_g = std::max(0.0, *u.hopper_g - *delivered_g);
    u.dose_id = dose_id;
    u.dose_status = status;
    if (target_g > 0 && delivered_g) u.progress_pct = std::min(100.0, 100.0 * *delivered_g / target_g);
    if (d) out.push(UnitStateMessage{*d, u});
}

UnitStateMessage LiveUnits::refill(const farm::Dispenser& d, double mass_g) {
    Lock lock(mu_);
    auto& lu = units_[d.id];
    touch(lu);
    auto& u = lu.view;
    u.hopper_g = mass_g;
    return {d, u};
}

void LiveUnits::forget(const std::string& dispenser) {
    Lock lock(mu_);
    if (units_.erase(dispenser) != 0) {
        ++changes_;
        changes_seen_.store(changes_, std::memory_order_release);
    }
}

UnitView LiveUnits::view(const std::string& dispenser) const {
    Lock lock(mu_);
    auto it = units_.find(dispenser);
    return it == units_.end() ? UnitView{} : it->second.view;
}

std::map<std::string, UnitView> LiveUnits::views() const {
    Lock lock(mu_);
    std::map<std::string, UnitView> v;
    for (const auto& [id, u] : units_) v.emplace(id, u.view);
    return v;
}

std::uint64_t LiveUnits::changed_since(std::uint64_t since, std::map<std::string, UnitView>& out) const {
    Lock lock(mu_);
    for (const auto& [id, u] : units_)
        if (u.changed > since || since == 0) out.insert_or_assign(id, u.view);
    return changes_;
}

planner::Availability LiveUnits::availability(const farm::Farm& farm, const std::string& pond) const {
    Lock lock(mu_);
    planner::Availability in;
    for (const auto* d : farm.dispensers_in_pond(pond)) {
        planner::DispenserStatus a;
        a.enabled = d->enabled;
        auto it = units_.find(d->id);
        if (it != units_.end() && it->second.view.seen) {
            const auto& u = it->second.view;
            a.online = u.online && u.compatible;
            a.faulted = blocking_faults(u.fault_bits) != 0 || u.last.live.mode == p::unit_mode::kNotConfigured;
            a.hopper_g = u.hopper_g;
        }
        in[d->id] = a;
    }
    return in;
}

std::map<std::string, bus::BusHealthMsg> LiveUnits::buses() const {
    Lock lock(mu_);
    return bus_health_;
}

int LiveUnits::online_count() const {
    Lock lock(mu_);
    int online = 0;
    for (const auto& [id, u] : units_) online += u.view.online;
    return online;
}

}  // namespace feeder::service
