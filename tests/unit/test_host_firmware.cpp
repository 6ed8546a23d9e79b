// The chip's main loop (board::Firmware) on the host hal: boot from the flash journal, a config commit kept across a reset, a failed flash write rolled back, a dose the power cut interrupted closed after the reboot, the learned after-flow kept, a blank unit.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "feeder/board/host_board.hpp"
#include "feeder/boot/update.hpp"
#include "feeder/modbus_bank.hpp"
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

    Rig() = default;
    explicit Rig(HostUnit::Blank b) : unit(0xABCD0010u, b) {}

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
        Bytes f{kAddr, fn};  // a blank rig's switches are set to kAddr too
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
    uint8_t commit() { return write(pr::kRegCfgCrc, {config_status().staged_crc, pr::config_command::kCommit}); }
    // A dose by the bus, run to its end; false when it was not accepted or did not end.
    bool dose(uint32_t id, int32_t target_mg, uint16_t controller = pr::controller::kP, uint16_t flags = 0) {
        pr::DoseCommand c;
        c.dose_id = id;
        c.target_mg = target_mg;
        c.controller = controller;
        c.flags = flags;  // 0, no release: the tray keeps what landed
        Words w(pr::kDoseCommandWords);
        EXPECT_TRUE(pr::encode_dose_command(c, w.data(), w.size()));
        if (write(pr::kDoseCommandAddress, w) != 0) return false;
        if (read_holding(pr::kRegResResult, 1) != Words{pr::start_result::kAccepted}) return false;
        for (int i = 0; i < 3000 && unit.app().dose().busy(); ++i) tick();
        return !unit.app().dose().busy();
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
    const double before_g = r.plant.truth().tray_g + r.plant.truth().pond_g;
    ASSERT_EQ(r.write(pr::kDoseCommandAddress, w), 0);
    for (int i = 0; i < 600 && r.unit.app().dose().state() != DoseState::kFill; ++i) r.tick();
    r.tick(20);  // filling
    ASSERT_TRUE(r.unit.app().dose().busy());
    ASSERT_GT(r.plant.truth().tray_g + r.plant.truth().in_flight_g - before_g, 1.0) << "feed was on its way";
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
    // the design (dose.cpp, kRecover): closed as aborted by a reset, never as delivered
    EXPECT_EQ(e->status, static_cast<uint8_t>(DoseStatus::kAborted));
    EXPECT_EQ(e->fault, static_cast<uint8_t>(FaultCode::kReset));
    // What it recorded is what reached the tray, the part that fell after the cut included: the
    // tare from before the cut (kept in the journal) against the tray weighed after the reboot.
    // Two still-tray readings, the second by an estimator restarted at the reboot, each within
    // the best pipeline's worst steady-state error on the motionless public scenarios
    // (docs/bench/estimator-{paper-lab,still}.json: max 0.053 g and 0.092 g), so 2 x 0.092 g.
    // Measured: 0.177 g short (the tare 0.087 g over an empty tray, the tray after the reboot
    // 0.089 g under), both well beyond the filter's own sigma (0.02 g and 0.04 g).
    constexpr double kTwoSteadyReadingsG = 2 * 0.092;
    const Truth& t = r.plant.truth();
    ASSERT_LT(t.in_flight_g, 1e-9) << "everything has landed";
    const double true_g = t.tray_g + t.pond_g - before_g;
    EXPECT_GT(true_g, 1.0);
    EXPECT_NEAR(e->delivered_mg * 1e-3, true_g, kTwoSteadyReadingsG) << "plant " << true_g << " g";
    // the same id is never dosed twice, also after the reboot
    ASSERT_EQ(r.write(pr::kDoseCommandAddress, w), 0);
    r.tick();
    EXPECT_FALSE(r.unit.app().dose().busy());
}

