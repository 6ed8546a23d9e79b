// feeder-pil: the firmware image under QEMU (netduino2) as one dispenser on an RS-485 line, its
// sensors and actuators served by the host plant simulator over the PIL link.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <regex>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "feeder/board/firmware.hpp"
#include "feeder/board/host_board.hpp"
#include "feeder/board/pil_link.hpp"
#include "feeder/sim/dose_bench.hpp"
#include "feeder/sim/plant.hpp"
#include "feeder/sim/scenario.hpp"

using namespace feeder;
using namespace feeder::sim;
using namespace feeder::board;
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

constexpr const char* kStorageAddr = "0x20010000";  // hal_pil.cpp: the journal's pages in QEMU

const char* controller_name(int c) { return c == 0 ? "p" : c == 1 ? "fuzzy" : c == 2 ? "str" : "?"; }
const char* pipeline_name(int p) { return p == 0 ? "paper" : p == 1 ? "best" : p == 2 ? "uncompensated" : "?"; }

// The flash journal as the factory leaves it: the commissioned configuration at `address`,
// written as the host board of feeder-sitl writes it (board/host/hal_host.cpp).
std::vector<uint8_t> storage_image(const AppConfig& cfg, int address) {
    static HostBoard board;  // 4 KB of flash
    write_factory_config(board, cfg, static_cast<uint8_t>(address));
    return std::vector<uint8_t>(board.storage.raw(), board.storage.raw() + decltype(board.storage)::kBytes);
}

void write_file(const fs::path& p, const std::vector<uint8_t>& bytes) {
    std::ofstream f(p, std::ios::binary | std::ios::trunc);
    f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    if (!f) throw std::runtime_error("cannot write " + p.string());
}

// Tick cost statistics of one (pipeline, controller, phase) class.
struct CostStats {
    uint64_t n = 0;
    double sum = 0;
    uint32_t max = 0;
    std::vector<uint32_t> all;
    void add(uint32_t c) {
        ++n;
        sum += c;
        max = std::max(max, c);
        all.push_back(c);
    }
    json to_json(double budget) const {
        std::vector<uint32_t> s = all;
        std::sort(s.begin(), s.end());
        const auto pct = [&](double q) {
            return s.empty() ? 0u : s[std::min(s.size() - 1, static_cast<size_t>(q * s.size()))];
        };
        return {{"ticks", n},
                {"mean_instructions", n ? sum / static_cast<double>(n) : 0.0},
                {"p99_instructions", pct(0.99)},
                {"max_instructions", max},
                {"max_share_of_tick", budget > 0 ? max / budget : 0.0}};
    }
};

struct DoseWatch {
    uint32_t id = 0;
    double start_g = 0;  // tray + pond when it began
    int controller = 0, pipeline = 0;
    uint32_t ticks = 0;
    double start_t_s = 0;  // plant time when the firmware first reported the dose
    double fill_t_s = -1;  // plant time of the sample the first fill began from (feeder-sitl writes the same)
};

int fail(const std::string& msg) {
    std::cerr << "feeder-pil: " << msg << "\n";
    return 1;
}

}  // namespace

