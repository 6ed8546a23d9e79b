// mbpoll, a Modbus master nobody here wrote, reads a feeder-sitl unit over a pty by the register map alone.
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "feeder/proto/registers.hpp"

namespace fs = std::filesystem;

namespace {
struct Sitl {
    pid_t pid = -1;
    std::string bus;
    Sitl(const std::string& dir, const std::string& units, int speed = 1, const std::string& scenario = "paper-lab") {
        bus = dir + "/bus";
        const std::string speed_text = std::to_string(speed);
        pid = fork();
        if (pid == 0) {
            const std::string scen = std::string(FEEDER_SCENARIO_DIR) + "/" + scenario + ".json";
            execl(FEEDER_SITL_EXE, FEEDER_SITL_EXE, "--bus", bus.c_str(), "--units", units.c_str(), "--scenario",
                  scen.c_str(), "--duration", "60", "--speed", speed_text.c_str(), static_cast<char*>(nullptr));
            _exit(127);
        }
        // wait for the link to the pty (commissioning takes a moment)
        for (int i = 0; i < 600 && !fs::is_symlink(bus); ++i)
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
        std::this_thread::sleep_for(std::chrono::milliseconds(300));
    }
    ~Sitl() {
        if (pid > 0) {
            kill(pid, SIGTERM);
            int st = 0;
            waitpid(pid, &st, 0);
        }
    }
};

std::string run(const std::string& cmd) {
    std::string out;
    FILE* p = popen((cmd + " 2>&1").c_str(), "r");
    char buf[512];
    while (p && fgets(buf, sizeof buf, p)) out += buf;
    if (p) pclose(p);
    return out;
}

// mbpoll prints "[ref]: value" lines
std::vector<long long> values(const std::string& out) {
    std::vector<long long> v;
    const std::regex re(R"(\[(\d+)\]:\s+(-?\d+))");
    for (auto it = std::sregex_iterator(out.begin(), out.end(), re); it != std::sregex_iterator(); ++it)
        v.push_back(std::stoll((*it)[2]));
    return v;
}

std::string mbpoll(const std::string& bus, int unit, const std::string& type, unsigned ref, int count) {
    // -0: PDU addresses as in the register map; -B: high word first; no parity on the simulated line
    return run("mbpoll -m rtu -b 115200 -P none -a " + std::to_string(unit) + " -t " + type + " -0 -B -r " +
               std::to_string(ref) + " -c " + std::to_string(count) + " -1 -o 1 " + bus);
}
}  // namespace

TEST(Mbpoll, ReadsIdentifyAndLiveStateOfASitlUnit) {
    const fs::path dir = fs::temp_directory_path() / ("feeder-mbpoll-" + std::to_string(getpid()));
    fs::create_directories(dir);
    {
        Sitl sitl(dir.string(), "1,2");
        ASSERT_TRUE(fs::is_symlink(sitl.bus)) << "feeder-sitl did not create the line";
        namespace p = feeder::proto;
        // identify: vendor, model, ... as 16-bit input registers
        const std::string id_out = mbpoll(sitl.bus, 2, "3", p::kRegIdVendor, 3);
        const auto id = values(id_out);
        ASSERT_EQ(id.size(), 3u) << id_out;
        EXPECT_EQ(id[0], 0x5346);
        // the schema hash (32 bits, high word first) tells the master which map the unit speaks
        const auto hash = values(mbpoll(sitl.bus, 2, "3:int", p::kRegIdSchemaHash, 1));
        ASSERT_EQ(hash.size(), 1u);
        EXPECT_EQ(static_cast<uint32_t>(hash[0]), p::kSchemaHash);
        const auto unit = values(mbpoll(sitl.bus, 2, "3", p::kRegIdUnitId, 1));
        ASSERT_EQ(unit.size(), 1u);
        EXPECT_EQ(unit[0], 2);
        // live state: the filtered mass of an empty tray, in mg, near zero once the filter settled
        std::this_thread::sleep_for(std::chrono::seconds(2));
        const auto mass = values(mbpoll(sitl.bus, 1, "3:int", p::kRegMassFilteredMg, 1));
        ASSERT_EQ(mass.size(), 1u);
        EXPECT_LT(std::llabs(mass[0]), 3000);
        // a unit that is not on the line does not answer
        EXPECT_TRUE(values(mbpoll(sitl.bus, 9, "3", p::kRegIdVendor, 1)).empty());
    }
    fs::remove_all(dir);
}

// A host slower than its simulated units still has them answer, as a board's UART answers whatever its control
// loop does: at --speed 1000 three units owe 30,000 control ticks a second, far more than one core runs, and a
// feeder-sitl that ran every owed tick before looking at the line again never answered (make soak on a loaded
// machine: a whole line offline for its last 6 minutes). Every read must be answered.
TEST(Mbpoll, UnitsTheHostCannotSimulateInRealTimeStillAnswer) {
    const fs::path dir = fs::temp_directory_path() / ("feeder-mbpoll-slow-" + std::to_string(getpid()));
    fs::create_directories(dir);
    {
        Sitl sitl(dir.string(), "1-3", 1000, "random-sea");
        ASSERT_TRUE(fs::is_symlink(sitl.bus)) << "feeder-sitl did not create the line";
        // long enough for a host that runs every owed tick first to fall seconds behind
        std::this_thread::sleep_for(std::chrono::seconds(3));
        namespace p = feeder::proto;
        int answered = 0;
        for (int i = 0; i < 6; ++i) {
            const auto v = values(mbpoll(sitl.bus, 1 + i % 3, "3", p::kRegIdVendor, 1));
            if (v.size() == 1 && v[0] == 0x5346) ++answered;
        }
        EXPECT_EQ(answered, 6);
    }
    fs::remove_all(dir);
}