// ---------------------------------------------------------------- the unit on its own (issue 20 item 4)
// At boot the motor is off until a dose is commanded: a fresh boot, polled on its line, and a reboot
// out of a dose the power cut (the journal says it was running: recovery must not drive the motor).
// The last part commands a dose and sees the motor run, so the checks above can fail.
TEST(HostFirmware, AtBootTheMotorIsOffUntilADoseIsCommanded) {
    Rig r;
    for (int i = 0; i < 100; ++i) {  // 10 s of ticks, the line polling the live state every tick
        r.tick();
        ASSERT_FALSE(r.read_input(pr::kLiveStateAddress, pr::kLiveStateWords).empty());
        ASSERT_EQ(r.cmd.motor_duty, 0.0f) << "motor on at tick " << i << " after boot";
    }
    pr::DoseCommand c;
    c.dose_id = 5151;
    c.target_mg = 15000;
    c.controller = pr::controller::kP;
    Words w(pr::kDoseCommandWords);
    ASSERT_TRUE(pr::encode_dose_command(c, w.data(), w.size()));
    ASSERT_EQ(r.write(pr::kDoseCommandAddress, w), 0);
    for (int i = 0; i < 600 && r.unit.app().dose().state() != DoseState::kFill; ++i) r.tick();
    r.tick(5);
    ASSERT_TRUE(r.unit.app().dose().busy());
    // the power is cut while the motor runs: after the reboot it stays off, through the recovery
    r.unit.power_up();
    r.cmd = r.unit.tick(r.plant.tick(ActuatorCommand{}), r.now_us += 100000);
    ASSERT_EQ(r.unit.app().dose().state(), DoseState::kRecover) << "the journal said it was running";
    for (int i = 0; i < 300; ++i) {
        ASSERT_EQ(r.cmd.motor_duty, 0.0f) << "motor on at tick " << i << " after the reboot";
        r.tick();
    }
    EXPECT_FALSE(r.unit.app().dose().busy()) << "the interrupted dose is closed";
    // commanded: the motor runs (the same check sees it)
    c.dose_id = 5152;
    ASSERT_TRUE(pr::encode_dose_command(c, w.data(), w.size()));
    ASSERT_EQ(r.write(pr::kDoseCommandAddress, w), 0);
    bool ran = false;
    for (int i = 0; i < 600 && !ran; ++i) {
        r.tick();
        ran = r.cmd.motor_duty > 0.0f;
    }
    EXPECT_TRUE(ran) << "a commanded dose drives the motor";
}

// A unit whose line goes silent during a dose finishes it by its own rules: no frame after the
// command, and the dose still ends delivered, its motor off, its journal holding the result the
// bridge reads when the line is back. Bound: the one of ADoseCutByAPowerLoss (two steady readings
// of the best pipeline, 2 x 0.092 g), against the plant's truth.
TEST(HostFirmware, ALineSilentDuringADoseLetsTheUnitFinishItAlone) {
    Rig r;
    r.tick(40);
    pr::DoseCommand c;
    c.dose_id = 6161;
    c.target_mg = 12000;
    c.controller = pr::controller::kP;
    c.flags = 0;  // the tray keeps what landed
    Words w(pr::kDoseCommandWords);
    ASSERT_TRUE(pr::encode_dose_command(c, w.data(), w.size()));
    const double before_g = r.plant.truth().tray_g + r.plant.truth().pond_g;
    ASSERT_EQ(r.write(pr::kDoseCommandAddress, w), 0);
    // from here the line is silent: ticks only, bounded (the dose's own timeout is far shorter)
    int ticks = 0;
    bool motor_ran = false;
    for (; ticks < 3000 && r.unit.app().dose().busy(); ++ticks) {
        r.tick();
        motor_ran = motor_ran || r.cmd.motor_duty > 0.0f;
    }
    ASSERT_FALSE(r.unit.app().dose().busy()) << "the dose did not end in " << ticks << " silent ticks";
    EXPECT_TRUE(motor_ran);
    for (int i = 0; i < 50; ++i) {
        r.tick();
        ASSERT_EQ(r.cmd.motor_duty, 0.0f) << "motor on " << i << " ticks after the dose ended";
    }
    const JournalEntry* e = nullptr;
    const Journal& j = r.unit.app().dose().journal();
    for (int i = 0; i < j.count; ++i)
        if (j.recent(i)->dose_id == 6161u) e = j.recent(i);
    ASSERT_NE(e, nullptr) << "the journal has the dose for the bridge to read";
    EXPECT_EQ(e->status, static_cast<uint8_t>(DoseStatus::kDelivered));
    const Truth& t = r.plant.truth();
    ASSERT_LT(t.in_flight_g, 1e-9) << "everything has landed";
    const double true_g = t.tray_g + t.pond_g - before_g;
    EXPECT_NEAR(e->delivered_mg * 1e-3, true_g, 2 * 0.092) << "plant " << true_g << " g";
    // the line is back: the unit answers, idle, the dose finished
    const Words live = r.read_input(pr::kLiveStateAddress, pr::kLiveStateWords);
    EXPECT_FALSE(live.empty());
}

