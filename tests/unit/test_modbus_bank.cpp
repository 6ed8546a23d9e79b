// The dispenser's register bank over RTU frames on a simulated dispenser: identify, live state, dose command, journal, exceptions, broadcast, config commit.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "feeder/modbus_bank.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/proto/codec.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/sim/dose_bench.hpp"
#include "feeder/sim/scenario.hpp"
#include "feeder/sim/sim_dispenser.hpp"
#include "sil_support.hpp"

using namespace feeder;
using namespace feeder::sim;
namespace pr = feeder::proto;
using Bytes = std::vector<uint8_t>;
using Words = std::vector<uint16_t>;

using feeder::test::best_config;
using feeder::test::lab;

namespace {

constexpr uint8_t kUnit = 5;

Bytes with_crc(Bytes f) {
    const uint16_t c = modbus_crc16(f.data(), f.size());
    f.push_back(static_cast<uint8_t>(c & 0xFF));
    f.push_back(static_cast<uint8_t>(c >> 8));
    return f;
}
void put16(Bytes& b, uint16_t v) {
    b.push_back(static_cast<uint8_t>(v >> 8));
    b.push_back(static_cast<uint8_t>(v & 0xFF));
}

// Answer of a request: an exception code (0 = none) and the words read, if any.
struct Reply {
    bool answered = false;
    uint8_t exception = 0;
    Words words;
};

// One simulated dispenser on an RTU line: plant + app + bank + slave, one clock.
struct Unit {
    SimDispenser dispenser;
    DispenserRegisters bank;
    RtuSlave slave;
    uint32_t now_us = 1000;

    static UnitIdentity identity() {
        UnitIdentity id;
        id.unit_id = kUnit;
        id.serial = 0xC0FFEE42u;
        id.fw_major = 1;
        id.fw_minor = 2;
        id.fw_patch = 3;
        id.hw_revision = 4;
        id.boot_count = 9;
        return id;
    }
    explicit Unit(uint64_t seed)
        : dispenser(lab(), PlantOptions{seed}, best_config()), bank(dispenser.app(), identity()) {
        EXPECT_TRUE(slave.configure(bank.modbus_address(), 115200, &bank));
        bank.attach_link(&slave);
        slave.poll(now_us);
        now_us += slave.t35_us();
        slave.poll(now_us);  // the initial t3.5 of silence
    }
    void tick(int n = 1) {
        for (int i = 0; i < n; ++i) {
            dispenser.tick();
            bank.tick();
        }
    }
    DispenserApp& app() { return dispenser.app(); }

    // Sends a frame byte by byte, waits t3.5, takes the reply.
    Bytes transact(const Bytes& frame) {
        for (uint8_t b : frame) {
            now_us += slave.char_us();
            slave.on_byte(b, now_us);
        }
        now_us += slave.t35_us();
        slave.poll(now_us);
        const uint8_t* data = nullptr;
        size_t len = 0;
        if (!slave.take_response(data, len)) return {};
        Bytes r(data, data + len);
        slave.on_tx_complete();
        return r;
    }
    Reply parse(const Bytes& r, uint8_t fn) {
        Reply out;
        if (r.empty()) return out;
        out.answered = true;
        EXPECT_EQ(modbus_crc16(r.data(), r.size()), 0);
        EXPECT_EQ(r[0], kUnit);
        if (r[1] == (fn | 0x80)) {
            out.exception = r[2];
            return out;
        }
        EXPECT_EQ(r[1], fn);
        if (fn == 0x03 || fn == 0x04) {
            for (size_t i = 0; i < r[2] / 2u; ++i)
                out.words.push_back(static_cast<uint16_t>((r[3 + 2 * i] << 8) | r[4 + 2 * i]));
        }
        return out;
    }
    Reply read(uint8_t fn, uint16_t addr, uint16_t n) {
        Bytes f{kUnit, fn};
        put16(f, addr);
        put16(f, n);
        return parse(transact(with_crc(f)), fn);
    }
    Reply read_input(uint16_t addr, uint16_t n) { return read(0x04, addr, n); }
    Reply read_holding(uint16_t addr, uint16_t n) { return read(0x03, addr, n); }
    Reply write(uint16_t addr, const Words& w, uint8_t to = kUnit) {
        Bytes f{to, 0x10};
        put16(f, addr);
        put16(f, static_cast<uint16_t>(w.size()));
        f.push_back(static_cast<uint8_t>(2 * w.size()));
        for (uint16_t v : w) put16(f, v);
        return parse(transact(with_crc(f)), 0x10);
    }
    Reply write1(uint16_t addr, uint16_t v, uint8_t to = kUnit) {
        Bytes f{to, 0x06};
        put16(f, addr);
        put16(f, v);
        return parse(transact(with_crc(f)), 0x06);
    }

