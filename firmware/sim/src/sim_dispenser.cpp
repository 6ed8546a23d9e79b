// SimDispenser: the firmware application on the simulated plant, with tick timing, the motor lease and brownout resets.
#include "feeder/sim/sim_dispenser.hpp"

namespace feeder::sim {

SimDispenser::SimDispenser(const Scenario& s, const PlantOptions& po, const AppConfig& cfg) : plant_(s, po), cfg_(cfg) {
    power_up();
}

void SimDispenser::power_up() {
    app_ = std::make_unique<DispenserApp>();
    app_->configure(cfg_, &store_);
    app_->boot();
    cmd_ = ActuatorCommand{};
    ++boots_;
}

void SimDispenser::tick() {
    sample_ = plant_.tick(cmd_);
    const bool powered = plant_.mcu_powered();
    if (!powered) {
        powered_ = false;
        cmd_ = ActuatorCommand{};
        return;
    }
    if (!powered_) {
        powered_ = true;
        power_up();
    }
    if (hang_ > 0) {
        --hang_;
        // the motor driver's lease: a command not refreshed for two ticks is dropped, and the
        // independent watchdog resets a firmware that stopped ticking for half a second
        if (++stale_cmd_ticks_ >= 2) cmd_ = ActuatorCommand{};
        if (stale_cmd_ticks_ >= 5) {
            hang_ = 0;
            stale_cmd_ticks_ = 0;
            power_up();
        }
        return;
    }
    stale_cmd_ticks_ = 0;
    cmd_ = app_->tick(sample_);
}

}  // namespace feeder::sim
