// Meal allocation in integer 0.1 g units: zone targets, equal in-zone split under hopper caps, neighbour
// failover, pond-wide spill, min-dose merging and dose cutting.
#include "feeder/planner/allocation.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "text.hpp"

namespace feeder::planner {
namespace {

using Dg = std::int64_t;  // 0.1 g
constexpr Dg kUnlimited = std::numeric_limits<Dg>::max() / 4;

Dg to_dg(double g) { return static_cast<Dg>(std::llround(g * 10.0)); }
double to_g(Dg dg) { return static_cast<double>(dg) / 10.0; }

// Largest-remainder apportionment of `total` units by `weights` (>= 0, not all 0): sums to total exactly.
std::vector<Dg> apportion(Dg total, const std::vector<double>& weights) {
    double sum = 0;
    for (double w : weights) sum += w;
    std::vector<Dg> out(weights.size(), 0);
    if (sum <= 0 || total <= 0) return out;
    std::vector<std::pair<double, std::size_t>> rema;
    Dg given = 0;
    for (std::size_t i = 0; i < weights.size(); ++i) {
        const double exact = static_cast<double>(total) * weights[i] / sum;
        out[i] = static_cast<Dg>(std::floor(exact));
        given += out[i];
        rema.push_back({exact - static_cast<double>(out[i]), i});
    }
    // ties go to the earlier zone, so the result does not depend on sort stability
    std::sort(rema.begin(), rema.end(), [](const auto& a, const auto& b) {
        return a.first != b.first ? a.first > b.first : a.second < b.second;
    });
    for (std::size_t k = 0; given < total && k < rema.size(); ++k, ++given) out[rema[k].second] += 1;
    return out;
}

struct Slot {
    const farm::Dispenser* d = nullptr;
    std::size_t zone = 0;
    bool up = false;      // can serve if its hopper had feed: enabled, online, not faulted
    bool serves = false;  // up and feed above the margin (or hoppers ignored)
    Dg cap = 0;           // most it can take in this meal
    Dg got = 0;
    std::string why_not;  // when !serves
    std::optional<double> hopper_g;
    double remaining_g = 0;  // hopper content after earlier meals of the plan
};

struct Work {
    const farm::Farm& farm;
    const farm::Pond& pond;
    std::vector<Slot> slots;
    std::vector<double> weight;  // per pond zone, normalised
    std::vector<std::string>* notes = nullptr;