    pr::LiveState live() {
        const Reply r = read_input(pr::kLiveStateAddress, pr::kLiveStateWords);
        EXPECT_EQ(r.exception, 0);
        pr::LiveState s;
        const pr::CodecResult c = pr::decode_live_state(r.words.data(), r.words.size(), s);
        EXPECT_TRUE(c) << "live state refused at " << c.field;
        return s;
    }
    pr::DoseResult result() {
        const Reply r = read_holding(pr::kDoseResultAddress, pr::kDoseResultWords);
        pr::DoseResult d;
        EXPECT_TRUE(pr::decode_dose_result(r.words.data(), r.words.size(), d));
        return d;
    }
    Reply command(uint32_t id, double grams, uint16_t controller = pr::controller::kP, uint16_t flags = 0) {
        pr::DoseCommand c;
        c.dose_id = id;
        c.target_mg = static_cast<int32_t>(grams * 1000);
        c.controller = controller;
        c.flags = flags;
        Words w(pr::kDoseCommandWords);
        EXPECT_TRUE(pr::encode_dose_command(c, w.data(), w.size()));
        return write(pr::kDoseCommandAddress, w);
    }
    pr::JournalEntry journal(uint16_t select) {
        EXPECT_EQ(write1(pr::kRegJrnSelect, select).exception, 0);
        const Reply r = read_holding(pr::kJournalEntryAddress, pr::kJournalEntryWords);
        pr::JournalEntry e;
        EXPECT_TRUE(pr::decode_journal_entry(r.words.data(), r.words.size(), e));
        return e;
    }
    pr::ConfigStatus config_status() {
        const Reply r = read_holding(pr::kConfigStatusAddress, pr::kConfigStatusWords);
        pr::ConfigStatus s;
        EXPECT_TRUE(pr::decode_config_status(r.words.data(), r.words.size(), s));
        return s;
    }
    // CRC over the staged blocks as they read back now (what a bridge computes from its own copy)
    uint16_t staged_crc_from_reads() {
        uint16_t crc = 0xFFFF;
        for (uint8_t b :
             {pr::kBlockConfigUnit, pr::kBlockConfigDose, pr::kBlockConfigController, pr::kBlockConfigCalibration}) {
            const Reply r = read_holding(pr::kBlocks[b].first, pr::kBlocks[b].words);
            EXPECT_EQ(r.exception, 0);
            crc = pr::crc16_modbus(r.words.data(), r.words.size(), crc);
        }
        return crc;
    }
    void run_to_idle(int max_ticks = 2000) {
        for (int i = 0; i < max_ticks && app().dose().busy(); ++i) tick();
    }
};

}  // namespace

TEST(ModbusBank, RamIsSmall) {
    // 2 x 166-word configuration images + state; see modbus_bank.hpp
    EXPECT_LE(sizeof(DispenserRegisters), 800u);
}

