// DDS side of the bridge: a BridgeSink publishing the feeder topics, and a listener turning DDS commands into Bridge calls.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>

#include "feeder/bus/bridge.hpp"
#include "feeder/bus/line_plan.hpp"
#include "feeder/dds/dds.hpp"

namespace feeder::bus {

// Publishes what the bridge reports on UnitIdentity, UnitState, DoseProgress, DoseResult,
// BusHealth and RegisterReply, and passes every call on to `next` (if any) as well, so the logging output stays.
// Owns the domain participant; a DdsCommandListener made from participant() must be destroyed
// before this sink. Thread-safe (dds_write is); a failed write is logged, never thrown into the
// line thread.
class DdsSink final : public BridgeSink {
public:
    explicit DdsSink(dds_domainid_t domain, BridgeSink* next = nullptr);
    ~DdsSink() override;
    DdsSink(const DdsSink&) = delete;
    DdsSink& operator=(const DdsSink&) = delete;

    void on_unit_identity(const UnitIdentityMsg& m) override;
    void on_register_reply(const RegisterReply& m) override;
    void on_unit_state(const UnitStateMsg& m) override;
    void on_dose_progress(const DoseProgressMsg& m) override;
    void on_dose_result(const DoseResultMsg& m) override;
    void on_bus_health(const BusHealthMsg& m) override;
    void on_event(const BridgeEvent& e) override;

    const dds::Participant& participant() const noexcept { return pp_; }

private:
    template <class Msg, class Writer>
    void publish(Writer& writer, const Msg& m, void (BridgeSink::*pass_on)(const Msg&));

    dds::Participant pp_;
    dds::Writer<feeder_UnitIdentity> identity_;
    dds::Writer<feeder_UnitState> state_;
    dds::Writer<feeder_DoseProgress> progress_;
    dds::Writer<feeder_DoseResult> result_;
    dds::Writer<feeder_BusHealth> health_;
    dds::Writer<feeder_RegisterReply> reply_;
    BridgeSink* next_;
};

// Takes DoseCommandMsg (only those for `bus`) into bridge.submit_dose, StopAll (for `bus` or
// every bus) into bridge.stop_all and RegisterRequest (for `bus`) into bridge.submit_register,
// each on a TakeLoop thread of its own. submit_dose only persists the dose (no bus I/O), stop_all
// only flags the line, submit_register only checks and queues, so the callbacks stay short.
// Destroy (or stop()) before the Bridge and before the participant's owner.
class DdsCommandListener {
public:
    // results: where a command for a dose already final gets its result again (the commander
    // asks again when it lost the first answer, e.g. after its own restart); may be null.
    DdsCommandListener(const dds::Participant& pp, Bridge& bridge, std::string bus, BridgeSink* results = nullptr);
    ~DdsCommandListener();
    DdsCommandListener(const DdsCommandListener&) = delete;
    DdsCommandListener& operator=(const DdsCommandListener&) = delete;
    void stop();  // joins both loops; idempotent

    // Counters, for logs and tests.
    uint64_t commands_taken() const noexcept { return commands_; }
    uint64_t stops_taken() const noexcept { return stops_; }
    uint64_t registers_taken() const noexcept { return registers_; }

private:
    void on_command(const dds::Sample<feeder_DoseCommandMsg>& s);
    void on_stop(const dds::Sample<feeder_StopAll>& s);
    void on_register(const dds::Sample<feeder_RegisterRequest>& s);

    Bridge& bridge_;
    std::string bus_;
    BridgeSink* results_ = nullptr;
    std::atomic<uint64_t> commands_{0}, stops_{0}, registers_{0};
    dds::Reader<feeder_DoseCommandMsg> cmd_reader_;
    dds::Reader<feeder_StopAll> stop_reader_;
    dds::Reader<feeder_RegisterRequest> reg_reader_;
    std::unique_ptr<dds::TakeLoop<feeder_DoseCommandMsg>> cmd_loop_;
    std::unique_ptr<dds::TakeLoop<feeder_StopAll>> stop_loop_;
    std::unique_ptr<dds::TakeLoop<feeder_RegisterRequest>> reg_loop_;
};

// Takes the gateway's hand-over (PlannedDose for `bus`, MealClaim, FeedingHold) and its
// GatewayHeartbeat into a LinePlan, each on a TakeLoop thread. Presence is a heartbeat topic, not
// DDS liveliness: a lease is counted in real time by Cyclone's participant lease (10 s by default,
// the same for every topic), while the grace is in farm time and per meal; the beat also carries
// the gateway's farm clock, which the line needs to feed on time once the gateway is gone.
class DdsPlanListener {
public:
    DdsPlanListener(const dds::Participant& pp, LinePlan& plan, std::string bus);
    ~DdsPlanListener();
    DdsPlanListener(const DdsPlanListener&) = delete;
    DdsPlanListener& operator=(const DdsPlanListener&) = delete;
    void stop();

private:
    LinePlan& plan_;
    std::string bus_;
    dds::Reader<feeder_PlannedDose> planned_r_;
    dds::Reader<feeder_MealClaim> claim_r_;
    dds::Reader<feeder_FeedingHold> hold_r_;
    dds::Reader<feeder_GatewayHeartbeat> beat_r_;
    std::unique_ptr<dds::TakeLoop<feeder_PlannedDose>> planned_loop_;
    std::unique_ptr<dds::TakeLoop<feeder_MealClaim>> claim_loop_;
    std::unique_ptr<dds::TakeLoop<feeder_FeedingHold>> hold_loop_;
    std::unique_ptr<dds::TakeLoop<feeder_GatewayHeartbeat>> beat_loop_;
};

}  // namespace feeder::bus
