// The bootloader's Modbus register bank: identify, update_status and the update blocks, over an Updater.
#pragma once
#include <stdint.h>

#include "feeder/boot/update.hpp"
#include "feeder/modbus_rtu.hpp"

namespace feeder::boot {

// What the bootloader reports in identify (id_fw_* are the bootloader's own version, so a
// gateway that verifies an update from identify cannot mistake update mode for the new image).
struct BootIdentity {
    uint8_t unit_id = 247;
    uint32_t serial = 0;
    uint8_t fw_major = 0, fw_minor = 0, fw_patch = 0, hw_revision = 0;
};

// Everything else of the register map answers exception 02: no dose can reach a unit in update
// mode. Writes are checked against the generated table first (ranges, keys, whole atomic
// blocks), then handed to the Updater; its status is kept for ups_status.
class BootRegisters final : public RegisterBank {
public:
    BootRegisters(Updater& u, const BootIdentity& id, AppCheck app) : u_(u), id_(id), app_(app) {}

    uint8_t read_input(uint16_t addr, uint16_t count, uint16_t* out) override;
    uint8_t read_holding(uint16_t addr, uint16_t count, uint16_t* out) override;
    uint8_t write_holding(uint16_t addr, uint16_t count, const uint16_t* values, bool broadcast) override;

    // run_application was written: reset once its reply has gone out.
    bool reset_requested() const { return reset_; }
    Status status() const { return status_; }

private:
    uint8_t result(Status s);

    Updater& u_;
    BootIdentity id_;
    AppCheck app_;
    Status status_ = Status::kOk;
    bool reset_ = false;
};

}  // namespace feeder::boot
