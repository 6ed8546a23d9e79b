// feeder-loadgen's pure parts: the send stamp carried in a state sample, lag histograms, the dose ledger of one bridge.
//
// None of this touches DDS or sockets, so the unit tests check it directly; units.cpp and
// ws_clients.cpp wire it to Cyclone DDS and Beast.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <tuple>
#include <vector>

namespace feeder::loadgen {

// ---- the send stamp ---------------------------------------------------------------------------
// UnitState has no field for a send time that reaches the WebSocket (stamp_ns stays in the gateway;
// the stream's updated_at is farm time, which runs fast in a bench). The loadgen therefore puts the
// wall-clock millisecond of the send, modulo kStampModulus_ms, into mass_filtered_mg: the stream
// shows it as state.mass_g (mg / 1000, exact in a double), so a client on the same host reads the
// send time back and the lag is its own clock minus that. Lags up to 1000 s decode unambiguously.
inline constexpr std::int64_t kStampModulus_ms = 1'000'000;

// The host's wall clock (the stamps' clock: units and ws run on the same host) and this process's CPU time
// (user + system), for the reports.
std::int64_t wall_clock_ms();
double process_cpu_s();

std::int32_t encode_stamp_mg(std::int64_t wall_ms);
// The lag of a sample stamped `stamp_mg` seen at `recv_wall_ms`, in [0, kStampModulus_ms).
std::int64_t lag_ms(std::int32_t stamp_mg, std::int64_t recv_wall_ms);
// state.mass_g of a "unit_state" stream message (text frame), or nothing for another message type
// or a unit_state without a mass (never seen, offline). Cheap: finds the keys, does not parse the
// whole document, so a client keeps up with thousands of messages a second.
std::optional<std::int32_t> unit_state_stamp_mg(std::string_view message);
// The "type" of a stream message ("" when there is none).
std::string_view message_type(std::string_view message);

// A text frame of the stream (openapi.json StreamFrame): since v2 a batch {"type":"batch","v":2,"snapshot":..,
// "messages":[{"type":..,"data":..},...]} whose messages the gateway lays out type first; before, one message a
// frame. Calls `fn(type, message)` for each of its messages, in order, and returns whether the frame is a snapshot
// batch. Cheap: a message starts at {"type":" (a nested object whose first key is "type" would split it; no
// stream data has one), nothing is parsed.
bool for_each_message(std::string_view frame, const std::function<void(std::string_view, std::string_view)>& fn);
// state.mass_g of a batch's "unit_state" message (type first), or nothing (as unit_state_stamp_mg).
std::optional<std::int32_t> batch_unit_state_stamp_mg(std::string_view message);

// ---- lag histogram ------------------------------------------------------------------------------
// Whole milliseconds 0..kMaxLag_ms (above: counted in the last bin, and in over()). Lock-free, so
// several client threads add to one histogram.
class LagHistogram {
public:
    static constexpr std::int64_t kMaxLag_ms = 60'000;
    void add(std::int64_t lag_ms);
    std::uint64_t count() const;
    std::uint64_t over() const { return over_.load(std::memory_order_relaxed); }
    // The smallest lag L such that at least q of the samples are <= L (q in [0, 1]); -1 when empty.
    std::int64_t quantile(double q) const;
    std::int64_t max() const;
    double mean() const;

private:
    std::array<std::atomic<std::uint64_t>, kMaxLag_ms + 1> bins_{};
    std::atomic<std::uint64_t> over_{0};
};

// ---- one bridge's doses -------------------------------------------------------------------------
// What a real bridge keeps per unit: the doses it holds (queued, running) and the ids it finished,
// so that a command is run exactly once per (unit, dose id) however often it arrives.
enum class Admit {
    kNew,          // first time: queued (runs when the unit is free)
    kRepeatHeld,   // already queued or running: nothing to do (a bridge answers duplicate)
    kRepeatFinal,  // already finished: the bridge answers its result again
    kUnknownUnit,  // not one of this bridge's units: a bridge answers rejected
};

struct Dose {
    int unit = 0;
    std::uint32_t dose_id = 0;
    std::int32_t target_mg = 0;
    std::uint16_t controller = 0;
    std::int64_t received_ms = 0;  // steady ms it was admitted
    std::int64_t started_ms = -1;  // steady ms it started on the unit (-1: queued)
    std::int64_t duration_ms = 0;  // how long it runs once started
    std::int32_t delivered_mg = 0;
    std::uint16_t status = 0;  // proto dose_status once final
    std::uint16_t fault = 0;   // proto fault_code once final
    std::uint8_t outcome = 0;  // bus dose_outcome once final
    std::string reason;        // for cancelled / rejected
    std::uint32_t journal_sequence = 0;
    std::uint32_t start_s = 0;  // wall seconds at start
};

// How a dose runs, as a unit's belt would: duration = settle_ms + target / flow, delivered within
// +/- error_pct of the target (deterministic per dose id: reruns give the same masses).
struct DoseModel {
    double flow_g_s = 4.0;
    std::int64_t settle_ms = 3'000;
    double error_pct = 1.0;
    std::int64_t duration_ms(std::int32_t target_mg) const;
    std::int32_t delivered_mg(std::uint32_t dose_id, std::int32_t target_mg) const;
};

struct LedgerCounts {
    std::uint64_t commands = 0;       // DoseCommandMsg samples for this bridge's bus
    std::uint64_t doses = 0;          // distinct dose ids admitted (kNew)
    std::uint64_t repeats_held = 0;   // a command again while the dose was queued or running
    std::uint64_t repeats_final = 0;  // a command again after its result
    std::uint64_t unknown_unit = 0;
    std::uint64_t results = 0;  // DoseResult samples sent (first results and answers again)
    std::uint64_t delivered = 0, aborted = 0, cancelled = 0;
    std::uint64_t stops = 0;  // StopAll samples for this bus (or every bus)
};

// Not thread-safe: the bridge holds its lock around every call.
class DoseLedger {
public:
    DoseLedger(std::vector<int> units, DoseModel model) : units_(std::move(units)), model_(model) {}