TEST(ModbusBank, IdentifyDecodesAndMatchesTheSchema) {
    Unit u(31);
    const Reply r = u.read_input(pr::kIdentifyAddress, pr::kIdentifyWords);
    ASSERT_TRUE(r.answered);
    ASSERT_EQ(r.exception, 0);
    pr::Identify id;
    ASSERT_TRUE(pr::decode_identify(r.words.data(), r.words.size(), id));
    EXPECT_EQ(pr::check_identify(id, kUnit), pr::IdentifyCheck::kOk);
    EXPECT_EQ(id.schema_hash, pr::kSchemaHash);
    EXPECT_EQ(id.protocol_version, pr::kSchemaVersion);
    EXPECT_EQ(id.serial, 0xC0FFEE42u);
    EXPECT_EQ(id.fw_major, 1);
    EXPECT_EQ(id.fw_minor, 2);
    EXPECT_EQ(id.fw_patch, 3);
    EXPECT_EQ(id.hw_revision, 4);
    EXPECT_EQ(id.journal_capacity, pr::kJournalCapacity);
    EXPECT_EQ(id.sample_capacity, pr::kSampleCapacity);
    EXPECT_EQ(id.sample_capacity, feeder::SampleRecorder::kCapacity);
    // part of a 32-bit value, unmapped gap, input register via FC 0x03
    EXPECT_EQ(u.read_input(pr::kRegIdSchemaHash + 1, 1).exception, kMbIllegalDataAddress);
    EXPECT_EQ(u.read_input(pr::kIdentifyAddress, pr::kIdentifyWords + 1).exception, kMbIllegalDataAddress);
    EXPECT_EQ(u.read_holding(pr::kIdentifyAddress, 1).exception, kMbIllegalDataAddress);
}

TEST(ModbusBank, LiveStateFromTheAppAndTimeSync) {
    Unit u(32);
    u.tick(80);
    pr::LiveState s = u.live();
    EXPECT_EQ(s.mode, pr::unit_mode::kReady);
    EXPECT_EQ(s.dose_state, pr::dose_state::kIdle);
    EXPECT_EQ(s.uptime_s, u.app().uptime_s());
    EXPECT_EQ(s.uptime_s, 8u);
    EXPECT_EQ(s.load_counts, u.dispenser.last_sample().load_counts);
    EXPECT_EQ(s.encoder_counts, u.dispenser.last_sample().encoder_counts);
    EXPECT_NEAR(s.mass_filtered_mg, u.app().estimate().mass_g * 1000.0, 1.0);
    EXPECT_NEAR(s.pitch, u.dispenser.last_sample().pitch_rad, 1e-4);
    EXPECT_EQ(s.hopper_mg, -1);  // no hopper estimate configured
    EXPECT_EQ(s.time_s, 0u);
    EXPECT_NE(s.fault_bits & pr::fault_bits::kTimeUnsynced, 0u);
    EXPECT_EQ(s.boot_count, 9);
    EXPECT_EQ(s.journal_sequence, 0u);
    EXPECT_GE(s.bus_frames, 1u);  // this read and the one before

    // broadcast time sync: no reply, then time_s runs from it
    EXPECT_FALSE(u.write(pr::kRegBcTimeS, {pr::high16(1700000000u), pr::low16(1700000000u)}, 0).answered);
    u.tick(20);
    s = u.live();
    EXPECT_EQ(s.time_s, 1700000002u);
    EXPECT_EQ(s.fault_bits & pr::fault_bits::kTimeUnsynced, 0u);
    // a time before 2020 is out of range
    EXPECT_EQ(u.write(pr::kRegBcTimeS, {0, 5}).exception, kMbIllegalDataValue);

    // clear_counters zeroes the bus figures seen through live state
    EXPECT_EQ(u.write1(pr::kRegUnitCommand, pr::unit_command::kClearCounters).exception, 0);
    s = u.live();
    EXPECT_EQ(s.bus_frames, 1u);  // just this read
    EXPECT_EQ(s.bus_exceptions, 0u);
}

