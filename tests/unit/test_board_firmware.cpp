// The configuration as the chip keeps it: commissioned config -> register image -> flash journal record -> a fresh unit, which must dose as the original does.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <vector>

#include "feeder/board/firmware.hpp"
#include "feeder/board/ram_flash.hpp"
#include "feeder/modbus_bank.hpp"
#include "feeder/proto/codec.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/sim/dose_bench.hpp"
#include "feeder/sim/sim_dispenser.hpp"
#include "sil_support.hpp"

namespace {

using namespace feeder;

const AppConfig& paper_config() {
    static const AppConfig c = [] {
        sim::CommissionOptions o;
        o.seed = 5;
        return sim::commission_by_harness(test::lab(), Pipeline::kPaper, o, nullptr);
    }();
    return c;
}

// What a unit booting from the journal ends up running: the image of `cfg`, adopted by a unit
// that started from factory defaults (Firmware::boot's path, without the hardware).
AppConfig through_the_image(const AppConfig& cfg) {
    DispenserApp src;
    EXPECT_TRUE(src.configure(cfg, nullptr));
    UnitIdentity id;
    id.unit_id = 7;
    DispenserRegisters src_bank(src, id);
    static board::RamFlash<4> flash;
    flash = board::RamFlash<4>();
    board::FlashJournal j;
    EXPECT_EQ(j.mount(flash), board::FlashJournal::Status::kOk);
    board::JournalConfigStore store(j);
    EXPECT_TRUE(store.save(src_bank.active_image(), DispenserRegisters::kConfigWords, 3));
    board::FlashJournal j2;
    EXPECT_EQ(j2.mount(flash), board::FlashJournal::Status::kOk);
    board::ConfigRecord back;
    // the header and the image, written from the bank's words as they are (no spare word)
    EXPECT_EQ(j2.read(board::RecordType::kConfiguration, &back, sizeof back),
              static_cast<int32_t>(8 + 2 * DispenserRegisters::kConfigWords));
    EXPECT_EQ(back.schema_hash, proto::kSchemaHash);

    DispenserApp dst;
    EXPECT_FALSE(dst.configure(AppConfig{}, nullptr)) << "factory defaults are not a calibration";
    UnitIdentity id2;  // address 247 until the image says otherwise
    DispenserRegisters dst_bank(dst, id2);
    EXPECT_TRUE(dst_bank.adopt_active(back.words, back.generation));
    EXPECT_TRUE(dst.ok());
    EXPECT_EQ(dst_bank.modbus_address(), 7);
    EXPECT_EQ(dst_bank.config_generation(), 3u);
    EXPECT_EQ(0, std::memcmp(dst_bank.active_image(), src_bank.active_image(), DispenserRegisters::kConfigWords * 2));
    AppConfig out;
    out.estimator = dst.estimator().config();
    out.pipeline = dst.estimator().pipeline();
    out.dose = dst.dose().config();
    return out;
}

// One dose of target_g on the plant with `cfg`; the plant's true delivered mass.
double dose_on_plant(const AppConfig& cfg, double target_g, DoseStatus* status) {
    sim::PlantOptions po;
    po.seed = 4242;
    sim::SimDispenser unit(test::lab(), po, cfg);
    for (int i = 0; i < 50; ++i) unit.tick();
    const auto& t0 = unit.plant().truth();
    const double start = t0.tray_g + t0.pond_g;
    DoseCommand c;
    c.dose_id = 1;
    c.target_mg = static_cast<int32_t>(target_g * 1000);
    c.controller = ControllerKind::kFuzzy;
    EXPECT_EQ(unit.app().start_dose(c), StartResult::kAccepted);
    for (int i = 0; i < 1200 && unit.app().dose().busy(); ++i) unit.tick();
    EXPECT_FALSE(unit.app().dose().busy());
    *status = static_cast<DoseStatus>(unit.app().dose().last_result()->status);
    const auto& t1 = unit.plant().truth();
    return t1.tray_g + t1.pond_g - start;
}

class ConfigThroughFlash : public ::testing::TestWithParam<Pipeline> {};

TEST_P(ConfigThroughFlash, DosesAsTheCommissionedConfig) {
    const AppConfig& cfg = GetParam() == Pipeline::kBest ? test::best_config() : paper_config();
    const AppConfig img = through_the_image(cfg);
    // the paper pipeline doses above its reference offset only (about 14 g on this rig)
    const double target_g = GetParam() == Pipeline::kBest ? 12.0 : 30.0;
    DoseStatus st_direct{}, st_image{};
    const double direct_g = dose_on_plant(cfg, target_g, &st_direct);
    const double image_g = dose_on_plant(img, target_g, &st_image);
    EXPECT_EQ(st_direct, DoseStatus::kDelivered);
    EXPECT_EQ(st_image, DoseStatus::kDelivered);
    // (the paper's fixed offset and Fuzzy-P sets are made for its larger doses: the best
    // pipeline is the one held to the dose accuracy here)
    if (GetParam() == Pipeline::kBest) {
        EXPECT_NEAR(direct_g, target_g, 1.0);
    }
    EXPECT_GT(direct_g, 1.0);
    EXPECT_NEAR(image_g, direct_g, 0.05) << "the image carries everything the dose depends on";
}

INSTANTIATE_TEST_SUITE_P(Pipelines, ConfigThroughFlash, ::testing::Values(Pipeline::kBest, Pipeline::kPaper),
                         [](const auto& i) { return i.param == Pipeline::kBest ? "best" : "paper"; });

TEST(PaperPipeline, RefusesATargetItsOffsetWouldSwallow) {
    const AppConfig& cfg = paper_config();
    ASSERT_GT(cfg.dose.reference_offset_g, 1.0f);
    DispenserApp app;
    ASSERT_TRUE(app.configure(cfg, nullptr));
    app.boot();
    DoseCommand c;
    c.dose_id = 9;
    c.controller = ControllerKind::kP;
    c.target_mg = static_cast<int32_t>(cfg.dose.reference_offset_g * 1000.0f);  // "delivered" 0 g before the fix
    EXPECT_EQ(app.start_dose(c), StartResult::kBadTarget);
    // each controller has its own offset: Fuzzy-P's slower approach overshoots less, so the
    // same target is one it can dose
    ASSERT_LT(cfg.dose.reference_offset_fuzzy_g, cfg.dose.reference_offset_g - 1.0f);
    c.controller = ControllerKind::kFuzzy;
    EXPECT_EQ(app.start_dose(c), StartResult::kAccepted);
    app.stop_all();
    c.dose_id = 10;
    c.controller = ControllerKind::kP;
    c.target_mg += 5000;
    EXPECT_EQ(app.start_dose(c), StartResult::kAccepted);
}

}  // namespace