// ---------------------------------------------------------------- the learned after-flow
TEST(HostFirmware, TheLearnedAfterFlowSurvivesAResetAndANewAfterSStartsAfresh) {
    Rig r;
    r.tick(80);
    const DoseConfig& configured = test::best_config().dose;
    ASSERT_TRUE(r.dose(1, 40000));
    const float learned = r.unit.app().dose().after_s(), var = r.unit.app().dose().after_var_s2();
    const uint16_t n = r.unit.app().dose().after_n();
    ASSERT_GT(n, 0);
    ASSERT_NE(learned, configured.after_s);
    r.tick(2);  // the record is written once the unit is idle
    // and only then: an idle unit does not write the same values again
    const uint32_t programs = r.unit.board().storage.programs();
    r.tick(100);
    EXPECT_EQ(r.unit.board().storage.programs(), programs);

    r.unit.power_up();  // RAM lost: the journal gives it back
    r.tick(3);          // the slave's first t3.5 of silence
    EXPECT_FLOAT_EQ(r.unit.app().dose().after_s(), learned);
    EXPECT_FLOAT_EQ(r.unit.app().dose().after_var_s2(), var);
    EXPECT_EQ(r.unit.app().dose().after_n(), n);

    // a commit that leaves after_s alone keeps learning from where it was, across a reset too
    ASSERT_EQ(r.commit_max_dose(7000), 0);
    r.tick(2);
    r.unit.power_up();
    r.tick(3);
    EXPECT_EQ(r.config_status().generation, 2u);
    EXPECT_FLOAT_EQ(r.unit.app().dose().after_s(), learned);
    EXPECT_EQ(r.unit.app().dose().after_n(), n);

    // a commit that gives after_s anew starts from the configured value, after a reset too: the
    // record learned under generation 2 does not belong to generation 3
    const uint32_t bits = pr::f32_to_bits(0.5f);
    ASSERT_EQ(r.write(pr::kRegAfterS, {pr::high16(bits), pr::low16(bits)}), 0);
    ASSERT_EQ(r.commit(), 0);
    EXPECT_FLOAT_EQ(r.unit.app().dose().after_s(), 0.5f);
    r.tick(2);
    r.unit.power_up();
    r.tick(3);
    EXPECT_EQ(r.config_status().generation, 3u);
    EXPECT_FLOAT_EQ(r.unit.app().dose().after_s(), 0.5f);
    EXPECT_EQ(r.unit.app().dose().after_n(), 0);

    // and it learns again from there, kept again
    r.tick(80);
    ASSERT_TRUE(r.dose(2, 6000));  // under the 7 g max_dose committed above
    const float again = r.unit.app().dose().after_s();
    EXPECT_NE(again, 0.5f);
    r.tick(2);
    r.unit.power_up();
    r.tick(3);
    EXPECT_FLOAT_EQ(r.unit.app().dose().after_s(), again);
}

