// The dispenser's hardware interface: declared once, implemented by the STM32F103 board, its
// QEMU variant (pil) and the host simulation, one of which is linked into each image.
#pragma once
#include <stdint.h>

#include "feeder/board/flash_journal.hpp"
#include "feeder/sample.hpp"

// Free functions, not a virtual class: one board per image, chosen at link time, so the calls
// cost nothing and the compiler sees every register access of the real board.
//
// Timing contract (Firmware::poll relies on it):
//   - take_tick() turns true once per control period (100 ms), set by a timer interrupt; a
//     period missed because the loop was late is counted by missed_ticks(), not queued.
//   - bus bytes are received by an interrupt into a ring; bus_receive() hands them out in
//     order with the time each arrived (the RTU slave needs it for the t1.5/t3.5 gaps).
//   - bus_send() turns the RS-485 driver on and queues the frame; bus_sent() reports, once,
//     that the last stop bit left the wire and the driver is off again.
namespace feeder::hal {

enum class ResetCause : uint8_t { kPowerOn = 0, kPin = 1, kWatchdog = 2, kSoftware = 3, kBrownOut = 4, kUnknown = 5 };

// Clocks, pins and peripherals; outputs come up safe (motor off, tray closed). The tick timer
// runs from here on. The reason for this reset is returned (and cleared in the hardware).
ResetCause init();

uint32_t now_us();        // free-running, wraps after 71 minutes
bool take_tick();         // a control period began (clears the flag)
uint32_t missed_ticks();  // periods that passed while the previous one was still set
void idle();              // sleep until the next interrupt (WFI)

// One control tick of sensor data. Load cell: the newest HX711 conversion (load_new false when
// none arrived since the last call); IMU: one burst read; encoder: the free-running count.
SensorSample read_sensors();
void drive(const ActuatorCommand& cmd);  // belt motor PWM duty, tray servo position
void safe_outputs();                     // motor off, tray closed: before a halt or a reset

// The RS-485 line (Modbus RTU slave).
void bus_open(uint32_t baud);
bool bus_receive(uint8_t* byte, uint32_t* at_us);
bool bus_send(const uint8_t* data, uint16_t n);  // false while a frame is still going out
bool bus_sent();

// The application hands the unit to the bootloader's update mode (upc_command enter_update):
// the request and the unit's address in the RAM words the bootloader reads at reset
// (feeder/boot/mailbox.hpp), then a system reset; never returns on the chip. Boards without a
// bootloader (the host) keep Firmware's weak default, which does nothing.
void enter_bootloader(uint8_t unit_address);

void watchdog_start();  // independent watchdog, about 0.5 s
void watchdog_kick();

// The flash journal's pages: the top 16 KB of the F103C8's 64 KB, everything the 48 KB image
// budget leaves. Every save of the dose journal (a 520 B record) opens a page and erases the
// oldest, so the page count sets the wear: 16 pages x 10k erase cycles = 160k saves, some
// 50k doses of two or three saves each.
constexpr uint16_t kStoragePages = 16;
board::FlashDevice& storage();  // the pages of the flash journal (kStoragePages)
uint32_t unique_id();           // the 96-bit device id folded to 32 bits
// The Modbus address set by hand on the board (DIP switches), 0 = none: a unit without a
// configuration answers there instead of on 247, so blank units can share a line. The boards
// without switches keep Firmware's weak default (0); the host board sets it per unit.
uint8_t address_switches();

// Cost of a stretch of code: CPU cycles on the chip (DWT), instructions under QEMU (-icount).
uint32_t cycles();

// What the firmware reports about itself after each tick (the PIL host collects it; the real
// board keeps nothing of it).
struct TickReport {
    uint32_t tick = 0;
    uint32_t tick_cycles = 0;  // cycles() across app.tick() + bank.tick()
    uint32_t stack_used_bytes = 0;
    uint8_t dose_state = 0;
    uint8_t pipeline = 0;
    uint8_t controller = 0;
    float mass_g = 0.0f;   // the estimate, for the host's trace
    uint32_t dose_id = 0;  // the running (or last) dose
};
void report(const TickReport& r);
// Once after Firmware::boot(): whether a configuration came from flash, the journal's mount
// status (FlashJournal::Status). The PIL host waits for it; the real board ignores it.
void booted(bool configured, uint8_t mount_status);

// Stack high-water mark: bytes of the stack region no longer holding the fill pattern the
// reset handler wrote (0 where the board cannot tell).
uint32_t stack_used_bytes();

}  // namespace feeder::hal
