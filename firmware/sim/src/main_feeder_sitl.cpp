// feeder-sitl: several simulated dispensers (firmware + plant) on one RS-485 line, a pseudo-terminal.
// Each unit runs the chip's firmware (board::Firmware: boot from the flash journal, Modbus slave,
// control tick) over the host implementation of the hardware interface (board/host/hal_host.cpp).
// --blank starts units from an empty journal (as they leave the factory); --hands is a socket
// where a test or a demo plays the commissioner's hands (known masses on and off a tray).
// --pace gives the line its wire time (sim/paced_wire.hpp): every character 10 bit times at
// --baud, the t3.5 silence between frames and a driver turnaround, in both directions.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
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
#include <nlohmann/json.hpp>

#include "feeder/board/host_board.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/sim/dose_bench.hpp"
#include "feeder/sim/paced_wire.hpp"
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
std::vector<int> parse_units(const std::string& text, const std::string& option = "--units") {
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
            throw std::invalid_argument(option + ": \"" + part + "\" is not a unit address or range (e.g. 1,2,5-8)");
        }
        if (a < 1 || b > 247 || a > b)
            throw std::invalid_argument(option + ": addresses must be 1..247 (got \"" + part + "\")");
        for (int u = a; u <= b; ++u) out.push_back(u);
    }
    if (out.empty()) throw std::invalid_argument(option + ": no unit given");
    return out;
}

struct Faults {
    double corrupt = 0, drop = 0, delay = 0, reset = 0;  // per frame (reset: per unit and tick)
};

// Ground truth of the doses (--truth): what each dose really put on the tray and into the pond.
struct DoseTruth {
    double tray0_g = 0, pond0_g = 0;
    int executions = 0;
    double fill_t_s = -1;      // plant time of the sample the first fill began from (feeder-pil writes the same)
    double since_boot_s = -1;  // how long the firmware had been up when the dose first began (a fresh estimator?)
    // the first tare: the unit's estimate then minus the tray's true load, its stated sigma and the wait:
    // a record's error against the truth is (final reading's error) - (tare's error)
    double tare_err_g = 0, tare_sigma_g = -1, tare_wait_s = -1, tare_t0_s = -1;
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
    bool blank = false;  // started from an empty flash journal
    std::unique_ptr<Plant> plant;
    std::unique_ptr<HostUnit> fw;
    ActuatorCommand cmd{};  // applied by the plant over the next period
    bool powered = true;
    bool unplugged = false;    // hands "unplug": its transceiver off the line, it hears and answers nothing
    uint64_t hand_resets = 0;  // hands "reset": power cuts made by hand
    // --truth bookkeeping: kept across firmware resets (it watches from outside the firmware)
    uint32_t last_id = 0;
    bool last_busy = false;
    DoseState last_state = DoseState::kIdle;
    std::map<uint32_t, DoseTruth> doses;
    std::set<uint32_t> reported;
    double boot_t_s = 0;  // plant time of the firmware's last boot (a reset or a power return)
    // --clock-rate: its oscillator's rate against nominal; ticks owed at that rate (the firmware's
    // clock, its control loop and its plant all run on them, as on a board with a wrong crystal)
    double tick_rate = 1.0, tick_credit = 0.0;
};

