// feeder-sitl: several simulated dispensers (firmware + plant) on one RS-485 line, a pseudo-terminal.
// Each unit runs the chip's firmware (board::Firmware: boot from the flash journal, Modbus slave,
// control tick) over the host implementation of the hardware interface (board/host/hal_host.cpp).
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <map>
#include <memory>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "feeder/board/host_board.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/sim/dose_bench.hpp"
#include "feeder/sim/plant.hpp"
#include "feeder/sim/scenario.hpp"

using namespace feeder;
using namespace feeder::sim;
using namespace feeder::board;

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

uint32_t now_us() {
    using namespace std::chrono;
    return static_cast<uint32_t>(duration_cast<microseconds>(steady_clock::now().time_since_epoch()).count());
}

// "1,2,5-8" -> {1, 2, 5, 6, 7, 8}; addresses 1..247
std::vector<int> parse_units(const std::string& text) {
    std::vector<int> out;
    std::stringstream ss(text);
    std::string part;
    while (std::getline(ss, part, ',')) {
        const auto dash = part.find('-');
        int a = 0, b = 0;
        try {
            a = std::stoi(part.substr(0, dash));
            b = dash == std::string::npos ? a : std::stoi(part.substr(dash + 1));
        } catch (const std::exception&) {
            throw std::invalid_argument("--units: \"" + part + "\" is not a unit address or range (e.g. 1,2,5-8)");
        }
        if (a < 1 || b > 247 || a > b)
            throw std::invalid_argument("--units: addresses must be 1..247 (got \"" + part + "\")");
        for (int u = a; u <= b; ++u) out.push_back(u);
    }
    if (out.empty()) throw std::invalid_argument("--units: no unit given");
    return out;
}

struct Faults {
    double corrupt = 0, drop = 0, delay = 0, reset = 0;  // per frame (reset: per unit and tick)
};

// Ground truth of the doses (--truth): what each dose really put on the tray and into the pond.
struct DoseTruth {
    double tray0_g = 0, pond0_g = 0;
    int executions = 0;
};
Faults parse_faults(const std::string& text) {
    Faults f;
    if (text.empty()) return f;
    std::stringstream ss(text);
    std::string kv;
    while (std::getline(ss, kv, ',')) {
        const auto eq = kv.find('=');
        const std::string k = kv.substr(0, eq);
        double v = 0;
        try {
            v = eq == std::string::npos ? -1 : std::stod(kv.substr(eq + 1));
        } catch (const std::exception&) {
            v = -1;
        }
        if (v < 0 || v > 1)
            throw std::invalid_argument("--faults: \"" + kv + "\" needs a probability in [0, 1], e.g. corrupt=0.02");
        if (k == "corrupt")
            f.corrupt = v;
        else if (k == "drop")
            f.drop = v;
        else if (k == "delay")
            f.delay = v;
        else if (k == "reset")
            f.reset = v;
        else
            throw std::invalid_argument("--faults: unknown kind \"" + k + "\" (corrupt, drop, delay, reset)");
    }
    return f;
}

// One dispenser on the line: its plant and the firmware on its (host) board.
struct Unit {
    int address = 0;
    std::unique_ptr<Plant> plant;
    std::unique_ptr<HostUnit> fw;
    ActuatorCommand cmd{};  // applied by the plant over the next period
    bool powered = true;
    // --truth bookkeeping: kept across firmware resets (it watches from outside the firmware)
    uint32_t last_id = 0;
    bool last_busy = false;
    DoseState last_state = DoseState::kIdle;
    std::map<uint32_t, DoseTruth> doses;
    std::set<uint32_t> reported;
};