    void note(const std::string& s) {
        if (notes && std::find(notes->begin(), notes->end(), s) == notes->end()) notes->push_back(s);
    }
    std::size_t zone_index(const std::string& id) const {
        for (std::size_t i = 0; i < pond.zones.size(); ++i)
            if (pond.zones[i].id == id) return i;
        return pond.zones.size();
    }
    bool zone_has_room(std::size_t z) const {
        for (const auto& s : slots)
            if (s.zone == z && s.serves && s.got < s.cap) return true;
        return false;
    }
    bool zone_serves(std::size_t z) const {
        for (const auto& s : slots)
            if (s.zone == z && s.serves) return true;
        return false;
    }
    // Equal increments over the zone's dispensers with room, up to their caps. Returns what was placed.
    Dg fill_zone(std::size_t z, Dg amount) {
        Dg placed = 0;
        while (amount > 0) {
            std::vector<Slot*> open;
            for (auto& s : slots)
                if (s.zone == z && s.serves && s.got < s.cap) open.push_back(&s);
            if (open.empty()) break;
            const Dg each = amount / static_cast<Dg>(open.size());
            for (Slot* s : open) {
                const Dg give = each > 0 ? std::min(each, s->cap - s->got) : (amount > 0 ? 1 : 0);
                s->got += give;
                amount -= give;
                placed += give;
            }
        }
        return placed;
    }
};

// Steps 1-3. Returns the unserved mass; adds notes when `w.notes` is set.
Dg split(Work& w, Dg total) {
    const auto& zones = w.pond.zones;
    const std::vector<Dg> target = apportion(total, w.weight);
    std::vector<Dg> over(zones.size(), 0);

    // dispensers that cannot serve, and where their share goes
    for (const auto& s : w.slots) {
        if (s.serves) continue;
        const bool mates = w.zone_serves(s.zone);
        w.note(s.d->id + " " + s.why_not + ": gets nothing" +
               (mates ? "; its share goes to the other dispensers of zone " + zones[s.zone].id : ""));
    }
    // pass 1: each zone's own dispensers
    for (std::size_t z = 0; z < zones.size(); ++z) {
        if (target[z] == 0) continue;
        over[z] = target[z] - w.fill_zone(z, target[z]);
    }
    // pass 2: listed neighbours, in order
    for (std::size_t z = 0; z < zones.size(); ++z) {
        if (over[z] == 0) continue;
        const std::string why = w.zone_serves(z) ? "zone " + zones[z].id + ": its hoppers cannot hold its share"
                                                 : "zone " + zones[z].id + " cannot be served";
        for (const auto& nb_id : zones[z].neighbours) {
            const std::size_t nb = w.zone_index(nb_id);
            if (nb >= zones.size() || over[z] == 0) continue;
            const Dg placed = w.fill_zone(nb, over[z]);
            if (placed > 0) w.note(why + ": the rest goes to neighbour zone " + nb_id);
            over[z] -= placed;
        }
        if (over[z] > 0) w.note(why + " and its neighbours cannot take it all: spread over the pond");
    }
    // pass 3: the pond's zones with room, by weight (equal when their weights are all 0)
    Dg rest = 0;
    for (Dg o : over) rest += o;
    while (rest > 0) {
        std::vector<std::size_t> open;
        std::vector<double> wts;
        double sum = 0;
        for (std::size_t z = 0; z < zones.size(); ++z)
            if (w.zone_has_room(z)) {
                open.push_back(z);
                wts.push_back(w.weight[z]);
                sum += w.weight[z];
            }
        if (open.empty()) break;
        if (sum <= 0) std::fill(wts.begin(), wts.end(), 1.0);
        const std::vector<Dg> share = apportion(rest, wts);
        Dg progress = 0;
        for (std::size_t k = 0; k < open.size(); ++k) progress += w.fill_zone(open[k], share[k]);
        if (progress == 0) break;
        rest -= progress;
    }
    return rest;
}

Slot* merge_target(Work& w, const Slot& from, Dg amount) {
    auto best_in = [&](auto&& accept) -> Slot* {
        Slot* best = nullptr;
        for (auto& s : w.slots) {
            if (&s == &from || s.got == 0 || !s.serves || s.cap - s.got < amount || !accept(s)) continue;
            if (!best || s.got > best->got) best = &s;
        }
        return best;
    };
    if (Slot* s = best_in([&](const Slot& s) { return s.zone == from.zone; })) return s;
    for (const auto& nb_id : w.pond.zones[from.zone].neighbours) {
        const std::size_t nb = w.zone_index(nb_id);
        if (Slot* s = best_in([&](const Slot& s) { return s.zone == nb; })) return s;
    }
    return best_in([](const Slot&) { return true; });
}

// Step 4a: shares below the minimum dose go onto another dispenser. Returns the mass that could not be sent.
Dg merge_small(Work& w, Dg min_dg, std::string& reason) {
    Dg dropped = 0;
    for (;;) {
        Slot* small = nullptr;
        std::size_t nonzero = 0;
        for (auto& s : w.slots) {
            if (s.got == 0) continue;
            ++nonzero;
            if (s.got < min_dg && (!small || s.got < small->got)) small = &s;
        }
        if (!small) break;
        if (nonzero == 1) {
            reason = "the meal (" + detail::grams(to_g(small->got)) + ") is below min_dose_g " +
                     detail::grams(to_g(min_dg)) + ": not sent";
            w.note(reason);
            dropped += small->got;
            small->got = 0;
            break;
        }
        if (Slot* to = merge_target(w, *small, small->got)) {
            w.note(small->d->id + " share below min_dose_g " + detail::grams(to_g(min_dg)) + ": merged onto " +
                   to->d->id);
            to->got += small->got;
            small->got = 0;
        } else {
            reason = small->d->id + " share below min_dose_g and no other dispenser has room for it: not sent";
            w.note(reason);
            dropped += small->got;
            small->got = 0;
        }
    }
    return dropped;
}

std::vector<double> cut_doses(Dg mass, Dg max_dg) {
    std::vector<double> doses;
    if (mass <= 0) return doses;
    const Dg n = (mass + max_dg - 1) / max_dg;
    const Dg each = mass / n, extra = mass % n;
    for (Dg i = 0; i < n; ++i) doses.push_back(to_g(each + (i < extra ? 1 : 0)));
    return doses;
}

std::string unavailable_reason(const farm::Dispenser& d, const DispenserStatus* st) {
    if (!d.enabled) return "is disabled in the config";
    if (!st) return "has no state reported";
    if (!st->enabled) return "is disabled";
    if (!st->online) return "is offline";
    if (st->faulted) return "is faulted";
    return "";
}

}  // namespace

std::vector<std::string> servable_zones(const farm::Farm& farm, const farm::Pond& pond) {
    std::vector<std::string> out;
    for (const auto& z : pond.zones)
        for (const auto* d : farm.dispensers_in_zone(z.id))
            if (d->enabled && d->pond == pond.id) {
                out.push_back(z.id);
                break;
            }
    return out;
}

MealAllocation allocate_meal(const farm::Farm& farm, const std::string& pond_id, const std::string& meal_id,
                             double total_g, const std::vector<ZoneWeight>& weights, const Availability& availability,
                             const AllocationOptions& options) {
    const farm::Pond* pond = farm.find_pond(pond_id);
    if (!pond) throw std::invalid_argument("no pond '" + pond_id + "'");
    const farm::Policies& pol = farm.policies;

    MealAllocation out;
    out.meal = meal_id;
    const Dg total = std::max<Dg>(0, to_dg(total_g));
    out.total_g = to_g(total);

    Work w{farm, *pond, {}, std::vector<double>(pond->zones.size(), 0.0), &out.notes};
    for (std::size_t z = 0; z < pond->zones.size(); ++z)
        for (const auto& zw : weights)
            if (zw.zone == pond->zones[z].id) w.weight[z] = std::max(0.0, zw.weight);
    {
        double sum = 0;
        for (double x : w.weight) sum += x;
        for (double& x : w.weight) x = sum > 0 ? x / sum : 0.0;
    }

    for (const farm::Dispenser* d : farm.dispensers_in_pond(pond->id)) {
        Slot s;
        s.d = d;
        s.zone = w.zone_index(d->zone);
        if (s.zone >= pond->zones.size()) continue;  // cannot happen in a validated farm
        auto it = availability.find(d->id);
        const DispenserStatus* st = it == availability.end() ? nullptr : &it->second;
        s.why_not = unavailable_reason(*d, st);
        s.up = s.why_not.empty();
        const double used = options.hopper_used_g.count(d->id) ? options.hopper_used_g.at(d->id) : 0.0;
        if (st) s.hopper_g = st->hopper_g;
        if (s.up && options.ignore_hoppers) {
            s.serves = true;
            s.cap = kUnlimited;
        } else if (s.up) {
            const double content = st->hopper_g ? *st->hopper_g : d->hopper_capacity_g;
            s.remaining_g = content - used;
            const double usable = s.remaining_g - pol.refill_margin_g;
            s.cap = usable > 0 ? static_cast<Dg>(std::floor(usable * 10.0 + 1e-9)) : 0;
            s.serves = s.cap > 0;
            if (!st->hopper_g) out.notes.push_back(d->id + ": hopper content unknown, up to its capacity assumed");
            if (!s.serves)
                s.why_not = used > 0 ? "has its hopper used up by earlier meals (refill)"
                                     : "has its hopper empty (" + detail::grams(content) + ", refill margin " +
                                           detail::grams(pol.refill_margin_g) + ")";
        }
        w.slots.push_back(s);
    }

    if (total > 0) {
        double wsum = 0;
        for (double x : w.weight) wsum += x;
        Dg unserved = 0;
        if (wsum <= 0) {
            unserved = total;
            out.unserved_reason = "every zone weight is 0 (no zone with an enabled dispenser, or overrides at 0)";
            out.notes.push_back(out.unserved_reason);
        } else {
            // the split with full hoppers, to know what each dispenser should have had (refills)
            Work ideal = w;
            ideal.notes = nullptr;
            for (auto& s : ideal.slots) {
                s.serves = s.up;
                s.cap = s.up ? kUnlimited : 0;
            }
            split(ideal, total);
            for (const auto& s : ideal.slots) out.full_hopper_g[s.d->id] = to_g(s.got);

            unserved = split(w, total);
            if (unserved > 0) {
                bool any_up = false;
                for (const auto& s : w.slots) any_up = any_up || s.up;
                out.unserved_reason = any_up ? "the pond's hoppers cannot hold the meal above the refill margin"
                                             : "no dispenser of the pond can serve";
                out.notes.push_back(out.unserved_reason + ": " + detail::grams(to_g(unserved)) + " unserved");
            }
            if (options.refill_requests) {
                for (std::size_t i = 0; i < w.slots.size(); ++i) {
                    const Slot& s = w.slots[i];
                    const Slot& full = ideal.slots[i];
                    if (!s.up || !s.hopper_g || full.got <= s.got) continue;
                    // enough for its full share above the margin, within the hopper's capacity
                    const double want = std::min(s.d->hopper_capacity_g, to_g(full.got) + pol.refill_margin_g);
                    const double needed = std::ceil((want - s.remaining_g) * 10.0 - 1e-9) / 10.0;
                    if (needed > 0) out.refill_requests.push_back({s.d->id, needed, s.hopper_g, meal_id});
                }
            }
            std::string merge_reason;
            const Dg dropped = merge_small(w, to_dg(pol.min_dose_g), merge_reason);
            if (dropped > 0) {
                unserved += dropped;
                out.unserved_reason =
                    out.unserved_reason.empty() ? merge_reason : out.unserved_reason + "; " + merge_reason;
            }
        }
        out.unserved_g = to_g(unserved);
    }

    const Dg max_dg = std::max<Dg>(1, to_dg(pol.max_dose_g));
    for (std::size_t z = 0; z < pond->zones.size(); ++z) {
        Dg mass = 0;
        for (const auto& s : w.slots)
            if (s.zone == z) mass += s.got;
        out.zones.push_back({pond->zones[z].id, w.weight[z], to_g(mass)});
    }
    for (const auto& s : w.slots)
        if (s.got > 0)
            out.dispensers.push_back({s.d->id, pond->zones[s.zone].id, to_g(s.got), cut_doses(s.got, max_dg)});
    return out;
}

MealAllocation allocate_meal(const farm::Farm& farm, const std::string& pond_id, const std::string& meal_id,
                             double total_g, const ZoneEstimator& zones, const farm::UtcTime& now,
                             const Availability& availability) {
    const farm::Pond* pond = farm.find_pond(pond_id);
    if (!pond) throw std::invalid_argument("no pond '" + pond_id + "'");
    ZoneEstimator est = zones;
    est.sync(*pond, farm.policies.zone_model);
    const std::vector<std::string> servable = servable_zones(farm, *pond);
    return allocate_meal(farm, pond_id, meal_id, total_g, est.weights(now, &servable), availability);
}

}  // namespace feeder::planner