// After a tick: count dose starts (the running id changes, or a fresh tare from idle; a reset's
// recovery of the same id is not a start) and write one truth line per dose that left running.
void watch_doses(Unit& u, const Truth& before, std::FILE* out) {
    if (!u.fw->in_application()) return;  // off, or the bootloader's update mode
    const DoseCycle& d = u.fw->app().dose();
    const bool busy = d.busy();
    const DoseState st = d.state();
    if (busy && st != DoseState::kRecover &&
        (d.current_id() != u.last_id || (st == DoseState::kTare && !u.last_busy))) {
        DoseTruth& t = u.doses[d.current_id()];
        if (t.executions++ == 0) {
            t.tray0_g = before.tray_g;
            t.pond0_g = before.pond_g;
            t.since_boot_s = before.t_s - u.boot_t_s;
        }
    }
    if (busy && st == DoseState::kTare && u.last_state != DoseState::kTare) {
        const auto it = u.doses.find(d.current_id());
        if (it != u.doses.end() && it->second.tare_sigma_g < 0) it->second.tare_t0_s = before.t_s;
    }
    if (busy && u.last_state == DoseState::kTare && st != DoseState::kTare) {
        const auto it = u.doses.find(d.current_id());
        if (it != u.doses.end() && it->second.tare_sigma_g < 0) {
            const Truth& now = u.plant->truth();
            const MassEstimate& e = u.fw->app().estimate();
            it->second.tare_err_g = e.mass_g - (now.tray_g + now.calibration_g);
            it->second.tare_sigma_g = e.sigma_g;
            it->second.tare_wait_s = it->second.tare_t0_s >= 0 ? now.t_s - it->second.tare_t0_s : -1;
        }
    }
    if (busy && st == DoseState::kFill) {
        const auto it = u.doses.find(d.current_id());
        if (it != u.doses.end() && it->second.fill_t_s < 0) it->second.fill_t_s = u.plant->truth().t_s;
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
                         "\"true_delivered_mg\":%.1f,\"executions\":%d,\"fill_t_s\":%.1f,\"since_boot_s\":%.1f,"
                         "\"tare_err_mg\":%.1f,\"tare_sigma_mg\":%.1f,\"tare_wait_s\":%.1f,\"state_at_end\":\"%d\"}\n",
                         u.address, e->dose_id, status, e->delivered_mg, true_g * 1000.0, it->second.executions,
                         it->second.fill_t_s, it->second.since_boot_s, it->second.tare_err_g * 1000.0,
                         it->second.tare_sigma_g * 1000.0, it->second.tare_wait_s, static_cast<int>(st));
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
        u.boot_t_s = u.plant->truth().t_s;
    }
    u.cmd = u.fw->tick(s, now);
}

// ---- the commissioner's hands (--hands): one command per line, one JSON line back
//   place UNIT MASS_G   a known mass onto the unit's tray (added to what is there)
//   remove UNIT         every known mass off it
//   tray UNIT           what the tray holds
//   refill UNIT         the hopper filled to its capacity (the unit is not told: the operator
//                       records a refill over the API, which tells it)
//   unplug UNIT         its line cable pulled: it keeps running (a dose goes on) but hears and
//                       answers nothing until "plug UNIT"
//   reset UNIT          a power cut: RAM lost, the flash journal kept, as the --faults reset
// The line of a client that sends more than kMaxLine bytes without a newline is answered with
// an error and dropped; a client that goes away is forgotten.
constexpr size_t kMaxLine = 256;
constexpr double kMaxCalibrationG = 5000.0;

nlohmann::json tray_state(const Unit& u) {
    const Truth& t = u.plant->truth();
    return {{"ok", true},
            {"unit", u.address},
            {"calibration_g", t.calibration_g},
            {"feed_g", t.tray_g},
            {"releasing", t.releasing},
            {"blank", u.blank},
            {"hopper_g", t.hopper_g}};
}

nlohmann::json hands_error(const std::string& why) { return {{"ok", false}, {"error", why}}; }

nlohmann::json hands_command(const std::string& line, std::vector<std::unique_ptr<Unit>>& units) {
    std::istringstream in(line);
    std::string verb, unit_text, mass_text, extra;
    in >> verb >> unit_text >> mass_text >> extra;
    const char* usage =
        "commands: place UNIT MASS_G, remove UNIT, tray UNIT, refill UNIT, unplug UNIT, plug UNIT, "
        "reset UNIT";
    if (verb.empty()) return hands_error(std::string("empty command; ") + usage);
    if (verb != "place" && verb != "remove" && verb != "tray" && verb != "refill" && verb != "unplug" &&
        verb != "plug" && verb != "reset")
        return hands_error("unknown command \"" + verb + "\"; " + usage);
    const size_t want = verb == "place" ? 2 : 1;
    const size_t got = (unit_text.empty() ? 0 : 1) + (mass_text.empty() ? 0 : 1) + (extra.empty() ? 0 : 1);
    if (got != want)
        return hands_error(verb + " takes " + (want == 2 ? "UNIT MASS_G" : "UNIT") + " (got " + std::to_string(got) +
                           " arguments)");
    int address = 0;
    size_t used = 0;
    try {
        address = std::stoi(unit_text, &used);
    } catch (const std::exception&) {
        used = 0;
    }
    if (used != unit_text.size() || address < 1 || address > 247)
        return hands_error("UNIT must be a unit address 1..247 (got \"" + unit_text + "\")");
    Unit* u = nullptr;
    for (auto& x : units)
        if (x->address == address) u = x.get();
    if (u == nullptr) return hands_error("unit " + std::to_string(address) + " is not on this line");
    if (verb == "place") {
        double g = 0;
        try {
            g = std::stod(mass_text, &used);
        } catch (const std::exception&) {
            used = 0;
        }
        if (used != mass_text.size() || !(g > 0.0) || g > kMaxCalibrationG)
            return hands_error("MASS_G must be a mass in grams, 0 < MASS_G <= 5000 (got \"" + mass_text + "\")");
        u->plant->add_calibration_mass(g);
    } else if (verb == "remove") {
        u->plant->remove_calibration_mass();
    } else if (verb == "refill") {
        u->plant->set_hopper(u->plant->scenario().feeder.hopper_capacity_g);
    } else if (verb == "unplug" || verb == "plug") {
        u->unplugged = verb == "unplug";
    } else if (verb == "reset" && u->powered) {
        u->fw->power_up();
        u->boot_t_s = u->plant->truth().t_s;
        ++u->hand_resets;
    }
    nlohmann::json st = tray_state(*u);
    st["unplugged"] = u->unplugged;
    return st;
}