TEST(ModbusBank, DoseCommandRunsJournalsAndNeverDosesTwice) {
    Unit u(33);
    u.tick(80);
    const uint32_t finished0 = u.app().dose().finished_doses();
    const Reply w = u.command(4711, 20.0);
    ASSERT_TRUE(w.answered);
    ASSERT_EQ(w.exception, 0);
    pr::DoseResult res = u.result();
    EXPECT_EQ(res.dose_id, 4711u);
    EXPECT_EQ(res.result, pr::start_result::kAccepted);
    EXPECT_TRUE(u.app().dose().busy());
    u.tick(30);
    pr::LiveState s = u.live();
    EXPECT_EQ(s.mode, pr::unit_mode::kDosing);
    EXPECT_EQ(s.dose_id, 4711u);
    EXPECT_EQ(s.dose_status, pr::dose_status::kRunning);
    EXPECT_EQ(s.dose_target_mg, 20000);
    EXPECT_GT(s.dose_elapsed_ds, 0u);

    // a second id while this one runs: busy
    EXPECT_EQ(u.command(4712, 5.0).exception, 0);
    EXPECT_EQ(u.result().result, pr::start_result::kBusy);

    u.run_to_idle();
    ASSERT_FALSE(u.app().dose().busy());
    s = u.live();
    EXPECT_EQ(s.mode, pr::unit_mode::kReady);
    EXPECT_EQ(s.dose_status, pr::dose_status::kDelivered);
    EXPECT_NEAR(s.dose_delivered_mg, 20000, 600);
    EXPECT_EQ(s.doses_finished, finished0 + 1);
    // the register carries 0.01 %: the delivered mass divided out, rounded to that
    EXPECT_NEAR(s.dose_progress, s.dose_delivered_mg >= 20000 ? 100.0 : s.dose_delivered_mg / 200.0, 0.005 + 1e-9);

    const pr::JournalEntry e = u.journal(0);
    EXPECT_EQ(e.dose_id, 4711u);
    EXPECT_EQ(e.sequence, s.journal_sequence);
    EXPECT_EQ(e.sequence, u.app().dose().journal().sequence);
    EXPECT_EQ(e.status, pr::dose_status::kDelivered);
    EXPECT_EQ(e.target_mg, 20000);
    EXPECT_EQ(e.delivered_mg, s.dose_delivered_mg);
    EXPECT_EQ(e.controller, pr::controller::kP);
    EXPECT_GT(e.duration_ds, 0u);
    EXPECT_EQ(u.journal(1).sequence, 0u);  // one entry only: the slot before it is empty
    const Reply st = u.read_holding(pr::kJournalStatusAddress, pr::kJournalStatusWords);
    pr::JournalStatus js;
    ASSERT_TRUE(pr::decode_journal_status(st.words.data(), st.words.size(), js));
    EXPECT_EQ(js.count, 1);
    EXPECT_EQ(js.newest_sequence, e.sequence);

    // the retry of a lost answer: same id -> duplicate, nothing doses
    const double pond = u.dispenser.plant().truth().pond_g;
    EXPECT_EQ(u.command(4711, 20.0).exception, 0);
    res = u.result();
    EXPECT_EQ(res.dose_id, 4711u);
    EXPECT_EQ(res.result, pr::start_result::kDuplicate);
    EXPECT_FALSE(u.app().dose().busy());
    u.tick(50);
    EXPECT_EQ(u.app().dose().finished_doses(), finished0 + 1);
    EXPECT_EQ(u.app().dose().journal().count, 1);
    EXPECT_EQ(u.dispenser.plant().truth().pond_g, pond);
    EXPECT_EQ(u.live().duty, 0.0);

    // over max_dose_mg (5 kg commissioned): bad target
    EXPECT_EQ(u.command(4713, 6000.0).exception, 0);
    EXPECT_EQ(u.result().result, pr::start_result::kBadTarget);
}