// ---------------------------------------------------------------- a blank unit
TEST(HostFirmware, ABlankUnitAnswersOnItsSwitchAddressAndKeepsItsFirstCommit) {
    Rig r(HostUnit::Blank{kAddr});
    EXPECT_FALSE(r.unit.firmware().configured());
    r.tick(5);
    const Words id = r.read_input(pr::kIdentifyAddress, pr::kIdentifyWords);
    ASSERT_EQ(id.size(), pr::kIdentifyWords) << "the blank unit answers on its switches' address";
    pr::Identify ident;
    ASSERT_TRUE(pr::decode_identify(id.data(), id.size(), ident));
    EXPECT_EQ(ident.unit_id, kAddr);
    const Words lw = r.read_input(pr::kLiveStateAddress, pr::kLiveStateWords);
    pr::LiveState live;
    ASSERT_TRUE(pr::decode_live_state(lw.data(), lw.size(), live));
    EXPECT_EQ(live.mode, pr::unit_mode::kNotConfigured);
    EXPECT_EQ(r.config_status().generation, 0u);
    EXPECT_FALSE(r.dose(1, 5000)) << "refused: not_ready";
    EXPECT_EQ(r.read_holding(pr::kRegResResult, 1), Words{pr::start_result::kNotReady});

    // the commissioned image, block by block, then the commit with the CRC the unit reports
    DispenserApp donor;
    ASSERT_TRUE(donor.configure(test::best_config(), nullptr));
    UnitIdentity did;
    did.unit_id = kAddr;
    DispenserRegisters dbank(donor, did);
    for (uint8_t b :
         {pr::kBlockConfigUnit, pr::kBlockConfigDose, pr::kBlockConfigController, pr::kBlockConfigCalibration}) {
        Words img(pr::kBlocks[b].words);
        ASSERT_EQ(dbank.read_holding(pr::kBlocks[b].first, pr::kBlocks[b].words, img.data()), 0);
        ASSERT_EQ(r.write(pr::kBlocks[b].first, img), 0) << int(b);
    }
    ASSERT_EQ(r.commit(), 0);
    EXPECT_TRUE(r.unit.firmware().configured());
    r.unit.power_up();
    r.tick(3);
    EXPECT_TRUE(r.unit.firmware().configured()) << "the commit is in flash";
    EXPECT_EQ(r.config_status().generation, 1u);
    r.tick(80);
    EXPECT_TRUE(r.dose(2, 10000));
}

// ---------------------------------------------------------------- flash wear
uint32_t total_erases(const HostBoard& b) {
    uint32_t n = 0;
    for (uint16_t p = 0; p < HostBoard::kStoragePages; ++p) n += b.storage.erase_count(p);
    return n;
}

