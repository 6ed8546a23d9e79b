// Bridge: one thread per line polls its units round-robin, drives each unit's dose queue exactly once, runs tunnelled register requests.
#include "feeder/bus/bridge.hpp"

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <thread>

#include <spdlog/spdlog.h>

#include "feeder/bus/register_port.hpp"
#include "feeder/bus/register_tunnel.hpp"
#include "feeder/bus/rtu_line.hpp"
#include "feeder/bus/unit_client.hpp"
#include "feeder/bus/unit_clock.hpp"

namespace feeder::bus {
namespace p = feeder::proto;
using Clock = std::chrono::steady_clock;
using Level = BridgeEvent::Level;

const char* to_string(SubmitResult r) {
    switch (r) {
        case SubmitResult::kQueued: return "queued";
        case SubmitResult::kAlreadyKnown: return "already_known";
        case SubmitResult::kAlreadyFinal: return "already_final";
        case SubmitResult::kConflict: return "conflict";
        case SubmitResult::kUnknownBus: return "unknown_bus";
        case SubmitResult::kUnknownUnit: return "unknown_unit";
        case SubmitResult::kInvalid: return "invalid";
    }
    return "?";
}

uint8_t outcome_code(const std::string& name) {
    for (uint8_t v = dose_outcome::kDelivered; v <= dose_outcome::kUnknown; ++v)
        if (name == dose_outcome::name(v)) return v;
    return dose_outcome::kNone;
}

std::string outcome_name(const DoseResultMsg& m) {
    const char* n = dose_outcome::name(m.outcome);
    return n ? n : "outcome" + std::to_string(m.outcome);
}

DoseResultMsg refusal_result(const DoseRequest& req, const std::string& reason) {
    DoseResultMsg m;
    m.bus = req.bus;
    m.unit = req.unit;
    m.dose_id = req.dose_id;
    m.target_mg = req.target_mg;
    m.status = p::dose_status::kFailed;
    m.controller = req.controller;
    m.outcome = dose_outcome::kRejected;
    m.reason = reason;
    return m;
}

DoseResultMsg to_result_msg(const DoseRecord& r) {
    DoseResultMsg m;
    m.bus = r.line;
    m.unit = r.unit;
    m.dose_id = r.dose_id;
    m.journal_sequence = r.journal_sequence;
    m.target_mg = r.target_mg;
    m.delivered_mg = r.delivered_mg;
    m.status = r.status;
    m.fault = r.fault;
    m.controller = r.used_controller;
    m.cycles = r.cycles;
    m.start_s = r.start_s;
    m.duration_ds = r.duration_ds;
    m.outcome = outcome_code(r.outcome);
    m.reason = r.reason;
    m.attempts = r.attempts;
    m.started_by_line = r.by_line;
    return m;
}

namespace {
uint64_t wall_ns() {
    using namespace std::chrono;
    return static_cast<uint64_t>(duration_cast<nanoseconds>(system_clock::now().time_since_epoch()).count());
}
// A dose record of a request on `line`, before its phase and order are decided.
DoseRecord record_of(const std::string& line, const DoseRequest& req) {
    DoseRecord r;
    r.line = line;
    r.unit = req.unit;
    r.dose_id = req.dose_id;
    r.target_mg = req.target_mg;
    r.controller = req.controller;
    r.flags = req.flags;
    return r;
}

}  // namespace

// ---------------------------------------------------------------- one line, its thread
class LineWorker {
public:
    LineWorker(LineConfig cfg, DoseStore& store, BridgeSink& sink, std::chrono::milliseconds health_period)
        : cfg_(std::move(cfg)), store_(store), sink_(sink), health_period_(health_period) {}
    ~LineWorker() { stop(); }

    const std::string& name() const { return cfg_.name; }
    bool has_unit(int u) const { return std::find(cfg_.units.begin(), cfg_.units.end(), u) != cfg_.units.end(); }

