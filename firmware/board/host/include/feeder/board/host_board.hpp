// The host implementation of the dispenser's hardware interface (feeder/board/hal.hpp): one
// HostBoard per simulated unit, selected before each call into its firmware.
#pragma once
#include <cstdint>
#include <deque>
#include <memory>
#include <utility>
#include <vector>

#include "feeder/board/firmware.hpp"
#include "feeder/board/ram_flash.hpp"
#include "feeder/sample.hpp"

namespace feeder::board {

// What the chip's pins and peripherals are to the firmware, as plain data the simulation fills
// and reads: the sensors of the current tick, the actuator command, the UART's bytes, the flash.
// The flash survives a reset of the firmware (a new Firmware object), as the chip's does.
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
};

// Points the hal at `b` (nullptr: none). Single-threaded, as the firmware is.
void select_board(HostBoard* b);

// Writes the commissioned configuration into the board's flash journal, as the factory would,
// so that the firmware boots configured at `address`. Throws std::runtime_error when the
// configuration is not valid.
void write_factory_config(HostBoard& b, const AppConfig& cfg, uint8_t address);

// One simulated dispenser on a line: its board and the firmware over it. power_up() replaces the
// firmware (RAM lost, flash kept).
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
    void power_up();
    void power_down() { fw_.reset(); }
    bool powered() const { return fw_ != nullptr; }
    // One control period: the sample of this tick in, the command for the next period out.
    ActuatorCommand tick(const SensorSample& s, uint32_t now_us);
    // Line bytes that arrived at `now_us` (a burst: each byte one character time earlier than
    // the next), then a pass of the main loop.
    void receive(const uint8_t* data, size_t n, uint32_t now_us, uint32_t char_us);
    // A pass of the main loop at `now_us` (the slave ends frames on its t3.5 timer); returns the
    // frame it sent, if any.
    std::vector<uint8_t> poll(uint32_t now_us);
    const Firmware& firmware() const { return *fw_; }
    const DispenserApp& app() const { return fw_->app(); }
    uint32_t boots() const { return boots_; }
    HostBoard& board() { return board_; }  // tests: the flash (power cuts), the pins

private:
    HostBoard board_;
    std::unique_ptr<Firmware> fw_;
    uint32_t boots_ = 0;
    uint32_t baud_;
};

}  // namespace feeder::board
