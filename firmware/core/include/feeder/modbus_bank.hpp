// The dispenser's Modbus register bank: the generated register map (feeder-registers.json) bound to DispenserApp.
#pragma once
#include <stdint.h>

#include "feeder/app.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/proto/config_image.hpp"
#include "feeder/proto/registers.hpp"

namespace feeder {

// What the board knows about itself at power-up; the identify block reports it.
struct UnitIdentity {
    uint8_t unit_id = 247;  // Modbus address at power-up (flash or switches), 1..247
    uint32_t serial = 0;    // STM32 unique id folded to 32 bits
    uint8_t fw_major = 0, fw_minor = 0, fw_patch = 0;
    uint8_t hw_revision = 0;
    uint16_t boot_count = 0;  // power-ups counted by the board's flash layer (0 = not counted)
};

// RegisterBank of one dispenser. Wiring (board or simulator):
//
//   app.configure(cfg, &store); app.boot();
//   DispenserRegisters bank(app, identity);      // after configure(): reads the active config
//   slave.configure(bank.modbus_address(), baud, &bank);
//   bank.attach_link(&slave);                     // bus counters in live state (optional)
//   every control tick:  app.tick(sample); bank.tick();
//   main loop:           feed bytes, slave.poll(now), send take_response(), on TC on_tx_complete();
//                        then if (bank.modbus_address() != slave.unit_address())
//                        slave.configure(bank.modbus_address(), baud, &bank)  // after the reply
//
// The bank holds references, no copies of the app: when the app object is replaced (a power
// cycle of the simulator), build a new bank too, as the MCU's RAM would be lost.
//
// RAM: the staged and the active configuration image (2 x 166 words = 664 B) and about 60 B
// of state: 736 B on the Cortex-M3 (the unit test checks sizeof <= 800). The active image stands in for
// the flash page that the board layer will hold (memory-mapped, so it then costs no RAM).
// Stack: a commit builds one AppConfig (704 B) in the Modbus handler; the deepest path (commit)
// is about 1.5 KB (-fstack-usage, arm MinSizeRel); the PIL run measures the whole image's
// high-water mark at about 2 KB of the 3 KB stack.
// Where a committed configuration image is kept (the board's flash journal). save() returns
// false when the write failed; the commit then rolls back and reports flash_error.
class ConfigStore {
public:
    virtual bool save(const uint16_t* image, uint16_t words, uint32_t generation) = 0;

protected:
    ~ConfigStore() = default;
};

class DispenserRegisters final : public RegisterBank {
public:
    static constexpr uint16_t kConfigWords = proto::kConfigImageWords;  // staged blocks' registers, in address order

    DispenserRegisters(DispenserApp& app, const UnitIdentity& id);

    // Boot from flash: the image read back from the ConfigStore becomes the active (and staged)
    // copy, unit-only fields included. Returns false, changing nothing, when the app does not
    // take it (a corrupt or outdated record: the unit then reports not_configured).
    bool adopt_active(const uint16_t* image, uint32_t generation);
    // Commits go to this store first; nullptr (default) keeps them in RAM only.
    void attach_config_store(ConfigStore* store) { store_ = store; }
    // The RTU slave whose counters live state reports; nullptr (default) reads them as 0.
    void attach_link(const RtuSlave* link) { link_ = link; }
    // Once per control tick after app.tick(): the hopper estimate follows finished doses.
    void tick();

    uint8_t read_input(uint16_t addr, uint16_t count, uint16_t* out) override;
    uint8_t read_holding(uint16_t addr, uint16_t count, uint16_t* out) override;
    uint8_t write_holding(uint16_t addr, uint16_t count, const uint16_t* values, bool broadcast) override;

    // Address of the active configuration: the one the unit answers on after a commit.
    uint8_t modbus_address() const;
    bool time_synced() const { return synced_; }
    // enter_update was accepted (answers once): the board resets into the bootloader once the
    // reply went out.
    bool take_update_request() {
        const bool r = update_requested_;
        update_requested_ = false;
        return r;
    }
    uint32_t time_s() const;  // synced Unix time, 0 when never synced
    uint16_t config_state() const { return cfg_state_; }
    uint32_t config_generation() const { return cfg_generation_; }
    const uint16_t* active_image() const { return active_; }  // kConfigWords, for a flash layer

private:
    uint8_t read(uint8_t table, uint16_t addr, uint16_t count, uint16_t* out);  // moves the batch cursor
    void fill(uint8_t block, uint16_t* w) const;
    void fill_live(uint16_t* w) const;
    void fill_journal_entry(uint16_t* w) const;
    void fill_batch(uint16_t* w) const;
    uint8_t commit(uint16_t crc);
    uint8_t commit_factory(uint16_t crc);
    bool apply(const uint16_t* img);
    uint32_t start_time_s() const { return synced_ ? time_s() : app_.uptime_s(); }
    int32_t hopper_mg() const;

    DispenserApp& app_;
    const RtuSlave* link_ = nullptr;
    ConfigStore* store_ = nullptr;
    uint32_t serial_;
    uint32_t time_offset_s_ = 0;   // synced time = uptime + offset
    uint32_t cfg_generation_ = 0;  // kept with the image by the ConfigStore
    uint32_t smp_select_ = 0;
    uint32_t res_dose_id_ = 0;
    uint32_t base_frames_ = 0, base_crc_ = 0, base_exceptions_ = 0;  // clear_counters baseline
    uint32_t seen_finished_ = 0;
    int32_t hopper_base_mg_ = -1;        // at the last refill minus finished doses since; -1 unknown
    int32_t hopper_dose_offset_mg_ = 0;  // delivered by the running dose before the refill
    uint16_t boot_count_;
    uint16_t active_crc_ = 0;
    uint16_t cfg_state_ = proto::config_state::kActive;
    uint16_t jrn_select_ = 0;
    uint8_t res_result_ = 0;
    uint8_t ids_result_ = 0;   // answer to the last 'ID' command (start_result)
    uint16_t upd_status_ = 0;  // ups_status: the last update request's outcome (update_status)
    bool update_requested_ = false;
    uint8_t fw_[3];
    uint8_t hw_revision_;
    bool synced_ = false;
    bool factory_staged_ = false;  // the staged image is the factory's (config_command factory)
    uint16_t staged_[kConfigWords];
    uint16_t active_[kConfigWords];
};

}  // namespace feeder
