// feeder-loadgen units: N stand-in bridges on one DDS participant, publishing what feeder-bridge publishes and answering doses.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <vector>

#include "feeder/bus/messages.hpp"
#include "feeder/dds/dds.hpp"
#include "feeder/dds/strings.hpp"
#include "feeder/dds/topic_map.hpp"
#include "feeder/loadgen/run.hpp"
#include "feeder/proto/registers.hpp"

namespace feeder::loadgen {

namespace p = feeder::proto;
using json = nlohmann::json;

namespace {

std::int64_t steady_ms() {
    using namespace std::chrono;
    return duration_cast<milliseconds>(steady_clock::now().time_since_epoch()).count();
}

// The writers every stand-in bridge publishes on (one set per bridge, as each real bridge has its own).
struct Writers {
    explicit Writers(const dds::Participant& pp) : identity(pp), state(pp), progress(pp), result(pp), health(pp) {}
    dds::Writer<feeder_UnitIdentity> identity;
    dds::Writer<feeder_UnitState> state;
    dds::Writer<feeder_DoseProgress> progress;
    dds::Writer<feeder_DoseResult> result;
    dds::Writer<feeder_BusHealth> health;
};

// One stand-in bridge: its line thread polls nobody, it publishes its units' state at the line's
// rate and runs the doses of the ledger; its command and stop readers feed the ledger.
class StandInBridge {
public:
    StandInBridge(const dds::Participant& pp, std::string bus, int units, const UnitsOptions& o)
        : bus_(std::move(bus)), o_(o), w_(pp), cmd_r_(pp), stop_r_(pp), ledger_(unit_list(units), o.model) {
        for (int u = 1; u <= units; ++u)
            hopper_mg_.push_back(static_cast<std::int32_t>(std::llround(o.hopper_g * 1000)));
        cmd_loop_ = std::make_unique<dds::TakeLoop<feeder_DoseCommandMsg>>(
            cmd_r_, [this](const dds::Sample<feeder_DoseCommandMsg>& s) { on_command(s); });
        stop_loop_ = std::make_unique<dds::TakeLoop<feeder_StopAll>>(
            stop_r_, [this](const dds::Sample<feeder_StopAll>& s) { on_stop(s); });
    }
    ~StandInBridge() { stop(); }
    StandInBridge(const StandInBridge&) = delete;
    StandInBridge& operator=(const StandInBridge&) = delete;

    void start(std::int64_t phase_ms) {
        thread_ = std::thread([this, phase_ms] { run(phase_ms); });
    }
    void stop() {
        running_ = false;
        if (thread_.joinable()) thread_.join();
        if (cmd_loop_) cmd_loop_->stop();
        if (stop_loop_) stop_loop_->stop();
    }

    json report(bool with_doses) const {
        std::lock_guard<std::mutex> g(mu_);
        const auto& c = ledger_.counts();
        json j = {{"bus", bus_},
                  {"units", static_cast<int>(hopper_mg_.size())},
                  {"states_sent", states_sent_},
                  {"progress_sent", progress_sent_},
                  {"write_errors", write_errors_},
                  {"commands", c.commands},
                  {"doses_received", c.doses},
                  {"repeated_ids", c.repeats_held + c.repeats_final},
                  {"repeated_while_held", c.repeats_held},
                  {"repeated_after_result", c.repeats_final},
                  {"unknown_unit", c.unknown_unit},
                  {"results_sent", c.results},
                  {"delivered", c.delivered},
                  {"aborted", c.aborted},
                  {"cancelled", c.cancelled},
                  {"stops", c.stops},
                  {"running_or_queued", c.doses - c.delivered - c.aborted - c.cancelled}};
        if (with_doses) {
            json doses = json::array();
            for (const auto& d : ledger_.finished())
                doses.push_back({{"unit", d.unit},
                                 {"dose_id", d.dose_id},
                                 {"target_mg", d.target_mg},
                                 {"delivered_mg", d.delivered_mg},
                                 {"outcome", bus::dose_outcome::name(d.outcome)},
                                 {"queued_ms", d.started_ms >= 0 ? d.started_ms - d.received_ms : -1}});
            j["doses"] = std::move(doses);
        }
        return j;
    }

private:
    static std::vector<int> unit_list(int n) {
        std::vector<int> v;
        for (int u = 1; u <= n; ++u) v.push_back(u);
        return v;
    }

    template <class W, class S>
    void guarded_write(W& writer, const S& sample) {
        try {
            writer.write(sample);
        } catch (const std::exception& e) {
            ++write_errors_;
            if (write_errors_ <= 5) std::fprintf(stderr, "feeder-loadgen: %s: write: %s\n", bus_.c_str(), e.what());
        }
    }

