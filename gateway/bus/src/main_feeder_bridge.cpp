// feeder-bridge: runs the Bridge on one RS-485 line; events to the log, dose results as JSON lines on stdout, optionally DDS.
#include <signal.h>
#include <sys/stat.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "feeder/bus/bridge.hpp"
#include "feeder/bus/dds_sink.hpp"
#include "feeder/bus/line_budget.hpp"
#include "feeder/bus/register_port.hpp"

using namespace feeder::bus;

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

std::vector<int> parse_units(const std::string& text) {
    std::vector<int> out;
    std::stringstream ss(text);
    std::string part;
    while (std::getline(ss, part, ',')) {
        const auto dash = part.find('-');
        const int a = std::stoi(part.substr(0, dash));
        const int b = dash == std::string::npos ? a : std::stoi(part.substr(dash + 1));
        if (a < 1 || b > 247 || a > b) throw std::invalid_argument("--units: addresses 1..247, e.g. 1-8 or 1,3");
        for (int u = a; u <= b; ++u) out.push_back(u);
    }
    return out;
}

// UNIT:ID:TARGET_MG[:controller]
DoseRequest parse_dose(const std::string& text, uint16_t flags) {
    std::vector<std::string> f;
    std::stringstream ss(text);
    std::string part;
    while (std::getline(ss, part, ':')) f.push_back(part);
    if (f.size() < 3 || f.size() > 4)
        throw std::invalid_argument("--dose " + text + ": expected UNIT:ID:TARGET_MG[:controller]");
    DoseRequest r;
    r.unit = std::stoi(f[0]);
    r.dose_id = static_cast<uint32_t>(std::stoul(f[1]));
    r.target_mg = std::stoi(f[2]);
    if (f.size() == 4) {
        const std::string& c = f[3];
        r.controller = c == "p" ? 0 : c == "fuzzy" ? 1 : c == "str" ? 2 : static_cast<uint16_t>(std::stoi(c));
    }
    r.flags = flags;
    return r;
}

// The log gets the events (stderr); stdout gets one JSON line per final dose result.
class LogSink final : public BridgeSink {
public:
    void on_unit_identity(const UnitIdentityMsg& m) override {
        spdlog::info("{} unit {}: identify {} (serial {})", m.bus, m.unit, m.compatible ? "ok" : m.mismatch,
                     m.id.serial);
    }
    void on_register_reply(const RegisterReply& m) override {
        spdlog::debug("{} unit {}: register request #{}: {}", m.bus, m.unit, m.request_id, describe(m));
    }
    void on_unit_state(const UnitStateMsg& m) override {
        spdlog::trace("{} unit {}: mode {} mass {} mg", m.bus, m.unit, m.live.mode, m.live.mass_filtered_mg);
    }
    void on_dose_progress(const DoseProgressMsg& m) override {
        spdlog::debug("{} unit {} dose {}: {:.1f} % ({} mg)", m.bus, m.unit, m.dose_id, m.progress, m.delivered_mg);
    }
    void on_dose_result(const DoseResultMsg& m) override {
        nlohmann::json j = {{"bus", m.bus},
                            {"unit", m.unit},
                            {"dose_id", m.dose_id},
                            {"outcome", outcome_name(m)},
                            {"reason", m.reason},
                            {"target_mg", m.target_mg},
                            {"delivered_mg", m.delivered_mg},
                            {"status", m.status},
                            {"fault", m.fault},
                            {"controller", m.controller},
                            {"cycles", m.cycles},
                            {"journal_sequence", m.journal_sequence},
                            {"start_s", m.start_s},
                            {"duration_ds", m.duration_ds},
                            {"attempts", m.attempts}};
        std::lock_guard<std::mutex> g(mu_);
        if (printed_.count({m.unit, m.dose_id})) {
            reported_.insert({m.unit, m.dose_id});
            return;  // printed by an earlier run of this state directory
        }
        std::cout << j.dump() << std::endl;  // flushed: a reader (test, pipe) sees it at once
        reported_.insert({m.unit, m.dose_id});
        note_printed(m.unit, m.dose_id);
    }
    // The results this state directory's runs have printed (`printed.txt`, a line each). The
    // bridge persists a result before it reports it, so a run killed in between would never
    // print it: the next run prints what is final but not in this ledger. The ledger line is
    // written right after the print (no fsync: a killed process loses nothing it wrote), which
    // narrows the double-print window to microseconds.
    void open_ledger(const std::filesystem::path& file) {
        std::lock_guard<std::mutex> g(mu_);
        std::ifstream in(file);
        int unit = 0;
        uint32_t id = 0;
        while (in >> unit >> id) printed_.insert({unit, id});
        ledger_.open(file, std::ios::app);
    }
    bool printed(int unit, uint32_t id) {
        std::lock_guard<std::mutex> g(mu_);
        return printed_.count({unit, id}) != 0;
    }
    void on_bus_health(const BusHealthMsg& h) override {
        spdlog::debug("{}: {} / {} online, {} requests, {} timeouts, {} crc, round {} ms", h.bus, h.units_online,
                      h.units_configured, h.requests, h.timeouts, h.crc_errors, h.poll_period_ms);
    }
    void on_event(const BridgeEvent& e) override {
        const auto lvl = e.level == BridgeEvent::Level::kError  ? spdlog::level::err
                         : e.level == BridgeEvent::Level::kWarn ? spdlog::level::warn
                                                                : spdlog::level::info;
        if (e.dose_id != 0)
            spdlog::log(lvl, "{} unit {} dose {}: {}: {}", e.bus, e.unit, e.dose_id, e.kind, e.text);
        else if (e.unit != 0)
            spdlog::log(lvl, "{} unit {}: {}: {}", e.bus, e.unit, e.kind, e.text);
        else
            spdlog::log(lvl, "{}: {}: {}", e.bus, e.kind, e.text);
    }
    // every (unit, id) in `want` has had its result printed by this run
    bool reported_all(const std::vector<std::pair<int, uint32_t>>& want) {
        std::lock_guard<std::mutex> g(mu_);
        for (const auto& k : want)
            if (!reported_.count(k)) return false;
        return true;
    }

private:
    void note_printed(int unit, uint32_t id) {
        printed_.insert({unit, id});
        if (ledger_) ledger_ << unit << ' ' << id << '\n' << std::flush;
    }
    std::mutex mu_;
    std::set<std::pair<int, uint32_t>> reported_;
    std::set<std::pair<int, uint32_t>> printed_;
    std::ofstream ledger_;
};

