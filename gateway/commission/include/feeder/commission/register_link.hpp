// A UnitLink over a unit's Modbus registers (recorder, step test, configuration), whatever carries the requests.
//
// The gateway reaches the registers through the bridge's register tunnel, the simulator's bench
// through the firmware's RTU slave in the same process; both use this one implementation of the
// register map's commissioning blocks. Doses do not go through registers here: they take the
// ordinary dose path of whoever owns it (the gateway's dispatcher with its exactly-once ids).
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "feeder/commission/procedure.hpp"

namespace feeder::commission {

// One unit's registers. Both calls throw LinkError with a reason an operator can act on.
class Registers {
public:
    virtual ~Registers() = default;
    // FC 0x03 (holding) or 0x04 (input): `count` words from `address` into `out`.
    virtual void read(uint8_t function, uint16_t address, uint16_t count, uint16_t* out) = 0;
    // FC 0x10: `count` words from `address`.
    virtual void write(uint16_t address, uint16_t count, const uint16_t* words) = 0;
};

struct LinkHooks {
    std::function<double()> now_s;
    std::function<void(double)> wait_s;
    std::function<DoseOutcomeOnLink(double target_g, ControllerKind k, double timeout_s,
                                    const std::function<void()>& meanwhile)>
        dose;
};

class RegisterLink final : public UnitLink {
public:
    RegisterLink(Registers& regs, LinkHooks hooks) : regs_(regs), hooks_(std::move(hooks)) {}
    double now_s() override { return hooks_.now_s(); }
    void wait_s(double s) override { hooks_.wait_s(s); }
    float tick_hz() override { return 10.0f; }  // the firmware's control timer
    LiveView live() override;
    void start_recording() override;
    void stop_recording() override;
    void pull_samples(std::vector<RecordedSample>& out) override;
    void start_identification(const IdentProfile& p) override;
    std::string identification_state() override;
    void stop_unit() override;
    void release_tray() override;
    void hopper_refilled() override;
    std::vector<uint16_t> read_configuration(uint32_t& generation) override;
    CommitOutcome write_configuration(const std::vector<uint16_t>& image) override;
    CommitOutcome factory_reset() override;
    bool read_learned(float& after_s, uint16_t& after_n, float& after_var_s2) override;
    DoseOutcomeOnLink dose(double target_g, ControllerKind k, double timeout_s,
                           const std::function<void()>& meanwhile) override {
        return hooks_.dose(target_g, k, timeout_s, meanwhile);
    }

    uint64_t requests() const { return requests_; }
    uint64_t batches() const { return batches_; }

private:
    void command(uint16_t key);
    void rewind();
    void read(uint8_t fc, uint16_t addr, uint16_t n, uint16_t* out) {
        ++requests_;
        regs_.read(fc, addr, n, out);
    }
    void write(uint16_t addr, uint16_t n, const uint16_t* w) {
        ++requests_;
        regs_.write(addr, n, w);
    }

    Registers& regs_;
    LinkHooks hooks_;
    uint32_t next_sample_ = 0;
    uint64_t requests_ = 0, batches_ = 0;
};

}  // namespace feeder::commission