    // TakeLoop thread: the command into the ledger, answered as feeder-bridge answers it.
    void on_command(const dds::Sample<feeder_DoseCommandMsg>& s) {
        if (!s.valid()) return;
        if (dds::get(s.value.bus) != bus_) return;  // another bridge's line
        const bus::DoseRequest r = dds::from_dds(s.value);
        std::lock_guard<std::mutex> g(mu_);
        ledger_.count_command();
        const Admit a = ledger_.admit(r.unit, r.dose_id, r.target_mg, r.controller, steady_ms());
        switch (a) {
            case Admit::kNew: {
                Dose d;
                d.unit = r.unit;
                d.dose_id = r.dose_id;
                d.target_mg = r.target_mg;
                acknowledge(d);
                break;
            }
            case Admit::kRepeatHeld: break;  // the bridge answers duplicate: nothing on the topics
            case Admit::kRepeatFinal:
                if (auto f = ledger_.final_dose(r.unit, r.dose_id)) publish_result(*f);
                break;
            case Admit::kUnknownUnit: {
                Dose d;
                d.unit = r.unit;
                d.dose_id = r.dose_id;
                d.target_mg = r.target_mg;
                d.controller = r.controller;
                d.status = p::dose_status::kFailed;
                d.outcome = bus::dose_outcome::kRejected;
                d.reason = "unit " + std::to_string(r.unit) + " is not served by the bridge of " + bus_;
                publish_result(d);
                break;
            }
        }
    }

    void on_stop(const dds::Sample<feeder_StopAll>& s) {
        if (!s.valid()) return;
        const std::string bus = dds::get(s.value.bus);
        if (!bus.empty() && bus != bus_) return;
        std::lock_guard<std::mutex> g(mu_);
        ledger_.count_stop();
        for (const auto& d : ledger_.stop_all(steady_ms())) end_dose(d);
    }

    // "This bridge holds the dose": DoseProgress with status none, as LineWorker::acknowledge.
    void acknowledge(const Dose& d) {
        bus::DoseProgressMsg m;
        m.bus = bus_;
        m.unit = d.unit;
        m.dose_id = d.dose_id;
        m.stamp_ns = static_cast<std::uint64_t>(wall_clock_ms()) * 1'000'000u;
        m.dose_state = p::dose_state::kIdle;
        m.status = p::dose_status::kNone;
        m.target_mg = d.target_mg;
        guarded_write(w_.progress, dds::to_dds(m));
        ++progress_sent_;
    }

