// Merge-patch edits of one section of the farm: patch a copy of the document, validate it whole, keep or refuse.
#include <set>

#include "feeder/farm/config.hpp"
#include "json_reader.hpp"

namespace feeder::farm {
namespace {

using detail::in_quotes;

// Maps the full document's error pointers into the patched object: "/ponds/1/stock/abw_g" -> "/stock/abw_g".
// `prefixes` are the document pointers of the patched object's fields, with what each becomes in the patch.
struct PointerMap {
    std::vector<std::pair<std::string, std::string>> prefixes;  // document prefix -> patch prefix

    ConfigError map(const ConfigError& e) const {
        for (const auto& [doc, patch] : prefixes) {
            if (e.pointer == doc || e.pointer.rfind(doc + "/", 0) == 0)
                return {patch + e.pointer.substr(doc.size()), e.message};
        }
        // Outside the patched object: something else that the change broke. Keep its location in the text.
        return {"", (e.pointer.empty() ? std::string("(document)") : e.pointer) + ": " + e.message};
    }
};

// Splits a patch into the keys this scope may change and errors for the others.
json allowed_part(const json& patch, const std::set<std::string>& allowed, const char* what,
                  std::vector<ConfigError>& errors) {
    json keep = json::object();
    for (auto it = patch.begin(); it != patch.end(); ++it) {
        if (allowed.count(it.key()))
            keep[it.key()] = it.value();
        else {
            std::string list;
            for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
            errors.push_back({detail::ptr("", it.key()),
                              "cannot be changed by a " + std::string(what) + " patch (patchable: " + list + ")"});
        }
    }
    return keep;
}

EditResult finish(const json& doc, const PointerMap& map, std::vector<ConfigError> errors) {
    LoadResult r = load_farm(doc);
    for (const auto& e : r.errors) errors.push_back(map.map(e));
    if (!errors.empty()) return {std::nullopt, std::move(errors)};
    return {std::move(r.farm), {}};
}

std::size_t index_of_pond(const Farm& f, const std::string& id) {
    for (std::size_t i = 0; i < f.ponds.size(); ++i)
        if (f.ponds[i].id == id) return i;
    return f.ponds.size();
}

std::size_t index_of_dispenser(const Farm& f, const std::string& id) {
    for (std::size_t i = 0; i < f.dispensers.size(); ++i)
        if (f.dispensers[i].id == id) return i;
    return f.dispensers.size();
}

}  // namespace

EditResult apply_merge_patch(const Farm& farm, PatchScope scope, const std::string& id, const json& patch) {
    if (!patch.is_object()) return {std::nullopt, {{"", "a merge patch must be a JSON object"}}};
    std::vector<ConfigError> errors;
    json doc = to_json(farm);  // a copy: the input farm is never touched

    switch (scope) {
        case PatchScope::kFarm: {
            json p = allowed_part(patch, {"name", "timezone", "policies", "feeding_table", "buses", "users"}, "farm",
                                  errors);
            // name and timezone live under "farm" in the document, the rest at its top level.
            json farm_part = json::object(), top = json::object();
            for (auto it = p.begin(); it != p.end(); ++it)
                (it.key() == "name" || it.key() == "timezone" ? farm_part : top)[it.key()] = it.value();
            doc["farm"].merge_patch(farm_part);
            doc.merge_patch(top);
            PointerMap map{{{"/farm/name", "/name"},
                            {"/farm/timezone", "/timezone"},
                            {"/farm", ""},
                            {"/policies", "/policies"},
                            {"/feeding_table", "/feeding_table"},
                            {"/buses", "/buses"},
                            {"/users", "/users"}}};
            return finish(doc, map, std::move(errors));
        }
        case PatchScope::kPond: {
            const std::size_t i = index_of_pond(farm, id);
            if (i == farm.ponds.size()) return {std::nullopt, {{"", "no pond " + in_quotes(id)}}};
            json p = allowed_part(patch, {"name", "area_m2", "stock", "meals", "zones"}, "pond", errors);
            doc["ponds"][i].merge_patch(p);
            PointerMap map{{{"/ponds/" + std::to_string(i), ""}}};
            return finish(doc, map, std::move(errors));
        }
        case PatchScope::kDispenser: {
            const std::size_t i = index_of_dispenser(farm, id);
            if (i == farm.dispensers.size()) return {std::nullopt, {{"", "no dispenser " + in_quotes(id)}}};
            json p = allowed_part(
                patch, {"zone", "bus", "unit_id", "position_m", "hopper_capacity_g", "controller", "enabled"},
                "dispenser", errors);
            doc["dispensers"][i].merge_patch(p);
            PointerMap map{{{"/dispensers/" + std::to_string(i), ""}}};
            return finish(doc, map, std::move(errors));
        }
    }
    return {std::nullopt, {{"", "unknown patch scope"}}};
}

EditResult add_dispenser(const Farm& farm, const json& dispenser) {
    if (!dispenser.is_object()) return {std::nullopt, {{"", "a dispenser must be a JSON object"}}};
    json doc = to_json(farm);
    const std::size_t i = doc["dispensers"].size();
    doc["dispensers"].push_back(dispenser);
    PointerMap map{{{"/dispensers/" + std::to_string(i), ""}}};
    return finish(doc, map, {});
}

EditResult remove_dispenser(const Farm& farm, const std::string& dispenser_id) {
    const std::size_t i = index_of_dispenser(farm, dispenser_id);
    if (i == farm.dispensers.size()) return {std::nullopt, {{"", "no dispenser " + in_quotes(dispenser_id)}}};
    Farm out = farm;
    out.dispensers.erase(out.dispensers.begin() + static_cast<std::ptrdiff_t>(i));
    return {std::move(out), {}};
}

}  // namespace feeder::farm