// Days of doses through the firmware's own loop, the flash counted by the RAM model: what one
// dose costs the journal (bytes programmed, pages erased) and so the erase life in doses at
// 10k cycles a page (wear is even over the ring). No erase falls inside a dose: each waits for
// an idle reply (Firmware::pump_bus). The figures go to journal-wear.json for make bench-fw.
TEST(HostFirmware, JournalWearOverDaysOfDoses) {
    Rig r;
    r.tick(80);
    uint32_t id = 0, erases_in_doses = 0, delivered = 0;
    // One dose with the bridge's polls after it, as on the line: each idle reply is where a
    // pending erase may run. Counts erases that fell inside the dose itself.
    auto one_dose = [&] {
        ++id;
        // 5 g to 45 g, each one tray cycle (its checkpoint record)
        const int32_t target_mg = static_cast<int32_t>(5000 + 10000 * (id % 5));
        if (id % 30 == 0) r.plant.set_hopper(3000.0);  // the farm tops the hopper up
        const uint32_t e0 = total_erases(r.unit.board());
        ASSERT_TRUE(r.dose(id, target_mg, pr::controller::kP, pr::dose_flags::kAutoRelease)) << id;
        erases_in_doses += total_erases(r.unit.board()) - e0;
        const JournalEntry* e = r.unit.app().dose().last_result();
        ASSERT_NE(e, nullptr);
        ASSERT_EQ(e->dose_id, id);
        if (e->status == static_cast<uint8_t>(DoseStatus::kDelivered)) ++delivered;
        for (int i = 0; i < 60; ++i) {  // the tray tips and settles
            r.tick();
            if (i % 10 == 0) EXPECT_EQ(r.read_holding(pr::kRegResResult, 1).size(), 1u);
        }
    };
    // The first trip around the 16 KB ring needs no erase (some 90 doses): warm up past it, so
    // the figures are the steady state's.
    while (total_erases(r.unit.board()) == 0 && id < 400) {
        one_dose();
        if (HasFatalFailure()) return;
    }
    ASSERT_GT(total_erases(r.unit.board()), 0u) << "the ring never wrapped";
    // then 50 doses a day (a day's meals over one dispenser) for 6 days
    constexpr uint32_t kDoses = 300;
    const uint32_t first_id = id + 1;
    const uint32_t programs0 = r.unit.board().storage.programs();
    const uint32_t erases0 = total_erases(r.unit.board());
    erases_in_doses = delivered = 0;
    for (uint32_t n = 0; n < kDoses; ++n) {
        one_dose();
        if (HasFatalFailure()) return;
    }
    EXPECT_EQ(delivered, kDoses);
    const double bytes_per_dose = 2.0 * (r.unit.board().storage.programs() - programs0) / kDoses;
    const double erases_per_dose = static_cast<double>(total_erases(r.unit.board()) - erases0) / kDoses;
    constexpr double kCyclesPerPage = 10000.0;
    const double life_doses = HostBoard::kStoragePages * kCyclesPerPage / erases_per_dose;
    // Bounds from the design, not from a run: three to six 46 B entry records and one 30 B
    // learned record a dose, plus the copies forward a page switch makes (against 1,060 B and
    // one erase for nearly every save with the whole 520 B journal rewritten).
    EXPECT_LT(bytes_per_dose, 400.0);
    EXPECT_LT(erases_per_dose, 0.5);
    EXPECT_EQ(erases_in_doses, 0u) << "an erase fell inside a dose";
    // the journal still gives the day back after a reset
    r.unit.power_up();
    r.tick(3);
    EXPECT_EQ(r.unit.app().dose().journal().sequence, id);
    EXPECT_EQ(r.unit.app().dose().last_result()->dose_id, id);

    char json[512];
    snprintf(json, sizeof json,
             "{\"warm_up_doses\": %u, \"doses\": %u, \"bytes_programmed\": %u, \"pages_erased\": %u, "
             "\"bytes_programmed_per_dose\": %.1f, "
             "\"pages_erased_per_dose\": %.4f, \"erases_inside_doses\": %u, \"pages\": %u, \"cycles_per_page\": %.0f, "
             "\"erase_life_doses\": %.0f, \"erase_life_years_at_50_doses_a_day\": %.1f}",
             first_id - 1, kDoses, 2 * (r.unit.board().storage.programs() - programs0),
             total_erases(r.unit.board()) - erases0, bytes_per_dose, erases_per_dose, erases_in_doses,
             static_cast<unsigned>(HostBoard::kStoragePages), kCyclesPerPage, life_doses, life_doses / 50.0 / 365.0);
    printf("%s\n", json);
    std::ofstream(std::string(FEEDER_BENCH_OUT_DIR) + "/journal-wear.json") << json << "\n";
}

// ---- the host board's bootloader (firmware/boot over the board's program flash): an update over the bus

