// Bridge core: polls the units of each line, runs queued doses exactly once, reports through a BridgeSink.
#pragma once
#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "feeder/bus/dose_store.hpp"
#include "feeder/bus/messages.hpp"
#include "feeder/proto/codec.hpp"

namespace feeder::bus {

// ---- what the bridge reports (UnitIdentityMsg, UnitStateMsg, DoseProgressMsg, DoseResultMsg,
// BusHealthMsg) and the command it takes (DoseRequest) are feeder-registers.json's topics as plain
// structs, generated into feeder/bus/messages.hpp with their DDS mappings (feeder/dds/topic_map.hpp)

struct BridgeEvent {
    enum class Level { kInfo, kWarn, kError };
    Level level = Level::kInfo;
    std::string bus;
    int unit = 0;          // 0: the line itself
    uint32_t dose_id = 0;  // 0: not about a dose
    std::string kind;      // short machine name: unit_incompatible, unit_reset, dose_sent, ...
    std::string text;
};

// Called from the line threads (one per line): an implementation shared by several lines must
// be thread-safe. Calls must return quickly; the line waits for them. on_register_reply is also
// called from the thread of Bridge::submit_register (refusals and busy answers).
class BridgeSink {
public:
    virtual ~BridgeSink() = default;
    virtual void on_unit_identity(const UnitIdentityMsg&) {}
    virtual void on_register_reply(const RegisterReply&) {}
    virtual void on_unit_state(const UnitStateMsg&) = 0;
    virtual void on_dose_progress(const DoseProgressMsg&) = 0;
    virtual void on_dose_result(const DoseResultMsg&) = 0;
    virtual void on_bus_health(const BusHealthMsg&) = 0;
    virtual void on_event(const BridgeEvent&) = 0;
};

// ---- configuration and commands

struct LineConfig {
    std::string name;  // bus name (DDS key, state key); default: the device's file name
    std::string path;
    int baud = 115200;
    std::vector<int> units;
    std::chrono::milliseconds poll_period{200};  // each unit's live state this often
    std::chrono::milliseconds response_timeout{100};
    int retries = 2;
    std::chrono::seconds time_sync_period{60};
    int offline_after = 3;  // failed polls in a row before a unit is reported offline
    // Register tunnel requests waiting on this line; one more is answered busy. Small: the
    // requester waits for each reply before its next request to a unit.
    std::size_t tunnel_queue = 8;
};

struct BridgeConfig {
    std::vector<LineConfig> lines;
    std::filesystem::path state_dir;
    std::chrono::milliseconds health_period{1000};
};

enum class SubmitResult {
    kQueued,        // persisted; it will end with exactly one DoseResult
    kAlreadyKnown,  // same id and parameters already queued or running: nothing new (idempotent)
    kAlreadyFinal,  // same id already final: not run and not reported again (see final_result())
    kConflict,      // same id with other parameters: refused, an id is never reused
    kUnknownBus,
    kUnknownUnit,
    kInvalid,  // id 0, target out of range, bad controller/flags
};
const char* to_string(SubmitResult r);

class LineWorker;

// Owns one thread per line. Construction loads the state directory (doses not final resume, in
// their order, and are reconciled against the units' journals before anything is sent) and
// starts the threads; destruction stops and joins them (a dose running on a unit keeps running;
// the next bridge on the same state directory picks it up).
class Bridge {
public:
    Bridge(BridgeConfig cfg, BridgeSink& sink);
    ~Bridge();
    Bridge(const Bridge&) = delete;
    Bridge& operator=(const Bridge&) = delete;

    // Any thread. The dose is on disk (fdatasync'd) when this returns kQueued.
    SubmitResult submit_dose(const DoseRequest& r);
    // The same for a dose the bridge starts itself from the meal plan it holds (the gateway is
    // away): recorded and reported with started_by_line. An id already known keeps its starter.
    SubmitResult submit_planned_dose(const DoseRequest& r);
    // Any thread. Ends a planned dose the line will never start (its meal held, past its window,
    // or over a cap while the gateway is away): kept final as `cancelled` with the reason and
    // reported once, so a returning gateway learns how it ended. False, and nothing changes, for
    // an id already known (whoever started it, its own end stands) or a bus/unit not served.
    bool end_unstarted(const DoseRequest& r, const std::string& reason);
    // Any thread. Broadcast stop on the line (empty: every line), done before any queued work;
    // doses not yet started on a unit are cancelled (a stop must not be followed by a new dose).
    void stop_all(const std::string& bus = "");
    std::optional<DoseResultMsg> final_result(const std::string& bus, int unit, uint32_t dose_id) const;
    // Any thread. Queues a register tunnel request (check_register_request: one remote block) for
    // its line's thread, which runs it between the polls (see LineWorker::run_tunnel) and answers
    // through BridgeSink::on_register_reply with the same request_id. A request for another bus
    // or an unknown unit, outside the remote blocks, or finding the queue full is answered at
    // once, from this thread (refused / busy). True when queued.
    bool submit_register(const RegisterRequest& r);
    void stop();  // joins the line threads; idempotent

private:
    BridgeConfig cfg_;
    BridgeSink& sink_;
    std::unique_ptr<DoseStore> store_;
    std::vector<std::unique_ptr<LineWorker>> lines_;
    SubmitResult submit(const DoseRequest& r, bool by_line);
    // The line a request names (an empty bus on a one-line bridge is that line); nullptr when not served.
    LineWorker* line_for(const std::string& bus) const;
    std::mutex submit_mu_;  // makes "look up the id, then persist it" one step
    bool stopped_ = false;
};

DoseResultMsg to_result_msg(const DoseRecord& r);
// The outcome's code for a DoseRecord's outcome name (none for a name it does not know), and back.
uint8_t outcome_code(const std::string& name);
std::string outcome_name(const DoseResultMsg& m);
// The final result of a command the bridge refused before keeping it (a unit it does not serve,
// an invalid command): rejected, with the reason, no journal entry. Not stored: the same command
// asked again gets the same answer.
DoseResultMsg refusal_result(const DoseRequest& req, const std::string& reason);

}  // namespace feeder::bus