TEST(ModbusBank, RefusedWritesChangeNothing) {
    Unit u(34);
    u.tick(40);
    pr::DoseCommand c;
    c.dose_id = 99;
    c.target_mg = 5000;
    Words w(pr::kDoseCommandWords);
    ASSERT_TRUE(pr::encode_dose_command(c, w.data(), w.size()));
    // part of the atomic block (FC 0x10 without the key; FC 0x06 of the key alone)
    EXPECT_EQ(u.write(pr::kDoseCommandAddress, Words(w.begin(), w.begin() + 4)).exception, kMbIllegalDataAddress);
    EXPECT_EQ(u.write1(pr::kRegCmdCommit, pr::dose_commit::kStart).exception, kMbIllegalDataAddress);
    // whole block, wrong key
    Words bad = w;
    bad[6] = 0x1234;
    EXPECT_EQ(u.write(pr::kDoseCommandAddress, bad).exception, kMbIllegalDataValue);
    // id 0 and an unknown controller are out of range
    Words zero = w;
    zero[0] = zero[1] = 0;
    EXPECT_EQ(u.write(pr::kDoseCommandAddress, zero).exception, kMbIllegalDataValue);
    Words ctl = w;
    ctl[4] = 3;
    EXPECT_EQ(u.write(pr::kDoseCommandAddress, ctl).exception, kMbIllegalDataValue);
    // read-only registers and unmapped addresses
    EXPECT_EQ(u.write1(pr::kRegCfgState, 0).exception, kMbIllegalDataAddress);
    EXPECT_EQ(u.write(pr::kRegResDoseId, {0, 1}).exception, kMbIllegalDataAddress);
    EXPECT_EQ(u.write1(pr::kRegJrnCount, 0).exception, kMbIllegalDataAddress);
    EXPECT_EQ(u.write1(0x2007, 0).exception, kMbIllegalDataAddress);
    // half of a 32-bit configuration value
    EXPECT_EQ(u.write1(pr::kRegMaxDoseMg, 0).exception, kMbIllegalDataAddress);
    // a stray unit command value is not a key
    EXPECT_EQ(u.write1(pr::kRegUnitCommand, 1).exception, kMbIllegalDataValue);
    EXPECT_FALSE(u.app().dose().busy());
    EXPECT_EQ(u.app().dose().journal().count, 0);
    EXPECT_EQ(u.result().dose_id, 0u);
    EXPECT_EQ(u.config_status().state, pr::config_state::kActive);
    // write-only registers read as 0
    const Reply r = u.read_holding(pr::kDoseCommandAddress, pr::kDoseCommandWords);
    ASSERT_EQ(r.exception, 0);
    EXPECT_EQ(r.words, Words(pr::kDoseCommandWords, 0));
    // and the same command, whole, starts
    EXPECT_EQ(u.write(pr::kDoseCommandAddress, w).exception, 0);
    EXPECT_EQ(u.result().result, pr::start_result::kAccepted);
}

TEST(ModbusBank, BroadcastStopAllStopsARunningDoseSilently) {
    Unit u(35);
    u.tick(80);
    ASSERT_EQ(u.command(7, 40.0).exception, 0);
    ASSERT_EQ(u.result().result, pr::start_result::kAccepted);
    for (int i = 0; i < 600 && u.app().dose().state() != DoseState::kFill; ++i) u.tick();
    u.tick(20);
    ASSERT_EQ(u.app().dose().state(), DoseState::kFill);
    ASSERT_GT(u.app().dose().duty(), 0.0f);
    // a broadcast of anything but the broadcast blocks is ignored
    EXPECT_FALSE(u.write1(pr::kRegUnitCommand, pr::unit_command::kStop, 0).answered);
    EXPECT_TRUE(u.app().dose().busy());
    // the stop key to address 0: no reply, motor off now
    EXPECT_FALSE(u.write1(pr::kRegBcStopAll, pr::stop_all::kStop, 0).answered);
    EXPECT_FALSE(u.app().dose().busy());
    EXPECT_EQ(u.app().dose().duty(), 0.0f);
    u.tick();
    EXPECT_EQ(u.dispenser.command().motor_duty, 0.0f);
    const pr::LiveState s = u.live();
    EXPECT_EQ(s.mode, pr::unit_mode::kStopped);
    EXPECT_EQ(s.dose_status, pr::dose_status::kAborted);
    EXPECT_EQ(s.last_fault, pr::fault_code::kStopped);
    const pr::JournalEntry e = u.journal(0);
    EXPECT_EQ(e.dose_id, 7u);
    EXPECT_EQ(e.status, pr::dose_status::kAborted);
    EXPECT_EQ(e.fault, pr::fault_code::kStopped);
    // wrong stop key, unicast: refused
    EXPECT_EQ(u.write1(pr::kRegBcStopAll, 1).exception, kMbIllegalDataValue);
}

