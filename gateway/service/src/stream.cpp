// The stream messages' JSON (one builder per message type), the stream's subscriber, and events.
#include "feeder/service/stream.hpp"

#include <spdlog/spdlog.h>

#include "feeder/service/views.hpp"
#include "feeder/store/json.hpp"

namespace feeder::service {

using api::json;

namespace {

struct ToJson {
    json operator()(const UnitStateMessage& m) const {
        return {{"type", "unit_state"}, {"data", dispenser_json(m.dispenser, &m.unit)}};
    }
    json operator()(const DoseMessage& m) const { return {{"type", "dose"}, {"data", json(m.dose)}}; }
    json operator()(const EventMessage& m) const { return {{"type", "event"}, {"data", json(m.event)}}; }
    json operator()(const MealMessage& m) const { return {{"type", "meal"}, {"data", json(m.meal)}}; }
    json operator()(const PondMessage& m) const { return {{"type", "pond"}, {"data", m.pond}}; }
    json operator()(const ZoneMessage& m) const { return {{"type", "zone"}, {"data", m.zone}}; }
    json operator()(const DoseProgressMessage& m) const {
        return {{"type", "dose_progress"},
                {"data",
                 {{"dose_id", m.dose_id},
                  {"dispenser", m.dispenser},
                  {"pond", m.pond},
                  {"zone", m.zone},
                  {"target_g", m.target_g},
                  {"delivered_g", m.delivered_g},
                  {"progress_pct", m.progress_pct},
                  {"dose_state", m.dose_state},
                  {"elapsed_s", m.elapsed_s},
                  {"at", format_utc(m.at_ms)}}}};
    }
};

}  // namespace

json to_json(const StreamMessage& m) { return std::visit(ToJson{}, m); }

void Stream::set(api::Service::StreamFn fn) {
    std::lock_guard<std::mutex> lock(mu_);
    fn_ = std::move(fn);
}

void Stream::emit(Outbox& out) {
    api::Service::StreamFn fn;
    {
        std::lock_guard<std::mutex> lock(mu_);
        fn = fn_;
    }
    const auto msgs = out.take();
    if (fn)
        for (const auto& m : msgs) fn(to_json(m));
}

std::int64_t raise_event(store::Store& store, TimeMs at_ms, store::Severity sev, const std::string& kind,
                         const std::string& text, std::optional<std::string> pond, std::optional<std::string> dispenser,
                         std::optional<std::uint32_t> dose, Outbox& out) {
    store::NewEvent e;
    e.at_ms = at_ms;
    e.severity = sev;
    e.kind = kind;
    e.text = text;
    e.pond = std::move(pond);
    e.dispenser = std::move(dispenser);
    e.dose = dose;
    const auto rec = store.add_event(e);
    const auto lvl = sev == store::Severity::kAlarm     ? spdlog::level::err
                     : sev == store::Severity::kWarning ? spdlog::level::warn
                                                        : spdlog::level::info;
    spdlog::log(lvl, "event {}: {}: {}", rec.id, kind, text);
    out.push(EventMessage{rec});
    return rec.id;
}

}  // namespace feeder::service
