// Farm model lookups, enum names, shipped defaults and equality.
#include "feeder/farm/farm.hpp"

#include <tuple>

namespace feeder::farm {

const Zone* Pond::find_zone(const std::string& zone_id) const {
    for (const auto& z : zones)
        if (z.id == zone_id) return &z;
    return nullptr;
}

const Meal* Pond::find_meal(const std::string& meal_id) const {
    for (const auto& m : meals)
        if (m.id == meal_id) return &m;
    return nullptr;
}

const Pond* Farm::find_pond(const std::string& pond_id) const {
    for (const auto& p : ponds)
        if (p.id == pond_id) return &p;
    return nullptr;
}

const Dispenser* Farm::find_dispenser(const std::string& dispenser_id) const {
    for (const auto& d : dispensers)
        if (d.id == dispenser_id) return &d;
    return nullptr;
}

const Bus* Farm::find_bus(const std::string& bus_name) const {
    if (!buses) return nullptr;
    for (const auto& b : *buses)
        if (b.name == bus_name) return &b;
    return nullptr;
}

const User* Farm::find_user(const std::string& user_name) const {
    for (const auto& u : users)
        if (u.name == user_name) return &u;
    return nullptr;
}

const User* Farm::find_user_by_token_hash(const std::string& token_hash) const {
    for (const auto& u : users)
        if (u.token_hash && *u.token_hash == token_hash) return &u;
    return nullptr;
}

const Pond* Farm::pond_of_zone(const std::string& zone_id) const {
    for (const auto& p : ponds)
        if (p.find_zone(zone_id)) return &p;
    return nullptr;
}

const Zone* Farm::find_zone(const std::string& zone_id) const {
    const Pond* p = pond_of_zone(zone_id);
    return p ? p->find_zone(zone_id) : nullptr;
}

std::vector<const Dispenser*> Farm::dispensers_in_pond(const std::string& pond_id) const {
    std::vector<const Dispenser*> out;
    for (const auto& d : dispensers)
        if (d.pond == pond_id) out.push_back(&d);
    return out;
}

std::vector<const Dispenser*> Farm::dispensers_in_zone(const std::string& zone_id) const {
    std::vector<const Dispenser*> out;
    for (const auto& d : dispensers)
        if (d.zone == zone_id) out.push_back(&d);
    return out;
}

const char* to_string(Controller c) {
    switch (c) {
        case Controller::kP: return "p";
        case Controller::kFuzzy: return "fuzzy";
        case Controller::kStr: return "str";
    }
    return "fuzzy";
}

std::optional<Controller> controller_from_string(const std::string& s) {
    if (s == "p") return Controller::kP;
    if (s == "fuzzy") return Controller::kFuzzy;
    if (s == "str") return Controller::kStr;
    return std::nullopt;
}

const char* to_string(MissedMeal m) { return m == MissedMeal::kCatchUp ? "catch_up" : "skip"; }

std::optional<MissedMeal> missed_meal_from_string(const std::string& s) {
    if (s == "skip") return MissedMeal::kSkip;
    if (s == "catch_up") return MissedMeal::kCatchUp;
    return std::nullopt;
}

const char* to_string(MakeUp m) {
    switch (m) {
        case MakeUp::kNone: return "none";
        case MakeUp::kNextMeal: return "next_meal";
        case MakeUp::kWindow: return "window";
    }
    return "none";
}

std::optional<MakeUp> make_up_from_string(const std::string& s) {
    for (auto m : {MakeUp::kNone, MakeUp::kNextMeal, MakeUp::kWindow})
        if (s == to_string(m)) return m;
    return std::nullopt;
}

const char* to_string(Role r) {
    switch (r) {
        case Role::kViewer: return "viewer";
        case Role::kOperator: return "operator";
        case Role::kAdmin: return "admin";
        case Role::kIntegration: return "integration";
    }
    return "viewer";
}

std::optional<Role> role_from_string(const std::string& s) {
    if (s == "viewer") return Role::kViewer;
    if (s == "operator") return Role::kOperator;
    if (s == "admin") return Role::kAdmin;
    if (s == "integration") return Role::kIntegration;
    return std::nullopt;
}

// Tank protocol (penaeusdomesticus.com): 0.1-1 g: 25 -> 11 %, 1-3 g: 11 -> 7 %, 3-12 g: 7 -> 3 %; then the pond
// example (bioaqua.vn) ends at 1.3 %/day at day 130, where we assume an ABW of about 25 g (DOMAIN.md gives no
// ABW for that day: an assumption stated in config/README.md).
std::vector<FeedingRow> default_feeding_table() {
    return {{0.1, 25.0}, {1.0, 11.0}, {3.0, 7.0}, {12.0, 3.0}, {25.0, 1.3}};
}

// Optimum 29-31 °C (Skretting India) at x1. Heat: shrimp eat more without growing faster (Limsuwan & Ching),
// so the factor never rises above 1 and eases off as water and FCR worsen. Cold: cut. The intermediate values
// are the project's choice, not a published table.
std::vector<TemperatureRow> default_temperature_table() {
    return {{20.0, 0.4}, {25.0, 0.75}, {29.0, 1.0}, {31.0, 1.0}, {33.0, 0.9}, {35.0, 0.7}};
}

// aqtinfo.com (2016): all eaten +5 %; up to 10 % left keep; 11-25 % -10 %; 26-50 % -30 %; more: skip next meal.
std::vector<TrayRule> default_tray_rules() {
    return {{0.0, 5.0, false}, {10.0, 0.0, false}, {25.0, -10.0, false}, {50.0, -30.0, false}, {100.0, 0.0, true}};
}

Policies default_policies() {
    Policies p;
    p.temperature.table = default_temperature_table();
    p.tray.rules = default_tray_rules();
    return p;
}

bool operator==(const PointM& a, const PointM& b) { return a.x == b.x && a.y == b.y; }
bool operator==(const RectM& a, const RectM& b) { return a.x == b.x && a.y == b.y && a.w == b.w && a.h == b.h; }
bool operator==(const Stock& a, const Stock& b) {
    return a.count == b.count && a.abw_g == b.abw_g && a.sampled_on == b.sampled_on &&
           a.growth_g_day == b.growth_g_day && a.daily_mortality_pct == b.daily_mortality_pct;
}
bool operator==(const Meal& a, const Meal& b) { return a.id == b.id && a.time == b.time && a.share == b.share; }
bool operator==(const Zone& a, const Zone& b) {
    return a.id == b.id && a.name == b.name && a.rect_m == b.rect_m && a.neighbours == b.neighbours &&
           a.prior_weight == b.prior_weight;
}
bool operator==(const Pond& a, const Pond& b) {
    return a.id == b.id && a.name == b.name && a.area_m2 == b.area_m2 && a.stock == b.stock && a.meals == b.meals &&
           a.zones == b.zones;
}
bool operator==(const Dispenser& a, const Dispenser& b) {
    return a.id == b.id && a.pond == b.pond && a.zone == b.zone && a.bus == b.bus && a.unit_id == b.unit_id &&
           a.position_m == b.position_m && a.hopper_capacity_g == b.hopper_capacity_g && a.controller == b.controller &&
           a.enabled == b.enabled;
}
bool operator==(const Bus& a, const Bus& b) { return a.name == b.name && a.device == b.device && a.baud == b.baud; }
bool operator==(const FeedingRow& a, const FeedingRow& b) {
    return a.abw_g == b.abw_g && a.rate_pct_bw_day == b.rate_pct_bw_day;
}
bool operator==(const TemperatureRow& a, const TemperatureRow& b) {
    return a.temperature_c == b.temperature_c && a.factor == b.factor;
}
bool operator==(const TemperaturePolicy& a, const TemperaturePolicy& b) {
    return a.optimum_min_c == b.optimum_min_c && a.optimum_max_c == b.optimum_max_c && a.table == b.table;
}
bool operator==(const TrayRule& a, const TrayRule& b) {
    return a.up_to_pct == b.up_to_pct && a.adjust_pct == b.adjust_pct && a.skip_next_meal == b.skip_next_meal;
}
bool operator==(const TrayPolicy& a, const TrayPolicy& b) { return a.rules == b.rules && a.max_age_h == b.max_age_h; }
bool operator==(const ZoneModelPolicy& a, const ZoneModelPolicy& b) {
    return a.alpha == b.alpha && a.half_life_h == b.half_life_h && a.window_h == b.window_h;
}
bool operator==(const Policies& a, const Policies& b) {
    return a.missed_meal == b.missed_meal && a.catch_up_window_min == b.catch_up_window_min &&
           a.do_hold_below_mg_l == b.do_hold_below_mg_l && a.do_reduce_below_mg_l == b.do_reduce_below_mg_l &&
           a.do_reduce_factor == b.do_reduce_factor && a.temperature == b.temperature && a.tray == b.tray &&
           a.zone_model == b.zone_model && a.max_dose_g == b.max_dose_g && a.min_dose_g == b.min_dose_g &&
           a.refill_margin_g == b.refill_margin_g && a.observation_max_age_h == b.observation_max_age_h &&
           a.make_up == b.make_up && a.make_up_window_min == b.make_up_window_min &&
           a.make_up_max_pct == b.make_up_max_pct;
}
bool operator==(const User& a, const User& b) {
    return a.name == b.name && a.role == b.role && a.token_hash == b.token_hash;
}
bool operator==(const Webhook& a, const Webhook& b) {
    return a.id == b.id && a.url == b.url && a.secret == b.secret && a.events == b.events && a.enabled == b.enabled &&
           a.description == b.description;
}
bool operator==(const Farm& a, const Farm& b) {
    return a.name == b.name && a.timezone == b.timezone && a.ponds == b.ponds && a.dispensers == b.dispensers &&
           a.buses == b.buses && a.feeding_table == b.feeding_table && a.policies == b.policies && a.users == b.users &&
           a.webhooks == b.webhooks;
}

// ---- webhooks ---------------------------------------------------------------------------------------------

const std::vector<std::string>& webhook_event_kinds() {
    // the events an operator may want pushed besides alarms (alarms come as alarm.*, whatever their kind)
    static const std::vector<std::string> kinds = {
        "meal_short",        "meal_stopped", "meal_missed",  "meal_skipped", "meal_held",
        "meal_left_to_line", "dose_failed",  "dose_aborted", "dose_lost",    "dose_no_answer",
        "dose_send_failed",  "unit_offline", "unit_online",  "unit_fault",   "unit_fault_cleared",
        "refill_needed",     "pond_paused",  "pond_resumed", "stop_all",     "gateway_started",
        "commissioning"};
    return kinds;
}

std::vector<std::string> default_webhook_events() { return {"alarm.raised", "alarm.cleared", "alarm.acknowledged"}; }

std::string webhook_event_problem(const std::string& name) {
    if (name == "alarm.raised" || name == "alarm.cleared" || name == "alarm.acknowledged" || name == "alarm.*")
        return {};
    for (const auto& k : webhook_event_kinds())
        if (k == name) return {};
    std::string list;
    for (const auto& k : webhook_event_kinds()) list += (list.empty() ? "" : ", ") + k;
    return "must be \"alarm.raised\", \"alarm.cleared\", \"alarm.acknowledged\", \"alarm.*\" or an event kind (" +
           list + "), got \"" + name + "\"";
}

std::string webhook_secret_problem(const std::string& secret) {
    if (secret.size() < 16 || secret.size() > 256)
        return "must be 16-256 characters (a random string the receiver also holds; 32 or more is good), got " +
               std::to_string(secret.size());
    for (unsigned char c : secret)
        if (c < 0x21 || c > 0x7e) return "must be printable ASCII without spaces";
    return {};
}

std::optional<HttpUrl> parse_http_url(const std::string& url, std::string& why) {
    const std::string scheme = "http://";
    if (url.rfind("https://", 0) == 0) {
        why =
            "https is not supported by the gateway's sender: give an http:// URL (on the farm's network, or to a "
            "local relay that forwards over https), got \"" +
            url + "\"";
        return std::nullopt;
    }
    if (url.rfind(scheme, 0) != 0) {
        why = "must start with http://, got \"" + url + "\"";
        return std::nullopt;
    }
    if (url.size() > 2048) {
        why = "must be at most 2048 characters";
        return std::nullopt;
    }
    const std::string rest = url.substr(scheme.size());
    const auto slash = rest.find('/');
    const std::string authority = rest.substr(0, slash);
    HttpUrl u;
    u.target = slash == std::string::npos ? "/" : rest.substr(slash);
    if (authority.find('@') != std::string::npos) {
        why = "must not carry a user or password (the signature authenticates the gateway), got \"" + url + "\"";
        return std::nullopt;
    }
    const auto colon = authority.rfind(':');
    u.host = authority.substr(0, colon);
    if (colon != std::string::npos) {
        const std::string port = authority.substr(colon + 1);
        if (port.empty() || port.size() > 5 || port.find_first_not_of("0123456789") != std::string::npos ||
            std::stoi(port) < 1 || std::stoi(port) > 65535) {
            why = "has a bad port \"" + port + "\" (1-65535)";
            return std::nullopt;
        }
        u.port = std::stoi(port);
    }
    if (u.host.empty() || u.host.find_first_of(" []#?") != std::string::npos) {
        why = "has no host name (http://host[:port]/path), got \"" + url + "\"";
        return std::nullopt;
    }
    for (unsigned char c : u.target)
        if (c <= 0x20 || c >= 0x7f) {
            why = "has a space or a non-ASCII character in its path: percent-encode it";
            return std::nullopt;
        }
    return u;
}

}  // namespace feeder::farm