TEST(ModbusBank, UnitCommandsReleaseStopAndHopper) {
    Unit u(36);
    u.tick(80);
    // a hopper estimate needs hopper_full_mg: stage and commit it
    const Reply unit = u.read_holding(pr::kConfigUnitAddress, pr::kConfigUnitWords);
    pr::ConfigUnit cu;
    ASSERT_TRUE(pr::decode_config_unit(unit.words.data(), unit.words.size(), cu));
    cu.hopper_full_mg = 2000000;
    Words w(pr::kConfigUnitWords);
    ASSERT_TRUE(pr::encode_config_unit(cu, w.data(), w.size()));
    ASSERT_EQ(u.write(pr::kConfigUnitAddress, w).exception, 0);
    ASSERT_EQ(u.write(pr::kRegCfgCrc, {u.staged_crc_from_reads(), pr::config_command::kCommit}).exception, 0);
    EXPECT_EQ(u.write1(pr::kRegUnitCommand, pr::unit_command::kHopperRefilled).exception, 0);
    EXPECT_EQ(u.live().hopper_mg, 2000000);

    ASSERT_EQ(u.command(8, 30.0).exception, 0);
    u.tick(60);
    // release only while idle
    EXPECT_EQ(u.write1(pr::kRegUnitCommand, pr::unit_command::kRelease).exception, kMbServerBusy);
    u.run_to_idle();
    const pr::LiveState s = u.live();
    EXPECT_EQ(s.hopper_mg, 2000000 - s.dose_delivered_mg);
    EXPECT_EQ(u.write1(pr::kRegUnitCommand, pr::unit_command::kRelease).exception, 0);
    u.tick();
    EXPECT_EQ(u.app().dose().state(), DoseState::kRelease);
    u.run_to_idle();
    // unit stop of a running dose
    ASSERT_EQ(u.command(9, 30.0).exception, 0);
    u.tick(40);
    EXPECT_EQ(u.write1(pr::kRegUnitCommand, pr::unit_command::kStop).exception, 0);
    EXPECT_FALSE(u.app().dose().busy());
    EXPECT_EQ(u.journal(0).fault, pr::fault_code::kStopped);
}