// The line plan's hands on the bridge.
class BridgeActions final : public LineActions {
public:
    explicit BridgeActions(Bridge& b) : b_(b) {}
    SubmitResult start(const DoseRequest& r) override { return b_.submit_planned_dose(r); }
    void end_unstarted(const DoseRequest& r, const std::string& reason) override { b_.end_unstarted(r, reason); }
    std::optional<int32_t> delivered_mg(int unit, uint32_t dose_id) const override {
        if (auto f = b_.final_result(bus_, unit, dose_id)) return f->delivered_mg;
        return std::nullopt;
    }
    std::string bus_;

private:
    Bridge& b_;
};

int64_t now_ms(bool steady) {
    using namespace std::chrono;
    return steady ? duration_cast<milliseconds>(steady_clock::now().time_since_epoch()).count()
                  : duration_cast<milliseconds>(system_clock::now().time_since_epoch()).count();
}

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"feeder-bridge: Modbus RTU master of the feed dispensers on one RS-485 line, exactly-once doses"};
    std::string bus, name, units_text = "1", state_dir, log_level = "info";
    int baud = 115200, poll_ms = 200, timeout_ms = 100, retries = 2;
    double exit_after_s = 0;
    bool auto_release = false, budget = false, exit_when_done = false, use_dds = false, no_line_plan = false;
    int domain = -1;
    std::vector<std::string> doses;
    app.add_option("--bus", bus, "serial device of the line (or a feeder-sitl pty link)");
    app.add_option("--name,--bus-name", name,
                   "bus name in results, state and DDS keys (default: the device's file name)");
    app.add_option("--baud", baud, "line speed")->check(CLI::Range(1200, 921600));
    app.add_option("--units", units_text, "unit addresses, e.g. 1-8 or 1,3,5");
    app.add_option("--state", state_dir, "state directory: the dose record that makes doses exactly-once");
    app.add_option("--poll-ms", poll_ms, "live state of each unit this often")->check(CLI::Range(10, 60000));
    app.add_option("--timeout-ms", timeout_ms, "response timeout")->check(CLI::Range(10, 5000));
    app.add_option("--retries", retries, "repeats after a timeout or CRC error")->check(CLI::Range(0, 10));
    app.add_option("--dose", doses, "UNIT:ID:TARGET_MG[:p|fuzzy|str] (repeatable): command a dose");
    app.add_flag("--auto-release", auto_release, "tip the tray after each --dose");
    app.add_flag("--exit-when-done", exit_when_done, "exit once every --dose has its result");
    app.add_option("--exit-after", exit_after_s, "exit after this many seconds (0 = at SIGINT/SIGTERM)");
    app.add_flag("--dds", use_dds, "publish the feeder topics on DDS and take DoseCommandMsg / StopAll for this bus");
    app.add_option("--domain", domain, "DDS domain id (default: Cyclone's default, i.e. CYCLONEDDS_URI's)")
        ->check(CLI::Range(0, 232));
    app.add_flag("--no-line-plan", no_line_plan,
                 "with --dds: never feed from the gateway's handed-over meal plan, even when the gateway is gone");
    app.add_option("--log-level", log_level, "trace, debug, info, warn, error");
    app.add_flag("--line-budget", budget, "print the computed line budget for --baud as JSON and exit");
    CLI11_PARSE(app, argc, argv);
    // Nothing the bridge creates (state files, the ledger) is for other users, whatever the caller's umask
    // (issue 17); the dose store makes its files 0600 by itself too.
    ::umask(::umask(0) | 027);

    spdlog::set_default_logger(spdlog::stderr_color_mt("feeder-bridge"));
    spdlog::set_level(spdlog::level::from_str(log_level));
    if (budget) {
        LineBudgetInput in;
        in.baud = baud;
        std::cout << to_json(in, compute_line_budget(in)) << std::endl;
        return 0;
    }
    if (bus.empty() || state_dir.empty()) {
        std::cerr << "feeder-bridge: --bus and --state are required\n";
        return 2;
    }
    BridgeConfig cfg;
    cfg.state_dir = state_dir;
    // the DDS key and the state key are the same name, so it is fixed here, not in the Bridge
    if (name.empty()) name = std::filesystem::path(bus).filename().string();
    LineConfig line;
    line.name = name;
    line.path = bus;
    line.baud = baud;
    line.poll_period = std::chrono::milliseconds(poll_ms);
    line.response_timeout = std::chrono::milliseconds(timeout_ms);
    line.retries = retries;
    std::vector<DoseRequest> requests;
    try {
        line.units = parse_units(units_text);
        for (const auto& d : doses) requests.push_back(parse_dose(d, auto_release ? 1 : 0));
    } catch (const std::exception& e) {
        std::cerr << "feeder-bridge: " << e.what() << "\n";
        return 2;
    }
    cfg.lines.push_back(line);

    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    LogSink sink;
    try {
        // --dds: the DDS sink publishes and passes every report on to the log sink
        std::unique_ptr<DdsSink> dds_sink;
        if (use_dds) dds_sink = std::make_unique<DdsSink>(domain < 0 ? DDS_DOMAIN_DEFAULT : domain, &sink);
        BridgeSink& active = dds_sink ? static_cast<BridgeSink&>(*dds_sink) : sink;
        Bridge bridge(cfg, active);
        sink.open_ledger(std::filesystem::path(state_dir) / "printed.txt");  // the bridge made the folder
        std::unique_ptr<DdsCommandListener> commands;
        if (dds_sink) {
            commands = std::make_unique<DdsCommandListener>(dds_sink->participant(), bridge, name, dds_sink.get());
            spdlog::info("dds: domain {}, bus {}", domain < 0 ? std::string("default") : std::to_string(domain), name);
        }
        // the meals handed over ahead, fed by the line when the gateway is gone (issue 20)
        std::unique_ptr<LinePlan> plan;
        std::unique_ptr<DdsPlanListener> plan_listener;
        BridgeActions actions(bridge);
        actions.bus_ = name;
        if (dds_sink && !no_line_plan) {
            plan = std::make_unique<LinePlan>(std::filesystem::path(state_dir) / "line-plan.json", name);
            plan_listener = std::make_unique<DdsPlanListener>(dds_sink->participant(), *plan, name);
            // the results of the plan's doses that are final, kept again for a gateway that comes back
            for (const auto& [unit, id] : plan->doses())
                if (auto f = bridge.final_result(name, unit, id)) dds_sink->on_dose_result(*f);
        }
        // by id, not by count: a dose resumed from the state directory may finish (and be reported)
        // before its own submit_dose, which then says kAlreadyFinal
        std::vector<std::pair<int, uint32_t>> expected;
        for (const auto& r : requests) {
            const SubmitResult s = bridge.submit_dose(r);
            spdlog::info("dose {} on unit {}: {}", r.dose_id, r.unit, to_string(s));
            if (s == SubmitResult::kQueued || s == SubmitResult::kAlreadyKnown) expected.push_back({r.unit, r.dose_id});
            // final in the state directory but never printed (an earlier run was killed between
            // persisting and printing it): printed now
            if (s == SubmitResult::kAlreadyFinal && !sink.printed(r.unit, r.dose_id))
                if (auto f = bridge.final_result(name, r.unit, r.dose_id)) sink.on_dose_result(*f);
        }
        const auto t0 = std::chrono::steady_clock::now();
        while (!g_stop) {
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
            if (plan) {
                try {
                    plan->tick(now_ms(true), now_ms(false), actions);
                } catch (const std::exception& e) {
                    spdlog::error("line plan: {}", e.what());
                }
            }
            if (exit_when_done && sink.reported_all(expected)) break;
            if (exit_after_s > 0 && std::chrono::steady_clock::now() - t0 > std::chrono::duration<double>(exit_after_s))
                break;
        }
        if (plan_listener) plan_listener->stop();
        if (commands) commands->stop();  // no submit_dose after the line threads are gone
        bridge.stop();
    } catch (const std::exception& e) {
        spdlog::error("{}", e.what());
        return 1;
    }
    return 0;
}
