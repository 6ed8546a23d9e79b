// Rows of the history store (doses, meal runs, observations, events, audit, users, kv, state) and their filters.
//
// Times: every *_ms field is UTC, integer milliseconds since the Unix epoch (the column holds the
// same integer). Days: local_day / local_date are "YYYY-MM-DD" in the farm's time zone, computed
// by the caller (the store never converts time zones). Masses: grams, as doubles.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "feeder/time/time.hpp"

namespace feeder::store {

using TimeMs = time::TimeMs;  // UTC ms since the Unix epoch

// A page of a list. next_cursor is opaque (pass it back as `cursor`); empty optional: last page.
template <class T>
struct Page {
    std::vector<T> items;
    std::optional<std::string> next_cursor;
};

constexpr std::size_t kMaxPageLimit = 1000;  // limit must be 1..kMaxPageLimit

// ---- doses ---------------------------------------------------------------------------------

// pending: written, command not yet out; sent: written to the bus; running: the unit reports it;
// delivered/aborted/failed: the unit's final word; lost: the outcome can never be known (the
// command expired with no bridge holding it, or the unit's evidence is gone). A lost dose is the
// one final status a later word may replace: a unit's journal entry that turns up after all.
enum class DoseStatus { kPending, kSent, kRunning, kDelivered, kAborted, kFailed, kLost };
const char* to_string(DoseStatus s);
std::optional<DoseStatus> dose_status_from_string(const std::string& s);
inline bool is_final(DoseStatus s) { return s >= DoseStatus::kDelivered; }

struct NewDose {
    std::string pond, zone, dispenser, bus;
    int unit_id = 0;                       // Modbus address 1..247
    std::optional<std::int64_t> meal_run;  // meal run id, none for a manual dose
    double target_g = 0;
    std::string controller;                 // "fuzzy", "p", "str", ...
    std::string requested_by;               // user name, or "scheduler"
    std::optional<std::string> request_id;  // client idempotency key (manual doses)
    TimeMs created_at_ms = 0;
    std::string local_day;  // farm-local day of created_at, for the daily reports
};

struct DoseRecord {
    std::uint32_t id = 0;  // goes to the dispenser: 1..2^32-1, never reused
    std::string pond, zone, dispenser, bus;
    int unit_id = 0;
    std::optional<std::int64_t> meal_run;
    double target_g = 0;
    std::optional<double> delivered_g, error_g;  // error_g = delivered_g - target_g
    std::string controller;
    DoseStatus status = DoseStatus::kPending;
    std::string fault;   // "" = none
    std::string reason;  // why it ended so, in words ("" = nothing to add to the status and fault)
    std::string requested_by;
    std::optional<std::string> request_id;
    TimeMs created_at_ms = 0;
    std::optional<TimeMs> sent_at_ms, started_at_ms, finished_at_ms;
    std::string local_day;
    // who started it: "gateway" (its command) or "line" (the bridge, from the meal plan handed
    // over ahead, while the gateway was away: issue 20)
    std::string started_by = "gateway";
};

struct CreatedDose {
    DoseRecord dose;
    bool created = false;  // false: the request_id was already used for these parameters
};

// The final outcome of a dose, as reported once by the bus side.
struct DoseResult {
    DoseStatus status = DoseStatus::kDelivered;  // must be final
    std::optional<double> delivered_g;           // none for lost (nothing measured)
    std::string fault;
    TimeMs finished_at_ms = 0;
    std::optional<TimeMs> started_at_ms;  // kept only when the dose has none yet
    std::string reason;                   // why, in words (not compared: a repeated report may word it anew)
};

enum class CompleteOutcome {
    kApplied,     // the dose is now final with this result
    kSameResult,  // it was already final with this result: nothing changed (a repeated report)
    kConflict,    // it was already final with another result: refused, kept the first, event logged
};
const char* to_string(CompleteOutcome o);

struct Completion {
    CompleteOutcome outcome = CompleteOutcome::kApplied;
    DoseRecord dose;  // as stored after the call
    bool changed() const { return outcome == CompleteOutcome::kApplied; }
};

struct DoseFilter {
    std::optional<std::string> pond, zone, dispenser;
    std::optional<DoseStatus> status;
    std::optional<TimeMs> from_ms, to_ms;         // created_at in [from, to)
    std::optional<std::string> from_day, to_day;  // local_day in [from_day, to_day] (inclusive)
    std::optional<std::int64_t> meal_run;
    // Leaves out the doses of meals not due yet (meal runs pending with scheduled_at after this):
    // those of a meal handed to the lines ahead (issue 20), made with their ids hours before it.
    std::optional<TimeMs> meal_due_by_ms;
};

// ---- meal runs -----------------------------------------------------------------------------

// How a meal ended (issue 14: a status tells the truth): done (delivered its plan, within the tolerance of
// service/meal_outcome.hpp), short (delivered less: short_g says how much), stopped (an emergency stop ended
// its doses), skipped (pond paused), missed (the gateway was down at its time); held is the planner's hold.
enum class MealStatus { kPending, kRunning, kDone, kHeld, kSkipped, kMissed, kShort, kStopped };
const char* to_string(MealStatus s);
std::optional<MealStatus> meal_status_from_string(const std::string& s);
// done, short, stopped, skipped and missed are final: a meal that ended is never started again.
inline bool is_final(MealStatus s) {
    return s == MealStatus::kDone || s == MealStatus::kSkipped || s == MealStatus::kMissed || s == MealStatus::kShort ||
           s == MealStatus::kStopped;
}

struct NewMealRun {
    std::string pond, meal, local_date;
    std::string local_time;  // "HH:MM" of the meal in the farm zone, shown by the API
    TimeMs scheduled_at_ms = 0;
    double planned_g = 0;
    std::string plan_json = "{}";  // JSON text of the plan the scheduler dosed from
    TimeMs now_ms = 0;
};

struct MealClaim {
    std::int64_t id = 0;
    bool inserted = false;  // false: the meal was already claimed (by us before a restart, or another thread)
    MealStatus status = MealStatus::kPending;
};

struct MealRunRecord {
    std::int64_t id = 0;
    std::string pond, meal, local_date, local_time;
    TimeMs scheduled_at_ms = 0;
    double planned_g = 0;
    std::string plan_json;
    MealStatus status = MealStatus::kPending;
    std::string reason;
    TimeMs created_at_ms = 0, updated_at_ms = 0;
    std::optional<TimeMs> started_at_ms, finished_at_ms;
    double delivered_g = 0;               // sum over its doses' delivered_g (running ones: so far)
    std::vector<std::uint32_t> dose_ids;  // ascending
    // Once it ended (final or held): planned_g - delivered_g, at least 0; none while pending or running.
    std::optional<double> short_g;
};

struct MealFilter {
    std::optional<std::string> pond, local_date;
    std::optional<MealStatus> status;
    // Leaves out the meal runs pending with scheduled_at after this: meals handed to the lines
    // ahead (issue 20) whose time has not come.
    std::optional<TimeMs> due_by_ms;
};

// ---- observations and samplings ------------------------------------------------------------

struct NewObservation {
    std::string pond;
    std::optional<std::string> zone;
    std::string kind;  // tray_leftover_pct, shrimp_count, activity_index, do_mg_l, temperature_c, ...
    double value = 0;
    TimeMs at_ms = 0;
    std::string source, by;
};

struct ObservationRecord {
    std::int64_t id = 0;
    std::string pond;
    std::optional<std::string> zone;
    std::string kind;
    double value = 0;
    TimeMs at_ms = 0;
    std::string source, by;
};

struct ObservationFilter {
    std::optional<std::string> pond, zone, kind;
    std::optional<TimeMs> from_ms, to_ms;  // at in [from, to)
};

struct NewSampling {
    std::string pond;
    TimeMs at_ms = 0;
    std::int64_t count = 0;  // shrimp in the pond (estimate)
    double abw_g = 0;        // average body weight
    std::string by;
    std::string local_day;  // farm-local day of at_ms (the FCR report's from/to)
};

struct SamplingRecord {
    std::int64_t id = 0;
    std::string pond;
    TimeMs at_ms = 0;
    std::int64_t count = 0;
    double abw_g = 0;
    std::string by;
    std::string local_day;
    double biomass_g() const { return static_cast<double>(count) * abw_g; }
};

// ---- events and audit ----------------------------------------------------------------------

enum class Severity { kInfo, kWarning, kAlarm };
const char* to_string(Severity s);
std::optional<Severity> severity_from_string(const std::string& s);

struct NewEvent {
    TimeMs at_ms = 0;
    Severity severity = Severity::kInfo;
    std::string kind, text;
    std::optional<std::string> pond, dispenser;
    std::optional<std::uint32_t> dose;
    // Active: needs attention until acknowledged or cleared. Default: warnings and alarms are.
    std::optional<bool> active;
};

struct EventRecord {
    std::int64_t id = 0;
    TimeMs at_ms = 0;
    Severity severity = Severity::kInfo;
    std::string kind, text;
    std::optional<std::string> pond, dispenser;
    std::optional<std::uint32_t> dose;
    bool active = false;
    std::optional<std::string> acked_by;
    std::optional<TimeMs> acked_at_ms, cleared_at_ms;
};

struct AckResult {
    EventRecord event;
    bool changed = false;  // false: it was already acknowledged (the first ack is kept)
};

struct EventFilter {
    std::optional<std::string> pond, dispenser, kind;
    std::optional<Severity> severity;
    std::optional<bool> active;
    std::optional<TimeMs> from_ms, to_ms;
};

struct NewAudit {
    TimeMs at_ms = 0;
    std::string user, role, method, path;
    int status = 0;  // HTTP status of the answer
    std::string summary;
    std::string address;  // the client's address ("" when unknown)
    // > 0: counted into the row of the same user and address begun less than this long ago, if any, instead of
    // a new row (the core sets one minute for anonymous attempts, so a flood makes one row a minute).
    TimeMs coalesce_window_ms = 0;
};

struct AuditRecord {
    std::int64_t id = 0;
    TimeMs at_ms = 0;
    std::string user, role, method, path;
    int status = 0;
    std::string summary;
    std::string address;
    std::int64_t repeats = 1;          // attempts this row stands for (the first one's method, path, status)
    std::optional<TimeMs> last_at_ms;  // the last of them, when repeats > 1
};

struct AuditFilter {
    std::optional<std::string> user;
    std::optional<TimeMs> from_ms, to_ms;
};

// ---- users, kv, dispenser state ------------------------------------------------------------

struct UserRecord {
    std::string name, role, token_hash;
    TimeMs created_at_ms = 0;
    std::optional<TimeMs> revoked_at_ms;
};

struct KvEntry {
    std::string key;
    std::string value_json;
    TimeMs updated_at_ms = 0;
};

// ---- firmware (issue 18) --------------------------------------------------------------------

struct FirmwareImageRow {
    std::string id;
    std::string image_hex;  // empty in lists
    std::string meta_json;  // the API's FirmwareImage without the bytes
    TimeMs created_at_ms = 0;
};

// ---- webhooks (issue 14) --------------------------------------------------------------------

struct WebhookEndpoint {
    std::string id, url;
    std::string secret;               // the HMAC-SHA256 key; never answered by the API
    std::vector<std::string> events;  // what it is sent (see feeder::service::webhook_matches)
    bool enabled = true;
    std::string description;
    std::string source = "api";  // "config" (seeded from the farm config) or "api"
    TimeMs created_at_ms = 0, updated_at_ms = 0;
};

// A delivery not made yet: its body is fixed when it is queued, so every attempt signs the same bytes.
struct WebhookJob {
    std::int64_t id = 0;
    std::string endpoint, delivery_id, type;
    std::int64_t event_id = 0;  // 0: a test send
    std::string body;
    int attempts = 0;       // made so far
    TimeMs next_at_ms = 0;  // real time
    TimeMs created_at_ms = 0;
};

// One attempt (or the end of a delivery that was dropped unsent).
struct WebhookDelivery {
    std::int64_t id = 0;
    std::string endpoint, delivery_id, type;
    std::int64_t event_id = 0;
    int attempt = 0;
    std::optional<int> status_code;  // none: no HTTP answer (error says why)
    std::string error;
    std::string outcome;  // delivered | retry | gave_up | dropped
    TimeMs at_ms = 0;     // real time
    std::int64_t duration_ms = 0;
};

struct StateSample {
    std::string dispenser;
    TimeMs at_ms = 0;
    std::optional<double> hopper_g, mass_g;
    bool online = false;
};

// ---- reports -------------------------------------------------------------------------------

enum class FeedGroup { kPond, kZone };

struct FeedQuery {
    std::string from_day, to_day;  // inclusive, "YYYY-MM-DD" farm-local
    FeedGroup group = FeedGroup::kPond;
    std::optional<std::string> pond;
};

// What a pond was fed on one farm-local day: every dose of the day, meal or manual (a running one counts
// what it delivered so far, a lost one nothing).
struct DayDelivered {
    double total_g = 0, meals_g = 0, manual_g = 0;
    std::int64_t doses = 0, manual_doses = 0;
};

// Feed of final doses (delivered, aborted, failed) that recorded a delivered mass.
struct FeedRow {
    std::string day, pond;
    std::optional<std::string> zone;  // with FeedGroup::kZone only
    double delivered_g = 0;
    std::int64_t doses = 0;
};

// Between two consecutive samplings of a pond.
struct FcrRow {
    std::string pond;
    TimeMs from_ms = 0, to_ms = 0;
    std::string from_day, to_day;  // the samplings' local days
    double feed_g = 0;             // delivered by doses finished in [from, to)
    double biomass_gain_g = 0;     // count2 * abw2 - count1 * abw1
    std::optional<double> fcr;     // feed_g / biomass_gain_g; none when the gain is <= 0
    std::string reason;            // why fcr is none ("" otherwise)
};

}  // namespace feeder::store
