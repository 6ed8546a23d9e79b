// DdsSink and DdsCommandListener: the bridge's reports published on the feeder.idl topics (generated mappings), and commands back.
#include "feeder/bus/dds_sink.hpp"

#include <chrono>
#include <cstring>
#include <exception>
#include <utility>

#include <spdlog/spdlog.h>

#include "feeder/dds/strings.hpp"
#include "feeder/dds/topic_map.hpp"
#include "feeder/proto/codec.hpp"

namespace feeder::bus {

namespace {

using dds::get;

// A write that fails (e.g. TIMEOUT on a full reliable history) is logged; the line thread goes on.
template <class F>
void guarded(const char* topic, F f) {
    try {
        f();
    } catch (const std::exception& e) {
        spdlog::warn("dds: write {}: {}", topic, e.what());
    }
}

}  // namespace

// One report on its topic (the generated mapping), then on to `next` as well.
template <class Msg, class Writer>
void DdsSink::publish(Writer& writer, const Msg& m, void (BridgeSink::*pass_on)(const Msg&)) {
    guarded(Msg::kTopic, [&] { writer.write(dds::to_dds(m)); });
    if (next_) (next_->*pass_on)(m);
}

DdsSink::DdsSink(dds_domainid_t domain, BridgeSink* next)
    : pp_(domain), identity_(pp_), state_(pp_), progress_(pp_), result_(pp_), health_(pp_), reply_(pp_), next_(next) {}

DdsSink::~DdsSink() = default;

void DdsSink::on_unit_identity(const UnitIdentityMsg& m) { publish(identity_, m, &BridgeSink::on_unit_identity); }
void DdsSink::on_register_reply(const RegisterReply& m) { publish(reply_, m, &BridgeSink::on_register_reply); }
void DdsSink::on_unit_state(const UnitStateMsg& m) { publish(state_, m, &BridgeSink::on_unit_state); }
void DdsSink::on_dose_progress(const DoseProgressMsg& m) { publish(progress_, m, &BridgeSink::on_dose_progress); }

void DdsSink::on_dose_result(const DoseResultMsg& m) {
    guarded(DoseResultMsg::kTopic, [&] { result_.write(dds::to_dds(m)); });
    // The dose is over: its DoseProgress instance is done (the writer need not keep it). A dose
    // that never ran has no such instance; Cyclone's refusal then is expected and ignored.
    DoseProgressMsg key;
    key.bus = m.bus;
    key.unit = m.unit;
    key.dose_id = m.dose_id;
    try {
        progress_.unregister(dds::to_dds(key));
    } catch (const std::exception&) {}
    if (next_) next_->on_dose_result(m);
}

void DdsSink::on_bus_health(const BusHealthMsg& m) { publish(health_, m, &BridgeSink::on_bus_health); }

void DdsSink::on_event(const BridgeEvent& e) {
    if (next_) next_->on_event(e);  // events have no topic (yet): log only
}

DdsCommandListener::DdsCommandListener(const dds::Participant& pp, Bridge& bridge, std::string bus, BridgeSink* results)
    : bridge_(bridge), bus_(std::move(bus)), results_(results), cmd_reader_(pp), stop_reader_(pp), reg_reader_(pp) {
    // the readers exist before the loops start, and the loops before the first sample is taken
    cmd_loop_ = std::make_unique<dds::TakeLoop<feeder_DoseCommandMsg>>(
        cmd_reader_, [this](const dds::Sample<feeder_DoseCommandMsg>& s) { on_command(s); });
    stop_loop_ = std::make_unique<dds::TakeLoop<feeder_StopAll>>(
        stop_reader_, [this](const dds::Sample<feeder_StopAll>& s) { on_stop(s); });
    reg_loop_ = std::make_unique<dds::TakeLoop<feeder_RegisterRequest>>(
        reg_reader_, [this](const dds::Sample<feeder_RegisterRequest>& s) { on_register(s); });
}

DdsCommandListener::~DdsCommandListener() { stop(); }

void DdsCommandListener::stop() {
    if (cmd_loop_) cmd_loop_->stop();
    if (stop_loop_) stop_loop_->stop();
    if (reg_loop_) reg_loop_->stop();
}

namespace {
// The register of a dose command the codec refuses (the same check submit_dose made).
std::string invalid_field(const DoseRequest& r) {
    proto::DoseCommand c;
    c.dose_id = r.dose_id;
    c.target_mg = r.target_mg;
    c.controller = r.controller;
    c.flags = r.flags;
    uint16_t words[proto::kDoseCommandWords];
    const proto::CodecResult res = proto::encode_dose_command(c, words, proto::kDoseCommandWords);
    return res ? std::string("a field") : std::string(res.field);
}
}  // namespace

// TakeLoop thread. A callback that throws would end the loop: catch everything.
void DdsCommandListener::on_command(const dds::Sample<feeder_DoseCommandMsg>& s) {
    if (!s.valid()) return;  // disposed / no writers: nothing to do
    const auto& c = s.value;
    if (get(c.bus) != bus_) return;  // another bridge's line
    ++commands_;
    const int64_t age_ns = dds_time() - s.info.source_timestamp;
    if (age_ns > DDS_SECS(30))
        spdlog::warn("dds: dose {} on unit {} arrived {:.0f} s after it was written", c.dose_id, c.unit_id,
                     static_cast<double>(age_ns) / 1e9);
    DoseRequest r = dds::from_dds(c);
    try {
        const SubmitResult res = bridge_.submit_dose(r);
        spdlog::info("dds: dose {} on unit {} ({} mg): {}", r.dose_id, r.unit, r.target_mg, to_string(res));
        // Asked again for a dose that is over: the commander missed the result (it restarted and
        // the transient-local sample was gone with an earlier bridge process). Answer it again.
        if (res == SubmitResult::kAlreadyFinal && results_ != nullptr)
            if (auto fr = bridge_.final_result(r.bus, r.unit, r.dose_id)) results_->on_dose_result(*fr);
        // A command this bridge will never run ends here, with a result the operator sees, not
        // only in this log. A conflict (same id, other parameters) is not answered: a result
        // would overwrite the original dose's instance, which keeps its own.
        if ((res == SubmitResult::kUnknownUnit || res == SubmitResult::kInvalid) && results_ != nullptr) {
            const std::string why = res == SubmitResult::kUnknownUnit
                                        ? "unit " + std::to_string(r.unit) + " is not served by the bridge of " + bus_ +
                                              ": add it to the bridge's units or correct the dispenser's unit_id"
                                        : "invalid command: " + invalid_field(r) + " out of range (target " +
                                              std::to_string(r.target_mg) + " mg, controller " +
                                              std::to_string(r.controller) + ", flags " + std::to_string(r.flags) +
                                              "); see the register map's dose_command";
            DoseResultMsg m = refusal_result(r, why);
            m.bus = bus_;
            results_->on_dose_result(m);
        }
    } catch (const std::exception& e) {
        spdlog::error("dds: dose {} on unit {}: {}", r.dose_id, r.unit, e.what());
    }
}

void DdsCommandListener::on_stop(const dds::Sample<feeder_StopAll>& s) {
    if (!s.valid()) return;
    const std::string bus = get(s.value.bus);
    if (!bus.empty() && bus != bus_) return;
    ++stops_;
    spdlog::warn("dds: stop-all #{} for {}: {}", s.value.stop_sequence, bus.empty() ? "every bus" : bus,
                 get(s.value.reason));
    try {
        bridge_.stop_all(bus_);
    } catch (const std::exception& e) {
        spdlog::error("dds: stop-all: {}", e.what());
    }
}

// TakeLoop thread. Refusals are published from here (submit_register answers them at once).
void DdsCommandListener::on_register(const dds::Sample<feeder_RegisterRequest>& s) {
    if (!s.valid()) return;
    if (get(s.value.bus) != bus_) return;  // another bridge's line
    ++registers_;
    try {
        bridge_.submit_register(dds::from_dds(s.value));
    } catch (const std::exception& e) {
        spdlog::error("dds: register request #{} for unit {}: {}", s.value.request_id, s.value.unit_id, e.what());
    }
}

namespace {
int64_t steady_now_ms() {
    using namespace std::chrono;
    return duration_cast<milliseconds>(steady_clock::now().time_since_epoch()).count();
}
int64_t system_now_ms() {
    using namespace std::chrono;
    return duration_cast<milliseconds>(system_clock::now().time_since_epoch()).count();
}
// A callback that throws would end its TakeLoop: the plan's disk errors are logged instead.
template <class F>
void plan_guarded(const char* what, F f) {
    try {
        f();
    } catch (const std::exception& e) {
        spdlog::error("line plan: {}: {}", what, e.what());
    }
}
}  // namespace

DdsPlanListener::DdsPlanListener(const dds::Participant& pp, LinePlan& plan, std::string bus)
    : plan_(plan), bus_(std::move(bus)), planned_r_(pp), claim_r_(pp), hold_r_(pp), beat_r_(pp) {
    planned_loop_ = std::make_unique<dds::TakeLoop<feeder_PlannedDose>>(
        planned_r_, [this](const dds::Sample<feeder_PlannedDose>& s) {
            // an unregistered instance (the meal is over at the gateway) is not a change of plan
            if (!s.valid() || get(s.value.bus) != bus_) return;
            PlannedDoseIn d;
            d.unit = s.value.unit_id;
            d.dose_id = s.value.dose_id;
            d.target_mg = s.value.target_mg;
            d.controller = s.value.controller;
            d.flags = s.value.flags;
            d.pond = get(s.value.pond);
            d.meal_key = get(s.value.meal_key);
            d.local_date = get(s.value.local_date);
            d.start_ms = static_cast<int64_t>(s.value.start_ms);
            d.grace_ms = s.value.grace_ms;
            d.window_end_ms = static_cast<int64_t>(s.value.window_end_ms);
            d.meal_doses = s.value.meal_doses;
            d.meal_cap = s.value.meal_cap;
            d.day_cap = s.value.day_cap;
            plan_guarded("planned dose", [&] { plan_.on_planned(d); });
        });
    claim_loop_ =
        std::make_unique<dds::TakeLoop<feeder_MealClaim>>(claim_r_, [this](const dds::Sample<feeder_MealClaim>& s) {
            if (s.valid())
                plan_guarded("meal claim", [&] { plan_.on_claim(get(s.value.meal_key), get(s.value.decision)); });
        });
    hold_loop_ =
        std::make_unique<dds::TakeLoop<feeder_FeedingHold>>(hold_r_, [this](const dds::Sample<feeder_FeedingHold>& s) {
            if (s.valid())
                plan_guarded("feeding hold",
                             [&] { plan_.on_hold(get(s.value.pond), s.value.held, get(s.value.reason)); });
        });
    beat_loop_ = std::make_unique<dds::TakeLoop<feeder_GatewayHeartbeat>>(
        beat_r_, [this](const dds::Sample<feeder_GatewayHeartbeat>& s) {
            if (s.valid())
                plan_guarded("heartbeat", [&] {
                    plan_.on_heartbeat(static_cast<int64_t>(s.value.farm_time_ms), s.value.farm_scale, steady_now_ms(),
                                       system_now_ms());
                });
        });
}

DdsPlanListener::~DdsPlanListener() { stop(); }

void DdsPlanListener::stop() {
    if (planned_loop_) planned_loop_->stop();
    if (claim_loop_) claim_loop_->stop();
    if (hold_loop_) hold_loop_->stop();
    if (beat_loop_) beat_loop_->stop();
}

}  // namespace feeder::bus
