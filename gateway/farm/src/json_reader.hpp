// Private: a JSON object reader that collects errors with pointers, refuses unknown keys and suggests the near miss.
#pragma once

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/farm/config.hpp"

namespace feeder::farm::detail {

struct Errors {
    std::vector<ConfigError> list;
    void add(const std::string& pointer, std::string message) { list.push_back({pointer, std::move(message)}); }
    std::size_t size() const { return list.size(); }
};

// RFC 6901 reference tokens.
std::string ptr(const std::string& base, const std::string& key);
std::string ptr(const std::string& base, std::size_t index);

// Numbers in messages, up to 10 significant digits: "-3", "0.7", "1000.5".
std::string num(double v);
// A value as it appeared, for "got ..." (strings quoted, long values cut).
std::string shown(const json& j);
std::string in_quotes(const std::string& s);
std::string join(const std::vector<std::string>& items, const char* sep = ", ");

bool is_slug(const std::string& s);  // [a-z0-9-]+

enum class Need { kOptional, kRequired };

class ObjectReader {
public:
    // Reports "must be an object" or one error per unknown key (with a suggestion when a known key is close).
    ObjectReader(const json& j, std::string pointer, Errors& errors, std::initializer_list<const char*> allowed);

    bool valid() const { return valid_; }
    const std::string& pointer() const { return pointer_; }
    std::string at(const std::string& key) const { return ptr(pointer_, key); }
    bool has(const std::string& key) const;
    const json* get(const std::string& key) const;  // nullptr when absent (or the reader is not valid)

    std::optional<std::string> string(const std::string& key, Need need);
    std::optional<double> number(const std::string& key, Need need);
    std::optional<std::int64_t> integer(const std::string& key, Need need);
    std::optional<bool> boolean(const std::string& key, Need need);
    const json* array(const std::string& key, Need need);
    const json* object(const std::string& key, Need need);

private:
    const json* fetch(const std::string& key, Need need);
    const json* j_;
    std::string pointer_;
    Errors& errors_;
    bool valid_ = false;
};

}  // namespace feeder::farm::detail
