// Aligned text tables and cell formatting of feederctl (masses with one decimal, "-" for none).
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace feeder::ctl {

using json = nlohmann::json;

enum class Align { kLeft, kRight };

struct Column {
    std::string header;  // the JSON field name, unit included: "target_g"
    Align align = Align::kLeft;
};

// Columns two spaces apart, padded to the widest cell (counted in UTF-8 characters, so pond
// names with accents line up), no trailing blanks. Rows shorter than the header are padded.
class Table {
public:
    explicit Table(std::vector<Column> columns) : columns_(std::move(columns)) {}
    void add_row(std::vector<std::string> cells);
    bool empty() const { return rows_.empty(); }
    std::size_t size() const { return rows_.size(); }
    std::string render() const;  // header line and one line per row, each ending in '\n'

private:
    std::vector<Column> columns_;
    std::vector<std::vector<std::string>> rows_;
};

// Text from the gateway made safe for a terminal: control characters (ESC, CR, C1 codes...)
// become '?', so a name or fault text cannot move the cursor or recolour the screen.
std::string sanitize(const std::string& s);
// Width in terminal columns, as one per UTF-8 code point.
std::size_t display_width(const std::string& s);

// Cells from JSON values. Absent or null -> "-".
std::string cell(const json& v);                           // strings as-is, numbers, yes/no
std::string cell_field(const json& obj, const char* key);  // cell(obj[key]) when obj is an object
std::string mass(const json& v);                           // grams, one decimal: "120.0"
std::string fixed(const json& v, int decimals);            // "0.25"
std::string fixed(double v, int decimals);
std::string joined(const json& array, const char* sep = ",");  // ["a","b"] -> "a,b"; [] -> "-"

}  // namespace feeder::ctl