    void publish_result(const Dose& d) {
        bus::DoseResultMsg m;
        m.bus = bus_;
        m.unit = d.unit;
        m.dose_id = d.dose_id;
        m.journal_sequence = d.journal_sequence;
        m.target_mg = d.target_mg;
        m.delivered_mg = d.delivered_mg;
        m.status = d.status;
        m.fault = d.fault;
        m.controller = d.controller;
        m.cycles = static_cast<std::uint16_t>(1 + d.target_mg / 50'000);
        m.start_s = d.start_s;
        m.duration_ds = static_cast<std::uint32_t>(d.started_ms >= 0 ? d.duration_ms / 100 : 0);
        m.outcome = d.outcome;
        m.reason = d.reason;
        m.attempts = d.started_ms >= 0 ? 1 : 0;
        guarded_write(w_.result, dds::to_dds(m));
        ledger_.count_result();
    }

    // A dose ended: the result, the progress instance released, the hopper lighter.
    void end_dose(const Dose& d) {
        publish_result(d);
        bus::DoseProgressMsg key;
        key.bus = bus_;
        key.unit = d.unit;
        key.dose_id = d.dose_id;
        try {
            w_.progress.unregister(dds::to_dds(key));
        } catch (const std::exception&) {}  // a dose that never ran may have no instance
        auto& h = hopper_mg_[static_cast<std::size_t>(d.unit - 1)];
        h = std::max<std::int32_t>(0, h - d.delivered_mg);
    }

    void publish_identities() {
        for (int u = 1; u <= static_cast<int>(hopper_mg_.size()); ++u) {
            bus::UnitIdentityMsg m;
            m.bus = bus_;
            m.unit = u;
            m.id.vendor = static_cast<std::uint16_t>(p::kVendorId);
            m.id.model = 1;
            m.id.hw_revision = 1;
            m.id.fw_major = 0;
            m.id.fw_minor = 1;
            m.id.protocol_version = p::kSchemaVersion;
            m.id.schema_hash = p::kSchemaHash;
            m.id.unit_id = static_cast<std::uint16_t>(u);
            m.id.serial = 0x10000000u + static_cast<std::uint32_t>(std::hash<std::string>{}(bus_) % 0xFFFFu) * 256u +
                          static_cast<std::uint32_t>(u);
            m.compatible = true;
            guarded_write(w_.identity, dds::to_dds(m));
        }
    }

    // One unit's poll: its state (send stamp in mass_filtered_mg) and, while a dose runs, its progress.
    void poll(int unit, std::int64_t now_steady, std::int64_t now_wall, std::uint32_t uptime_s) {
        std::lock_guard<std::mutex> g(mu_);
        for (const auto& d : ledger_.advance(now_steady, static_cast<std::uint32_t>(now_wall / 1000))) end_dose(d);
        const Dose* run = ledger_.running(unit);
        bus::UnitStateMsg m;
        m.bus = bus_;
        m.unit = unit;
        m.stamp_ns = static_cast<std::uint64_t>(now_wall) * 1'000'000u;
        m.online = true;
        auto& l = m.live;
        l.mode = run ? p::unit_mode::kDosing : p::unit_mode::kReady;
        l.dose_state = run ? p::dose_state::kFill : p::dose_state::kIdle;
        l.mass_filtered_mg = encode_stamp_mg(now_wall);
        l.mass_raw_mg = l.mass_filtered_mg;
        l.mass_sigma_mg = 200;
        l.hopper_mg = hopper_mg_[static_cast<std::size_t>(unit - 1)];
        l.flow_mg_s = run ? static_cast<std::int32_t>(o_.model.flow_g_s * 1000) : 0;
        l.duty = run ? 60.0 : 0.0;
        l.uptime_s = uptime_s;
        l.time_s = static_cast<std::uint32_t>(now_wall / 1000);
        l.doses_finished = static_cast<std::uint32_t>(ledger_.counts().delivered + ledger_.counts().aborted);
        if (run) {
            l.dose_id = run->dose_id;
            l.dose_status = p::dose_status::kRunning;
            l.dose_target_mg = run->target_mg;
            const double part = std::clamp(static_cast<double>(now_steady - run->started_ms) /
                                               static_cast<double>(std::max<std::int64_t>(1, run->duration_ms)),
                                           0.0, 1.0);
            l.dose_delivered_mg = static_cast<std::int32_t>(std::llround(part * run->target_mg));
            l.dose_progress = 100.0 * part;
            l.dose_elapsed_ds = static_cast<std::uint32_t>((now_steady - run->started_ms) / 100);
        }
        guarded_write(w_.state, dds::to_dds(m));
        ++states_sent_;
        if (run) {
            bus::DoseProgressMsg pm;
            pm.bus = bus_;
            pm.unit = unit;
            pm.dose_id = run->dose_id;
            pm.stamp_ns = m.stamp_ns;
            pm.dose_state = l.dose_state;
            pm.status = p::dose_status::kRunning;
            pm.target_mg = run->target_mg;
            pm.delivered_mg = l.dose_delivered_mg;
            pm.progress = l.dose_progress;
            pm.elapsed_ds = l.dose_elapsed_ds;
            guarded_write(w_.progress, dds::to_dds(pm));
            ++progress_sent_;
        }
    }

    // Once a second: BusHealth, and every dose held but not running acknowledged again.
    void housekeeping(std::int64_t now_wall, std::int64_t round_ms) {
        std::lock_guard<std::mutex> g(mu_);
        bus::BusHealthMsg h;
        h.bus = bus_;
        h.stamp_ns = static_cast<std::uint64_t>(now_wall) * 1'000'000u;
        h.units_configured = static_cast<int>(hopper_mg_.size());
        h.units_online = h.units_configured;
        h.requests = states_sent_;
        h.poll_period_ms = static_cast<std::uint32_t>(round_ms);
        guarded_write(w_.health, dds::to_dds(h));
        for (const auto& d : ledger_.queued()) acknowledge(d);
    }

    // The line thread: unit after unit, evenly over one round of 1 / state_hz, as a line polls.
    void run(std::int64_t phase_ms) {
        publish_identities();
        const int n = static_cast<int>(hopper_mg_.size());
        const auto round = std::chrono::microseconds(static_cast<std::int64_t>(1e6 / std::max(0.01, o_.state_hz)));
        const auto step = round / std::max(1, n);
        const std::int64_t t0 = steady_ms();
        auto next = std::chrono::steady_clock::now() + std::chrono::milliseconds(phase_ms);
        auto next_health = next;
        while (running_) {
            for (int u = 1; u <= n && running_; ++u) {
                std::this_thread::sleep_until(next);
                next += step;
                const std::int64_t now_wall = wall_clock_ms();
                poll(u, steady_ms(), now_wall, static_cast<std::uint32_t>((steady_ms() - t0) / 1000 + 3600));
            }
            if (std::chrono::steady_clock::now() >= next_health) {
                housekeeping(wall_clock_ms(), std::chrono::duration_cast<std::chrono::milliseconds>(round).count());
                next_health += std::chrono::seconds(1);
            }
            // a loaded machine that fell behind does not burst to catch up: the next round starts now
            const auto now = std::chrono::steady_clock::now();
            if (next < now - round) next = now;
        }
    }

    const std::string bus_;
    const UnitsOptions& o_;
    Writers w_;
    dds::Reader<feeder_DoseCommandMsg> cmd_r_;
    dds::Reader<feeder_StopAll> stop_r_;
    mutable std::mutex mu_;
    DoseLedger ledger_;
    std::vector<std::int32_t> hopper_mg_;  // by unit - 1
    std::uint64_t states_sent_ = 0, progress_sent_ = 0, write_errors_ = 0;
    std::atomic<bool> running_{true};
    std::thread thread_;
    std::unique_ptr<dds::TakeLoop<feeder_DoseCommandMsg>> cmd_loop_;
    std::unique_ptr<dds::TakeLoop<feeder_StopAll>> stop_loop_;
};

std::string bus_name(const std::string& prefix, int i) {
    char b[16];
    std::snprintf(b, sizeof b, "%02d", i);
    return prefix + b;
}

json collect(const std::vector<std::unique_ptr<StandInBridge>>& bridges, const UnitsOptions& o, double elapsed_s,
             double cpu0, bool final) {
    json per = json::array();
    json totals = json::object();
    for (const auto& b : bridges) {
        json r = b->report(true);
        for (const auto& [k, v] : r.items())
            if (v.is_number_unsigned() && k != "units") totals[k] = totals.value(k, 0ull) + v.get<std::uint64_t>();
        per.push_back(std::move(r));
    }
    return {
        {"tool", "feeder-loadgen units"},
        {"final", final},
        {"bridges", o.bridges},
        {"units_per_bridge", o.units},
        {"units", o.bridges * o.units},
        {"state_hz", o.state_hz},
        {"elapsed_s", elapsed_s},
        {"cpu_s", process_cpu_s() - cpu0},
        {"stamp", "UnitState.mass_filtered_mg = wall-clock ms of the send modulo 1e6 (see feeder/loadgen/loadgen.hpp)"},
        {"totals", totals},
        {"per_bridge", per}};
}

}  // namespace

void write_report(const std::string& path, const json& j) {
    if (path.empty()) return;
    const std::string tmp = path + ".tmp";
    {
        std::ofstream f(tmp);
        if (!f)
            throw std::runtime_error("cannot write the report " + tmp + ": check the folder exists and is writable");
        f << j.dump(2) << "\n";
    }
    if (std::rename(tmp.c_str(), path.c_str()) != 0) throw std::runtime_error("cannot rename " + tmp + " to " + path);
}

json run_units(const UnitsOptions& o, Signals& sig) {
    if (o.bridges < 1 || o.bridges > 99)
        throw std::invalid_argument("--bridges must be 1..99, got " + std::to_string(o.bridges));
    if (o.units < 1 || o.units > 247)
        throw std::invalid_argument("--units must be 1..247 (Modbus addresses), got " + std::to_string(o.units));
    if (!(o.state_hz > 0 && o.state_hz <= 50))
        throw std::invalid_argument("--state-hz must be in (0, 50], got " + std::to_string(o.state_hz));
    const double cpu0 = process_cpu_s();
    dds::Participant pp(o.domain < 0 ? DDS_DOMAIN_DEFAULT : static_cast<dds_domainid_t>(o.domain));
    std::vector<std::unique_ptr<StandInBridge>> bridges;
    for (int i = 1; i <= o.bridges; ++i)
        bridges.push_back(std::make_unique<StandInBridge>(pp, bus_name(o.bus_prefix, i), o.units, o));
    // the bridges' rounds are spread over one period, as independent lines would be
    const auto period_ms = static_cast<std::int64_t>(1000.0 / o.state_hz);
    for (int i = 0; i < o.bridges; ++i) bridges[static_cast<std::size_t>(i)]->start(period_ms * i / o.bridges);
    std::fprintf(stderr, "feeder-loadgen: %d bridges x %d units at %.1f Hz on DDS domain %d\n", o.bridges, o.units,
                 o.state_hz, o.domain);
    const std::int64_t t0 = steady_ms();
    const auto elapsed = [&] { return static_cast<double>(steady_ms() - t0) / 1000.0; };
    while (!sig.stop) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        if (o.duration_s > 0 && elapsed() >= o.duration_s) break;
        if (sig.report.exchange(false)) write_report(o.report, collect(bridges, o, elapsed(), cpu0, false));
    }
    for (auto& b : bridges) b->stop();
    json r = collect(bridges, o, elapsed(), cpu0, true);
    write_report(o.report, r);
    bridges.clear();  // every reader and writer before the participant
    return r;
}

}  // namespace feeder::loadgen