TEST(ModbusBank, ConfigCommitChecksTheCrcAndAppliesWhole) {
    Unit u(37);
    u.tick(40);
    const pr::ConfigStatus st0 = u.config_status();
    EXPECT_EQ(st0.state, pr::config_state::kActive);
    EXPECT_EQ(st0.active_crc, st0.staged_crc);
    EXPECT_EQ(u.staged_crc_from_reads(), st0.active_crc);

    // the active values read back, decoded by the bridge's codec
    const Reply unit = u.read_holding(pr::kConfigUnitAddress, pr::kConfigUnitWords);
    ASSERT_EQ(unit.exception, 0);
    pr::ConfigUnit cu;
    ASSERT_TRUE(pr::decode_config_unit(unit.words.data(), unit.words.size(), cu));
    EXPECT_EQ(cu.modbus_address, kUnit);
    EXPECT_EQ(cu.pipeline, pr::pipeline::kBest);
    EXPECT_EQ(cu.max_dose_mg, std::lround(best_config().dose.max_dose_g * 1000.0));
    const Reply cal = u.read_holding(pr::kConfigCalibrationAddress, pr::kConfigCalibrationWords);
    pr::ConfigCalibration cc;
    ASSERT_TRUE(pr::decode_config_calibration(cal.words.data(), cal.words.size(), cc));
    EXPECT_EQ(cc.lin_counts_per_g, best_config().estimator.lin_counts_per_g);
    EXPECT_EQ(cc.best_p[kCdG], best_config().estimator.best_p[kCdG]);
    const Reply ctl = u.read_holding(pr::kConfigControllerAddress, pr::kConfigControllerWords);
    pr::ConfigController ccl;
    ASSERT_TRUE(pr::decode_config_controller(ctl.words.data(), ctl.words.size(), ccl));
    EXPECT_EQ(ccl.fuzzy_in_center_g[2], best_config().dose.controllers[1].fuzzy.in_center_g[2]);

    // a wrong CRC with nothing staged: refused, nothing changes
    EXPECT_EQ(
        u.write(pr::kRegCfgCrc, {static_cast<uint16_t>(st0.active_crc ^ 1), pr::config_command::kCommit}).exception,
        kMbIllegalDataValue);
    EXPECT_EQ(u.config_status().state, pr::config_state::kRejectedCrc);

    // stage a smaller max dose (1 g), out-of-range first
    cu.max_dose_mg = 1000;
    Words w(pr::kConfigUnitWords);
    ASSERT_TRUE(pr::encode_config_unit(cu, w.data(), w.size()));
    Words bad = w;
    bad[pr::kRegMaxTopups - pr::kConfigUnitAddress] = 11;
    EXPECT_EQ(u.write(pr::kConfigUnitAddress, bad).exception, kMbIllegalDataValue);
    EXPECT_EQ(u.write(pr::kConfigUnitAddress, w).exception, 0);
    pr::ConfigStatus st = u.config_status();
    EXPECT_EQ(st.state, pr::config_state::kStaged);
    EXPECT_NE(st.staged_crc, st0.active_crc);
    EXPECT_EQ(st.active_crc, st0.active_crc);
    const uint16_t good = u.staged_crc_from_reads();
    EXPECT_EQ(good, st.staged_crc);
    // the codec's config_crc over the decoded blocks gives the same
    {
        const Reply d = u.read_holding(pr::kConfigDoseAddress, pr::kConfigDoseWords);
        pr::ConfigDose cd;
        ASSERT_TRUE(pr::decode_config_dose(d.words.data(), d.words.size(), cd));
        uint16_t crc = 0;
        ASSERT_TRUE(pr::config_crc(cu, cd, ccl, cc, crc));
        EXPECT_EQ(crc, good);
    }

    // the commit with a wrong CRC: 03, rejected_crc, the active configuration unchanged
    EXPECT_EQ(u.write(pr::kRegCfgCrc, {static_cast<uint16_t>(good + 1), pr::config_command::kCommit}).exception,
              kMbIllegalDataValue);
    st = u.config_status();
    EXPECT_EQ(st.state, pr::config_state::kRejectedCrc);
    EXPECT_EQ(st.active_crc, st0.active_crc);
    EXPECT_EQ(st.generation, 0u);
    EXPECT_EQ(u.app().dose().config().max_dose_g, best_config().dose.max_dose_g);
    EXPECT_EQ(u.command(1, 2.0).exception, 0);
    EXPECT_EQ(u.result().result, pr::start_result::kAccepted);  // 2 g still allowed

    // commit while a dose runs: 06, rejected_busy
    EXPECT_EQ(u.write(pr::kRegCfgCrc, {good, pr::config_command::kCommit}).exception, kMbServerBusy);
    EXPECT_EQ(u.config_status().state, pr::config_state::kRejectedBusy);
    u.run_to_idle();

    // the right CRC while idle: applied
    EXPECT_EQ(u.write(pr::kRegCfgCrc, {good, pr::config_command::kCommit}).exception, 0);
    st = u.config_status();
    EXPECT_EQ(st.state, pr::config_state::kActive);
    EXPECT_EQ(st.active_crc, good);
    EXPECT_EQ(st.generation, 1u);
    EXPECT_FLOAT_EQ(u.app().dose().config().max_dose_g, 1.0f);
    EXPECT_TRUE(u.app().ok());
    EXPECT_EQ(u.command(2, 2.0).exception, 0);
    EXPECT_EQ(u.result().result, pr::start_result::kBadTarget);

    // a set the estimator refuses (zero gain, caught at commit): rejected_value, old one kept
    const Reply cal2 = u.read_holding(pr::kConfigCalibrationAddress, pr::kConfigCalibrationWords);
    Words cw = cal2.words;
    cw[pr::kRegLinCountsPerG - pr::kConfigCalibrationAddress] = 0;
    cw[pr::kRegLinCountsPerG - pr::kConfigCalibrationAddress + 1] = 0;
    ASSERT_EQ(u.write(pr::kConfigCalibrationAddress, cw).exception, 0);
    EXPECT_EQ(u.write(pr::kRegCfgCrc, {u.staged_crc_from_reads(), pr::config_command::kCommit}).exception,
              kMbIllegalDataValue);
    st = u.config_status();
    EXPECT_EQ(st.state, pr::config_state::kRejectedValue);
    EXPECT_EQ(st.active_crc, good);
    EXPECT_TRUE(u.app().ok());
    EXPECT_EQ(u.app().estimator().config().lin_counts_per_g, best_config().estimator.lin_counts_per_g);

    // discard: the staged copy is the active one again
    EXPECT_EQ(u.write(pr::kRegCfgCrc, {0, pr::config_command::kDiscard}).exception, 0);
    st = u.config_status();
    EXPECT_EQ(st.state, pr::config_state::kActive);
    EXPECT_EQ(st.staged_crc, good);
    // the commit register pair is atomic
    EXPECT_EQ(u.write1(pr::kRegCfgCommand, pr::config_command::kCommit).exception, kMbIllegalDataAddress);
    // factory stages the firmware's defaults, the address kept
    EXPECT_EQ(u.write(pr::kRegCfgCrc, {0, pr::config_command::kFactory}).exception, 0);
    EXPECT_EQ(u.config_status().state, pr::config_state::kStaged);
    const Reply f = u.read_holding(pr::kConfigUnitAddress, pr::kConfigUnitWords);
    pr::ConfigUnit fu;
    ASSERT_TRUE(pr::decode_config_unit(f.words.data(), f.words.size(), fu));
    EXPECT_EQ(fu.modbus_address, kUnit);
    EXPECT_EQ(fu.max_dose_mg, 5000000);
}

