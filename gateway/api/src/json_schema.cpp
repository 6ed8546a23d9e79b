// JSON Schema subset validator: enough of 2020-12 for the request bodies in openapi.json.
#include "feeder/api/json_schema.hpp"

#include <cmath>
#include <optional>
#include <regex>

namespace feeder::api {
namespace {

using nlohmann::json;

constexpr std::size_t kPatternMax = 1024;  // bytes of a string a `pattern` is matched against

std::string escape_token(const std::string& key) {
    std::string out;
    for (char c : key) {
        if (c == '~')
            out += "~0";
        else if (c == '/')
            out += "~1";
        else
            out += c;
    }
    return out;
}

bool has_type(const json& v, const std::string& t) {
    if (t == "null") return v.is_null();
    if (t == "boolean") return v.is_boolean();
    if (t == "object") return v.is_object();
    if (t == "array") return v.is_array();
    if (t == "string") return v.is_string();
    if (t == "number") return v.is_number();
    if (t == "integer") {
        if (v.is_number_integer()) return true;
        if (v.is_number_float()) {
            // A float with no fraction is an integer (2.0, 1e3), within what the core reads it into: an int64.
            // 1e300 is not one (casting it to long long, as this once did, is undefined behaviour).
            const double d = v.get<double>();
            return std::isfinite(d) && d >= -9223372036854775808.0 && d < 9223372036854775808.0 && std::trunc(d) == d;
        }
        return false;
    }
    return false;
}

std::string type_phrase(const json& type) {
    if (type.is_string()) return type.get<std::string>();
    std::string out;
    for (std::size_t i = 0; i < type.size(); ++i) {
        if (i) out += i + 1 == type.size() ? " or " : ", ";
        out += type[i].get<std::string>();
    }
    return out;
}

bool digits(const std::string& s, std::size_t at, std::size_t n) {
    if (at + n > s.size()) return false;
    for (std::size_t i = at; i < at + n; ++i)
        if (s[i] < '0' || s[i] > '9') return false;
    return true;
}

// YYYY-MM-DD at `at` (syntax only; whether 2024-02-30 exists is the core's business).
bool is_date_at(const std::string& s, std::size_t at) {
    return digits(s, at, 4) && s[at + 4] == '-' && digits(s, at + 5, 2) && s[at + 7] == '-' && digits(s, at + 8, 2);
}

// Hand-written, not std::regex: libstdc++ matches `\d+` by recursing once per character, so a fraction of seconds
// of 60,000 digits overflowed the stack and took the gateway down (found by fuzz_api_http).
bool matches_format(const std::string& format, const std::string& s) {
    if (format == "date") return s.size() == 10 && is_date_at(s, 0);
    if (format == "date-time") {
        // RFC 3339: YYYY-MM-DDTHH:MM:SS[.fraction](Z|+HH:MM|-HH:MM)
        if (s.size() < 20 || !is_date_at(s, 0) || (s[10] != 'T' && s[10] != 't')) return false;
        if (!digits(s, 11, 2) || s[13] != ':' || !digits(s, 14, 2) || s[16] != ':' || !digits(s, 17, 2)) return false;
        std::size_t i = 19;
        if (s[i] == '.') {
            const std::size_t first = ++i;
            while (i < s.size() && s[i] >= '0' && s[i] <= '9') ++i;
            if (i == first) return false;
        }
        const std::string zone = s.substr(i);
        if (zone == "Z" || zone == "z") return true;
        return zone.size() == 6 && (zone[0] == '+' || zone[0] == '-') && digits(zone, 1, 2) && zone[3] == ':' &&
               digits(zone, 4, 2);
    }
    if (format == "time")
        return (s.size() == 5 || (s.size() == 8 && s[5] == ':' && digits(s, 6, 2))) && digits(s, 0, 2) && s[2] == ':' &&
               digits(s, 3, 2);
    return true;  // unknown formats are annotations
}

// Length in code points, as JSON Schema counts it.
std::size_t utf8_length(const std::string& s) {
    std::size_t n = 0;
    for (unsigned char c : s)
        if ((c & 0xC0) != 0x80) ++n;
    return n;
}

std::string num(const json& j) { return j.dump(); }

// A non-negative integer keyword (minLength...), however the schema's number was stored.
std::optional<std::size_t> count(const json& j) {
    if (!j.is_number_integer() || j.get<long long>() < 0) return std::nullopt;
    return static_cast<std::size_t>(j.get<long long>());
}

class Validator {
public:
    explicit Validator(const json& root) : root_(root) {}