// The update's requests, as a gateway sends them (protocol/README.md, "Firmware update").
struct Updating {
    Rig& r;
    const Bytes& img;
    uint32_t crc() const { return boot::crc32(0, img.data(), static_cast<uint32_t>(img.size())); }
    uint16_t blocks() const { return static_cast<uint16_t>((img.size() + 63) / 64); }
    uint8_t command(uint16_t key) { return r.write(pr::kRegUpcCommand, {key}); }
    uint8_t begin() {
        const uint32_t n = static_cast<uint32_t>(img.size()), c = crc();
        return r.write(pr::kRegUpbImageBytes,
                       {static_cast<uint16_t>(n >> 16), static_cast<uint16_t>(n), static_cast<uint16_t>(c >> 16),
                        static_cast<uint16_t>(c), static_cast<uint16_t>(pr::kSchemaHash >> 16),
                        static_cast<uint16_t>(pr::kSchemaHash), pr::update_begin_key::kBegin});
    }
    uint8_t block(uint16_t k) {
        Words w{k};
        for (size_t i = 0; i < 32; ++i) {
            const size_t at = k * 64u + 2 * i;
            const uint8_t hi = at < img.size() ? img[at] : 0xFF, lo = at + 1 < img.size() ? img[at + 1] : 0xFF;
            w.push_back(static_cast<uint16_t>((hi << 8) | lo));
        }
        return r.write(pr::kRegUpkNumber, w);
    }
    uint8_t commit() {
        const uint32_t c = crc();
        return r.write(pr::kRegUpmImageCrc32,
                       {static_cast<uint16_t>(c >> 16), static_cast<uint16_t>(c), pr::update_commit_key::kCommit});
    }
    pr::UpdateStatus status() {
        const Words w = r.read_holding(pr::kUpdateStatusAddress, pr::kUpdateStatusWords);
        pr::UpdateStatus s;
        EXPECT_TRUE(pr::decode_update_status(w.data(), w.size(), s));
        return s;
    }
    pr::Identify identify() {
        const Words w = r.read_input(pr::kIdentifyAddress, pr::kIdentifyWords);
        pr::Identify id;
        EXPECT_TRUE(pr::decode_identify(w.data(), w.size(), id));
        return id;
    }
};

TEST(HostBootloader, EnterUpdateTransferCommitRunsTheNewImagesVersion) {
    Rig r;
    r.tick(5);  // the slave's start-up silence
    ASSERT_TRUE(r.unit.in_application());
    const Bytes img = make_host_image({0, 3, 1, 0}, 3000, 11);
    Updating u{r, img};
    EXPECT_EQ(u.identify().fw_minor, kImageVersion.minor) << "the factory image's header";
    ASSERT_EQ(u.command(pr::update_command::kEnterUpdate), 0);
    ASSERT_TRUE(r.unit.in_update_mode()) << "enter_update resets into the bootloader";
    r.tick(2);
    EXPECT_EQ(u.status().mode, pr::update_mode::kBootloader);
    EXPECT_EQ(u.identify().fw_major, 1) << "update mode reports the bootloader's version";
    EXPECT_EQ(u.identify().unit_id, kAddr) << "at the application's address (the mailbox)";
    ASSERT_EQ(u.begin(), 0);
    EXPECT_EQ(u.status().total_blocks, u.blocks());
    for (uint16_t k = 0; k < u.blocks(); ++k) ASSERT_EQ(u.block(k), 0) << "block " << k;
    ASSERT_EQ(u.commit(), 0);
    EXPECT_TRUE(r.unit.in_update_mode()) << "commit alone does not start it";
    ASSERT_EQ(u.command(pr::update_command::kRunApplication), 0) << "answered before the reset";
    ASSERT_TRUE(r.unit.in_application());
    r.tick(2);
    const pr::Identify id = u.identify();
    EXPECT_EQ(id.fw_major, 0);
    EXPECT_EQ(id.fw_minor, 3);
    EXPECT_EQ(id.fw_patch, 1);
    EXPECT_EQ(id.schema_hash, pr::kSchemaHash);
    EXPECT_TRUE(r.unit.firmware().configured()) << "the journal (the configuration) is not the slot";
    EXPECT_TRUE(r.dose(4242, 2000)) << "the updated unit doses";
}

