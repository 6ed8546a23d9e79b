// RegisterLink reads the unit's active configuration back even after a refused commit left another image staged.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "feeder/commission/register_link.hpp"
#include "feeder/proto/config_image.hpp"
#include "feeder/proto/registers.hpp"

namespace feeder::commission {
namespace {

namespace p = feeder::proto;

// The configuration blocks of a unit as DispenserRegisters keeps them: an active and a staged
// image, the blocks reading the staged one, a discard copying the active one over it.
class ConfigUnit final : public Registers {
public:
    ConfigUnit() : active(p::kConfigImageWords), staged(p::kConfigImageWords) {
        for (uint16_t i = 0; i < p::kConfigImageWords; ++i) active[i] = staged[i] = static_cast<uint16_t>(i * 7 + 1);
    }
    void read(uint8_t, uint16_t address, uint16_t count, uint16_t* out) override {
        const p::BlockInfo& cs = p::kBlocks[p::kBlockConfigStatus];
        for (uint16_t i = 0; i < count; ++i) out[i] = 0;
        if (address == cs.first) {
            out[p::kRegCfgState - cs.first] = state;
            out[p::kRegCfgActiveCrc - cs.first] = p::crc16_modbus(active.data(), p::kConfigImageWords);
            return;
        }
        for (uint16_t i = 0; i < count; ++i) out[i] = staged[p::config_image_word(static_cast<uint16_t>(address + i))];
    }
    void write(uint16_t address, uint16_t count, const uint16_t* words) override {
        if (address == p::kRegCfgCrc && count == 2 && words[1] == p::config_command::kDiscard) {
            staged = active;
            state = p::config_state::kActive;
            ++discards;
        }
    }
    std::vector<uint16_t> active, staged;
    uint16_t state = p::config_state::kActive;
    int discards = 0;
};

LinkHooks hooks() {
    LinkHooks h;
    h.now_s = [] { return 0.0; };
    h.wait_s = [](double) {};
    return h;
}

TEST(RegisterLinkConfig, ReadsTheActiveImage) {
    ConfigUnit unit;
    RegisterLink link(unit, hooks());
    uint32_t gen = 0;
    EXPECT_EQ(link.read_configuration(gen), unit.active);
    EXPECT_EQ(unit.discards, 0);
}

TEST(RegisterLinkConfig, AfterARefusedCommitTheStagedImageIsDiscardedFirst) {
    for (uint16_t refused : {p::config_state::kRejectedValue, p::config_state::kRejectedCrc,
                             p::config_state::kRejectedBusy, p::config_state::kStaged}) {
        ConfigUnit unit;
        unit.staged[3] ^= 0xFFFF;  // what the refused commit (a rollback to a blank image) left staged
        unit.state = refused;
        RegisterLink link(unit, hooks());
        uint32_t gen = 0;
        EXPECT_EQ(link.read_configuration(gen), unit.active) << "cfg_state " << refused;
        EXPECT_EQ(unit.discards, 1) << "cfg_state " << refused;
    }
}

}  // namespace
}  // namespace feeder::commission
