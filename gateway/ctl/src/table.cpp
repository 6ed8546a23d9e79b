// Aligned text tables and cell formatting.
#include "feeder/ctl/table.hpp"

#include <cmath>
#include <cstdio>

namespace feeder::ctl {

void Table::add_row(std::vector<std::string> cells) {
    for (auto& c : cells) c = sanitize(c);
    cells.resize(columns_.size());
    rows_.push_back(std::move(cells));
}

std::string Table::render() const {
    std::vector<std::size_t> width(columns_.size(), 0);
    for (std::size_t i = 0; i < columns_.size(); ++i) width[i] = display_width(columns_[i].header);
    for (const auto& row : rows_)
        for (std::size_t i = 0; i < row.size(); ++i) width[i] = std::max(width[i], display_width(row[i]));

    std::string out;
    auto line = [&](auto cell_at) {
        std::string l;
        for (std::size_t i = 0; i < columns_.size(); ++i) {
            const std::string& c = cell_at(i);
            const std::string pad(width[i] - display_width(c), ' ');
            if (i > 0) l += "  ";
            l += columns_[i].align == Align::kRight ? pad + c : c + pad;
        }
        while (!l.empty() && l.back() == ' ') l.pop_back();
        out += l + '\n';
    };
    line([&](std::size_t i) -> const std::string& { return columns_[i].header; });
    for (const auto& row : rows_) line([&](std::size_t i) -> const std::string& { return row[i]; });
    return out;
}

std::string sanitize(const std::string& s) {
    std::string out;
    out.reserve(s.size());
    for (std::size_t i = 0; i < s.size(); ++i) {
        const auto c = static_cast<unsigned char>(s[i]);
        if (c == '\t' || c == '\n' || c == '\r') {
            out += ' ';  // a line break would split a table row
        } else if (c < 0x20 || c == 0x7f) {
            out += '?';
        } else if (c == 0xc2 && i + 1 < s.size() && static_cast<unsigned char>(s[i + 1]) >= 0x80 &&
                   static_cast<unsigned char>(s[i + 1]) <= 0x9f) {
            out += '?';  // U+0080..U+009F: C1 controls, U+009B is a CSI on some terminals
            ++i;
        } else {
            out += static_cast<char>(c);
        }
    }
    return out;
}

std::size_t display_width(const std::string& s) {
    std::size_t n = 0;
    for (unsigned char c : s)
        if ((c & 0xc0) != 0x80) ++n;
    return n;
}

std::string fixed(double v, int decimals) {
    if (!std::isfinite(v)) return "-";
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
    std::string s = buf;
    // -0.04 g rounds to "-0.0", which reads like a real deficit
    if (s.front() == '-' && s.find_first_not_of("-0.") == std::string::npos) s.erase(0, 1);
    return s;
}

std::string fixed(const json& v, int decimals) {
    if (v.is_number()) return fixed(v.get<double>(), decimals);
    return cell(v);
}

std::string mass(const json& v) { return fixed(v, 1); }

std::string cell(const json& v) {
    if (v.is_null()) return "-";
    if (v.is_string()) {
        const auto& s = v.get_ref<const std::string&>();
        return s.empty() ? "-" : sanitize(s);
    }
    if (v.is_boolean()) return v.get<bool>() ? "yes" : "no";
    if (v.is_number_integer() || v.is_number_unsigned()) return v.dump();
    if (v.is_number_float()) return fixed(v.get<double>(), 2);
    if (v.is_array()) return joined(v);
    if (v.is_object() && v.empty()) return "-";
    // replace: a string that is not valid UTF-8 must not make dump() throw
    return sanitize(v.dump(-1, ' ', false, json::error_handler_t::replace));
}

std::string cell_field(const json& obj, const char* key) {
    if (!obj.is_object()) return "-";
    const auto it = obj.find(key);
    return it == obj.end() ? "-" : cell(*it);
}

std::string joined(const json& array, const char* sep) {
    if (!array.is_array()) return cell(array);
    std::string out;
    for (const auto& e : array) {
        if (!out.empty()) out += sep;
        // faults may come as objects; their code is what an operator looks up
        if (e.is_object() && e.contains("code"))
            out += cell(e["code"]);
        else
            out += cell(e);
    }
    return out.empty() ? "-" : out;
}

}  // namespace feeder::ctl