int main(int argc, char** argv) {
    CLI::App cli{
        "feeder-pil: the dispenser firmware image under QEMU on one RS-485 line (a pseudo-terminal), "
        "its plant simulated on the host"};
    std::string firmware, qemu = "qemu-system-arm", bus, scenario_path, truth_path, report_path, storage_out,
                          pipeline_text = "best";
    uint64_t seed = 1;
    int address = 1;
    double duration_s = 0;
    int hang_after_motor_ticks = 0;
    cli.add_option("--firmware", firmware, "the PIL image (feeder-fw-pil.elf)");
    cli.add_option("--qemu", qemu, "qemu-system-arm to run it with");
    cli.add_option("--bus", bus, "path of the line: a link to QEMU's pseudo-terminal of USART2 is made there");
    cli.add_option("--scenario", scenario_path, "scenario JSON of the plant")->required();
    cli.add_option("--seed", seed, "random seed of the plant (as feeder-sitl: the plant of unit A gets seed*1000+A)");
    cli.add_option("--address", address, "Modbus address the unit is commissioned with")->check(CLI::Range(1, 247));
    cli.add_option("--pipeline", pipeline_text, "estimator pipeline it is commissioned for: best or paper")
        ->check(CLI::IsMember({"best", "paper"}));
    cli.add_option("--truth", truth_path, "append one JSON line per finished dose: the plant's ground truth of it");
    cli.add_option("--report", report_path, "write the run's figures (tick instructions, stack, RAM) as JSON at exit");
    cli.add_option("--write-storage", storage_out,
                   "only write the commissioned flash journal image to this file and exit");
    cli.add_option("--duration", duration_s, "stop after this many seconds (0 = until SIGTERM)");
    cli.add_option("--hang-after-motor-ticks", hang_after_motor_ticks,
                   "tests only: once a dose has driven the motor for this many ticks, tell the firmware to hang "
                   "its main loop (PIL link kHang) and record the motor output the plant gets from then on");
    CLI11_PARSE(cli, argc, argv);

    Scenario sc;
    try {
        sc = load_scenario(scenario_path);
    } catch (const ScenarioError& e) {
        std::cerr << "feeder-pil: bad scenario: " << e.what() << "\n";
        return 2;
    }
    if (storage_out.empty() && (firmware.empty() || bus.empty())) {
        std::cerr << "feeder-pil: --firmware and --bus are needed to run (or --write-storage FILE)\n";
        return 2;
    }
    const Pipeline pipeline = pipeline_text == "paper" ? Pipeline::kPaper : Pipeline::kBest;

    // The same commissioning as feeder-sitl on the same seed: the unit the chip holds in flash.
    std::cerr << "feeder-pil: commissioning the dispenser on " << sc.name << "...\n";
    CommissionOptions co;
    co.seed = seed;
    const AppConfig cfg = commission_by_harness(sc, pipeline, co, nullptr);
    std::vector<uint8_t> storage;
    try {
        storage = storage_image(cfg, address);
    } catch (const std::exception& e) {
        return fail(e.what());
    }
    if (!storage_out.empty()) {
        try {
            write_file(storage_out, storage);
        } catch (const std::exception& e) {
            return fail(e.what());
        }
        return 0;
    }
    if (!fs::exists(firmware)) return fail("no firmware image at " + firmware + " (build the firmware_arm target)");
    struct stat st {};
    if (lstat(bus.c_str(), &st) == 0 && !S_ISLNK(st.st_mode))
        return fail(bus + " exists and is not a link; not replacing it");

    char tmpl[] = "/tmp/feeder-pil-XXXXXX";
    if (mkdtemp(tmpl) == nullptr) return fail(std::string("mkdtemp: ") + std::strerror(errno));
    const fs::path work = tmpl;
    const fs::path storage_file = work / "storage.bin", sock_path = work / "plant.sock";
    write_file(storage_file, storage);

    // The plant link: QEMU connects to this socket as USART3's character device.
    const int lsock = socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un sa{};
    sa.sun_family = AF_UNIX;
    std::snprintf(sa.sun_path, sizeof sa.sun_path, "%s", sock_path.c_str());
    if (lsock < 0 || bind(lsock, reinterpret_cast<sockaddr*>(&sa), sizeof sa) != 0 || listen(lsock, 1) != 0)
        return fail("cannot listen on " + sock_path.string() + ": " + std::strerror(errno));

    // QEMU: USART1 unused, USART2 = the RS-485 line (a pty), USART3 = the plant link.
    // -icount shift=0: one instruction per virtual nanosecond, which TIM2 counts (hal_pil.cpp).
    int out_pipe[2];
    if (pipe(out_pipe) != 0) return fail("pipe failed");
    const std::vector<std::string> qargs = {
        qemu,         "-M",       "netduino2",
        "-nographic", "-monitor", "none",
        "-icount",    "shift=0",  "-kernel",
        firmware,     "-device",  "loader,file=" + storage_file.string() + ",addr=" + kStorageAddr,
        "-serial",    "null",     "-serial",
        "pty",        "-serial",  "unix:" + sock_path.string()};
    const pid_t qpid = fork();
    if (qpid == 0) {
        prctl(PR_SET_PDEATHSIG, SIGTERM);  // QEMU goes with feeder-pil, however that ends
        dup2(out_pipe[1], 1);
        dup2(out_pipe[1], 2);
        close(out_pipe[0]);
        std::vector<char*> a;
        for (const auto& s : qargs) a.push_back(const_cast<char*>(s.c_str()));
        a.push_back(nullptr);
        execvp(a[0], a.data());
        std::fprintf(stderr, "feeder-pil: cannot run %s: %s\n", a[0], std::strerror(errno));
        _exit(127);
    }
    close(out_pipe[1]);
    fcntl(out_pipe[0], F_SETFL, O_NONBLOCK);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);

    auto cleanup = [&](int rc) {
        kill(qpid, SIGTERM);
        int wst = 0;
        for (int i = 0; i < 100 && waitpid(qpid, &wst, WNOHANG) == 0; ++i) usleep(20000);
        kill(qpid, SIGKILL);
        waitpid(qpid, &wst, 0);
        unlink(bus.c_str());
        fs::remove_all(work);
        return rc;
    };

    // QEMU names the pty it made on its output; it connects to the plant socket before running.
    std::string qemu_out, pts;
    int link = -1;
    const auto t_start = std::chrono::steady_clock::now();
    const std::regex pty_re("char device redirected to (/dev/pts/[0-9]+)");
    while ((pts.empty() || link < 0) && !g_stop) {
        if (std::chrono::steady_clock::now() - t_start > std::chrono::seconds(20)) {
            std::cerr << "feeder-pil: QEMU did not come up:\n" << qemu_out << "\n";
            return cleanup(1);
        }
        pollfd pf[2] = {{out_pipe[0], POLLIN, 0}, {lsock, POLLIN, 0}};
        poll(pf, 2, 100);
        char buf[512];
        ssize_t n;
        while ((n = read(out_pipe[0], buf, sizeof buf)) > 0) qemu_out.append(buf, static_cast<size_t>(n));
        std::smatch m;
        if (pts.empty() && std::regex_search(qemu_out, m, pty_re)) pts = m[1];
        if (link < 0 && (pf[1].revents & POLLIN)) link = accept(lsock, nullptr, nullptr);
        int wst = 0;
        if (waitpid(qpid, &wst, WNOHANG) == qpid) {
            std::cerr << "feeder-pil: QEMU exited:\n" << qemu_out << "\n";
            unlink(bus.c_str());
            fs::remove_all(work);
            return 1;
        }
    }
    if (g_stop) return cleanup(0);

    std::FILE* truth_out = nullptr;
    if (!truth_path.empty() && (truth_out = std::fopen(truth_path.c_str(), "a")) == nullptr)
        return cleanup(fail("cannot open " + truth_path + ": " + std::strerror(errno)));

    PlantOptions po;
    po.seed = seed * 1000 + static_cast<uint64_t>(address);
    Plant plant(sc, po);
    pil::FrameReader reader;
    pil::BootMsg boot{};
    bool booted = false;
    uint64_t ticks = 0, bad_frames = 0;
    uint32_t stack_max = 0, missed = 0, last_tick_no = 0, tick_gaps = 0;
    std::map<std::string, CostStats> costs;
    CostStats idle_cost;
    DoseWatch dose;
    bool in_dose = false;
    std::vector<json> doses;
    const double budget = 7.2e6;  // cycles of one 100 ms tick at 72 MHz
    // The hang test: exchanges seen with the motor driven, and what the plant got after the hang.
    constexpr size_t kHangRecordExchanges = 30;  // 3 s: well past the watchdog's 0.67 s at the LSI's slowest
    int motor_ticks = 0;
    bool hang_sent = false;
    json hang = json::object();
    json after_hang = json::array();

    auto finish_dose = [&](const Truth& now) {
        const double true_g = now.tray_g + now.pond_g - dose.start_g;
        json d = {{"unit", address},
                  {"dose_id", dose.id},
                  {"true_delivered_mg", std::round(true_g * 10000.0) / 10.0},
                  {"executions", 1},
                  {"pipeline", pipeline_name(dose.pipeline)},
                  {"controller", controller_name(dose.controller)},
                  {"ticks", dose.ticks},
                  {"start_t_s", std::round(dose.start_t_s * 10.0) / 10.0},
                  {"fill_t_s", std::round(dose.fill_t_s * 10.0) / 10.0}};
        doses.push_back(d);
        if (truth_out != nullptr) {
            std::fprintf(truth_out, "%s\n", d.dump().c_str());
            std::fflush(truth_out);
        }
    };

    // The bus link appears only once QEMU runs the firmware, as feeder-sitl's does.
    unlink(bus.c_str());
    if (symlink(pts.c_str(), bus.c_str()) != 0)
        return cleanup(fail("cannot link " + bus + " -> " + pts + ": " + std::strerror(errno)));
    std::cerr << "feeder-pil: unit " << address << " on " << bus << " (" << pts << "), firmware " << firmware
              << ", scenario " << sc.name << ", pipeline " << pipeline_text << "\n";

    while (!g_stop) {
        if (duration_s > 0 && std::chrono::steady_clock::now() - t_start > std::chrono::duration<double>(duration_s))
            break;
        pollfd pf[2] = {{link, POLLIN, 0}, {out_pipe[0], POLLIN, 0}};
        if (poll(pf, 2, 200) <= 0) continue;
        char qbuf[512];
        ssize_t qn;
        while ((qn = read(out_pipe[0], qbuf, sizeof qbuf)) > 0) std::cerr.write(qbuf, qn);  // guest faults, QEMU errors
        if (!(pf[0].revents & (POLLIN | POLLHUP))) continue;
        uint8_t buf[512];
        const ssize_t n = read(link, buf, sizeof buf);
        if (n <= 0) {
            std::cerr << "feeder-pil: QEMU closed the plant link\n";
            break;
        }
        for (ssize_t i = 0; i < n; ++i) {
            if (!reader.push(buf[i])) continue;
            if (reader.type() == pil::MsgType::kBoot) {
                if (!pil::decode_boot(reader.payload(), reader.length(), &boot)) {
                    ++bad_frames;
                    continue;
                }
                booted = true;
                std::cerr << "feeder-pil: firmware booted: configured=" << int(boot.configured)
                          << " journal mount=" << int(boot.mount_status) << " static RAM " << boot.static_ram_bytes
                          << " B (stack " << boot.stack_bytes << " B)\n";
                continue;
            }
            if (reader.type() != pil::MsgType::kTick) continue;
            pil::TickMsg m;
            if (!pil::decode_tick(reader.payload(), reader.length(), &m)) {
                ++bad_frames;
                continue;
            }
            const bool driving = m.dose_state != static_cast<uint8_t>(DoseState::kIdle) && m.motor_duty > 0.0f;
            const bool record_hang = hang_sent && after_hang.size() < kHangRecordExchanges;
            bool hang_now = false;
            if (hang_after_motor_ticks > 0 && !hang_sent && driving && ++motor_ticks >= hang_after_motor_ticks) {
                hang_now = hang_sent = true;
                hang = {{"exchange", m.exchange}, {"tick", m.tick}, {"motor_duty", m.motor_duty}};
                std::cerr << "feeder-pil: hanging the firmware's loop at exchange " << m.exchange << " (duty "
                          << m.motor_duty << ")\n";
            }
            // m carries tick k-1's command and figures (m.tick 0: the first tick, nothing yet)
            if (m.tick > 0) {
                ++ticks;
                if (last_tick_no != 0 && m.tick != last_tick_no + 1) ++tick_gaps;
                last_tick_no = m.tick;
                stack_max = std::max(stack_max, m.stack_used_bytes);
                missed = m.missed_ticks;
                const bool busy = m.dose_state != static_cast<uint8_t>(DoseState::kIdle);
                if (busy) {
                    const std::string key =
                        std::string(pipeline_name(m.pipeline)) + "/" + controller_name(m.controller);
                    costs[key].add(m.tick_cycles);
                } else {
                    idle_cost.add(m.tick_cycles);
                }
                const Truth& before = plant.truth();
                if (busy && (!in_dose || m.dose_id != dose.id)) {
                    if (in_dose) finish_dose(before);
                    dose = DoseWatch{m.dose_id, before.tray_g + before.pond_g, m.controller, m.pipeline, 0, before.t_s};
                    in_dose = true;
                }
                if (busy) ++dose.ticks;
                // m reports the state after the firmware's tick on the sample taken at `before`
                if (busy && m.dose_state == static_cast<uint8_t>(DoseState::kFill) && dose.fill_t_s < 0)
                    dose.fill_t_s = before.t_s;
                if (!busy && in_dose) {
                    in_dose = false;
                    finish_dose(before);
                }
            }
            ActuatorCommand cmd;
            cmd.motor_duty = m.motor_duty;
            cmd.release = m.release != 0;
            const SensorSample s = plant.tick(cmd);
            if (record_hang)  // the output the plant held over this period, and the belt at its end
                after_hang.push_back({{"exchange", m.exchange},
                                      {"tick", m.tick},
                                      {"motor_duty", m.motor_duty},
                                      {"belt_speed", plant.truth().belt_speed}});
            if (record_hang && after_hang.size() == kHangRecordExchanges)
                std::cerr << "feeder-pil: hang recorded (" << kHangRecordExchanges << " exchanges)\n";
            uint8_t frame[2 * (pil::kMaxPayload + 5)];
            // the hang goes first: the firmware meets it while it waits for this sample
            size_t len = hang_now ? pil::encode_hang(frame) : 0;
            len += pil::encode_sample(m.exchange, s, frame + len);
            if (write(link, frame, len) != static_cast<ssize_t>(len)) {
                std::cerr << "feeder-pil: write to the plant link failed\n";
                g_stop = 1;
                break;
            }
        }
    }
    if (truth_out != nullptr) std::fclose(truth_out);

    if (!report_path.empty()) {
        json by_class = json::object();
        for (const auto& [k, c] : costs) by_class[k] = c.to_json(budget);
        uint32_t worst = idle_cost.max;
        for (const auto& [k, c] : costs) worst = std::max(worst, c.max);
        json r = {{"what", "feeder-fw-pil under qemu-system-arm -M netduino2 -icount shift=0"},
                  {"scenario", sc.name},
                  {"seed", seed},
                  {"pipeline_commissioned", pipeline_text},
                  {"booted", booted},
                  {"configured", boot.configured != 0},
                  {"journal_mount_status", boot.mount_status},
                  {"ticks", ticks},
                  {"tick_gaps", tick_gaps},
                  {"missed_ticks", missed},
                  {"bad_frames", bad_frames + reader.crc_errors()},
                  {"tick_budget_cycles", budget},
                  {"worst_tick_instructions", worst},
                  {"worst_share_of_tick", worst / budget},
                  {"idle", idle_cost.to_json(budget)},
                  {"dosing", by_class},
                  {"static_ram_bytes", boot.static_ram_bytes},
                  {"stack_region_bytes", boot.stack_bytes},
                  {"stack_used_max_bytes", stack_max},
                  {"ram_used_bytes", boot.static_ram_bytes - boot.stack_bytes + stack_max},
                  {"doses", doses}};
        if (hang_sent) {
            hang["after"] = after_hang;  // one entry per later exchange: the output the plant held
            r["hang"] = hang;
        }
        std::ofstream(report_path) << r.dump(2) << "\n";
    }
    std::cerr << "feeder-pil: stopped after " << ticks << " ticks; stack high-water " << stack_max << " B\n";
    return cleanup(0);
}
