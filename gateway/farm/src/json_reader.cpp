// Private: the pointer-tracking JSON object reader used by the config loader.
#include "json_reader.hpp"

#include <algorithm>
#include <cstdio>

namespace feeder::farm::detail {
namespace {

std::size_t edit_distance(const std::string& a, const std::string& b) {
    std::vector<std::size_t> prev(b.size() + 1), cur(b.size() + 1);
    for (std::size_t j = 0; j <= b.size(); ++j) prev[j] = j;
    for (std::size_t i = 1; i <= a.size(); ++i) {
        cur[0] = i;
        for (std::size_t j = 1; j <= b.size(); ++j) {
            const std::size_t sub = prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1);
            cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, sub});
        }
        std::swap(prev, cur);
    }
    return prev[b.size()];
}

std::string type_of(const json& j) {
    if (j.is_null()) return "null";
    if (j.is_boolean()) return "a boolean";
    if (j.is_number()) return "a number";
    if (j.is_string()) return "a string";
    if (j.is_array()) return "an array";
    return "an object";
}

}  // namespace

std::string ptr(const std::string& base, const std::string& key) {
    std::string out = base + "/";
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

std::string ptr(const std::string& base, std::size_t index) { return base + "/" + std::to_string(index); }

std::string num(double v) {
    // 10 significant digits: what a person typed reads back as typed, and a computed sum shows 0.9, not
    // 0.8999999999999999.
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.10g", v);
    return buf;
}

std::string in_quotes(const std::string& s) { return json(s).dump(); }

std::string shown(const json& j) {
    std::string s = j.is_number_float() ? num(j.get<double>()) : j.dump();
    if (s.size() > 40) s = s.substr(0, 37) + "...";
    return s;
}

std::string join(const std::vector<std::string>& items, const char* sep) {
    std::string out;
    for (std::size_t i = 0; i < items.size(); ++i) {
        if (i) out += sep;
        out += items[i];
    }
    return out;
}

bool is_slug(const std::string& s) {
    if (s.empty() || s.size() > 64) return false;
    return std::all_of(s.begin(), s.end(),
                       [](char c) { return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-'; });
}

ObjectReader::ObjectReader(const json& j, std::string pointer, Errors& errors,
                           std::initializer_list<const char*> allowed)
    : j_(&j), pointer_(std::move(pointer)), errors_(errors) {
    if (!j.is_object()) {
        errors_.add(pointer_, "must be an object, got " + type_of(j));
        return;
    }
    valid_ = true;
    std::vector<std::string> names(allowed.begin(), allowed.end());
    for (auto it = j.begin(); it != j.end(); ++it) {
        if (std::find(names.begin(), names.end(), it.key()) != names.end()) continue;
        std::string best;
        std::size_t best_d = 3;  // suggest only near misses: a transposition or two typos
        for (const auto& n : names) {
            const std::size_t d = edit_distance(it.key(), n);
            if (d < best_d) {
                best_d = d;
                best = n;
            }
        }
        std::string msg = "unknown key " + in_quotes(it.key());
        if (!best.empty())
            msg += " (did you mean " + in_quotes(best) + "?)";
        else
            msg += " (allowed: " + join(names) + ")";
        errors_.add(ptr(pointer_, it.key()), msg);
    }
}

bool ObjectReader::has(const std::string& key) const { return get(key) != nullptr; }

const json* ObjectReader::get(const std::string& key) const {
    if (!valid_) return nullptr;
    auto it = j_->find(key);
    return it == j_->end() ? nullptr : &*it;
}

const json* ObjectReader::fetch(const std::string& key, Need need) {
    const json* v = get(key);
    if (!v && valid_ && need == Need::kRequired) errors_.add(at(key), "is required");
    return v;
}

std::optional<std::string> ObjectReader::string(const std::string& key, Need need) {
    const json* v = fetch(key, need);
    if (!v) return std::nullopt;
    if (!v->is_string()) {
        errors_.add(at(key), "must be a string, got " + shown(*v));
        return std::nullopt;
    }
    return v->get<std::string>();
}

std::optional<double> ObjectReader::number(const std::string& key, Need need) {
    const json* v = fetch(key, need);
    if (!v) return std::nullopt;
    if (!v->is_number()) {
        errors_.add(at(key), "must be a number, got " + shown(*v));
        return std::nullopt;
    }
    const double d = v->get<double>();
    if (!std::isfinite(d)) {
        errors_.add(at(key), "must be a finite number");
        return std::nullopt;
    }
    return d;
}

std::optional<std::int64_t> ObjectReader::integer(const std::string& key, Need need) {
    const json* v = fetch(key, need);
    if (!v) return std::nullopt;
    if (v->is_number_integer()) return v->get<std::int64_t>();
    if (v->is_number_unsigned()) {
        const auto u = v->get<std::uint64_t>();
        if (u <= static_cast<std::uint64_t>(INT64_MAX)) return static_cast<std::int64_t>(u);
    }
    errors_.add(at(key), "must be a whole number, got " + shown(*v));
    return std::nullopt;
}

std::optional<bool> ObjectReader::boolean(const std::string& key, Need need) {
    const json* v = fetch(key, need);
    if (!v) return std::nullopt;
    if (!v->is_boolean()) {
        errors_.add(at(key), "must be true or false, got " + shown(*v));
        return std::nullopt;
    }
    return v->get<bool>();
}

const json* ObjectReader::array(const std::string& key, Need need) {
    const json* v = fetch(key, need);
    if (!v) return nullptr;
    if (!v->is_array()) {
        errors_.add(at(key), "must be an array, got " + type_of(*v));
        return nullptr;
    }
    return v;
}

const json* ObjectReader::object(const std::string& key, Need need) {
    const json* v = fetch(key, need);
    if (!v) return nullptr;
    if (!v->is_object()) {
        errors_.add(at(key), "must be an object, got " + type_of(*v));
        return nullptr;
    }
    return v;
}

}  // namespace feeder::farm::detail
