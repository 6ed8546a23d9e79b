// Core image for the chip until the board layer exists: the whole dispenser application (both
// estimator pipelines, the three controllers, the dose cycle) and its Modbus slave with the
// register bank, fed from volatile stand-ins.
#include <stdint.h>

#include <new>

#include "feeder/app.hpp"
#include "feeder/modbus_bank.hpp"
#include "feeder/modbus_rtu.hpp"

namespace {

// Volatile so the compiler cannot fold the inputs or drop the outputs: the image must contain
// the real code paths so that check_elf.sh judges what the board build will carry.
struct VolatileSource {
    int32_t load_counts;
    uint8_t load_new;
    float pitch_rad, roll_rad;
    float gyro_rad_s[3];
    float accel_m_s2[3];
    uint8_t imu_new;
    uint32_t encoder_counts;
    uint32_t command_id;
    int32_t command_target_mg;
    uint8_t command_controller;
    uint8_t command_pipeline;
    // the RS-485 UART as the ISR would queue it: a byte, its arrival time, a flag that it is new
    uint8_t rx_byte, rx_new;
    uint32_t now_us;
    uint8_t tx_done;
};
volatile VolatileSource g_source;

struct VolatileSink {
    float mass_g, duty;
    uint8_t release, state, fault;
    uint8_t tx_byte;
    uint16_t tx_len;
};
volatile VolatileSink g_sink;

// The journal lives in RAM here; flash pages with wear levelling come with the board layer.
class RamJournalStore final : public feeder::JournalStore {
public:
    bool load(feeder::Journal& out) override {
        if (!has_) return false;
        out = j_;
        return true;
    }
    bool save(const feeder::Journal& j) override {
        j_ = j;
        has_ = true;
        return true;
    }

private:
    feeder::Journal j_{};
    bool has_ = false;
};

// Raw .bss storage constructed in main(): as plain globals the objects' few non-zero member
// initialisers would put them whole in .data (copied from flash). Placement new allocates nothing.
alignas(feeder::DispenserApp) uint8_t g_app_storage[sizeof(feeder::DispenserApp)];
alignas(RamJournalStore) uint8_t g_store_storage[sizeof(RamJournalStore)];
alignas(feeder::AppConfig) uint8_t g_cfg_storage[sizeof(feeder::AppConfig)];
alignas(feeder::DispenserRegisters) uint8_t g_bank_storage[sizeof(feeder::DispenserRegisters)];
alignas(feeder::RtuSlave) uint8_t g_slave_storage[sizeof(feeder::RtuSlave)];

feeder::SensorSample read_source() {
    feeder::SensorSample s;
    s.load_counts = g_source.load_counts;
    s.load_new = g_source.load_new != 0;
    s.pitch_rad = g_source.pitch_rad;
    s.roll_rad = g_source.roll_rad;
    for (int i = 0; i < 3; ++i) {
        s.gyro_rad_s[i] = g_source.gyro_rad_s[i];
        s.accel_m_s2[i] = g_source.accel_m_s2[i];
    }
    s.imu_new = g_source.imu_new != 0;
    s.encoder_counts = g_source.encoder_counts;
    return s;
}

}  // namespace

int main() {
    feeder::AppConfig& cfg = *new (g_cfg_storage) feeder::AppConfig();
    // placeholders the estimator rejects at zero, until calibration is read from flash
    cfg.estimator.best_p[feeder::kCountsPerG] = 1.0f;
    cfg.estimator.best_p[feeder::kCdG] = 50.0f;
    cfg.pipeline = g_source.command_pipeline ? feeder::Pipeline::kBest : feeder::Pipeline::kPaper;
    auto* store = new (g_store_storage) RamJournalStore();
    feeder::DispenserApp& app = *new (g_app_storage) feeder::DispenserApp();
    app.configure(cfg, store);
    app.boot();
    feeder::UnitIdentity id;
    id.unit_id = 1;
    id.serial = g_source.command_id;
    feeder::DispenserRegisters& bank = *new (g_bank_storage) feeder::DispenserRegisters(app, id);
    feeder::RtuSlave& slave = *new (g_slave_storage) feeder::RtuSlave();
    slave.configure(bank.modbus_address(), 115200, &bank);
    bank.attach_link(&slave);
    for (;;) {
        if (g_source.rx_new != 0) slave.on_byte(g_source.rx_byte, g_source.now_us);
        slave.poll(g_source.now_us);
        const uint8_t* tx = nullptr;
        size_t tx_len = 0;
        if (slave.take_response(tx, tx_len)) {
            g_sink.tx_byte = tx[0];
            g_sink.tx_len = static_cast<uint16_t>(tx_len);
        }
        if (g_source.tx_done != 0) {
            slave.on_tx_complete();
            if (bank.modbus_address() != slave.unit_address()) slave.configure(bank.modbus_address(), 115200, &bank);
        }
        if (g_source.command_id != 0) {
            feeder::DoseCommand c;
            c.dose_id = g_source.command_id;
            c.target_mg = g_source.command_target_mg;
            c.controller = static_cast<feeder::ControllerKind>(g_source.command_controller % 3);
            app.start_dose(c);
        }
        const feeder::ActuatorCommand out = app.tick(read_source());
        bank.tick();
        g_sink.mass_g = app.estimate().mass_g;
        g_sink.duty = out.motor_duty;
        g_sink.release = out.release ? 1 : 0;
        g_sink.state = static_cast<uint8_t>(app.dose().state());
        g_sink.fault = static_cast<uint8_t>(app.dose().last_fault());
    }
}
