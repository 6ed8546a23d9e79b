// The farm model: ponds with their stock, meals and zones, the dispensers and buses, the feeding policies and
// the users. A plain value type (copyable, comparable, no globals); config.hpp loads and validates it.
//
// Defaults below are the ones of /work/shared/DOMAIN.md (see config/README.md for the sources); a farm changes
// any of them in its config. Units are in the names: masses in grams, lengths in metres, temperatures in °C.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "feeder/time/time.hpp"

namespace feeder::farm {

// The model's dates, meal times and instants are the gateway's one time vocabulary (gateway/time); they are
// named here too so the model reads as farm::Date, farm::LocalTime and farm::UtcTime.
using time::civil_from_days;
using time::Date;
using time::days_between;
using time::days_from_civil;
using time::hours_between;
using time::LocalTime;
using time::parse_date;
using time::parse_local_time;
using time::parse_rfc3339;
using time::to_rfc3339;
using time::to_string;
using time::UtcTime;

// ---- geometry (pond-local coordinates in metres, origin at a pond corner) ---------------------------------
struct PointM {
    double x = 0, y = 0;
};
struct RectM {
    double x = 0, y = 0, w = 0, h = 0;  // corner and size; w, h > 0
    bool contains(const PointM& p) const { return p.x >= x && p.x <= x + w && p.y >= y && p.y <= y + h; }
    double area_m2() const { return w * h; }
};

// ---- ponds ---------------------------------------------------------------------------------------------------
// The last sampling. Between samplings the planner projects ABW by growth_g_day and the count by the mortality.
struct Stock {
    std::int64_t count = 0;          // live shrimp at the sampling
    double abw_g = 0;                // average body weight at the sampling
    Date sampled_on;                 // farm-local date of the sampling
    double growth_g_day = 0;         // ABW gain per day
    double daily_mortality_pct = 0;  // % of the count lost per day
};

struct Meal {
    std::string id;    // slug, unique in the pond
    LocalTime time;    // farm-local
    double share = 0;  // fraction of the daily ration; the pond's shares sum to 1
};

struct Zone {
    std::string id;  // slug, unique farm-wide (the API addresses /zones/{id})
    std::string name;
    RectM rect_m;
    std::vector<std::string> neighbours;  // zone ids of the same pond, in failover order
    double prior_weight = 1;              // relative share of the shrimp expected here before observations
};

struct Pond {
    std::string id;  // slug
    std::string name;
    double area_m2 = 0;
    Stock stock;
    std::vector<Meal> meals;  // in time order
    std::vector<Zone> zones;