    void check(const json& schema, const json& v, const std::string& ptr, std::vector<SchemaError>& out,
               int depth = 0) const {
        if (depth > 64) {
            out.push_back({ptr, "schema nests too deeply"});
            return;
        }
        if (schema.is_boolean()) {
            if (!schema.get<bool>()) out.push_back({ptr, "is not allowed here"});
            return;
        }
        if (!schema.is_object()) return;
        if (auto it = schema.find("$ref"); it != schema.end() && it->is_string()) {
            const std::string ref = it->get<std::string>();
            if (ref.rfind('#', 0) != 0) {
                out.push_back({ptr, "schema reference " + ref + " is not local"});
                return;
            }
            const json* target = nullptr;
            try {
                target = &root_.at(json::json_pointer(ref.substr(1)));
            } catch (const json::exception&) {
                out.push_back({ptr, "schema reference " + ref + " does not resolve"});
                return;
            }
            check(*target, v, ptr, out, depth + 1);
            // 2020-12 allows siblings of $ref; they apply as well.
        }
        if (auto it = schema.find("type"); it != schema.end()) {
            bool ok = false;
            if (it->is_string())
                ok = has_type(v, it->get<std::string>());
            else if (it->is_array())
                for (const auto& t : *it) ok = ok || (t.is_string() && has_type(v, t.get<std::string>()));
            if (!ok) {
                out.push_back({ptr, "must be " + type_phrase(*it)});
                return;  // the other keywords would only repeat the same complaint
            }
        }
        if (auto it = schema.find("enum"); it != schema.end() && it->is_array()) {
            bool ok = false;
            for (const auto& e : *it) ok = ok || e == v;
            if (!ok) {
                std::string list;
                for (const auto& e : *it) list += (list.empty() ? "" : ", ") + e.dump();
                out.push_back({ptr, "must be one of " + list});
            }
        }
        if (auto it = schema.find("const"); it != schema.end() && *it != v)
            out.push_back({ptr, "must be " + it->dump()});
        if (v.is_number()) check_number(schema, v, ptr, out);
        if (v.is_string()) check_string(schema, v.get<std::string>(), ptr, out);
        if (v.is_array()) check_array(schema, v, ptr, out, depth);
        if (v.is_object()) check_object(schema, v, ptr, out, depth);
        for (const char* kw : {"anyOf", "oneOf"}) {
            auto it = schema.find(kw);
            if (it == schema.end() || !it->is_array()) continue;
            int matched = 0;
            std::vector<SchemaError> first;
            for (const auto& sub : *it) {
                std::vector<SchemaError> errs;
                check(sub, v, ptr, errs, depth + 1);
                if (errs.empty())
                    ++matched;
                else if (first.empty())
                    first = errs;
            }
            bool ok = std::string(kw) == "anyOf" ? matched >= 1 : matched == 1;
            if (!ok) {
                if (matched == 0 && !first.empty())
                    out.insert(out.end(), first.begin(), first.end());
                else
                    out.push_back({ptr, "matches more than one of the allowed forms"});
            }
        }
        if (auto it = schema.find("allOf"); it != schema.end() && it->is_array())
            for (const auto& sub : *it) check(sub, v, ptr, out, depth + 1);
        // if/then/else: a rule that depends on another field (an observation's range by its kind)
        if (auto it = schema.find("if"); it != schema.end()) {
            std::vector<SchemaError> cond;
            check(*it, v, ptr, cond, depth + 1);
            auto branch = schema.find(cond.empty() ? "then" : "else");
            if (branch != schema.end()) check(*branch, v, ptr, out, depth + 1);
        }
    }

private:
    void check_number(const json& s, const json& v, const std::string& ptr, std::vector<SchemaError>& out) const {
        // One complaint per value, the first bound it breaks: exclusive before inclusive, so -5 against
        // {exclusiveMinimum: 0, minimum: 1} is "greater than 0", once (a form shows one error per field).
        const double d = v.get<double>();
        auto bound = [&](const char* kw) -> const json* {
            auto it = s.find(kw);
            return it != s.end() && it->is_number() ? &*it : nullptr;
        };
        if (const json* b = bound("exclusiveMinimum"); b && d <= b->get<double>())
            out.push_back({ptr, "must be greater than " + num(*b)});
        else if (const json* b = bound("minimum"); b && d < b->get<double>())
            out.push_back({ptr, "must be at least " + num(*b)});
        else if (const json* b = bound("exclusiveMaximum"); b && d >= b->get<double>())
            out.push_back({ptr, "must be less than " + num(*b)});
        else if (const json* b = bound("maximum"); b && d > b->get<double>())
            out.push_back({ptr, "must be at most " + num(*b)});
    }

