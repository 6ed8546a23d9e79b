// SimDispenser: the firmware application (without the board main loop) on the simulated plant, with power loss.
#pragma once
#include <memory>

#include "feeder/app.hpp"
#include "feeder/sim/plant.hpp"

namespace feeder::sim {

// The journal's flash, simulated: survives the firmware's resets, not the process.
class MemoryJournalStore final : public JournalStore {
public:
    bool load(Journal& out) override {
        if (!has_) return false;
        out = j_;
        return true;
    }
    bool save(const Journal& j, int /*changed*/) override {
        j_ = j;
        has_ = true;
        ++writes_;
        return true;
    }
    uint32_t writes() const { return writes_; }

private:
    Journal j_{};
    bool has_ = false;
    uint32_t writes_ = 0;
};

// One dispenser: plant + firmware application, the board stood in for here: it samples the
// plant at the tick, runs the firmware, and applies the command during the next tick. When
// the plant's supply fails the firmware is gone (RAM lost) and a fresh one boots on return.
class SimDispenser {
public:
    SimDispenser(const Scenario& s, const PlantOptions& po, const AppConfig& cfg);
    void tick();
    Plant& plant() { return plant_; }
    DispenserApp& app() { return *app_; }
    const ActuatorCommand& command() const { return cmd_; }
    const SensorSample& last_sample() const { return sample_; }
    uint32_t boots() const { return boots_; }
    // A reset from outside (bus tests): RAM lost, the journal kept, as at a brownout.
    void power_cycle() { power_up(); }
    // A hung firmware (for the watchdog test): no ticks for `ticks` control periods.
    void hang(int ticks) { hang_ = ticks; }

private:
    void power_up();

    Plant plant_;
    AppConfig cfg_;
    MemoryJournalStore store_;
    std::unique_ptr<DispenserApp> app_;
    ActuatorCommand cmd_{};
    SensorSample sample_{};
    bool powered_ = true;
    uint32_t boots_ = 0;
    int hang_ = 0;
    int stale_cmd_ticks_ = 0;
};

}  // namespace feeder::sim