// After a tick: count dose starts (the running id changes, or a fresh tare from idle; a reset's
// recovery of the same id is not a start) and write one truth line per dose that left running.
void watch_doses(Unit& u, const Truth& before, std::FILE* out) {
    if (!u.fw->powered()) return;
    const DoseCycle& d = u.fw->app().dose();
    const bool busy = d.busy();
    const DoseState st = d.state();
    if (busy && st != DoseState::kRecover &&
        (d.current_id() != u.last_id || (st == DoseState::kTare && !u.last_busy))) {
        DoseTruth& t = u.doses[d.current_id()];
        if (t.executions++ == 0) {
            t.tray0_g = before.tray_g;
            t.pond0_g = before.pond_g;
        }
    }
    if (busy) u.last_id = d.current_id();
    u.last_busy = busy;
    u.last_state = st;
    const Journal& j = d.journal();
    for (int i = 0; i < j.count; ++i) {
        const JournalEntry* e = j.recent(i);
        if (e == nullptr || e->status == static_cast<uint8_t>(DoseStatus::kRunning) ||
            e->status == static_cast<uint8_t>(DoseStatus::kNone) || u.reported.count(e->dose_id))
            continue;
        u.reported.insert(e->dose_id);
        const Truth& now = u.plant->truth();
        const auto it = u.doses.find(e->dose_id);
        const char* status = e->status == static_cast<uint8_t>(DoseStatus::kDelivered) ? "delivered"
                             : e->status == static_cast<uint8_t>(DoseStatus::kAborted) ? "aborted"
                                                                                       : "failed";
        if (it == u.doses.end()) {
            std::fprintf(out,
                         "{\"unit\":%d,\"dose_id\":%u,\"status\":\"%s\",\"reported_mg\":%d,"
                         "\"true_delivered_mg\":null,\"executions\":0}\n",
                         u.address, e->dose_id, status, e->delivered_mg);
        } else {
            const double true_g = (now.tray_g - it->second.tray0_g) + (now.pond_g - it->second.pond0_g);
            std::fprintf(out,
                         "{\"unit\":%d,\"dose_id\":%u,\"status\":\"%s\",\"reported_mg\":%d,"
                         "\"true_delivered_mg\":%.1f,\"executions\":%d}\n",
                         u.address, e->dose_id, status, e->delivered_mg, true_g * 1000.0, it->second.executions);
        }
        std::fflush(out);
    }
}