TEST(ModbusBank, AddressChangeTakesEffectAfterTheCommitReply) {
    Unit u(38);
    u.tick(10);
    const Reply unit = u.read_holding(pr::kConfigUnitAddress, pr::kConfigUnitWords);
    Words w = unit.words;
    w[0] = 17;
    ASSERT_EQ(u.write(pr::kConfigUnitAddress, w).exception, 0);
    ASSERT_EQ(u.write(pr::kRegCfgCrc, {u.staged_crc_from_reads(), pr::config_command::kCommit}).exception, 0);
    EXPECT_EQ(u.bank.modbus_address(), 17);
    // the board reconfigures the slave once the reply has left
    ASSERT_TRUE(u.slave.configure(u.bank.modbus_address(), 115200, &u.bank));
    u.now_us += u.slave.t35_us();
    u.slave.poll(u.now_us);
    u.now_us += u.slave.t35_us();
    u.slave.poll(u.now_us);
    Bytes f{17, 0x04, 0x00, 0x00, 0x00, static_cast<uint8_t>(pr::kIdentifyWords)};
    const Bytes r = u.transact(with_crc(f));
    ASSERT_GE(r.size(), 5u);
    EXPECT_EQ(r[0], 17);
    EXPECT_EQ(r[1], 0x04);
    EXPECT_EQ(((r[3 + 2 * pr::kRegIdUnitId] << 8) | r[4 + 2 * pr::kRegIdUnitId]), 17);
}

TEST(ModbusBank, EnterUpdateIsRefusedDuringADoseAndTheTransferIsTheBootloaders) {
    Unit u(36);
    u.tick(80);
    Reply st = u.read_holding(pr::kRegUpsMode, 2);
    ASSERT_EQ(st.exception, 0);
    EXPECT_EQ(st.words[0], pr::update_mode::kApplication);
    // the image is written in place by the bootloader: the application takes no block
    EXPECT_EQ(u.write(pr::kRegUpbImageBytes, {0, 4000, 0, 1, 0, 1, pr::update_begin_key::kBegin}).exception,
              kMbIllegalDataAddress);
    EXPECT_EQ(u.read_holding(pr::kRegUpsStatus, 1).words.at(0), pr::update_status::kNotInUpdateMode);

    ASSERT_EQ(u.command(11, 40.0).exception, 0);
    ASSERT_EQ(u.result().result, pr::start_result::kAccepted);
    u.tick(30);
    ASSERT_TRUE(u.app().dose().busy());
    EXPECT_EQ(u.write1(pr::kRegUpcCommand, pr::update_command::kEnterUpdate).exception, kMbServerBusy);
    EXPECT_EQ(u.read_holding(pr::kRegUpsStatus, 1).words.at(0), pr::update_status::kDoseRunning);
    EXPECT_FALSE(u.bank.take_update_request());
    EXPECT_TRUE(u.app().dose().busy());  // the dose goes on

    u.run_to_idle();
    ASSERT_FALSE(u.app().dose().busy());
    EXPECT_EQ(u.write1(pr::kRegUpcCommand, pr::update_command::kEnterUpdate).exception, 0);
    EXPECT_EQ(u.read_holding(pr::kRegUpsStatus, 1).words.at(0), pr::update_status::kOk);
    EXPECT_TRUE(u.bank.take_update_request());
    EXPECT_FALSE(u.bank.take_update_request());  // once
}