    void start() {
        th_ = std::thread([this] { run(); });
    }
    void stop() {
        {
            std::lock_guard<std::mutex> g(mu_);
            quit_ = true;
        }
        cv_.notify_all();
        if (th_.joinable()) th_.join();
        // requests still queued were never sent: say so now rather than let each caller time out
        std::deque<RegisterRequest> left;
        {
            std::lock_guard<std::mutex> g(mu_);
            left.swap(tunnel_);
        }
        for (const auto& r : left)
            sink_.on_register_reply(make_register_reply(r, register_status::kOffline, "bridge stopping: not sent"));
    }
    void enqueue(DoseRecord r) {
        std::lock_guard<std::mutex> g(mu_);
        incoming_.push_back(std::move(r));
    }
    // false when the line's tunnel queue is full (the caller answers busy)
    bool enqueue_register(RegisterRequest r) {
        {
            std::lock_guard<std::mutex> g(mu_);
            if (tunnel_.size() >= cfg_.tunnel_queue) return false;
            tunnel_.push_back(std::move(r));
            ++tunnel_arrivals_;
        }
        cv_.notify_all();
        return true;
    }
    std::size_t tunnel_capacity() const { return cfg_.tunnel_queue; }
    void request_stop_all() {
        {
            std::lock_guard<std::mutex> g(mu_);
            stop_all_ = true;
        }
        cv_.notify_all();
    }

private:
    struct Unit {
        Unit(RtuLine& line, int a) : client(line, a), addr(a) {}
        UnitClient client;
        int addr;
        bool identified = false;  // identify read since the unit was last seen online
        Clock::time_point next_identify{};
        bool online = false;
        int fails = 0;
        bool have_live = false;
        p::LiveState live;
        std::deque<DoseRecord> doses;    // not final, in submission order; front is the one in work
        bool running_on_unit = false;    // front confirmed started on the unit
        bool reconcile = true;           // re-derive the front dose's state from the unit
        Clock::time_point not_before{};  // backoff before the next send
        // its clock against ours (issue 20): bad (never synced or wrong) since clock_since; reported
        // once per episode, which ends after a whole sync period ok
        bool clock_bad = false, clock_reported = false;
        bool clock_resynced = false;  // the one early sync of this wrong-clock episode was asked for
        Clock::time_point clock_since{};
        // in the bootloader's update mode (issue 18): only identify and the update registers answer;
        // online for the register tunnel (the gateway's firmware client), never dosed
        bool update_mode = false;
    };
    // The unit's ups_mode says bootloader (its live state was refused with exception 02).
    bool answers_update_mode(Unit& u);
    void check_clock(Unit& u, const UnitClockCheck& c, bool unsynced_bit);

    void event(Level l, int unit, uint32_t dose, const char* kind, const std::string& text) {
        BridgeEvent e;
        e.level = l;
        e.bus = cfg_.name;
        e.unit = unit;
        e.dose_id = dose;
        e.kind = kind;
        e.text = text;
        sink_.on_event(e);
    }

    void run();
    void drain();
    void do_stop_all();
    void sync_time();
    void publish_health();
    void acknowledge(const Unit& u, const DoseRecord& d);
    void service(Unit& u);
    void identify(Unit& u);
    void on_failure(Unit& u, const std::string& what);
    void drive(Unit& u);
    void reconcile(Unit& u);
    void try_send(Unit& u);
    void finalize_from_entry(Unit& u, const p::JournalEntry& e);
    void finalize_bridge(Unit& u, const char* outcome, const std::string& reason, uint16_t fault = 0);
    void finalize(Unit& u, const DoseRecord& f);  // the front dose
    void emit_final(Unit& u, const DoseRecord& f);
    void reject_all(Unit& u, const std::string& why);
    void run_tunnel(Clock::time_point slot_end);
    void wait_for_slot(Clock::time_point slot_end);
    RegisterReply execute_register(const RegisterRequest& r);