// One control period of a unit: the plant moves under the last command, the firmware sees the
// result. When the plant's supply fails the firmware is gone (RAM lost) and boots on return.
void tick_unit(Unit& u, uint32_t now) {
    const SensorSample s = u.plant->tick(u.cmd);
    if (!u.plant->mcu_powered()) {
        if (u.powered) u.fw->power_down();
        u.powered = false;
        u.cmd = ActuatorCommand{};
        return;
    }
    if (!u.powered) {
        u.powered = true;
        u.fw->power_up();
    }
    u.cmd = u.fw->tick(s, now);
}

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"feeder-sitl: simulated dispensers answering Modbus RTU on one pseudo-terminal, as on an RS-485 line"};
    std::string bus, units_text = "1", scenario_path, faults_text;
    uint64_t seed = 1;
    uint32_t baud = 115200;
    double duration_s = 0;
    int speed = 1;
    std::string truth_path;
    app.add_option("--bus", bus, "path of the line: a link to the pseudo-terminal is made there")->required();
    app.add_option("--units", units_text, "unit addresses, e.g. 1,2,3 or 1-8");
    app.add_option("--scenario", scenario_path, "scenario JSON of the plant")->required();
    app.add_option("--seed", seed, "random seed of the plants and faults");
    app.add_option("--baud", baud, "line speed (character timing of the slaves)")->check(CLI::Range(1200, 921600));
    app.add_option(
        "--faults", faults_text,
        "corrupt=P,drop=P,delay=P,reset=P: corruption and loss per frame (requests and replies), 50 ms reply delay; "
        "per-tick unit reset");
    app.add_option("--speed", speed, "control ticks per real tick period: simulated time runs this many times faster")
        ->check(CLI::Range(1, 1000));
    app.add_option("--truth", truth_path, "append one JSON line per finished dose: the plant's ground truth of it");
    app.add_option("--duration", duration_s, "stop after this many seconds (0 = until Ctrl-C)");
    CLI11_PARSE(app, argc, argv);

    Scenario sc;
    std::vector<int> addrs;
    Faults faults;
    try {
        sc = load_scenario(scenario_path);
        addrs = parse_units(units_text);
        faults = parse_faults(faults_text);
    } catch (const ScenarioError& e) {
        std::cerr << "feeder-sitl: bad scenario: " << e.what() << "\n";
        return 2;
    } catch (const std::invalid_argument& e) {
        std::cerr << "feeder-sitl: " << e.what() << "\n";
        return 2;
    }

    std::FILE* truth_out = nullptr;
    if (!truth_path.empty() && (truth_out = std::fopen(truth_path.c_str(), "a")) == nullptr) {
        std::cerr << "feeder-sitl: cannot open " << truth_path << ": " << std::strerror(errno) << "\n";
        return 1;
    }

    // the line: a pseudo-terminal in raw mode, linked at --bus
    const int master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0) {
        std::cerr << "feeder-sitl: cannot create a pseudo-terminal: " << std::strerror(errno) << "\n";
        return 1;
    }
    const std::string pts = ptsname(master);
    // keep the slave side open so the line survives a master program closing and reopening it
    const int keep = open(pts.c_str(), O_RDWR | O_NOCTTY);
    termios tio{};
    if (keep < 0 || tcgetattr(keep, &tio) != 0) {
        std::cerr << "feeder-sitl: cannot open " << pts << ": " << std::strerror(errno) << "\n";
        return 1;
    }
    cfmakeraw(&tio);
    tcsetattr(keep, TCSANOW, &tio);
    struct stat st {};
    if (lstat(bus.c_str(), &st) == 0 && !S_ISLNK(st.st_mode)) {
        std::cerr << "feeder-sitl: " << bus << " exists and is not a link; not replacing it\n";
        return 2;
    }

    std::cerr << "feeder-sitl: commissioning the simulated dispensers on " << sc.name << "...\n";
    CommissionOptions co;
    co.seed = seed;
    const AppConfig cfg = commission_by_harness(sc, Pipeline::kBest, co, nullptr);
    std::vector<std::unique_ptr<Unit>> line;
    for (int a : addrs) {
        auto u = std::make_unique<Unit>();
        u->address = a;
        PlantOptions po;
        po.seed = seed * 1000 + static_cast<uint64_t>(a);
        u->plant = std::make_unique<Plant>(sc, po);
        // the factory's flash: the commissioned configuration at this address
        u->fw = std::make_unique<HostUnit>(0x5100u + static_cast<uint32_t>(a), cfg, static_cast<uint8_t>(a), baud);
        if (!u->fw->firmware().configured()) {
            std::cerr << "feeder-sitl: unit " << a << " did not boot configured from its flash journal\n";
            return 1;
        }
        line.push_back(std::move(u));
    }
    // 11 bits a character (start, 8 data, parity or second stop, stop): the RTU slave's timing
    const uint32_t char_us = static_cast<uint32_t>(std::lround(11.0e6 / baud));

    // The line appears only now that every unit can answer: a master that waits for the link
    // never talks into a line nobody listens to (its bytes would pile up and time out).
    tcflush(master, TCIOFLUSH);
    unlink(bus.c_str());
    if (symlink(pts.c_str(), bus.c_str()) != 0) {
        std::cerr << "feeder-sitl: cannot link " << bus << " -> " << pts << ": " << std::strerror(errno) << "\n";
        return 1;
    }
    std::cerr << "feeder-sitl: units " << units_text << " on " << bus << " (" << pts << "), " << baud
              << " baud, scenario " << sc.name << "\n";

    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    std::mt19937_64 rng(seed ^ 0xfa17ULL);
    std::uniform_real_distribution<double> u01(0.0, 1.0);
    // --speed N: N control ticks in each real tick period, spread evenly over it
    const uint32_t tick_us = static_cast<uint32_t>(1e6 / sc.control_rate_hz / speed);
    const uint32_t t0 = now_us();
    uint32_t next_tick = t0 + tick_us;
    struct Pending {
        uint32_t due_us;
        std::vector<uint8_t> bytes;
    };
    std::vector<Pending> delayed;
    uint8_t buf[512];
    uint64_t resets = 0, req_dropped = 0, req_corrupted = 0, rep_dropped = 0, rep_corrupted = 0;

    while (!g_stop) {
        uint32_t now = now_us();
        if (duration_s > 0 && (now - t0) > duration_s * 1e6) break;
        // firmware ticks at the control rate, in real time: the master polls a live line
        while (static_cast<int32_t>(now - next_tick) >= 0) {
            for (auto& u : line) {
                if (faults.reset > 0 && u01(rng) < faults.reset && u->powered) {
                    u->fw->power_up();  // a reset: RAM lost, the flash journal kept
                    ++resets;
                }
                const Truth before = u->plant->truth();
                tick_unit(*u, now);
                if (truth_out != nullptr) watch_doses(*u, before, truth_out);
            }
            next_tick += tick_us;
        }
        pollfd pfd{master, POLLIN, 0};
        const int wait_ms = 1;  // the RTU frame end (t3.5) is under 2 ms at 115200 baud
        if (poll(&pfd, 1, wait_ms) > 0 && (pfd.revents & POLLIN)) {
            ssize_t n = read(master, buf, sizeof buf);
            now = now_us();
            // request-side faults: a pty read is one frame from the master
            if (n > 0 && faults.drop > 0 && u01(rng) < faults.drop) {
                ++req_dropped;
                n = 0;
            }
            if (n > 0 && faults.corrupt > 0 && u01(rng) < faults.corrupt) {
                ++req_corrupted;
                buf[static_cast<size_t>(u01(rng) * static_cast<double>(n)) % static_cast<size_t>(n)] ^=
                    static_cast<uint8_t>(1u << (rng() % 8));
            }
            // a pty delivers a frame in one burst: give its bytes the line's character timing
            if (n > 0)
                for (auto& u : line) u->fw->receive(buf, static_cast<size_t>(n), now, char_us);
        }
        now = now_us();
        for (auto& u : line) {
            // a pass of the unit's main loop: it ends frames on its t3.5 timer and answers
            std::vector<uint8_t> out = u->fw->poll(now);
            if (out.empty()) continue;
            if (faults.drop > 0 && u01(rng) < faults.drop) {
                ++rep_dropped;
                continue;
            }
            if (faults.corrupt > 0 && u01(rng) < faults.corrupt) {
                ++rep_corrupted;
                out[static_cast<size_t>(u01(rng) * out.size()) % out.size()] ^= static_cast<uint8_t>(1u << (rng() % 8));
            }
            if (faults.delay > 0 && u01(rng) < faults.delay) {
                delayed.push_back({now + 50000, out});
                continue;
            }
            if (write(master, out.data(), out.size()) < 0 && errno != EAGAIN) break;
        }
        for (size_t i = 0; i < delayed.size();) {
            if (static_cast<int32_t>(now - delayed[i].due_us) >= 0) {
                (void)!write(master, delayed[i].bytes.data(), delayed[i].bytes.size());
                delayed.erase(delayed.begin() + static_cast<long>(i));
            } else {
                ++i;
            }
        }
    }
    unlink(bus.c_str());
    close(keep);
    close(master);
    if (truth_out != nullptr) std::fclose(truth_out);
    std::cerr << "feeder-sitl: stopped; faults: " << resets << " resets, requests " << req_corrupted << " corrupted "
              << req_dropped << " dropped, replies " << rep_corrupted << " corrupted " << rep_dropped << " dropped\n";
    return 0;
}
