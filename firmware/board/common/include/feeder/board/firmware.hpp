// The dispenser firmware's main loop on any board: boot from the flash journal, then the Modbus
// slave and the 10 Hz control tick, over the hardware interface of feeder/board/hal.hpp.
#pragma once
#include <stdint.h>

#include "feeder/app.hpp"
#include "feeder/board/flash_journal.hpp"
#include "feeder/board/hal.hpp"
#include "feeder/modbus_bank.hpp"
#include "feeder/modbus_rtu.hpp"

namespace feeder::board {

// The configuration as the journal keeps it: the register bank's active image and the commit
// count. Fixed layout (little-endian on both the chip and the host tools that write it).
// schema_hash ties the words to the register layout they were written under: a firmware with
// another schema starts unconfigured rather than misread them.
struct ConfigRecord {
    uint32_t schema_hash = 0;
    uint32_t generation = 0;
    // an even count (a spare word after an odd image): the record has no padding to be undefined
    uint16_t words[DispenserRegisters::kConfigWords + DispenserRegisters::kConfigWords % 2] = {};
};
static_assert(sizeof(ConfigRecord) == 8 + 2 * (DispenserRegisters::kConfigWords + DispenserRegisters::kConfigWords % 2),
              "no padding in the record");

// What the dose cycle learned dose by dose (the after-flow: DoseCycle::after_s, its count and
// variance), kept so a reset does not forget it. Tied to the configuration it was learned
// under: a record whose generation is not the active configuration's is ignored at boot, so a
// commit that gave after_s anew (DispenserRegisters::apply) starts from the configured value
// after a reset too; a commit that kept the learned value re-writes the record under its own
// generation. Written only when a value changed, after the dose ended: one 30 B record per dose
// at most, beside the dose journal's two or three 46 B entry records of the same dose.
struct LearnedRecord {
    uint32_t schema_hash = 0;
    uint32_t generation = 0;
    float after_s = 0.0f;
    float after_var_s2 = 0.0f;
    uint16_t after_n = 0;
    uint16_t reserved = 0;
};
static_assert(sizeof(LearnedRecord) == 20, "no padding in the record");

// A commit of the register bank, written to the journal before it counts.
class JournalConfigStore final : public ConfigStore {
public:
    explicit JournalConfigStore(FlashJournal& j) : j_(j) {}
    bool save(const uint16_t* image, uint16_t words, uint32_t generation) override;

private:
    FlashJournal& j_;
};

struct FirmwareVersion {
    uint8_t major = 0, minor = 1, patch = 0, hw_revision = 0;
};
// The version of the board's image: identify reports it, and the header of an image for the
// bootloader's slot carries it (firmware/arm/app_header.cpp).
constexpr FirmwareVersion kImageVersion{0, 2, 0, 0};

// Owns the application, its register bank and the RTU slave. Construct once (it is large:
// put it in .bss, not on the stack), then boot() and poll() for ever.
class Firmware {
public:
    static constexpr uint32_t kBaud = 115200;

    Firmware() = default;
    Firmware(const Firmware&) = delete;
    Firmware& operator=(const Firmware&) = delete;

    // After hal::init(): mounts the journal, counts the boot, restores the configuration and the
    // dose journal, opens the bus and starts the watchdog.
    void boot(hal::ResetCause cause, const FirmwareVersion& v = {}, uint32_t baud = kBaud);
    // One pass of the main loop; sleeps when there is nothing to do.
    void poll();

    const DispenserApp& app() const { return app_; }
    bool configured() const { return app_.ok(); }
    FlashJournal::Status mount_status() const { return mount_; }
    uint32_t max_tick_cycles() const { return max_tick_cycles_; }

private:
    void control_tick();
    void pump_bus();
    void keep_learned();  // after a tick: a new learned value or a new generation goes to flash
    DispenserRegisters& bank() { return *bank_; }

    FlashJournal journal_{};
    FlashJournalStore dose_store_{journal_};
    JournalConfigStore config_store_{journal_};
    DispenserApp app_{};
    RtuSlave slave_{};
    // The bank holds a reference to the app and is built in boot(), when the identity is known.
    alignas(DispenserRegisters) uint8_t bank_storage_[sizeof(DispenserRegisters)] = {};
    DispenserRegisters* bank_ = nullptr;  // what placement new returned (no laundering needed)
    FlashJournal::Status mount_ = FlashJournal::Status::kNotMounted;
    LearnedRecord learned_{};  // as last read or written (generation 0: none)
    // what the last write attempt was for: one attempt per finished dose or commit, so a flash
    // that refuses the write is not worn (and the tick not stalled) by a retry every tick
    uint32_t learned_seen_finished_ = 0, learned_seen_generation_ = 0;
    uint32_t ticks_ = 0;
    uint32_t max_tick_cycles_ = 0;
    uint32_t baud_ = kBaud;
};

}  // namespace feeder::board