    LineConfig cfg_;
    DoseStore& store_;
    BridgeSink& sink_;
    std::chrono::milliseconds health_period_;
    std::unique_ptr<RtuLine> line_;
    std::vector<std::unique_ptr<Unit>> units_;
    std::thread th_;
    std::mutex mu_;
    std::condition_variable cv_;
    bool quit_ = false;
    bool stop_all_ = false;
    std::deque<DoseRecord> incoming_;
    std::deque<RegisterRequest> tunnel_;  // register tunnel requests, oldest first (under mu_)
    uint64_t tunnel_arrivals_ = 0;        // requests enqueued so far (under mu_): wakes the slot wait
    uint64_t tunnel_seen_ = 0;            // arrivals already looked at by run_tunnel (under mu_)
    Clock::time_point last_tunnel_{};     // start of the last tunnelled transaction (line thread)
    uint32_t round_ms_ = 0;
    Clock::time_point next_sync_{}, last_sync_{};
};

void LineWorker::run() {
    RtuLineOptions o;
    o.path = cfg_.path;
    o.baud = cfg_.baud;
    o.response_timeout = cfg_.response_timeout;
    o.retries = cfg_.retries;
    bool told = false;
    while (!line_) {
        try {
            line_ = std::make_unique<RtuLine>(o);
        } catch (const BusError& e) {
            if (!told)
                event(Level::kError, 0, 0, "line_open_failed", std::string(e.what()) + "; retrying every second");
            told = true;
            std::unique_lock<std::mutex> g(mu_);
            if (cv_.wait_for(g, std::chrono::seconds(1), [this] { return quit_; })) return;
        }
    }
    event(Level::kInfo, 0, 0, "line_open", cfg_.path + " at " + std::to_string(cfg_.baud) + " baud");
    for (int a : cfg_.units) units_.push_back(std::make_unique<Unit>(*line_, a));

    const auto slot = std::max(std::chrono::milliseconds(1), cfg_.poll_period / static_cast<int>(units_.size()));
    auto next_slot = Clock::now();
    next_sync_ = Clock::now();
    auto next_health = Clock::now() + health_period_;
    auto round_start = Clock::now();
    size_t rr = 0;
    for (;;) {
        {
            std::lock_guard<std::mutex> g(mu_);
            if (quit_) break;
        }
        drain();
        const auto now = Clock::now();
        if (now >= next_sync_) {
            sync_time();
            last_sync_ = now;
            next_sync_ = now + cfg_.time_sync_period;
        }
        try {
            service(*units_[rr]);
        } catch (const std::exception& e) {
            // a bug or a full disk must not kill the line: the dose stays where it was and is retried
            event(Level::kError, units_[rr]->addr, 0, "internal_error", e.what());
            units_[rr]->reconcile = true;
            units_[rr]->not_before = Clock::now() + std::chrono::seconds(1);
        }
        if (++rr == units_.size()) {
            rr = 0;
            const auto t = Clock::now();
            round_ms_ =
                static_cast<uint32_t>(std::chrono::duration_cast<std::chrono::milliseconds>(t - round_start).count());
            round_start = t;
        }
        if (Clock::now() >= next_health) {
            publish_health();
            next_health += health_period_;
        }
        next_slot += slot;
        if (next_slot < Clock::now() - slot) next_slot = Clock::now();  // overloaded line: no burst to catch up
        run_tunnel(next_slot);
        wait_for_slot(next_slot);
    }
}

// The tunnel's share of the line. Polls and doses come first: after each unit's slot, tunnelled
// requests run while the next one still fits in the idle rest of the slot (its line time from
// register_request_time); one that does not fit waits for a later slot, unless none has run for
// a whole poll period, then it runs anyway. So the polls keep their period whenever the line has
// idle time, a busy line delays its polls by at most one tunnelled transaction per poll period,
// and the tunnel never starves.
void LineWorker::run_tunnel(Clock::time_point slot_end) {
    for (;;) {
        RegisterRequest r;
        {
            std::lock_guard<std::mutex> g(mu_);
            tunnel_seen_ = tunnel_arrivals_;
            if (tunnel_.empty() || quit_ || stop_all_) return;  // a stop goes before anything queued
            const auto now = Clock::now();
            const bool fits = now + register_request_time(tunnel_.front(), cfg_.baud) <= slot_end;
            const bool starved = now - last_tunnel_ >= cfg_.poll_period;
            if (!fits && !starved) return;
            r = std::move(tunnel_.front());
            tunnel_.pop_front();
        }
        last_tunnel_ = Clock::now();
        RegisterReply reply;
        try {
            reply = execute_register(r);
        } catch (const std::exception& e) {
            reply = make_register_reply(r, register_status::kTimeout, std::string("bridge error: ") + e.what());
        }
        sink_.on_register_reply(reply);
    }
}

// Until the next slot; a tunnelled request arriving meanwhile runs at once if it fits.
void LineWorker::wait_for_slot(Clock::time_point slot_end) {
    for (;;) {
        {
            std::unique_lock<std::mutex> g(mu_);
            const bool woke =
                cv_.wait_until(g, slot_end, [this] { return quit_ || stop_all_ || tunnel_arrivals_ != tunnel_seen_; });
            if (!woke || quit_ || stop_all_) return;
        }
        run_tunnel(slot_end);
    }
}

// The unit's state decides first: only a unit identified compatible and answering its polls is
// sent anything (an incompatible unit may not even have these registers where we think).
RegisterReply LineWorker::execute_register(const RegisterRequest& r) {
    const std::string who = "unit " + std::to_string(r.unit);
    Unit* u = nullptr;
    for (auto& x : units_)
        if (x->addr == r.unit) u = x.get();
    if (u == nullptr)
        return make_register_reply(r, register_status::kRefused, who + " is not configured on " + cfg_.name);
    if (!u->identified)
        return make_register_reply(r, register_status::kOffline,
                                   who + " not identified yet (not answering, or the bridge just started)");
    if (u->client.compat() != UnitClient::Compat::kCompatible)
        return make_register_reply(
            r, register_status::kRefused,
            who + " identified incompatible (" + to_string(u->client.identify_check()) + "): not this register map");
    if (!u->online)
        return make_register_reply(r, register_status::kOffline, who + " is offline: its last polls were not answered");
    RegisterReply rep = run_register_request(*line_, r);
    spdlog::debug("{} {}: tunnel #{} fc {} 0x{:04X} x {}: {}", cfg_.name, who, r.request_id, r.function, r.address,
                  r.count, describe(rep));
    return rep;
}

void LineWorker::drain() {
    std::deque<DoseRecord> in;
    bool stop_all = false;
    {
        std::lock_guard<std::mutex> g(mu_);
        in.swap(incoming_);
        stop_all = stop_all_;
        stop_all_ = false;
    }
    // the stop goes first: a dose submitted just before it must not start after it
    if (stop_all) do_stop_all();
    for (auto& r : in) {
        for (auto& u : units_) {
            if (u->addr != r.unit) continue;
            if (r.phase == DosePhase::kPending && r.cancel == false && stop_all) r.cancel = true;
            u->doses.push_back(std::move(r));
            u->reconcile = true;
            acknowledge(*u, u->doses.back());
            break;
        }
    }
}

void LineWorker::do_stop_all() {
    event(Level::kWarn, 0, 0, "stop_all", "broadcast stop to every unit on " + cfg_.name);
    try {
        // a broadcast is never acknowledged: a second copy covers one lost to noise
        broadcast_stop_all(*line_);
        broadcast_stop_all(*line_);
    } catch (const BusError& e) {
        event(Level::kError, 0, 0, "stop_all_failed", e.what());
    }
    for (auto& u : units_) {
        // nothing not yet started on a unit may start after a stop: pending doses end cancelled,
        // sent ones are marked so that a reconcile that finds them absent cancels, not re-sends
        std::deque<DoseRecord> keep;
        for (auto& d : u->doses) {
            DoseRecord c = d;
            if (c.phase == DosePhase::kPending) {
                c.phase = DosePhase::kFinal;
                c.outcome = "cancelled";
                c.reason = "stop_all before it was sent";
                c.status = p::dose_status::kFailed;
                c.fault = p::fault_code::kStopped;
                c.used_controller = c.controller;
                emit_final(*u, c);
                continue;
            }
            if (!c.cancel) {
                c.cancel = true;
                store_.put(c);  // a restart must not re-send it either
            }
            keep.push_back(c);
        }
        u->doses.swap(keep);
        u->reconcile = true;
        // verify: a unit that missed both broadcasts gets its own stop
        if (!u->identified || u->client.compat() != UnitClient::Compat::kCompatible) continue;
        try {
            const p::LiveState s = u->client.read_live_state();
            if (s.mode == p::unit_mode::kDosing) {
                u->client.stop();
                event(Level::kWarn, u->addr, 0, "stop_unicast", "still dosing after the broadcast: stopped directly");
            }
        } catch (const std::exception& e) {
            event(Level::kError, u->addr, 0, "stop_verify_failed", e.what());
        }
    }
}

// A unit that booted or missed the broadcast has no time, one whose oscillator runs off has a wrong
// one: either is synced again soon (every 5 s at most), not in a minute, and reported once per
// episode. Never synced is normal for the first polls after a boot, so it counts after 15 s (three
// broadcasts); wrong counts at once, since a sync had reached it.
void LineWorker::check_clock(Unit& u, const UnitClockCheck& c, bool unsynced_bit) {
    const auto now = Clock::now();
    const bool bad = c.state != UnitClockState::kOk || unsynced_bit;
    if (bad != u.clock_bad) {
        u.clock_bad = bad;
        u.clock_since = now;
    }
    if (!bad) {
        // a whole sync period within the tolerance ends the episode: a later drift gets its early sync
        if (now - u.clock_since >= cfg_.time_sync_period) u.clock_resynced = false;
        if (u.clock_reported && now - u.clock_since >= cfg_.time_sync_period) {
            event(Level::kInfo, u.addr, 0, "unit_clock_ok",
                  "clock within " + std::to_string(kUnitClockToleranceS) + " s of the bridge's again (offset " +
                      std::to_string(c.offset_s) + " s)");
            u.clock_reported = false;
        }
        return;
    }
    // Never synced: sync again within 5 s, every time (a unit that booted needs its time). Wrong: one
    // early sync per episode, then the periodic one: a clock that keeps drifting (its oscillator, or
    // every unit of a simulator run at --speed N) is reported, not re-synced every 5 s, which only
    // filled the line with broadcasts (a faulty line's fault sequence shifted with them).
    const bool early = unsynced_bit || c.state != UnitClockState::kWrong || !u.clock_resynced;
    if (early && now - last_sync_ > std::chrono::seconds(5)) {
        next_sync_ = now;
        if (c.state == UnitClockState::kWrong) u.clock_resynced = true;
    }
    if (u.clock_reported) return;
    if (c.state == UnitClockState::kWrong) {
        event(Level::kWarn, u.addr, 0, "unit_clock_wrong",
              "clock " + std::to_string(c.offset_s < 0 ? -c.offset_s : c.offset_s) + " s " +
                  (c.offset_s < 0 ? "behind" : "ahead of") + " the bridge's (tolerance " +
                  std::to_string(kUnitClockToleranceS) +
                  " s): synced again; if it keeps drifting, its oscillator or firmware is at fault");
        u.clock_reported = true;
    } else if (now - u.clock_since >= std::chrono::seconds(15)) {
        event(Level::kWarn, u.addr, 0, "unit_clock_unsynced",
              "never synced (time_s 0) after 15 s of time broadcasts: does it hear broadcasts (address 0) on " +
                  cfg_.path + "?");
        u.clock_reported = true;
    }
}

void LineWorker::sync_time() {
    const auto s =
        std::chrono::duration_cast<std::chrono::seconds>(std::chrono::system_clock::now().time_since_epoch()).count();
    try {
        broadcast_time(*line_, static_cast<uint32_t>(s));
    } catch (const BusError& e) {
        event(Level::kWarn, 0, 0, "time_sync_failed", e.what());
    }
}

void LineWorker::publish_health() {
    const LineStats& s = line_->stats();
    BusHealthMsg h;
    h.bus = cfg_.name;
    h.stamp_ns = wall_ns();
    h.units_configured = static_cast<int>(units_.size());
    for (auto& u : units_) {
        if (u->online) ++h.units_online;
        if (u->identified && u->client.compat() == UnitClient::Compat::kIncompatible) ++h.units_incompatible;
    }
    h.requests = s.requests;
    h.timeouts = s.timeouts;
    h.crc_errors = s.crc_errors;
    h.exceptions = s.exceptions;
    h.bad_frames = s.bad_frames;
    h.retries = s.retries;
    h.poll_period_ms = round_ms_;
    sink_.on_bus_health(h);
    // every dose held here and not running on its unit is acknowledged again, so a commander that
    // restarted (or missed one) knows it is held, not lost, however long the unit stays away
    for (auto& u : units_)
        for (std::size_t i = 0; i < u->doses.size(); ++i)
            if (i > 0 || !u->running_on_unit) acknowledge(*u, u->doses[i]);
}

// A DoseProgress with status none: "this bridge holds the dose" (queued, or sent and not yet seen
// running). The running dose's own progress comes from the polls (drive()).
void LineWorker::acknowledge(const Unit& u, const DoseRecord& d) {
    DoseProgressMsg m;
    m.bus = cfg_.name;
    m.unit = u.addr;
    m.dose_id = d.dose_id;
    m.stamp_ns = wall_ns();
    m.dose_state = p::dose_state::kIdle;
    m.status = p::dose_status::kNone;
    m.target_mg = d.target_mg;
    sink_.on_dose_progress(m);
}

void LineWorker::identify(Unit& u) {
    const p::Identify id = u.client.read_identify();
    u.identified = true;
    u.next_identify = Clock::now() + std::chrono::seconds(10);
    UnitIdentityMsg m;
    m.bus = cfg_.name;
    m.unit = u.addr;
    m.id = id;
    m.compatible = u.client.compat() == UnitClient::Compat::kCompatible;
    m.mismatch = to_string(u.client.identify_check());
    sink_.on_unit_identity(m);
    char hash[16];
    std::snprintf(hash, sizeof hash, "0x%08X", id.schema_hash);
    char mine[16];
    std::snprintf(mine, sizeof mine, "0x%08X", p::kSchemaHash);
    if (m.compatible) {
        event(Level::kInfo, u.addr, 0, "unit_identified",
              "fw " + std::to_string(id.fw_major) + "." + std::to_string(id.fw_minor) + "." +
                  std::to_string(id.fw_patch) + ", serial " + std::to_string(id.serial) + ", schema " + hash);
    } else {
        event(Level::kError, u.addr, 0, "unit_incompatible",
              std::string("identify mismatch on ") + m.mismatch + " (vendor " + std::to_string(id.vendor) +
                  ", protocol " + std::to_string(id.protocol_version) + ", schema " + hash + ", bridge " + mine +
                  ", unit id " + std::to_string(id.unit_id) + "): this unit is never dosed");
    }
}

void LineWorker::on_failure(Unit& u, const std::string& what) {
    ++u.fails;
    spdlog::debug("{} unit {}: {}", cfg_.name, u.addr, what);
    // whatever was in flight, its effect on the unit is unknown: ask the unit, not our memory
    if (!u.doses.empty()) u.reconcile = true;
    if (!u.identified) u.next_identify = Clock::now() + std::chrono::seconds(2);
    if (u.online && u.fails >= cfg_.offline_after) {
        u.online = false;
        u.identified = false;  // a board swapped while it was away must identify again
        u.next_identify = Clock::now() + std::chrono::seconds(1);
        event(Level::kWarn, u.addr, 0, "unit_offline", what);
        UnitStateMsg m;
        m.bus = cfg_.name;
        m.unit = u.addr;
        m.stamp_ns = wall_ns();
        m.online = false;
        m.live = u.live;
        sink_.on_unit_state(m);
    }
}

void LineWorker::service(Unit& u) {
    try {
        if (!u.identified) {
            if (Clock::now() < u.next_identify) return;
            identify(u);
        }
        const bool compatible = u.client.compat() == UnitClient::Compat::kCompatible;
        if (!compatible) {
            reject_all(u, std::string("unit incompatible (") + to_string(u.client.identify_check()) + ")");
            // another protocol version: nothing of the map but identify can be trusted
            if (!u.client.protocol_matches()) {
                if (Clock::now() >= u.next_identify) identify(u);  // maybe the firmware was updated
                return;
            }
        }
        p::LiveState live;
        try {
            live = u.client.read_live_state();
        } catch (const BusError& e) {
            if (e.kind() != BusErrorKind::kException || e.exception_code() != 2 || !answers_update_mode(u)) throw;
            u.fails = 0;
            if (!u.update_mode)
                event(Level::kInfo, u.addr, 0, "unit_update_mode",
                      "in the bootloader's update mode: reachable for the firmware update, not dosed");
            u.update_mode = true;
            if (!u.online) {
                u.online = true;
                event(Level::kInfo, u.addr, 0, "unit_online", "answering (update mode)");
            }
            return;
        }
        if (u.update_mode) {
            // the application again (maybe another version): identify it before anything else
            u.update_mode = false;
            u.identified = false;
            u.next_identify = Clock::now();
            event(Level::kInfo, u.addr, 0, "unit_application", "out of update mode: identifying the application");
            return;
        }
        u.fails = 0;
        if (!u.online) {
            u.online = true;
            event(Level::kInfo, u.addr, 0, "unit_online", "answering");
        }
        if (u.have_live && (live.boot_count != u.live.boot_count || live.uptime_s < u.live.uptime_s)) {
            event(Level::kWarn, u.addr, 0, "unit_reset",
                  "boot count " + std::to_string(u.live.boot_count) + " -> " + std::to_string(live.boot_count) +
                      ", uptime " + std::to_string(u.live.uptime_s) + " -> " + std::to_string(live.uptime_s) + " s");
            u.reconcile = true;
        }
        check_clock(u, check_unit_clock(live.time_s, static_cast<std::int64_t>(wall_ns() / 1'000'000)),
                    (live.fault_bits & p::fault_bits::kTimeUnsynced) != 0);
        u.live = live;
        u.have_live = true;
        UnitStateMsg m;
        m.bus = cfg_.name;
        m.unit = u.addr;
        m.stamp_ns = wall_ns();
        m.online = true;
        m.live = live;
        sink_.on_unit_state(m);
        if (compatible && !u.doses.empty()) drive(u);
    } catch (const BusError& e) {
        on_failure(u, e.what());
    } catch (const DecodeError& e) {
        // values outside our map's ranges: not the unit we identified; identify again
        event(Level::kError, u.addr, 0, "decode_error", e.what());
        u.identified = false;
        on_failure(u, e.what());
    }
}

bool LineWorker::answers_update_mode(Unit& u) {
    uint16_t mode = 0;
    try {
        line_->read_holding(u.addr, p::kRegUpsMode, 1, &mode, 0);
    } catch (const BusError&) {
        return false;
    }
    return mode == p::update_mode::kBootloader;
}

void LineWorker::drive(Unit& u) {
    DoseRecord& d = u.doses.front();
    if (d.phase == DosePhase::kPending) {
        if (d.cancel) return finalize_bridge(u, "cancelled", "stop_all before it was sent", p::fault_code::kStopped);
        return try_send(u);
    }
    // sent: the live state tells a running dose; anything else is read from the journal
    if (u.live.dose_id == d.dose_id && u.live.dose_status == p::dose_status::kRunning) {
        if (!u.running_on_unit) event(Level::kInfo, u.addr, d.dose_id, "dose_running", "running on the unit");
        u.running_on_unit = true;
        u.reconcile = false;
        DoseProgressMsg m;
        m.bus = cfg_.name;
        m.unit = u.addr;
        m.dose_id = d.dose_id;
        m.stamp_ns = wall_ns();
        m.dose_state = u.live.dose_state;
        m.status = u.live.dose_status;
        m.target_mg = u.live.dose_target_mg;
        m.delivered_mg = u.live.dose_delivered_mg;
        m.progress = u.live.dose_progress;
        m.elapsed_ds = u.live.dose_elapsed_ds;
        sink_.on_dose_progress(m);
        return;
    }
    reconcile(u);
}

void LineWorker::reconcile(Unit& u) {
    const DoseRecord& d = u.doses.front();
    const JournalLookup jl = u.client.find_in_journal(d.dose_id, d.seq_before);
    if (jl.entry) {
        if (jl.entry->status == p::dose_status::kRunning) return;  // closing (e.g. recover after a reset): wait
        if (jl.entry->sequence <= d.seq_before)
            event(Level::kWarn, u.addr, d.dose_id, "dose_id_predates_send",
                  "the unit's journal held this id before the bridge sent it; reporting that entry");
        return finalize_from_entry(u, *jl.entry);
    }
    if (!jl.complete)
        return finalize_bridge(
            u, "unknown",
            "not in the unit's journal, and the journal no longer covers the send (wiped or rolled over)");
    // proven never started on the unit
    if (d.cancel)
        return finalize_bridge(u, "cancelled", "stop_all before the unit started it", p::fault_code::kStopped);
    if (d.attempts > 0)
        event(Level::kWarn, u.addr, d.dose_id, "dose_resend",
              "not in the unit's journal and not running: sending again with the same id (attempt " +
                  std::to_string(d.attempts + 1) + ")");
    try_send(u);
}

void LineWorker::try_send(Unit& u) {
    if (Clock::now() < u.not_before) return;
    // another dose (not ours, or a reset's recovery) is running: the unit would answer busy
    if (u.live.mode == p::unit_mode::kDosing) return;
    DoseRecord s = u.doses.front();
    s.phase = DosePhase::kSent;
    s.seq_before = u.live.journal_sequence;  // read in this same service call, just now
    ++s.attempts;
    store_.put(s);  // on disk before the write: a crash from here on is reconciled, never re-sent blind
    u.doses.front() = s;
    u.running_on_unit = false;
    u.reconcile = true;  // until the unit's answer says otherwise
    event(Level::kInfo, u.addr, s.dose_id, "dose_sent",
          "target " + std::to_string(s.target_mg) + " mg, controller " + std::to_string(s.controller) + ", attempt " +
              std::to_string(s.attempts));
    const p::DoseResult r = u.client.send_dose(s.dose_id, s.target_mg, s.controller, s.flags);
    if (r.dose_id != s.dose_id) return;  // reset between write and read: the journal will tell
    switch (r.result) {
        case p::start_result::kAccepted:
            u.running_on_unit = true;
            u.reconcile = false;
            event(Level::kInfo, u.addr, s.dose_id, "dose_accepted", "started");
            break;
        case p::start_result::kDuplicate: break;  // an earlier copy arrived: running or in the journal
        case p::start_result::kBusy:
            u.not_before = Clock::now() + std::chrono::milliseconds(500);
            event(Level::kInfo, u.addr, s.dose_id, "dose_busy", "unit busy; will send again when idle");
            break;
        default: finalize_bridge(u, "rejected", start_result_name(r.result)); break;
    }
}

void LineWorker::finalize_from_entry(Unit& u, const p::JournalEntry& e) {
    DoseRecord f = u.doses.front();
    f.phase = DosePhase::kFinal;
    f.outcome = dose_status_name(e.status);
    f.delivered_mg = e.delivered_mg;
    f.status = e.status;
    f.fault = e.fault;
    f.cycles = e.cycles;
    f.used_controller = e.controller;
    f.journal_sequence = e.sequence;
    f.start_s = e.start_s;
    f.duration_ds = e.duration_ds;
    finalize(u, f);
}

void LineWorker::finalize_bridge(Unit& u, const char* outcome, const std::string& reason, uint16_t fault) {
    DoseRecord f = u.doses.front();
    f.phase = DosePhase::kFinal;
    f.outcome = outcome;
    f.reason = reason;
    f.status = p::dose_status::kFailed;
    f.fault = fault;
    f.used_controller = f.controller;
    finalize(u, f);
}

void LineWorker::finalize(Unit& u, const DoseRecord& f) {
    emit_final(u, f);
    u.doses.pop_front();
    u.running_on_unit = false;
    u.reconcile = true;
}

void LineWorker::emit_final(Unit& u, const DoseRecord& f) {
    // persisted before it is reported: a crash in between loses the report, never doubles it
    store_.put(f);
    const Level l = f.outcome == "delivered" ? Level::kInfo : (f.outcome == "unknown" ? Level::kError : Level::kWarn);
    event(l, u.addr, f.dose_id, "dose_final",
          f.outcome + ", " + std::to_string(f.delivered_mg) + " of " + std::to_string(f.target_mg) + " mg" +
              (f.reason.empty() ? "" : " (" + f.reason + ")"));
    sink_.on_dose_result(to_result_msg(f));
}

void LineWorker::reject_all(Unit& u, const std::string& why) {
    while (!u.doses.empty()) {
        if (u.doses.front().phase == DosePhase::kPending)
            finalize_bridge(u, "rejected", why);
        else
            finalize_bridge(u, "unknown", "sent, then the unit identified incompatible: " + why);
    }
}

// ---------------------------------------------------------------- Bridge
Bridge::Bridge(BridgeConfig cfg, BridgeSink& sink) : cfg_(std::move(cfg)), sink_(sink) {
    if (cfg_.lines.empty()) throw std::invalid_argument("bridge: no line configured");
    store_ = std::make_unique<DoseStore>(cfg_.state_dir);
    for (auto& l : cfg_.lines) {
        if (l.name.empty()) l.name = std::filesystem::path(l.path).filename().string();
        if (l.units.empty()) throw std::invalid_argument("bridge: line " + l.name + " has no units");
        lines_.push_back(std::make_unique<LineWorker>(l, *store_, sink_, cfg_.health_period));
    }
    // doses not final resume in their order; each is reconciled with its unit before any send
    for (const DoseRecord& r : store_->all()) {
        if (r.phase == DosePhase::kFinal) continue;
        bool placed = false;
        for (auto& w : lines_)
            if (w->name() == r.line && w->has_unit(r.unit)) {
                w->enqueue(r);
                placed = true;
            }
        if (!placed) {
            BridgeEvent e;
            e.level = Level::kError;
            e.bus = r.line;
            e.unit = r.unit;
            e.dose_id = r.dose_id;
            e.kind = "dose_orphaned";
            e.text = std::string("dose ") + to_string(r.phase) + " for a unit not configured now; kept in the state";
            sink_.on_event(e);
        }
    }
    for (auto& w : lines_) w->start();
}

Bridge::~Bridge() { stop(); }

void Bridge::stop() {
    if (stopped_) return;
    stopped_ = true;
    for (auto& w : lines_) w->stop();
}

LineWorker* Bridge::line_for(const std::string& bus) const {
    if (bus.empty() && lines_.size() == 1) return lines_.front().get();
    for (const auto& l : lines_)
        if (l->name() == bus) return l.get();
    return nullptr;
}

SubmitResult Bridge::submit_dose(const DoseRequest& req) { return submit(req, false); }
SubmitResult Bridge::submit_planned_dose(const DoseRequest& req) { return submit(req, true); }

SubmitResult Bridge::submit(const DoseRequest& req, bool by_line) {
    LineWorker* w = line_for(req.bus);
    if (w == nullptr) return SubmitResult::kUnknownBus;
    if (!w->has_unit(req.unit)) return SubmitResult::kUnknownUnit;
    p::DoseCommand c;
    c.dose_id = req.dose_id;
    c.target_mg = req.target_mg;
    c.controller = req.controller;
    c.flags = req.flags;
    uint16_t words[p::kDoseCommandWords];
    if (!p::encode_dose_command(c, words, p::kDoseCommandWords)) return SubmitResult::kInvalid;

    std::lock_guard<std::mutex> g(submit_mu_);
    if (auto old = store_->get(w->name(), req.unit, req.dose_id)) {
        if (old->target_mg != req.target_mg || old->controller != req.controller || old->flags != req.flags)
            return SubmitResult::kConflict;
        return old->phase == DosePhase::kFinal ? SubmitResult::kAlreadyFinal : SubmitResult::kAlreadyKnown;
    }
    DoseRecord r = record_of(w->name(), req);
    r.by_line = by_line;
    r.phase = DosePhase::kPending;
    r.order = store_->next_order();
    store_->put(r);  // throws on a disk error: then the dose is not accepted
    w->enqueue(std::move(r));
    return SubmitResult::kQueued;
}

bool Bridge::end_unstarted(const DoseRequest& req, const std::string& reason) {
    LineWorker* w = line_for(req.bus);
    if (w == nullptr || !w->has_unit(req.unit)) return false;
    DoseRecord r;
    {
        std::lock_guard<std::mutex> g(submit_mu_);
        if (store_->get(w->name(), req.unit, req.dose_id)) return false;
        r = record_of(w->name(), req);
        r.by_line = true;
        r.cancel = true;
        r.phase = DosePhase::kFinal;
        r.outcome = "cancelled";
        r.reason = reason;
        r.status = p::dose_status::kFailed;  // as the line's own cancelled ends: never ran
        r.order = store_->next_order();
        store_->put(r);  // final before it is reported: a restart never reports it as anything else
    }
    sink_.on_dose_result(to_result_msg(r));
    return true;
}

bool Bridge::submit_register(const RegisterRequest& req) {
    LineWorker* w = line_for(req.bus);
    const auto refuse = [&](uint8_t status, const std::string& why) {
        sink_.on_register_reply(make_register_reply(req, status, why));
        return false;
    };
    if (w == nullptr) return refuse(register_status::kRefused, "bus '" + req.bus + "' is not served by this bridge");
    if (!w->has_unit(req.unit))
        return refuse(register_status::kRefused,
                      "unit " + std::to_string(req.unit) + " is not configured on bus " + w->name());
    if (std::string why = check_register_request(req); !why.empty()) return refuse(register_status::kRefused, why);
    if (!w->enqueue_register(req))
        return refuse(register_status::kBusy, "tunnel queue of bus " + w->name() + " is full (" +
                                                  std::to_string(w->tunnel_capacity()) + "): ask again later");
    return true;
}

void Bridge::stop_all(const std::string& bus) {
    for (auto& l : lines_)
        if (bus.empty() || l->name() == bus) l->request_stop_all();
}

std::optional<DoseResultMsg> Bridge::final_result(const std::string& bus, int unit, uint32_t dose_id) const {
    std::string b = bus;
    if (b.empty() && lines_.size() == 1) b = lines_.front()->name();
    auto r = store_->get(b, unit, dose_id);
    if (!r || r->phase != DosePhase::kFinal) return std::nullopt;
    return to_result_msg(*r);
}

}  // namespace feeder::bus
