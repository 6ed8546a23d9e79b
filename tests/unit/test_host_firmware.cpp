// The chip's main loop (board::Firmware) on the host hal: boot from the flash journal, a config commit kept across a reset, a failed flash write rolled back, a dose the power cut interrupted closed after the reboot.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "feeder/board/host_board.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/proto/codec.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/sim/plant.hpp"
#include "sil_support.hpp"

namespace {

using namespace feeder;
using namespace feeder::sim;
using namespace feeder::board;  // the host board (HostUnit, HostBoard)
namespace pr = feeder::proto;
using Bytes = std::vector<uint8_t>;
using Words = std::vector<uint16_t>;

constexpr uint8_t kAddr = 9;
constexpr uint32_t kCharUs = 96;  // 11 bits at 115200 baud

// A unit on the host board with its plant; Modbus by frames through the firmware's own loop.
struct Rig {
    Plant plant{test::lab(), PlantOptions{77}};
    HostUnit unit{0xABCD0009u, test::best_config(), kAddr};
    uint32_t now_us = 1000000;
    ActuatorCommand cmd{};

    void tick(int n = 1) {
        for (int i = 0; i < n; ++i) {
            now_us += 100000;
            cmd = unit.tick(plant.tick(cmd), now_us);
        }
    }
    Bytes transact(Bytes f) {
        const uint16_t c = modbus_crc16(f.data(), f.size());
        f.push_back(static_cast<uint8_t>(c & 0xFF));
        f.push_back(static_cast<uint8_t>(c >> 8));
        now_us += 5000;  // the line was quiet before the frame
        unit.poll(now_us);
        now_us += static_cast<uint32_t>(f.size()) * kCharUs;
        unit.receive(f.data(), f.size(), now_us, kCharUs);
        unit.poll(now_us);
        now_us += 2000;  // t3.5 passes: the frame ends and is answered
        return unit.poll(now_us);
    }
    static void put16(Bytes& b, uint16_t v) {
        b.push_back(static_cast<uint8_t>(v >> 8));
        b.push_back(static_cast<uint8_t>(v & 0xFF));
    }
    Words read_holding(uint16_t addr, uint16_t n, uint8_t* exception = nullptr) {
        return read(0x03, addr, n, exception);
    }
    Words read_input(uint16_t addr, uint16_t n) { return read(0x04, addr, n, nullptr); }
    Words read(uint8_t fn, uint16_t addr, uint16_t n, uint8_t* exception) {
        Bytes f{kAddr, fn};
        put16(f, addr);
        put16(f, n);
        const Bytes r = transact(f);
        Words w;
        if (r.size() < 5) return w;
        if (r[1] & 0x80) {
            if (exception) *exception = r[2];
            return w;
        }
        for (size_t i = 0; i < r[2] / 2u; ++i) w.push_back(static_cast<uint16_t>((r[3 + 2 * i] << 8) | r[4 + 2 * i]));
        return w;
    }
    uint8_t write(uint16_t addr, const Words& w) {
        Bytes f{kAddr, 0x10};
        put16(f, addr);
        put16(f, static_cast<uint16_t>(w.size()));
        f.push_back(static_cast<uint8_t>(2 * w.size()));
        for (uint16_t v : w) put16(f, v);
        const Bytes r = transact(f);
        if (r.size() < 5) return 0xFF;  // no answer
        return (r[1] & 0x80) ? r[2] : 0;
    }
    pr::ConfigStatus config_status() {
        const Words w = read_holding(pr::kConfigStatusAddress, pr::kConfigStatusWords);
        pr::ConfigStatus s;
        EXPECT_TRUE(pr::decode_config_status(w.data(), w.size(), s));
        return s;
    }
    pr::ConfigUnit config_unit() {
        const Words w = read_holding(pr::kConfigUnitAddress, pr::kConfigUnitWords);
        pr::ConfigUnit u;
        EXPECT_TRUE(pr::decode_config_unit(w.data(), w.size(), u));
        return u;
    }
    // Stages a max dose and commits it with the CRC the unit reports for the staged copy.
    uint8_t commit_max_dose(int32_t max_dose_mg) {
        pr::ConfigUnit cu = config_unit();
        cu.max_dose_mg = max_dose_mg;
        Words w(pr::kConfigUnitWords);
        EXPECT_TRUE(pr::encode_config_unit(cu, w.data(), w.size()));
        EXPECT_EQ(write(pr::kConfigUnitAddress, w), 0);
        const uint16_t crc = config_status().staged_crc;
        return write(pr::kRegCfgCrc, {crc, pr::config_command::kCommit});
    }
};

TEST(HostFirmware, BootsConfiguredFromTheFactoryJournal) {
    Rig r;
    EXPECT_TRUE(r.unit.firmware().configured());
    EXPECT_EQ(r.unit.firmware().mount_status(), board::FlashJournal::Status::kOk);
    r.tick(5);
    const Words id = r.read_input(pr::kIdentifyAddress, pr::kIdentifyWords);
    ASSERT_EQ(id.size(), pr::kIdentifyWords) << "the unit answers on the address its flash holds";
    pr::Identify ident;
    ASSERT_TRUE(pr::decode_identify(id.data(), id.size(), ident));
    EXPECT_EQ(ident.serial, 0xABCD0009u);
    EXPECT_EQ(r.config_status().generation, 1u);
}

TEST(HostFirmware, ACommitIsKeptInFlashAcrossAReset) {
    Rig r;
    r.tick(3);
    ASSERT_EQ(r.commit_max_dose(7000), 0);
    EXPECT_EQ(r.config_status().generation, 2u);
    EXPECT_FLOAT_EQ(r.unit.app().dose().config().max_dose_g, 7.0f);
    r.unit.power_up();  // RAM lost
    r.tick(3);
    EXPECT_TRUE(r.unit.firmware().configured());
    EXPECT_FLOAT_EQ(r.unit.app().dose().config().max_dose_g, 7.0f);
    const pr::ConfigStatus st = r.config_status();
    EXPECT_EQ(st.generation, 2u);
    EXPECT_EQ(st.state, pr::config_state::kActive);
    EXPECT_EQ(st.active_crc, st.staged_crc);
}

TEST(HostFirmware, AFailedFlashWriteLeavesThePreviousConfigurationRunning) {
    Rig r;
    r.tick(3);
    const float before = r.unit.app().dose().config().max_dose_g;
    r.unit.board().storage.power_cut_after(0);  // every erase and program now fails
    EXPECT_EQ(r.commit_max_dose(3000), kMbServerDeviceFailure);
    r.unit.board().storage.restore_power();
    const pr::ConfigStatus st = r.config_status();
    EXPECT_EQ(st.state, pr::config_state::kFlashError);
    EXPECT_EQ(st.generation, 1u);
    EXPECT_FLOAT_EQ(r.unit.app().dose().config().max_dose_g, before) << "what runs is what a reset comes back with";
    r.unit.power_up();
    EXPECT_FLOAT_EQ(r.unit.app().dose().config().max_dose_g, before);
}

TEST(HostFirmware, ADoseCutByAPowerLossIsClosedAfterTheReboot) {
    Rig r;
    r.tick(40);
    pr::DoseCommand c;
    c.dose_id = 4242;
    c.target_mg = 15000;
    c.controller = pr::controller::kFuzzy;
    Words w(pr::kDoseCommandWords);
    ASSERT_TRUE(pr::encode_dose_command(c, w.data(), w.size()));
    ASSERT_EQ(r.write(pr::kDoseCommandAddress, w), 0);
    for (int i = 0; i < 600 && r.unit.app().dose().state() != DoseState::kFill; ++i) r.tick();
    r.tick(20);  // filling
    ASSERT_TRUE(r.unit.app().dose().busy());
    r.unit.power_up();
    r.cmd = ActuatorCommand{};
    EXPECT_EQ(r.unit.app().dose().state(), DoseState::kRecover) << "the journal said it was running";
    for (int i = 0; i < 600 && r.unit.app().dose().busy(); ++i) r.tick();
    const JournalEntry* e = nullptr;
    const Journal& j = r.unit.app().dose().journal();
    for (int i = 0; i < j.count; ++i)
        if (j.recent(i)->dose_id == 4242u) e = j.recent(i);
    ASSERT_NE(e, nullptr);
    EXPECT_EQ(e->dose_id, 4242u);
    EXPECT_NE(e->status, static_cast<uint8_t>(DoseStatus::kRunning));
    // the same id is never dosed twice, also after the reboot
    ASSERT_EQ(r.write(pr::kDoseCommandAddress, w), 0);
    r.tick();
    EXPECT_FALSE(r.unit.app().dose().busy());
}

}  // namespace
