// Loading, validating, writing and editing the farm config (JSON, "format": "feeder-farm/1").
//
// Every check reports the JSON pointer of the field and a message saying what to fix; all errors are collected,
// not only the first. Unknown keys are errors (a typo must not be silently ignored). The format is described
// in config/README.md; config/farm-example.json is a complete example.
//
// Edits are RFC 7396 merge patches onto one section (the farm-level fields, one pond or one dispenser). They
// validate the whole farm after the change and return either the new farm or the errors: the input is never
// changed and nothing is half-applied.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/farm/farm.hpp"

namespace feeder::farm {

using json = nlohmann::json;

inline constexpr const char* kFarmFormat = "feeder-farm/1";

struct ConfigError {
    std::string pointer;  // RFC 6901 JSON pointer of the offending field ("/ponds/1/zones/0/rect_m/w"), "" = whole
    std::string message;  // what is wrong and what to do, e.g. "must be > 0 m, got -3"
};
bool operator==(const ConfigError& a, const ConfigError& b);
std::string to_string(const ConfigError& e);  // "/ponds/1/area_m2: must be > 0 m², got -3"

struct LoadResult {
    std::optional<Farm> farm;         // set iff errors is empty
    std::vector<ConfigError> errors;  // all of them, section by section (format, farm, tables, ponds, ...)
    bool ok() const { return farm.has_value(); }
};

LoadResult load_farm(const json& doc);
// Reads and parses the file first; an unreadable file or a JSON syntax error is one error at pointer "".
LoadResult load_farm_file(const std::filesystem::path& path);

// The config document of a farm, every default written out: load_farm(to_json(f)).farm == f.
json to_json(const Farm& farm);
// One dispenser as it stands in that document (the API's Dispenser view adds the live state to it).
json dispenser_json(const Dispenser& d);

// ---- edits ---------------------------------------------------------------------------------------------------
enum class PatchScope {
    kFarm,       // id ignored; patch keys: name, timezone, policies, feeding_table, buses, users
    kPond,       // id = pond id; patch keys: name, area_m2, stock, meals, zones (not id)
    kDispenser,  // id = dispenser id; patch keys: zone, bus, unit_id, position_m, hopper_capacity_g, controller,
                 // enabled (not id, not pond)
};

// The outcome of an edit. Errors point into the patched object ("/stock/abw_g" for a pond patch). A change that
// breaks something outside it (a zone shrunk so that a dispenser now lies outside) is reported at pointer ""
// with the farm-level pointer of the broken field at the start of the message.
struct EditResult {
    std::optional<Farm> farm;
    std::vector<ConfigError> errors;
    bool ok() const { return farm.has_value(); }
};

// RFC 7396: objects merge recursively, null removes a key (its default applies again), arrays are replaced whole.
// An unknown pond or dispenser id is one error at pointer "" ("no pond 'x'").
EditResult apply_merge_patch(const Farm& farm, PatchScope scope, const std::string& id, const json& patch);
// A new dispenser, given as its full config object; errors point into that object.
EditResult add_dispenser(const Farm& farm, const json& dispenser);
EditResult remove_dispenser(const Farm& farm, const std::string& dispenser_id);

}  // namespace feeder::farm
