// The host implementation of the dispenser's hardware interface (feeder/board/hal.hpp): one
// HostBoard per simulated unit, selected before each call into its firmware.
#pragma once
#include <cstdint>
#include <deque>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "feeder/board/firmware.hpp"
#include "feeder/board/ram_flash.hpp"
#include "feeder/boot/boot_registers.hpp"
#include "feeder/boot/mailbox.hpp"
#include "feeder/boot/update.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/sample.hpp"

namespace feeder::board {

// What the chip's pins and peripherals are to the firmware, as plain data the simulation fills
// and reads: the sensors of the current tick, the actuator command, the UART's bytes, the flash.
// The flash survives a reset of the firmware (a new Firmware object), as the chip's does.
// The chip's program flash below the journal (pages 0..47: the bootloader's pages, the update
// record, the application slot), the flash the bootloader library writes. Optionally kept in a
// file (one per unit): every erase and half-word program is written through at once, so a unit
// killed in the middle of a transfer comes back with what the chip would have kept.
class ProgramFlash final : public FlashDevice {
public:
    static constexpr uint32_t kBytes = boot::kDevicePages * kPageBytes;
    ProgramFlash();
    ~ProgramFlash();
    ProgramFlash(const ProgramFlash&) = delete;
    ProgramFlash& operator=(const ProgramFlash&) = delete;

    uint16_t page_count() const override { return boot::kDevicePages; }
    bool erase_page(uint16_t page) override;
    bool program_halfword(uint32_t addr, uint16_t value) override;
    void read(uint32_t addr, void* buf, uint32_t n_bytes) const override;

    // Keeps the flash in `path`: an existing file of kBytes is loaded (returns true), else the
    // current content is written there (returns false). Throws std::runtime_error when the file
    // cannot be opened or has another size.
    bool attach_file(const std::string& path);
    // The factory's programming of a whole image into the slot (not through the update path).
    void install(const std::vector<uint8_t>& image);
    uint32_t erases() const { return erases_; }
    uint32_t programs() const { return programs_; }

private:
    void write_through(uint32_t addr, uint32_t n);
    std::vector<uint8_t> mem_;
    int fd_ = -1;
    uint32_t erases_ = 0, programs_ = 0;
};

// An application image for the host board's slot: a valid header (version `v`, the generated
// schema hash unless `schema_hash` says another) and `body_bytes` of pseudo-random body from
// `seed`. The host cannot execute an ARM image, so any body with a valid header stands for one.
std::vector<uint8_t> make_host_image(const FirmwareVersion& v, uint32_t body_bytes, uint32_t seed = 1,
                                     uint32_t schema_hash = 0);

struct HostBoard {
    static constexpr uint16_t kStoragePages = hal::kStoragePages;  // as on the chip

    SensorSample sample{};      // what read_sensors() returns this tick
    ActuatorCommand command{};  // the last drive()
    bool tick_pending = false;  // set by the simulation at each control period
    uint32_t now_us = 0;        // the simulation's clock
    uint32_t unique_id = 0;
    uint8_t address_switches = 0;                 // hal::address_switches(): a blank unit's address (0 = 247)
    std::deque<std::pair<uint8_t, uint32_t>> rx;  // bytes from the line, with arrival times
    std::vector<uint8_t> tx;                      // the frame the firmware sent (taken by the simulation)
    bool sent = false;
    RamFlash<kStoragePages> storage;
    ProgramFlash program;  // bootloader, update record, application slot
    // The RAM words the application leaves the bootloader (feeder/boot/mailbox.hpp): a reset
    // keeps them, a power cut loses them.
    boot::BootMailbox mailbox{};
    bool reset_requested = false;  // hal::enter_bootloader asked for a system reset
};

// Points the hal at `b` (nullptr: none). Single-threaded, as the firmware is.
void select_board(HostBoard* b);

// Writes the commissioned configuration into the board's flash journal, as the factory would,
// so that the firmware boots configured at `address`. Throws std::runtime_error when the
// configuration is not valid.
void write_factory_config(HostBoard& b, const AppConfig& cfg, uint8_t address);

// The bootloader's update mode on the host: the same Updater, register bank and RTU slave as
// feeder-boot (firmware/boot/arm/boot_main.cpp), over the board's program flash.
struct HostBootloader {
    HostBootloader(FlashDevice& program, uint8_t asked_at, uint32_t serial, boot::AppCheck app, uint32_t baud);
    boot::Updater updater;
    boot::BootIdentity id;
    boot::BootRegisters bank;
    RtuSlave slave;
};

// One simulated dispenser on a line: its board and what runs on it. power_up() is a reset (RAM
// lost, flash kept): the boot decision of firmware/boot over the board's program flash starts
// the firmware (identify reports the installed image header's version) or the bootloader's
// update mode. A unit made without an image gets one at kImageVersion, as from the factory.
class HostUnit {
public:
    HostUnit(uint32_t unique_id, const AppConfig& cfg, uint8_t address, uint32_t baud = Firmware::kBaud);
    // A unit as it leaves the factory: an empty flash journal (no configuration), answering on
    // the address its switches set (0: the default 247).
    struct Blank {
        uint8_t switch_address = 0;
    };
    HostUnit(uint32_t unique_id, Blank blank, uint32_t baud = Firmware::kBaud);
    HostUnit(const HostUnit&) = delete;  // the firmware's journal points into board_
    HostUnit& operator=(const HostUnit&) = delete;
    // Keeps the board's program flash in `path` (ProgramFlash::attach_file), then a reset: true
    // when the file held a flash already (the unit comes back as it was left).
    bool attach_program_file(const std::string& path);
    void power_up();
    void power_down();  // the supply gone: RAM (and the mailbox) lost
    bool powered() const { return powered_; }
    bool in_application() const { return fw_ != nullptr; }  // powered, and the firmware runs
    bool in_update_mode() const { return boot_ != nullptr; }
    // The header of the image that runs (valid only while in_application()).
    const boot::AppHeader& running_image() const { return image_; }
    // One control period: the sample of this tick in, the command for the next period out.
    ActuatorCommand tick(const SensorSample& s, uint32_t now_us);
    // Line bytes that arrived at `now_us` (a burst: each byte one character time earlier than
    // the next), then a pass of the main loop.
    void receive(const uint8_t* data, size_t n, uint32_t now_us, uint32_t char_us);
    // A pass of the main loop at `now_us` (the slave ends frames on its t3.5 timer); returns the
    // frame it sent, if any.
    std::vector<uint8_t> poll(uint32_t now_us);
    const Firmware& firmware() const { return *fw_; }  // in_application() only
    const DispenserApp& app() const { return fw_->app(); }
    uint32_t boots() const { return boots_; }
    HostBoard& board() { return board_; }  // tests: the flash (power cuts), the pins

private:
    void reset_if_requested();
    HostBoard board_;
    std::unique_ptr<Firmware> fw_;
    std::unique_ptr<HostBootloader> boot_;
    boot::AppHeader image_{};
    bool powered_ = false;
    uint32_t boots_ = 0;
    uint32_t baud_;
};

}  // namespace feeder::board