struct HandsClient {
    int fd = -1;
    std::string pending;
};

// A listening Unix stream socket at `path` (an old socket file there is replaced), non-blocking.
int open_hands(const std::string& path) {
    sockaddr_un a{};
    if (path.size() >= sizeof a.sun_path) throw std::invalid_argument("--hands: path too long for a Unix socket");
    struct stat st {};
    if (lstat(path.c_str(), &st) == 0) {
        if (!S_ISSOCK(st.st_mode)) throw std::invalid_argument("--hands: " + path + " exists and is not a socket");
        unlink(path.c_str());
    }
    const int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (fd < 0) throw std::runtime_error(std::string("--hands: socket: ") + std::strerror(errno));
    a.sun_family = AF_UNIX;
    std::memcpy(a.sun_path, path.c_str(), path.size());
    if (bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || listen(fd, 8) != 0) {
        const std::string why = std::strerror(errno);
        close(fd);
        throw std::runtime_error("--hands: cannot listen on " + path + ": " + why);
    }
    return fd;
}

// Everything that is there now, without blocking: new clients, their lines, their answers.
void serve_hands(int listen_fd, std::vector<HandsClient>& clients, std::vector<std::unique_ptr<Unit>>& units) {
    for (;;) {
        const int c = accept4(listen_fd, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
        if (c < 0) break;
        clients.push_back({c, {}});
    }
    for (auto& cl : clients) {
        char buf[512];
        for (;;) {
            const ssize_t n = read(cl.fd, buf, sizeof buf);
            if (n == 0 || (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
                close(cl.fd);
                cl.fd = -1;
                break;
            }
            if (n < 0) break;
            cl.pending.append(buf, static_cast<size_t>(n));
        }
        if (cl.fd < 0) continue;
        std::string out;
        for (size_t nl; (nl = cl.pending.find('\n')) != std::string::npos;) {
            std::string line = cl.pending.substr(0, nl);
            cl.pending.erase(0, nl + 1);
            if (!line.empty() && line.back() == '\r') line.pop_back();
            out += hands_command(line, units).dump() + "\n";
        }
        if (cl.pending.size() > kMaxLine) {
            out += hands_error("line longer than 256 bytes").dump() + "\n";
            cl.pending.clear();
        }
        // replies are short; a client that does not read them loses them rather than stalling the line
        // MSG_NOSIGNAL: a client gone between its line and our answer must not SIGPIPE the line
        if (!out.empty() && send(cl.fd, out.data(), out.size(), MSG_NOSIGNAL) < 0 && errno != EAGAIN) {
            close(cl.fd);
            cl.fd = -1;
        }
    }
    clients.erase(std::remove_if(clients.begin(), clients.end(), [](const HandsClient& c) { return c.fd < 0; }),
                  clients.end());
}

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"feeder-sitl: simulated dispensers answering Modbus RTU on one pseudo-terminal, as on an RS-485 line"};
    std::string bus, units_text = "1", scenario_path, faults_text;
    uint64_t seed = 1;
    uint32_t baud = 115200;
    double duration_s = 0;
    int speed = 1;
    std::string truth_path, blank_text, hands_path;
    bool pace = false;
    uint32_t turnaround_us = WireTiming{}.turnaround_us;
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
    app.add_option("--blank", blank_text,
                   "units (of --units) that start as they leave the factory: an empty flash journal, no configuration; "
                   "they answer on their own address (set by switches), mode not_configured");
    app.add_option(
        "--hands", hands_path,
        "Unix stream socket for the commissioner's hands, one command a line: place UNIT MASS_G, remove "
        "UNIT, refill UNIT, "
        "tray UNIT, unplug UNIT / plug UNIT (its line cable), reset UNIT (a power cut); one JSON line answers "
        "each");
    app.add_flag("--pace", pace,
                 "give the line its wire time: each character 10 bits at --baud, the t3.5 silence before every frame "
                 "and --turnaround-us, both directions (without it a frame passes the pty at once)");
    app.add_option("--turnaround-us", turnaround_us,
                   "with --pace: a driver's turn-on before a frame's first start bit (default 10: one bit time at "
                   "115200, an auto-direction adapter's lead; a MAX485's own enable is under 0.1 us)")
        ->check(CLI::Range(0, 100000));
    std::string flash_dir;
    app.add_option("--flash-dir", flash_dir,
                   "keep each unit's program flash (bootloader pages, update record, application slot) in "
                   "DIR/unit-N.flash: a unit restarted comes back with the image (or the half-done update) it had; "
                   "without it every unit starts from its factory image");
    std::string clock_rate_text;
    app.add_option("--clock-rate", clock_rate_text,
                   "UNIT:RATE[,UNIT:RATE...]: that unit's oscillator runs RATE (0.25 to 4) times its nominal rate, so "
                   "its clock gains or loses against the line's (its control loop and plant run on the same ticks; "
                   "the firmware does not know), e.g. 2:1.5");
    CLI11_PARSE(app, argc, argv);

    Scenario sc;
    std::map<int, double> clock_rates;
    std::vector<int> addrs;
    std::set<int> blank;
    Faults faults;
    try {
        sc = load_scenario(scenario_path);
        addrs = parse_units(units_text);
        if (!blank_text.empty())
            for (int a : parse_units(blank_text, "--blank")) {
                if (std::find(addrs.begin(), addrs.end(), a) == addrs.end())
                    throw std::invalid_argument("--blank: unit " + std::to_string(a) + " is not in --units");
                blank.insert(a);
            }
        faults = parse_faults(faults_text);
        std::stringstream rates(clock_rate_text);
        for (std::string item; std::getline(rates, item, ',');) {
            const auto colon = item.find(':');
            const std::string what = "--clock-rate: '" + item + "' must be UNIT:RATE, RATE from 0.25 to 4";
            if (colon == std::string::npos) throw std::invalid_argument(what);
            const std::vector<int> a = parse_units(item.substr(0, colon), "--clock-rate");
            double rate = 0;
            try {
                std::size_t used = 0;
                rate = std::stod(item.substr(colon + 1), &used);
                if (used != item.size() - colon - 1) rate = 0;
            } catch (const std::exception&) {
                rate = 0;
            }
            if (a.size() != 1 || !(rate >= 0.25 && rate <= 4.0)) throw std::invalid_argument(what);
            if (std::find(addrs.begin(), addrs.end(), a[0]) == addrs.end())
                throw std::invalid_argument("--clock-rate: unit " + std::to_string(a[0]) + " is not in --units");
            clock_rates[a[0]] = rate;
        }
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

    int hands_fd = -1;
    if (!hands_path.empty()) {
        try {
            hands_fd = open_hands(hands_path);
        } catch (const std::exception& e) {
            std::cerr << "feeder-sitl: " << e.what() << "\n";
            return 2;
        }
    }

    AppConfig cfg{};
    if (blank.size() < addrs.size()) {  // commissioning takes a while: only when a unit needs it
        std::cerr << "feeder-sitl: commissioning the simulated dispensers on " << sc.name << "...\n";
        CommissionOptions co;
        co.seed = seed;
        cfg = commission_by_harness(sc, Pipeline::kBest, co, nullptr);
    }
    std::vector<std::unique_ptr<Unit>> line;
    const auto attach_flash = [&](Unit& u) {
        const std::string path = flash_dir + "/unit-" + std::to_string(u.address) + ".flash";
        bool kept = false;
        try {
            kept = u.fw->attach_program_file(path);
        } catch (const std::runtime_error& e) {
            std::cerr << "feeder-sitl: --flash-dir: " << e.what() << "\n";
            std::exit(1);
        }
        std::cerr << "feeder-sitl: unit " << u.address << ": program flash " << path
                  << (kept ? " (kept)" : " (factory image)") << ", "
                  << (u.fw->in_application() ? "application " + std::to_string(u.fw->running_image().fw_major) + "." +
                                                   std::to_string(u.fw->running_image().fw_minor) + "." +
                                                   std::to_string(u.fw->running_image().fw_patch)
                                             : std::string("update mode"))
                  << "\n";
    };
    for (int a : addrs) {
        auto u = std::make_unique<Unit>();
        u->address = a;
        u->blank = blank.count(a) != 0;
        if (auto r = clock_rates.find(a); r != clock_rates.end()) u->tick_rate = r->second;
        PlantOptions po;
        po.seed = seed * 1000 + static_cast<uint64_t>(a);
        u->plant = std::make_unique<Plant>(sc, po);
        const uint32_t uid = 0x5100u + static_cast<uint32_t>(a);
        if (u->blank) {
            // factory state: nothing in the journal; the switches give it its address on the line
            u->fw = std::make_unique<HostUnit>(uid, HostUnit::Blank{static_cast<uint8_t>(a)}, baud);
            if (!flash_dir.empty()) attach_flash(*u);
            line.push_back(std::move(u));
            continue;
        }
        // the factory's flash: the commissioned configuration at this address
        u->fw = std::make_unique<HostUnit>(uid, cfg, static_cast<uint8_t>(a), baud);
        if (!flash_dir.empty()) attach_flash(*u);
        if (u->fw->in_application() && !u->fw->firmware().configured()) {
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
              << (pace ? " baud paced (turnaround " + std::to_string(turnaround_us) + " us)" : " baud") << ", scenario "
              << sc.name << (blank.empty() ? "" : ", blank " + blank_text)
              << (hands_path.empty() ? "" : ", hands on " + hands_path) << "\n";
    std::vector<HandsClient> hands;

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
    // --pace: the line between the pty and the units has its wire time
    std::unique_ptr<PacedWire> wire;
    if (pace) {
        WireTiming wt;
        wt.baud = baud;
        wt.turnaround_us = turnaround_us;
        wire = std::make_unique<PacedWire>(wt);
    }
    // the units' t3.5 after the last request byte reached them: they end the frame then and answer
    const uint32_t unit_t35_us = WireTiming::t35_for(baud);
    bool frame_end_pending = false;
    uint32_t frame_end_us = 0;
    uint64_t wire_frames_in = 0, wire_frames_out = 0, wire_bytes = 0;

    // A host slower than its simulated units (a loaded machine) must not make them stop answering: on a
    // board the UART is served by interrupts whatever the control loop does. Ticks owed are run for at most
    // kCatchUpPassUs of wall time before the line is served again, and a backlog over kBacklogMaxUs is
    // dropped: the plants and the firmware then pause together (simulated time runs slower than --speed
    // for that moment; counted, printed at the stop). Without this, a pass that owed more ticks than the
    // host could run never reached the line again, and all its units went offline for good (make soak
    // at load 15: line b silent for the last 6 minutes while its plants finished their doses).
    constexpr uint32_t kCatchUpPassUs = 2000;
    constexpr uint32_t kBacklogMaxUs = 200000;
    uint64_t ticks_dropped = 0, catch_up_passes = 0;

    while (!g_stop) {
        uint32_t now = now_us();
        if (duration_s > 0 && (now - t0) > duration_s * 1e6) break;
        if (static_cast<int32_t>(now - next_tick) > static_cast<int32_t>(kBacklogMaxUs)) {
            const uint32_t owed = (now - next_tick) / tick_us;
            ticks_dropped += owed;
            next_tick += owed * tick_us;
        }
        const uint32_t pass_start = now;
        bool behind = false;
        // firmware ticks at the control rate, in real time: the master polls a live line
        while (static_cast<int32_t>(now - next_tick) >= 0) {
            if (now - pass_start > kCatchUpPassUs) {
                behind = true;  // the line first; the rest of the ticks on the next pass
                ++catch_up_passes;
                break;
            }
            for (auto& u : line) {
                // bounded: a rate is at most 4, so at most 4 ticks of a unit per line tick
                for (u->tick_credit += u->tick_rate; u->tick_credit >= 1.0; u->tick_credit -= 1.0) {
                    if (faults.reset > 0 && u01(rng) < faults.reset && u->powered) {
                        u->fw->power_up();  // a reset: RAM lost, the flash journal kept
                        u->boot_t_s = u->plant->truth().t_s;
                        ++resets;
                    }
                    const Truth before = u->plant->truth();
                    tick_unit(*u, now);
                    if (truth_out != nullptr) watch_doses(*u, before, truth_out);
                }
            }
            next_tick += tick_us;
            now = now_us();
        }
        pollfd pfd{master, POLLIN, 0};
        // the RTU frame end (t3.5) is under 2 ms at 115200 baud: 1 ms passes; a paced line wakes
        // when its next character or a unit's frame end falls due, if that is sooner
        int32_t wait_us = behind ? 0 : 1000;
        if (wire) {
            const auto until = [&](uint32_t due) { return std::max<int32_t>(0, static_cast<int32_t>(due - now)); };
            wait_us = std::min(wait_us, until(next_tick));
            if (!wire->idle()) wait_us = std::min(wait_us, until(wire->next_due_us()));
            if (frame_end_pending) wait_us = std::min(wait_us, until(frame_end_us));
        }
        const timespec wait_ts{0, static_cast<long>(wait_us) * 1000L};
        // the hands never wait: they are looked at once per pass, after the line's poll
        const bool line_ready = ppoll(&pfd, 1, &wait_ts, nullptr) > 0 && (pfd.revents & POLLIN);
        if (hands_fd >= 0) serve_hands(hands_fd, hands, line);
        if (line_ready) {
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
            if (n > 0 && wire) {
                // onto the wire: the units hear each character when its stop bit has passed
                wire->put(PacedWire::From::kMaster, buf, static_cast<size_t>(n), now);
                ++wire_frames_in;
                wire_bytes += static_cast<uint64_t>(n);
            } else if (n > 0) {
                // a pty delivers a frame in one burst: give its bytes the line's character timing
                for (auto& u : line)
                    if (!u->unplugged) u->fw->receive(buf, static_cast<size_t>(n), now, char_us);
            }
        }
        now = now_us();
        if (wire) {
            // every character due by now, before any unit looks at its t3.5 timer: a late pass
            // must not end a frame whose next characters were already on the wire
            const std::vector<PacedWire::Arrived> in = wire->take_for_units(now);
            for (const auto& a : in)
                for (auto& u : line)
                    if (!u->unplugged) u->fw->receive(&a.byte, 1, a.at_us, char_us);
            if (!in.empty()) {
                frame_end_pending = true;
                frame_end_us = in.back().at_us + unit_t35_us + 1;
            }
            if (frame_end_pending && static_cast<int32_t>(now - frame_end_us) >= 0) frame_end_pending = false;
        }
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
            if (wire) {
                wire->put(PacedWire::From::kUnit, out.data(), out.size(), now);
                ++wire_frames_out;
                wire_bytes += out.size();
                continue;
            }
            if (write(master, out.data(), out.size()) < 0 && errno != EAGAIN) break;
        }
        for (size_t i = 0; i < delayed.size();) {
            if (static_cast<int32_t>(now - delayed[i].due_us) >= 0) {
                if (wire) {
                    wire->put(PacedWire::From::kUnit, delayed[i].bytes.data(), delayed[i].bytes.size(), now);
                    ++wire_frames_out;
                    wire_bytes += delayed[i].bytes.size();
                } else {
                    (void)!write(master, delayed[i].bytes.data(), delayed[i].bytes.size());
                }
                delayed.erase(delayed.begin() + static_cast<long>(i));
            } else {
                ++i;
            }
        }
        if (wire) {
            const std::vector<uint8_t> back = wire->take_for_master(now_us());
            if (!back.empty()) (void)!write(master, back.data(), back.size());
        }
    }
    unlink(bus.c_str());
    close(keep);
    close(master);
    for (auto& c : hands) close(c.fd);
    if (hands_fd >= 0) {
        close(hands_fd);
        unlink(hands_path.c_str());
    }
    if (truth_out != nullptr) std::fclose(truth_out);
    std::cerr << "feeder-sitl: stopped; faults: " << resets << " resets, requests " << req_corrupted << " corrupted "
              << req_dropped << " dropped, replies " << rep_corrupted << " corrupted " << rep_dropped
              << " dropped; hands: " <<
        [&] {
            uint64_t n = 0;
            for (const auto& u : line) n += u->hand_resets;
            return n;
        }() << " resets\n";
    if (ticks_dropped > 0 || catch_up_passes > 0)
        std::cerr << "feeder-sitl: the host fell behind: " << catch_up_passes << " passes served the line before their "
                  << "ticks were done, " << ticks_dropped << " ticks dropped ("
                  << (static_cast<double>(ticks_dropped) / sc.control_rate_hz) << " s of simulated time)\n";
    if (wire)
        std::cerr << "feeder-sitl: paced line: " << wire_frames_in << " reads from the master, " << wire_frames_out
                  << " replies, " << wire_bytes << " characters\n";
    return 0;
}
