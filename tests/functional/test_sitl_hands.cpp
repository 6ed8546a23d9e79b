// feeder-sitl --blank and --hands: factory-blank units on the line, and the commissioner's hands putting known masses on a tray.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <termios.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "feeder/modbus_rtu.hpp"
#include "feeder/proto/codec.hpp"
#include "feeder/proto/registers.hpp"
#include "hands_support.hpp"
#include "proc_support.hpp"

namespace fs = std::filesystem;
namespace pr = feeder::proto;
using feeder::test::Child;
using feeder::test::Hands;
using nlohmann::json;

namespace {

// The bare minimum of a master: FC 0x04 of one block, one try, over the pty.
struct Line {
    int fd = -1;
    explicit Line(const std::string& path) {
        fd = open(path.c_str(), O_RDWR | O_NOCTTY);
        termios t{};
        if (fd >= 0 && tcgetattr(fd, &t) == 0) {
            cfmakeraw(&t);
            tcsetattr(fd, TCSANOW, &t);
        }
    }
    ~Line() {
        if (fd >= 0) close(fd);
    }
    // The words read, empty when no (good) answer came within 500 ms.
    std::vector<uint16_t> read_input(uint8_t unit, uint16_t addr, uint16_t n) {
        std::vector<uint8_t> f{unit,
                               0x04,
                               static_cast<uint8_t>(addr >> 8),
                               static_cast<uint8_t>(addr),
                               static_cast<uint8_t>(n >> 8),
                               static_cast<uint8_t>(n)};
        const uint16_t c = feeder::modbus_crc16(f.data(), f.size());
        f.push_back(static_cast<uint8_t>(c & 0xFF));
        f.push_back(static_cast<uint8_t>(c >> 8));
        tcflush(fd, TCIFLUSH);
        if (write(fd, f.data(), f.size()) != static_cast<ssize_t>(f.size())) return {};
        const size_t want = 5 + 2u * n;
        std::vector<uint8_t> r;
        const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(500);
        while (r.size() < want && std::chrono::steady_clock::now() < deadline) {
            pollfd p{fd, POLLIN, 0};
            if (poll(&p, 1, 20) <= 0) continue;
            uint8_t b[300];
            const ssize_t k = read(fd, b, sizeof b);
            if (k > 0) r.insert(r.end(), b, b + k);
        }
        if (r.size() != want || feeder::modbus_crc16(r.data(), r.size()) != 0 || r[0] != unit || r[1] != 0x04)
            return {};
        std::vector<uint16_t> w;
        for (size_t i = 0; i < n; ++i) w.push_back(static_cast<uint16_t>((r[3 + 2 * i] << 8) | r[4 + 2 * i]));
        return w;
    }
    bool live(uint8_t unit, pr::LiveState& s) {
        const auto w = read_input(unit, pr::kLiveStateAddress, pr::kLiveStateWords);
        return !w.empty() && static_cast<bool>(pr::decode_live_state(w.data(), w.size(), s));
    }
};

// The mean of the raw converter output over a few polls (the platform of paper-lab moves).
double mean_counts(Line& line, uint8_t unit) {
    double sum = 0;
    int n = 0;
    for (int i = 0; i < 10; ++i) {
        pr::LiveState s;
        if (line.live(unit, s)) {
            sum += s.load_counts;
            ++n;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return n > 0 ? sum / n : NAN;
}

TEST(SitlHands, BlankUnitsAnswerAndTheHandsPlaceAndRemoveKnownMasses) {
    const fs::path dir = fs::temp_directory_path() / ("sitl-hands-" + std::to_string(getpid()));
    fs::create_directories(dir);
    const std::string bus = (dir / "line").string(), sock = (dir / "hands.sock").string();
    // all blank: no commissioning before the line comes up
    Child sitl({FEEDER_SITL_EXE, "--bus", bus, "--units", "2,3", "--blank", "2,3", "--hands", sock, "--scenario",
                std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json", "--duration", "90"},
               dir / "sitl.log");
    ASSERT_TRUE(
        feeder::test::wait_until([&] { return fs::is_symlink(bus) && fs::exists(sock); }, std::chrono::seconds(30)))
        << feeder::test::slurp(dir / "sitl.log");
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    Line line(bus);
    ASSERT_GE(line.fd, 0);

    // blank units answer identify and live state on their own addresses, not configured
    for (uint8_t u : {2, 3}) {
        const auto w = line.read_input(u, pr::kIdentifyAddress, pr::kIdentifyWords);
        ASSERT_EQ(w.size(), pr::kIdentifyWords) << int(u);
        pr::Identify id;
        ASSERT_TRUE(pr::decode_identify(w.data(), w.size(), id));
        EXPECT_EQ(id.unit_id, u);
        EXPECT_EQ(id.sample_capacity, pr::kSampleCapacity);
        pr::LiveState s;
        ASSERT_TRUE(line.live(u, s));
        EXPECT_EQ(s.mode, pr::unit_mode::kNotConfigured);
    }

    Hands hands(sock);
    ASSERT_GE(hands.fd, 0);
    json r = hands.ask("tray 3");
    EXPECT_EQ(r["ok"], true) << r;
    EXPECT_EQ(r["unit"], 3);
    EXPECT_EQ(r["calibration_g"], 0.0);
    EXPECT_EQ(r["blank"], true);

    const double empty = mean_counts(line, 3);
    const double other_before = mean_counts(line, 2);
    r = hands.ask("place 3 200");
    EXPECT_EQ(r["ok"], true) << r;
    EXPECT_DOUBLE_EQ(r["calibration_g"].get<double>(), 200.0);
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    const double loaded = mean_counts(line, 3);
    r = hands.ask("place 3 50");
    EXPECT_DOUBLE_EQ(r["calibration_g"].get<double>(), 250.0) << "masses add up";
    EXPECT_DOUBLE_EQ(hands.ask("tray 3")["calibration_g"].get<double>(), 250.0);
    r = hands.ask("remove 3");
    EXPECT_EQ(r["ok"], true) << r;
    EXPECT_EQ(r["calibration_g"], 0.0);
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    const double removed = mean_counts(line, 3);
    // the unit's own converter saw the weight come and go; the other unit saw nothing of it
    ASSERT_TRUE(std::isfinite(empty) && std::isfinite(loaded) && std::isfinite(removed));
    const double step = loaded - empty;
    EXPECT_GT(std::fabs(step), 20.0 * std::fabs(removed - empty)) << empty << " " << loaded << " " << removed;
    EXPECT_LT(std::fabs(mean_counts(line, 2) - other_before), 0.05 * std::fabs(step));

    // bad commands: a clear error each, and the line keeps its timing
    for (const char* bad : {"jump 3", "place 3", "place 3 -5", "place 3 lots", "place 9 10", "tray", "tray 3 4", ""}) {
        r = hands.ask(bad);
        EXPECT_EQ(r["ok"], false) << bad;
        EXPECT_FALSE(r["error"].get<std::string>().empty()) << bad;
    }
    pr::LiveState s;
    EXPECT_TRUE(line.live(3, s));
    EXPECT_EQ(sitl.stop(), 0) << feeder::test::slurp(dir / "sitl.log");
    EXPECT_FALSE(fs::exists(sock)) << "the socket is removed at exit";
    fs::remove_all(dir);
}

// The hands' line faults: "unplug" takes one unit off the line (it answers nothing, the others still do) until
// "plug"; "reset" is a power cut (counted in the simulator's last line, apart from --faults resets).
TEST(SitlHands, UnplugSilencesOneUnitUntilPluggedAndResetCutsItsPower) {
    const fs::path dir = fs::temp_directory_path() / ("sitl-unplug-" + std::to_string(getpid()));
    fs::create_directories(dir);
    const std::string bus = (dir / "line").string(), sock = (dir / "hands.sock").string();
    Child sitl({FEEDER_SITL_EXE, "--bus", bus, "--units", "2,3", "--blank", "2,3", "--hands", sock, "--scenario",
                std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json", "--duration", "60"},
               dir / "sitl.log");
    ASSERT_TRUE(
        feeder::test::wait_until([&] { return fs::is_symlink(bus) && fs::exists(sock); }, std::chrono::seconds(30)))
        << feeder::test::slurp(dir / "sitl.log");
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    Line line(bus);
    ASSERT_GE(line.fd, 0);
    Hands hands(sock);
    ASSERT_GE(hands.fd, 0);
    pr::LiveState s;
    ASSERT_TRUE(line.live(3, s));
    json r = hands.ask("unplug 3");
    EXPECT_EQ(r["ok"], true) << r;
    EXPECT_EQ(r["unplugged"], true) << r;
    for (int i = 0; i < 3; ++i) {
        EXPECT_FALSE(line.live(3, s)) << "an unplugged unit answered";
        EXPECT_TRUE(line.live(2, s)) << "the other unit of the line is still on it";
    }
    r = hands.ask("plug 3");
    EXPECT_EQ(r["unplugged"], false) << r;
    EXPECT_TRUE(line.live(3, s));
    r = hands.ask("reset 2");
    EXPECT_EQ(r["ok"], true) << r;
    EXPECT_TRUE(feeder::test::wait_until([&] { return line.live(2, s); }, std::chrono::seconds(5)))
        << "the unit boots again";
    EXPECT_EQ(hands.ask("reset")["ok"], false);
    EXPECT_EQ(sitl.stop(), 0);
    const std::string log = feeder::test::slurp(dir / "sitl.log");
    EXPECT_NE(log.find("faults: 0 resets"), std::string::npos) << log;
    EXPECT_NE(log.find("hands: 1 resets"), std::string::npos) << log;
    fs::remove_all(dir);
}

TEST(SitlHands, ABlankListOutsideTheUnitsIsRefused) {
    const fs::path dir = fs::temp_directory_path() / ("sitl-blank-" + std::to_string(getpid()));
    fs::create_directories(dir);
    Child sitl({FEEDER_SITL_EXE, "--bus", (dir / "line").string(), "--units", "1,2", "--blank", "5", "--scenario",
                std::string(FEEDER_SCENARIO_DIR) + "/paper-lab.json", "--duration", "5"},
               dir / "sitl.log");
    int st = 0;
    ASSERT_EQ(waitpid(sitl.pid, &st, 0), sitl.pid);
    sitl.pid = -1;
    EXPECT_TRUE(WIFEXITED(st));
    EXPECT_EQ(WEXITSTATUS(st), 2);
    EXPECT_NE(feeder::test::slurp(dir / "sitl.log").find("--blank: unit 5 is not in --units"), std::string::npos);
    fs::remove_all(dir);
}

}  // namespace