TEST(HostBootloader, RefusedDuringADoseAndADamagedSlotStaysInUpdateMode) {
    Rig r;
    r.tick(5);
    const Bytes img = make_host_image({0, 3, 0, 0}, 2000, 12);
    Updating u{r, img};
    pr::DoseCommand c;
    c.dose_id = 77;
    c.target_mg = 3000;
    c.controller = pr::controller::kP;
    Words w(pr::kDoseCommandWords);
    ASSERT_TRUE(pr::encode_dose_command(c, w.data(), w.size()));
    ASSERT_EQ(r.write(pr::kDoseCommandAddress, w), 0);
    r.tick(2);
    ASSERT_TRUE(r.unit.app().dose().busy());
    EXPECT_EQ(u.command(pr::update_command::kEnterUpdate), kMbServerBusy) << "exception 06 while a dose runs";
    EXPECT_TRUE(r.unit.in_application());
    for (int i = 0; i < 3000 && r.unit.app().dose().busy(); ++i) r.tick();
    // half a transfer, then a power cut: the bootloader comes back, never a half-written application
    ASSERT_EQ(u.command(pr::update_command::kEnterUpdate), 0);
    r.tick(2);
    ASSERT_EQ(u.begin(), 0);
    for (uint16_t k = 0; k < 20; ++k) ASSERT_EQ(u.block(k), 0);
    r.unit.power_down();
    r.unit.power_up();
    r.tick(2);
    ASSERT_TRUE(r.unit.in_update_mode());
    EXPECT_EQ(u.status().next_block, 16) << "resumes at the first page not in flash";
    EXPECT_EQ(u.status().image_crc32, u.crc());
    EXPECT_EQ(u.identify().unit_id, kAddr) << "the update record keeps the address across the cut";
}

TEST(HostBootloader, ProgramFlashFileKeepsAHalfDoneTransferAcrossAProcessRestart) {
    const std::string path = testing::TempDir() + "/host-boot-" + std::to_string(::getpid()) + ".flash";
    std::remove(path.c_str());
    const Bytes img = make_host_image({0, 4, 0, 0}, 2500, 13);
    {
        Rig r;
        EXPECT_FALSE(r.unit.attach_program_file(path)) << "a new file takes the factory image";
        r.tick(5);
        Updating u{r, img};
        ASSERT_EQ(u.command(pr::update_command::kEnterUpdate), 0);
        r.tick(2);
        ASSERT_EQ(u.begin(), 0);
        for (uint16_t k = 0; k < 35; ++k) ASSERT_EQ(u.block(k), 0);
    }
    Rig r;  // another process: the same unit's flash file
    ASSERT_TRUE(r.unit.attach_program_file(path));
    r.tick(5);
    ASSERT_TRUE(r.unit.in_update_mode()) << "no valid application in the slot: update mode";
    Updating u{r, img};
    ASSERT_EQ(u.begin(), 0) << "the same begin keeps the progress";
    const uint16_t next = u.status().next_block;
    EXPECT_EQ(next, 32);
    EXPECT_EQ(u.block(static_cast<uint16_t>(next + 1)), kMbIllegalDataValue) << "out of order";
    EXPECT_EQ(u.status().status, pr::update_status::kOutOfOrder);
    for (uint16_t k = next; k < u.blocks(); ++k) ASSERT_EQ(u.block(k), 0);
    ASSERT_EQ(u.commit(), 0);
    ASSERT_EQ(u.command(pr::update_command::kRunApplication), 0);
    ASSERT_TRUE(r.unit.in_application());
    r.tick(2);
    EXPECT_EQ(u.identify().fw_minor, 4);
    std::remove(path.c_str());
}

}  // namespace
