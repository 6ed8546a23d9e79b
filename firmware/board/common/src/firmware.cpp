// Main loop of the dispenser firmware: flash-journal boot, Modbus slave, control tick, watchdog.
#include "feeder/board/firmware.hpp"

#include <stddef.h>

#include <new>

#include "feeder/proto/registers.hpp"

// The two calls only the PIL board has a use for: weak no-ops that a board may replace.
namespace feeder::hal {
__attribute__((weak)) void booted(bool, uint8_t) {}
__attribute__((weak)) void report(const TickReport&) {}
__attribute__((weak)) uint8_t address_switches() { return 0; }
}  // namespace feeder::hal

namespace feeder::board {

// The record is its header and the image, written from where the bank keeps the image: no
// 340 B buffer to assemble it (RAM is the scarce thing on the F103C8).
bool JournalConfigStore::save(const uint16_t* image, uint16_t words, uint32_t generation) {
    if (words != DispenserRegisters::kConfigWords) return false;
    const uint32_t head[2] = {proto::kSchemaHash, generation};
    static_assert(sizeof head == offsetof(ConfigRecord, words), "the record's header, as ConfigRecord lays it out");
    return j_.write(static_cast<uint8_t>(RecordType::kConfiguration), head, static_cast<uint16_t>(sizeof head), image,
                    static_cast<uint16_t>(words * sizeof(uint16_t))) == FlashJournal::Status::kOk;
}

void Firmware::boot(hal::ResetCause /*cause*/, const FirmwareVersion& v, uint32_t baud) {
    baud_ = baud;
    hal::safe_outputs();
    mount_ = journal_.mount(hal::storage());

    // Power-ups counted in the journal (the identify block reports them; 0 = no flash).
    uint16_t boots = 0;
    if (mount_ == FlashJournal::Status::kOk) {
        uint32_t n = 0;
        if (journal_.read(RecordType::kBootCount, &n, sizeof n) != static_cast<int32_t>(sizeof n)) n = 0;
        ++n;
        if (journal_.write(RecordType::kBootCount, &n, sizeof n) == FlashJournal::Status::kOk)
            boots = static_cast<uint16_t>(n);
    }

    // Factory defaults first: the estimator refuses them (no calibration), so a unit without a
    // configuration in flash answers on the bus as not_configured and never drives the motor.
    // The stores are attached even when the mount failed: their writes then fail visibly (the
    // dose journal's fault, a commit's flash_error) instead of being kept in RAM only.
    app_.configure(kFactoryConfig, &dose_store_);

    UnitIdentity id;
    // the Modbus default address (or the switches') until a configuration says otherwise
    const uint8_t switches = hal::address_switches();
    id.unit_id = switches >= 1 && switches <= 247 ? switches : 247;
    id.serial = hal::unique_id();
    id.fw_major = v.major;
    id.fw_minor = v.minor;
    id.fw_patch = v.patch;
    id.hw_revision = v.hw_revision;
    id.boot_count = boots;
    bank_ = new (bank_storage_) DispenserRegisters(app_, id);
    DispenserRegisters* bank = bank_;

    if (mount_ == FlashJournal::Status::kOk) {
        // on the boot stack, which is shallow here (the tick's deepest path is far deeper)
        ConfigRecord rec;
        // the image alone, or with the spare word that records written before the two-piece
        // write carried
        constexpr int32_t kRecordBytes = offsetof(ConfigRecord, words) + 2 * DispenserRegisters::kConfigWords;
        const int32_t n = journal_.read(RecordType::kConfiguration, &rec, sizeof rec);
        if ((n == kRecordBytes || n == static_cast<int32_t>(sizeof rec)) && rec.schema_hash == proto::kSchemaHash)
            bank->adopt_active(rec.words, rec.generation);
    }
    bank->attach_config_store(&config_store_);
    // What the dose cycle learned under this very configuration, over its configured values
    if (mount_ == FlashJournal::Status::kOk && app_.ok()) {
        LearnedRecord l;
        if (journal_.read(RecordType::kLearned, &l, sizeof l) == static_cast<int32_t>(sizeof l) &&
            l.schema_hash == proto::kSchemaHash && l.generation == bank->config_generation()) {
            app_.restore_learned(l.after_s, l.after_n, l.after_var_s2);
            learned_ = l;
        }
    }
    learned_seen_generation_ = bank->config_generation();  // nothing new to keep yet
    // After the configuration: a dose the power cut left running is closed with the estimator
    // of the configuration it ran under.
    app_.boot();

    slave_.configure(bank->modbus_address(), baud_, bank);
    bank->attach_link(&slave_);
    hal::bus_open(baud_);
    hal::watchdog_start();
}

void Firmware::pump_bus() {
    uint8_t b = 0;
    uint32_t at_us = 0;
    while (hal::bus_receive(&b, &at_us)) slave_.on_byte(b, at_us);
    slave_.poll(hal::now_us());
    const uint8_t* tx = nullptr;
    size_t tx_len = 0;
    if (slave_.take_response(tx, tx_len)) hal::bus_send(tx, static_cast<uint16_t>(tx_len));
    if (hal::bus_sent()) {
        slave_.on_tx_complete();
        // a written Modbus address takes effect after the reply went out on the old one
        if (bank().modbus_address() != slave_.unit_address()) slave_.configure(bank().modbus_address(), baud_, &bank());
        // The erase rule: a page is erased (20-40 ms with the CPU stalled, the receive interrupt
        // too) only here, right after our own reply has left and while no dose or profile runs,
        // so no tick of a dose is late and the master is busy reading our answer. Bytes lost
        // meanwhile belong to other units' frames (we ignore those anyway) or to a request to
        // us sent within the erase time, which goes unanswered and is retried by the master.
        // Writes themselves only program; one finds its page unerased only when a page filled
        // before such a reply came (then that write erases inline).
        if (!app_.busy() && journal_.erase_pending()) (void)journal_.maintain();
    }
}

void Firmware::keep_learned() {
    const DoseCycle& d = app_.dose();
    const uint32_t generation = bank().config_generation();
    if (d.finished_doses() == learned_seen_finished_ && generation == learned_seen_generation_) return;
    learned_seen_finished_ = d.finished_doses();
    learned_seen_generation_ = generation;
    // Kept also when nothing was learned yet: a commit that gave after_s by hand reset the
    // learning (after_n 0) while its image may still state an older confidence, and a boot must
    // come back with the reset (one record per commit at most: the values are compared below)
    if (!app_.ok() || mount_ != FlashJournal::Status::kOk) return;
    LearnedRecord l;
    l.schema_hash = proto::kSchemaHash;
    l.generation = bank().config_generation();
    l.after_s = d.after_s();
    l.after_var_s2 = d.after_var_s2();
    l.after_n = d.after_n();
    if (l.generation == learned_.generation && l.after_n == learned_.after_n && l.after_s == learned_.after_s &&
        l.after_var_s2 == learned_.after_var_s2)
        return;
    // a failed write is tried again after the next dose; the dose journal's own store reports flash faults
    if (journal_.write(RecordType::kLearned, &l, sizeof l) == FlashJournal::Status::kOk) learned_ = l;
}

void Firmware::control_tick() {
    const SensorSample s = hal::read_sensors();
    const uint32_t c0 = hal::cycles();
    const ActuatorCommand cmd = app_.tick(s);
    bank().tick();
    // only when idle: the values change when a dose's cut is verified, the write then waits for
    // its end (a page erase must not fall in the middle of a fill)
    if (!app_.busy()) keep_learned();
    const uint32_t cost = hal::cycles() - c0;
    hal::drive(cmd);
    hal::watchdog_kick();
    if (cost > max_tick_cycles_) max_tick_cycles_ = cost;

    hal::TickReport r;
    r.tick = ++ticks_;
    r.tick_cycles = cost;
    r.stack_used_bytes = hal::stack_used_bytes();
    r.dose_state = static_cast<uint8_t>(app_.dose().state());
    r.pipeline = static_cast<uint8_t>(app_.estimator().pipeline());
    r.controller = static_cast<uint8_t>(app_.dose().current_controller());
    r.mass_g = app_.estimate().mass_g;
    r.dose_id = app_.dose().current_id();
    hal::report(r);
}

void Firmware::poll() {
    pump_bus();
    if (hal::take_tick()) {
        control_tick();
        pump_bus();  // a request that arrived during the tick is answered without a sleep
        return;
    }
    // Mid-frame the slave ends the frame on its t3.5 timer, which only poll() looks at: no
    // sleep until it is done (the next interrupt could be the tick, 100 ms away).
    if (!slave_.needs_poll()) hal::idle();
}

}  // namespace feeder::board
