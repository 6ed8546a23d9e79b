// feeder::hal for the host: the firmware's hardware is a HostBoard the simulation fills and reads.
#include <algorithm>
#include <stdexcept>

#include "feeder/board/hal.hpp"
#include "feeder/board/host_board.hpp"
#include "feeder/modbus_bank.hpp"

namespace feeder::board {

namespace {
HostBoard* g_board = nullptr;

HostBoard& selected() {
    if (g_board == nullptr) throw std::logic_error("feeder::hal called with no HostBoard selected");
    return *g_board;
}
}  // namespace

void select_board(HostBoard* b) { g_board = b; }

void write_factory_config(HostBoard& b, const AppConfig& cfg, uint8_t address) {
    DispenserApp app;
    if (!app.configure(cfg, nullptr)) throw std::runtime_error("the commissioned configuration is not valid");
    UnitIdentity id;
    id.unit_id = address;
    DispenserRegisters bank(app, id);
    // the very store a commit on the unit writes through: the same record, schema hash included
    FlashJournal j;
    JournalConfigStore store(j);
    if (j.mount(b.storage) != FlashJournal::Status::kOk ||
        !store.save(bank.active_image(), DispenserRegisters::kConfigWords, 1))
        throw std::runtime_error("cannot write the configuration into the flash journal");
}

HostUnit::HostUnit(uint32_t unique_id, const AppConfig& cfg, uint8_t address, uint32_t baud) : baud_(baud) {
    board_.unique_id = unique_id;
    write_factory_config(board_, cfg, address);
    power_up();
}

HostUnit::HostUnit(uint32_t unique_id, Blank blank, uint32_t baud) : baud_(baud) {
    board_.unique_id = unique_id;
    board_.address_switches = blank.switch_address;
    power_up();
}

void HostUnit::power_up() {
    select_board(&board_);
    board_.rx.clear();
    board_.tx.clear();
    board_.sent = false;
    board_.tick_pending = false;
    board_.command = ActuatorCommand{};
    fw_ = std::make_unique<Firmware>();
    fw_->boot(hal::init(), FirmwareVersion{}, baud_);
    hal::booted(fw_->configured(), static_cast<uint8_t>(fw_->mount_status()));
    ++boots_;
    select_board(nullptr);
}

ActuatorCommand HostUnit::tick(const SensorSample& s, uint32_t now_us) {
    if (!fw_) return ActuatorCommand{};
    select_board(&board_);
    board_.sample = s;
    board_.now_us = now_us;
    board_.tick_pending = true;
    fw_->poll();
    select_board(nullptr);
    return board_.command;
}

void HostUnit::receive(const uint8_t* data, size_t n, uint32_t now_us, uint32_t char_us) {
    if (!fw_) return;
    for (size_t i = 0; i < n; ++i) board_.rx.emplace_back(data[i], now_us - static_cast<uint32_t>(n - 1 - i) * char_us);
}

std::vector<uint8_t> HostUnit::poll(uint32_t now_us) {
    std::vector<uint8_t> out;
    if (!fw_) return out;
    select_board(&board_);
    board_.now_us = now_us;
    fw_->poll();
    out.swap(board_.tx);
    select_board(nullptr);
    return out;
}

}  // namespace feeder::board

namespace feeder::hal {

using board::HostBoard;

ResetCause init() { return ResetCause::kPowerOn; }
uint32_t now_us() { return board::selected().now_us; }
bool take_tick() {
    HostBoard& b = board::selected();
    const bool t = b.tick_pending;
    b.tick_pending = false;
    return t;
}
uint32_t missed_ticks() { return 0; }
void idle() {}  // the simulation's loop is the clock
SensorSample read_sensors() { return board::selected().sample; }
void drive(const ActuatorCommand& cmd) { board::selected().command = cmd; }
void safe_outputs() {
    if (HostBoard* b = board::g_board) b->command = ActuatorCommand{};
}
void bus_open(uint32_t) {}
bool bus_receive(uint8_t* byte, uint32_t* at_us) {
    HostBoard& b = board::selected();
    if (b.rx.empty()) return false;
    *byte = b.rx.front().first;
    *at_us = b.rx.front().second;
    b.rx.pop_front();
    return true;
}
bool bus_send(const uint8_t* data, uint16_t n) {
    HostBoard& b = board::selected();
    b.tx.insert(b.tx.end(), data, data + n);
    b.sent = true;  // a pty takes the frame at once
    return true;
}
bool bus_sent() {
    HostBoard& b = board::selected();
    const bool s = b.sent;
    b.sent = false;
    return s;
}
void watchdog_start() {}
void watchdog_kick() {}
board::FlashDevice& storage() { return board::selected().storage; }
uint32_t unique_id() { return board::selected().unique_id; }
uint8_t address_switches() { return board::selected().address_switches; }
uint32_t cycles() { return 0; }
uint32_t stack_used_bytes() { return 0; }
void report(const TickReport&) {}
void booted(bool, uint8_t) {}

}  // namespace feeder::hal