    Admit admit(int unit, std::uint32_t dose_id, std::int32_t target_mg, std::uint16_t controller, std::int64_t now_ms);
    // Starts every queued dose whose unit is free; ends every running dose whose time is up. Returns
    // the doses that ended now (to publish as DoseResult).
    std::vector<Dose> advance(std::int64_t now_ms, std::uint32_t wall_s);
    // A stop-all: running doses end aborted (fault stopped) with what they delivered so far, queued
    // ones end cancelled. Returns them.
    std::vector<Dose> stop_all(std::int64_t now_ms);
    // The result of a finished dose, to answer a repeated command with.
    std::optional<Dose> final_dose(int unit, std::uint32_t dose_id) const;
    // The dose running on a unit now (for UnitState and DoseProgress), or null.
    const Dose* running(int unit) const;
    // Every dose held and not running (a bridge acknowledges them once a second).
    std::vector<Dose> queued() const;
    // Every dose the ledger finished, in the order they finished.
    const std::vector<Dose>& finished() const { return finished_; }
    std::int32_t delivered_total_mg(int unit) const;

    void count_command() { ++counts_.commands; }
    void count_stop() { ++counts_.stops; }
    void count_result() { ++counts_.results; }
    const LedgerCounts& counts() const { return counts_; }

private:
    using Key = std::pair<int, std::uint32_t>;
    bool serves(int unit) const;
    void finish(Dose d);

    std::vector<int> units_;
    DoseModel model_;
    std::map<int, std::vector<Dose>> held_;  // per unit, in arrival order; the front runs
    std::map<Key, std::size_t> final_;       // index into finished_
    std::vector<Dose> finished_;
    std::map<int, std::uint32_t> sequence_;  // per unit: the journal sequence of its last entry
    std::map<int, std::int32_t> delivered_total_mg_;
    LedgerCounts counts_;
};

}  // namespace feeder::loadgen