    void check_string(const json& s, const std::string& v, const std::string& ptr,
                      std::vector<SchemaError>& out) const {
        const std::size_t len = utf8_length(v);
        if (auto it = s.find("minLength"); it != s.end() && count(*it) && len < *count(*it))
            out.push_back(
                {ptr, *count(*it) == 1 ? "must not be empty" : "must be at least " + num(*it) + " characters"});
        if (auto it = s.find("maxLength"); it != s.end() && count(*it) && len > *count(*it))
            out.push_back({ptr, "must be at most " + num(*it) + " characters"});
        if (auto it = s.find("pattern"); it != s.end() && it->is_string()) {
            // std::regex recurses per character matched: a string longer than kPatternMax is refused unmatched
            // (openapi.json's patterns allow at most 64 characters).
            try {
                if (v.size() > kPatternMax ||
                    !std::regex_search(v, std::regex(it->get<std::string>(), std::regex::ECMAScript)))
                    out.push_back({ptr, "must match " + it->get<std::string>()});
            } catch (const std::regex_error&) {
                out.push_back({ptr, "schema pattern " + it->get<std::string>() + " is not a valid regex"});
            }
        }
        if (auto it = s.find("format"); it != s.end() && it->is_string() && !matches_format(it->get<std::string>(), v))
            out.push_back({ptr, "must be a " + it->get<std::string>() +
                                    (it->get<std::string>() == "date-time" ? " (RFC 3339, e.g. 2024-05-01T06:30:00Z)"
                                     : it->get<std::string>() == "date"    ? " (YYYY-MM-DD)"
                                                                           : " (HH:MM)")});
    }

    void check_array(const json& s, const json& v, const std::string& ptr, std::vector<SchemaError>& out,
                     int depth) const {
        if (auto it = s.find("minItems"); it != s.end() && count(*it) && v.size() < *count(*it))
            out.push_back({ptr, "must have at least " + num(*it) + " items"});
        if (auto it = s.find("maxItems"); it != s.end() && count(*it) && v.size() > *count(*it))
            out.push_back({ptr, "must have at most " + num(*it) + " items"});
        if (auto it = s.find("items"); it != s.end())
            for (std::size_t i = 0; i < v.size(); ++i) check(*it, v[i], ptr + "/" + std::to_string(i), out, depth + 1);
    }

    void check_object(const json& s, const json& v, const std::string& ptr, std::vector<SchemaError>& out,
                      int depth) const {
        if (auto it = s.find("required"); it != s.end() && it->is_array())
            for (const auto& name : *it)
                if (name.is_string() && !v.contains(name.get<std::string>()))
                    out.push_back({ptr + "/" + escape_token(name.get<std::string>()), "is required"});
        const json* props = nullptr;
        if (auto it = s.find("properties"); it != s.end() && it->is_object()) props = &*it;
        const auto extra = s.find("additionalProperties");
        for (auto it = v.begin(); it != v.end(); ++it) {
            const std::string child = ptr + "/" + escape_token(it.key());
            if (props && props->contains(it.key())) {
                check((*props)[it.key()], it.value(), child, out, depth + 1);
            } else if (extra != s.end()) {
                if (extra->is_boolean() && !extra->get<bool>()) {
                    std::string known;
                    if (props)
                        for (auto p = props->begin(); p != props->end(); ++p)
                            known += (known.empty() ? "" : ", ") + p.key();
                    out.push_back(
                        {child, "is not a known field" + (known.empty() ? std::string() : " (known: " + known + ")")});
                } else {
                    check(*extra, it.value(), child, out, depth + 1);
                }
            }
        }
    }

    const json& root_;
};

}  // namespace

std::vector<SchemaError> validate_schema(const nlohmann::json& root, const nlohmann::json& schema,
                                         const nlohmann::json& value) {
    std::vector<SchemaError> out;
    Validator(root).check(schema, value, "", out);
    return out;
}

}  // namespace feeder::api
