// The loadgen's pure parts: send stamps in mass_filtered_mg, the lag histogram, the dose ledger, the reports' clocks.
#include "feeder/loadgen/loadgen.hpp"

#include <sys/resource.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>

#include "feeder/bus/messages.hpp"
#include "feeder/proto/registers.hpp"

namespace feeder::loadgen {

namespace p = feeder::proto;

std::int64_t wall_clock_ms() {
    using namespace std::chrono;
    return duration_cast<milliseconds>(system_clock::now().time_since_epoch()).count();
}

double process_cpu_s() {
    rusage ru{};
    getrusage(RUSAGE_SELF, &ru);
    return static_cast<double>(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
           static_cast<double>(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec) / 1e6;
}

std::int32_t encode_stamp_mg(std::int64_t wall_ms) {
    return static_cast<std::int32_t>(((wall_ms % kStampModulus_ms) + kStampModulus_ms) % kStampModulus_ms);
}

std::int64_t lag_ms(std::int32_t stamp_mg, std::int64_t recv_wall_ms) {
    const std::int64_t now = encode_stamp_mg(recv_wall_ms);
    return ((now - stamp_mg) % kStampModulus_ms + kStampModulus_ms) % kStampModulus_ms;
}

std::string_view message_type(std::string_view m) {
    constexpr std::string_view key = "\"type\":\"";
    // nlohmann orders keys, so "type" comes after "data": search from the end
    const auto at = m.rfind(key);
    if (at == std::string_view::npos) return {};
    const auto from = at + key.size();
    const auto end = m.find('"', from);
    if (end == std::string_view::npos) return {};
    return m.substr(from, end - from);
}

namespace {

// state.mass_g of a unit_state message's text, its type already known.
std::optional<std::int32_t> state_stamp_mg(std::string_view m) {
    constexpr std::string_view state = "\"state\":{";
    constexpr std::string_view mass = "\"mass_g\":";
    const auto s = m.find(state);
    if (s == std::string_view::npos) return std::nullopt;
    const auto k = m.find(mass, s);
    if (k == std::string_view::npos) return std::nullopt;
    const char* first = m.data() + k + mass.size();
    const char* last = m.data() + m.size();
    double g = 0;
    // from_chars of double is in libstdc++ 11+; null (never seen, offline) does not parse
    const auto r = std::from_chars(first, last, g);
    if (r.ec != std::errc()) return std::nullopt;
    const double mg = std::round(g * 1000.0);
    if (mg < 0 || mg >= static_cast<double>(kStampModulus_ms)) return std::nullopt;
    return static_cast<std::int32_t>(mg);
}

}  // namespace

std::optional<std::int32_t> unit_state_stamp_mg(std::string_view m) {
    if (message_type(m) != "unit_state") return std::nullopt;
    return state_stamp_mg(m);
}

std::optional<std::int32_t> batch_unit_state_stamp_mg(std::string_view m) {
    constexpr std::string_view head = R"({"type":"unit_state",)";
    if (m.substr(0, head.size()) != head) return std::nullopt;
    return state_stamp_mg(m);
}

bool for_each_message(std::string_view frame, const std::function<void(std::string_view, std::string_view)>& fn) {
    constexpr std::string_view batch = R"({"type":"batch",)";
    constexpr std::string_view messages = R"("messages":[)";
    constexpr std::string_view start = R"({"type":")";
    if (frame.substr(0, batch.size()) != batch) {
        fn(message_type(frame), frame);
        return false;
    }
    const auto list = frame.find(messages);
    if (list == std::string_view::npos) return false;
    const bool snapshot = frame.substr(0, list).find(R"("snapshot":true)") != std::string_view::npos;
    auto at = frame.find(start, list);
    while (at != std::string_view::npos) {
        const auto next = frame.find(start, at + start.size());
        const auto msg = frame.substr(at, next == std::string_view::npos ? frame.size() - at : next - at);
        const auto type_end = msg.find('"', start.size());
        fn(type_end == std::string_view::npos ? std::string_view() : msg.substr(start.size(), type_end - start.size()),
           msg);
        at = next;
    }
    return snapshot;
}

// ---- LagHistogram ---------------------------------------------------------------------------------

void LagHistogram::add(std::int64_t lag) {
    if (lag < 0) lag = 0;
    if (lag > kMaxLag_ms) {
        over_.fetch_add(1, std::memory_order_relaxed);
        lag = kMaxLag_ms;
    }
    bins_[static_cast<std::size_t>(lag)].fetch_add(1, std::memory_order_relaxed);
}

std::uint64_t LagHistogram::count() const {
    std::uint64_t n = 0;
    for (const auto& b : bins_) n += b.load(std::memory_order_relaxed);
    return n;
}

std::int64_t LagHistogram::quantile(double q) const {
    const std::uint64_t n = count();
    if (n == 0) return -1;
    q = std::clamp(q, 0.0, 1.0);
    // the rank of the q-quantile, 1-based: ceil(q n), at least 1
    const auto rank = std::max<std::uint64_t>(1, static_cast<std::uint64_t>(std::ceil(q * static_cast<double>(n))));
    std::uint64_t seen = 0;
    for (std::size_t i = 0; i < bins_.size(); ++i) {
        seen += bins_[i].load(std::memory_order_relaxed);
        if (seen >= rank) return static_cast<std::int64_t>(i);
    }
    return kMaxLag_ms;
}

std::int64_t LagHistogram::max() const {
    for (std::size_t i = bins_.size(); i-- > 0;)
        if (bins_[i].load(std::memory_order_relaxed) > 0) return static_cast<std::int64_t>(i);
    return -1;
}

double LagHistogram::mean() const {
    double sum = 0;
    std::uint64_t n = 0;
    for (std::size_t i = 0; i < bins_.size(); ++i) {
        const auto c = bins_[i].load(std::memory_order_relaxed);
        sum += static_cast<double>(c) * static_cast<double>(i);
        n += c;
    }
    return n ? sum / static_cast<double>(n) : 0.0;
}

// ---- DoseModel ------------------------------------------------------------------------------------

std::int64_t DoseModel::duration_ms(std::int32_t target_mg) const {
    const double flow = flow_g_s > 0 ? flow_g_s : 1.0;
    return settle_ms + static_cast<std::int64_t>(std::llround(static_cast<double>(target_mg) / flow));
}

std::int32_t DoseModel::delivered_mg(std::uint32_t dose_id, std::int32_t target_mg) const {
    // a fixed hash of the id to [-1, 1]: the same dose gets the same mass on every run
    std::uint32_t h = dose_id * 2654435761u;
    h ^= h >> 15;
    const double u = static_cast<double>(h % 20001u) / 10000.0 - 1.0;
    return static_cast<std::int32_t>(std::llround(target_mg * (1.0 + u * error_pct / 100.0)));
}

// ---- DoseLedger -----------------------------------------------------------------------------------

bool DoseLedger::serves(int unit) const { return std::find(units_.begin(), units_.end(), unit) != units_.end(); }

Admit DoseLedger::admit(int unit, std::uint32_t dose_id, std::int32_t target_mg, std::uint16_t controller,
                        std::int64_t now_ms) {
    if (!serves(unit)) {
        ++counts_.unknown_unit;
        return Admit::kUnknownUnit;
    }
    if (final_.count({unit, dose_id})) {
        ++counts_.repeats_final;
        return Admit::kRepeatFinal;
    }
    auto& held = held_[unit];
    for (const auto& d : held)
        if (d.dose_id == dose_id) {
            ++counts_.repeats_held;
            return Admit::kRepeatHeld;
        }
    Dose d;
    d.unit = unit;
    d.dose_id = dose_id;
    d.target_mg = target_mg;
    d.controller = controller;
    d.received_ms = now_ms;
    d.duration_ms = model_.duration_ms(target_mg);
    held.push_back(d);
    ++counts_.doses;
    return Admit::kNew;
}

void DoseLedger::finish(Dose d) {
    final_[{d.unit, d.dose_id}] = finished_.size();
    finished_.push_back(std::move(d));
}

std::vector<Dose> DoseLedger::advance(std::int64_t now_ms, std::uint32_t wall_s) {
    std::vector<Dose> ended;
    for (auto& [unit, held] : held_) {
        if (held.empty()) continue;
        Dose& front = held.front();
        if (front.started_ms < 0) {
            front.started_ms = now_ms;
            front.start_s = wall_s;
        }
        if (now_ms - front.started_ms < front.duration_ms) continue;
        Dose d = front;
        held.erase(held.begin());
        d.delivered_mg = model_.delivered_mg(d.dose_id, d.target_mg);
        d.status = p::dose_status::kDelivered;
        d.outcome = bus::dose_outcome::kDelivered;
        d.journal_sequence = ++sequence_[unit];
        delivered_total_mg_[unit] += d.delivered_mg;
        ++counts_.delivered;
        ended.push_back(d);
        finish(std::move(d));
        // the next dose of this unit starts at the next advance, as a unit takes the next command
    }
    return ended;
}

std::vector<Dose> DoseLedger::stop_all(std::int64_t now_ms) {
    std::vector<Dose> ended;
    for (auto& [unit, held] : held_) {
        for (auto& d : held) {
            if (d.started_ms >= 0) {
                // ran on the unit: its journal entry says aborted, with what it had delivered
                const double part = std::clamp(static_cast<double>(now_ms - d.started_ms) /
                                                   static_cast<double>(std::max<std::int64_t>(1, d.duration_ms)),
                                               0.0, 1.0);
                d.delivered_mg = static_cast<std::int32_t>(std::llround(part * d.target_mg));
                d.status = p::dose_status::kAborted;
                d.fault = p::fault_code::kStopped;
                d.outcome = bus::dose_outcome::kAborted;
                d.journal_sequence = ++sequence_[unit];
                delivered_total_mg_[unit] += d.delivered_mg;
                ++counts_.aborted;
            } else {
                // never started: the bridge's own end, no journal entry
                d.status = p::dose_status::kFailed;
                d.fault = p::fault_code::kStopped;
                d.outcome = bus::dose_outcome::kCancelled;
                d.reason = "stop_all before it was sent";
                ++counts_.cancelled;
            }
            ended.push_back(d);
            finish(d);
        }
        held.clear();
    }
    return ended;
}

std::optional<Dose> DoseLedger::final_dose(int unit, std::uint32_t dose_id) const {
    const auto it = final_.find({unit, dose_id});
    if (it == final_.end()) return std::nullopt;
    return finished_[it->second];
}

const Dose* DoseLedger::running(int unit) const {
    const auto it = held_.find(unit);
    if (it == held_.end() || it->second.empty() || it->second.front().started_ms < 0) return nullptr;
    return &it->second.front();
}

std::vector<Dose> DoseLedger::queued() const {
    std::vector<Dose> out;
    for (const auto& [unit, held] : held_)
        for (const auto& d : held)
            if (d.started_ms < 0) out.push_back(d);
    return out;
}

std::int32_t DoseLedger::delivered_total_mg(int unit) const {
    const auto it = delivered_total_mg_.find(unit);
    return it == delivered_total_mg_.end() ? 0 : it->second;
}

}  // namespace feeder::loadgen