namespace {

// A store whose flash is gone: every save fails.
class FailingStore final : public ConfigStore {
public:
    bool save(const uint16_t*, uint16_t, uint32_t) override { return false; }
};

// Copies the staged blocks of `from` into `to` as a master would write them.
void stage_all(DispenserRegisters& from, DispenserRegisters& to) {
    for (uint8_t b : {proto::kBlockConfigUnit, proto::kBlockConfigDose, proto::kBlockConfigController,
                      proto::kBlockConfigCalibration}) {
        const proto::BlockInfo& bi = proto::kBlocks[b];
        std::vector<uint16_t> w(bi.words);
        ASSERT_EQ(from.read_holding(bi.first, bi.words, w.data()), 0);
        ASSERT_EQ(to.write_holding(bi.first, bi.words, w.data(), false), 0) << "block " << int(b);
    }
}

TEST(ConfigCommit, AFailedFlashWriteLeavesAnUnconfiguredUnitUnconfigured) {
    DispenserApp src;
    ASSERT_TRUE(src.configure(test::best_config(), nullptr));
    UnitIdentity id;
    id.unit_id = 3;
    DispenserRegisters src_bank(src, id);

    DispenserApp dst;
    EXPECT_FALSE(dst.configure(AppConfig{}, nullptr));
    DispenserRegisters dst_bank(dst, id);
    FailingStore store;
    dst_bank.attach_config_store(&store);
    stage_all(src_bank, dst_bank);
    uint16_t st[proto::kConfigStatusWords];
    ASSERT_EQ(dst_bank.read_holding(proto::kConfigStatusAddress, proto::kConfigStatusWords, st), 0);
    proto::ConfigStatus cs;
    ASSERT_TRUE(proto::decode_config_status(st, proto::kConfigStatusWords, cs));
    const uint16_t cmd[2] = {cs.staged_crc, proto::config_command::kCommit};
    EXPECT_EQ(dst_bank.write_holding(proto::kRegCfgCrc, 2, cmd, false), kMbServerDeviceFailure);
    EXPECT_EQ(dst_bank.config_state(), proto::config_state::kFlashError);
    EXPECT_FALSE(dst.ok()) << "a configuration that is not in flash must not run";
    EXPECT_EQ(dst_bank.config_generation(), 0u);
}

TEST(ConfigCommit, ABadImageFromFlashIsNotAdopted) {
    DispenserApp src;
    ASSERT_TRUE(src.configure(test::best_config(), nullptr));
    UnitIdentity id;
    id.unit_id = 3;
    DispenserRegisters src_bank(src, id);
    std::vector<uint16_t> img(src_bank.active_image(), src_bank.active_image() + DispenserRegisters::kConfigWords);
    // the Modbus address is the image's first word (config_unit block, first register)
    ASSERT_EQ(img[0], 3);
    for (uint16_t bad_addr : {uint16_t{0}, uint16_t{248}}) {
        img[0] = bad_addr;
        DispenserApp dst;
        dst.configure(AppConfig{}, nullptr);
        DispenserRegisters dst_bank(dst, UnitIdentity{});
        EXPECT_FALSE(dst_bank.adopt_active(img.data(), 1)) << "address " << bad_addr;
        EXPECT_FALSE(dst.ok());
        EXPECT_EQ(dst_bank.modbus_address(), 247) << "still on the default address";
    }
}

}  // namespace
