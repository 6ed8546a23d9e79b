// A JSON Schema subset (the keywords openapi.json uses) so request bodies are checked against the published document.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace feeder::api {

struct SchemaError {
    std::string pointer;  // JSON pointer into the checked value, "" for the root
    std::string detail;
};

// Checks `value` against `schema`; "$ref": "#/..." is resolved in `root` (the whole OpenAPI document).
// Keywords: $ref, type (string or list), enum, const, properties, required, additionalProperties,
// items, minItems, maxItems, minimum, maximum, exclusiveMinimum, exclusiveMaximum, minLength, maxLength,
// pattern, format (date, date-time, time), anyOf, oneOf, allOf, if/then/else. Others (description,
// examples...) are ignored.
std::vector<SchemaError> validate_schema(const nlohmann::json& root, const nlohmann::json& schema,
                                         const nlohmann::json& value);

}  // namespace feeder::api