    const Zone* find_zone(const std::string& zone_id) const;
    const Meal* find_meal(const std::string& meal_id) const;
};

// ---- dispensers and buses ------------------------------------------------------------------------------------
enum class Controller { kP, kFuzzy, kStr };
const char* to_string(Controller c);
std::optional<Controller> controller_from_string(const std::string& s);

struct Dispenser {
    std::string id;     // slug, unique farm-wide
    std::string pond;   // pond id
    std::string zone;   // zone id in that pond
    std::string bus;    // RS-485 line name (<= 31 chars: the bridge's line name field)
    int unit_id = 1;    // Modbus address 1..247, unique on its bus
    PointM position_m;  // inside its zone's rect
    double hopper_capacity_g = 1000;
    Controller controller = Controller::kFuzzy;
    bool enabled = true;
};

struct Bus {
    std::string name;
    std::string device;  // e.g. "/dev/ttyUSB0"
    int baud = 115200;
};

// ---- policies ------------------------------------------------------------------------------------------------
struct FeedingRow {
    double abw_g = 0;
    double rate_pct_bw_day = 0;  // % of biomass per day at this ABW
};

struct TemperatureRow {
    double temperature_c = 0;
    double factor = 1;  // multiplies the ration; <= 1 above the optimum (a cap, never a raise)
};
struct TemperaturePolicy {
    double optimum_min_c = 29;
    double optimum_max_c = 31;
    std::vector<TemperatureRow> table;  // sorted by temperature, interpolated, clamped at the ends
};

// One band of the feed-tray rule: applies when the pond's mean tray leftover is <= up_to_pct (and above the
// previous band's bound).
struct TrayRule {
    double up_to_pct = 0;
    double adjust_pct = 0;        // ration change, e.g. +5, -30
    bool skip_next_meal = false;  // hold the next meal after the check
};
struct TrayPolicy {
    std::vector<TrayRule> rules;  // up_to_pct strictly increasing, the last one 100
    double max_age_h = 24;        // an older tray check is ignored (checks come 1-3 h after a meal)
};

// Parameters of the planner's ZoneEstimator (see feeder/planner/zone_estimator.hpp for the model).
struct ZoneModelPolicy {
    double alpha = 0.3;       // exponential smoothing weight of a new observation, 0 < alpha <= 1
    double half_life_h = 48;  // estimates decay toward the priors with this half-life
    double window_h = 12;     // other zones' observations of the same kind this recent normalise a new one
};

enum class MissedMeal { kSkip, kCatchUp };
// Make-up feeding (issue 14): what a meal that ended short, stopped or missed did not deliver is added to the
// pond's next meal of the same day (kNextMeal), or only when that meal comes within make_up_window_min of it
// (kWindow); kNone carries nothing. The planner caps it (planner::cap_make_up).
enum class MakeUp { kNone, kNextMeal, kWindow };
const char* to_string(MakeUp m);
std::optional<MakeUp> make_up_from_string(const std::string& s);
const char* to_string(MissedMeal m);
std::optional<MissedMeal> missed_meal_from_string(const std::string& s);

struct Policies {
    MissedMeal missed_meal = MissedMeal::kSkip;
    int catch_up_window_min = 60;     // catch_up: a meal missed by less than this is still fed
    double do_hold_below_mg_l = 3;    // DO below this: meals held
    double do_reduce_below_mg_l = 4;  // DO below this (and >= hold): ration x do_reduce_factor
    double do_reduce_factor = 0.7;
    TemperaturePolicy temperature;
    TrayPolicy tray;
    ZoneModelPolicy zone_model;
    double max_dose_g = 500;           // one command to one dispenser at most this; larger shares become several doses
    double min_dose_g = 5;             // smaller shares are merged onto another dispenser rather than sent
    double refill_margin_g = 20;       // never plan a hopper below this (the belt needs feed on it)
    double observation_max_age_h = 6;  // DO and temperature older than this are ignored (the plan says so)
    MakeUp make_up = MakeUp::kNone;
    int make_up_window_min = 180;  // kWindow: the next meal must begin within this of the short one
    double make_up_max_pct = 50;   // a make-up adds at most this % of the meal's own plan
};

// ---- users ---------------------------------------------------------------------------------------------------
enum class Role { kViewer, kOperator, kAdmin, kIntegration };
const char* to_string(Role r);
std::optional<Role> role_from_string(const std::string& s);

struct User {
    std::string name;
    Role role = Role::kViewer;
    std::optional<std::string> token_hash;  // lowercase hex BLAKE2b-256 of the bearer token; none: cannot log in
};

// ---- webhooks (issue 14) -------------------------------------------------------------------------------------
std::vector<std::string> default_webhook_events();  // the three alarm changes
// An endpoint the gateway posts alarms and chosen events to (the sender is feeder::service::WebhookSender).
struct Webhook {
    std::string id;      // slug
    std::string url;     // http://host[:port]/path (parse_http_url)
    std::string secret;  // the HMAC-SHA256 key, 16-256 characters
    std::vector<std::string> events = default_webhook_events();
    bool enabled = true;
    std::string description;
};
// What an endpoint may ask for: "alarm.raised", "alarm.cleared", "alarm.acknowledged", "alarm.*", or
// an event kind (webhook_event_kinds(): a meal short, a dose failed, the gateway started, ...).
const std::vector<std::string>& webhook_event_kinds();
// "" when fine, else what to fix (each says what it got).
std::string webhook_event_problem(const std::string& name);
std::string webhook_secret_problem(const std::string& secret);
struct HttpUrl {
    std::string host;
    int port = 80;
    std::string target = "/";  // path and query
};
// http only (https: a local relay; see config/README.md). On failure `why` says what to fix.
std::optional<HttpUrl> parse_http_url(const std::string& url, std::string& why);

// ---- the farm ------------------------------------------------------------------------------------------------
struct Farm {
    std::string name;
    std::string timezone;  // IANA name; only its shape is checked here
    std::vector<Pond> ponds;
    std::vector<Dispenser> dispensers;
    std::optional<std::vector<Bus>> buses;  // when present, every dispenser's bus must be listed
    std::vector<FeedingRow> feeding_table;  // sorted by ABW, interpolated, clamped at the ends
    Policies policies;
    std::vector<User> users;
    std::vector<Webhook> webhooks;  // the initial endpoints; the API's edits live in the store

    const Pond* find_pond(const std::string& pond_id) const;
    const Dispenser* find_dispenser(const std::string& dispenser_id) const;
    const Bus* find_bus(const std::string& name) const;
    const User* find_user(const std::string& name) const;
    const User* find_user_by_token_hash(const std::string& token_hash) const;
    // The pond holding a zone (zone ids are unique farm-wide), or nullptr.
    const Pond* pond_of_zone(const std::string& zone_id) const;
    const Zone* find_zone(const std::string& zone_id) const;
    std::vector<const Dispenser*> dispensers_in_pond(const std::string& pond_id) const;
    std::vector<const Dispenser*> dispensers_in_zone(const std::string& zone_id) const;
};

// The defaults shipped with the code (and in config/farm-example.json); sources in config/README.md.
std::vector<FeedingRow> default_feeding_table();
std::vector<TemperatureRow> default_temperature_table();
std::vector<TrayRule> default_tray_rules();
Policies default_policies();

// Member-wise equality (doubles compared exactly: a round trip through JSON keeps them bit for bit).
bool operator==(const PointM& a, const PointM& b);
bool operator==(const RectM& a, const RectM& b);
bool operator==(const Stock& a, const Stock& b);
bool operator==(const Meal& a, const Meal& b);
bool operator==(const Zone& a, const Zone& b);
bool operator==(const Pond& a, const Pond& b);
bool operator==(const Dispenser& a, const Dispenser& b);
bool operator==(const Bus& a, const Bus& b);
bool operator==(const FeedingRow& a, const FeedingRow& b);
bool operator==(const TemperatureRow& a, const TemperatureRow& b);
bool operator==(const TemperaturePolicy& a, const TemperaturePolicy& b);
bool operator==(const TrayRule& a, const TrayRule& b);
bool operator==(const TrayPolicy& a, const TrayPolicy& b);
bool operator==(const ZoneModelPolicy& a, const ZoneModelPolicy& b);
bool operator==(const Policies& a, const Policies& b);
bool operator==(const User& a, const User& b);
bool operator==(const Webhook& a, const Webhook& b);
bool operator==(const Farm& a, const Farm& b);
inline bool operator!=(const Pond& a, const Pond& b) { return !(a == b); }
inline bool operator!=(const Dispenser& a, const Dispenser& b) { return !(a == b); }
inline bool operator!=(const Policies& a, const Policies& b) { return !(a == b); }
inline bool operator!=(const Farm& a, const Farm& b) { return !(a == b); }

}  // namespace feeder::farm
