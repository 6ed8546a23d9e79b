// The live stream's messages as typed values, the outbox a call collects them in, and the one place each becomes JSON.
//
// Components push typed messages into an Outbox while they work; the facade hands the outbox to the
// Stream after every lock is released, so a slow WebSocket never holds the core. to_json() is the only
// place a message's JSON is built; its shapes are gateway/api/openapi.json's StreamMessage (a test
// validates every message the core emits against it).
#pragma once

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <variant>
#include <vector>

#include "feeder/api/service.hpp"
#include "feeder/bus/bridge.hpp"
#include "feeder/farm/farm.hpp"
#include "feeder/service/meal_calendar.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

// What the gateway knows of one unit from the bridges' reports (a copy; see LiveUnits).
struct UnitView {
    bool seen = false, online = false, compatible = true;
    bus::UnitStateMsg last;
    TimeMs updated_ms = 0;           // farm time of the last report
    std::uint32_t fault_bits = 0;    // as last reported
    std::optional<double> hopper_g;  // from the unit; refill sets it until the unit reports
    // the unit's current or last dose, from DoseProgress / DoseResult (UnitState has no progress)
    std::uint32_t dose_id = 0;
    double progress_pct = 0;
    std::string dose_status;
};

struct UnitStateMessage {  // "unit_state": a Dispenser with its state
    farm::Dispenser dispenser;
    UnitView unit;
};
struct DoseMessage {  // "dose": a Dose
    store::DoseRecord dose;
};
// What happened to an event: the stream sends it again on each change, a webhook says which.
enum class EventChange { kRaised, kCleared, kAcked, kUnchanged };
struct EventMessage {  // "event": an Event (again when acknowledged or cleared)
    store::EventRecord event;
    EventChange change = EventChange::kRaised;
};
struct MealMessage {  // "meal": a MealRun
    store::MealRunRecord meal;
};
struct PondMessage {  // "pond": the Pond view (pond_json)
    api::json pond;
};
struct ZoneMessage {  // "zone": the Zone view (zone_json)
    api::json zone;
};
struct DoseProgressMessage {  // "dose_progress": a DoseProgress
    std::uint32_t dose_id = 0;
    std::string dispenser, pond, zone;
    double target_g = 0, delivered_g = 0, progress_pct = 0, elapsed_s = 0;
    std::string dose_state;
    TimeMs at_ms = 0;
};

using StreamMessage = std::variant<UnitStateMessage, DoseMessage, EventMessage, MealMessage, PondMessage, ZoneMessage,
                                   DoseProgressMessage>;

// {"type": ..., "data": ...}
api::json to_json(const StreamMessage& m);

// Messages of one call, in the order they happened.
class Outbox {
public:
    void push(StreamMessage m) { messages_.push_back(std::move(m)); }
    bool empty() const { return messages_.empty(); }
    const std::vector<StreamMessage>& messages() const { return messages_; }
    std::vector<StreamMessage> take() { return std::exchange(messages_, {}); }

private:
    std::vector<StreamMessage> messages_;
};

// The subscriber of the live stream (the API's WebSocket fan-out). Its lock is a leaf.
class Stream {
public:
    void set(api::Service::StreamFn fn);
    // Sends and clears the outbox; call with no component lock held.
    void emit(Outbox& out);

private:
    mutable std::mutex mu_;
    api::Service::StreamFn fn_;
};

// Writes an event to the store, logs it and queues its stream message; returns its id.
std::int64_t raise_event(store::Store& store, TimeMs at_ms, store::Severity sev, const std::string& kind,
                         const std::string& text, std::optional<std::string> pond, std::optional<std::string> dispenser,
                         std::optional<std::uint32_t> dose, Outbox& out);

}  // namespace feeder::service
