// Core image for the chip until the board layer exists: the whole dispenser application (both
// estimator pipelines, the three controllers, the dose cycle) fed from volatile stand-ins.
#include <stdint.h>

#include <new>

#include "feeder/app.hpp"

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
};
volatile VolatileSource g_source;

struct VolatileSink {
    float mass_g, duty;
    uint8_t release, state, fault;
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
    for (;;) {
        if (g_source.command_id != 0) {
            feeder::DoseCommand c;
            c.dose_id = g_source.command_id;
            c.target_mg = g_source.command_target_mg;
            c.controller = static_cast<feeder::ControllerKind>(g_source.command_controller % 3);
            app.start_dose(c);
        }
        const feeder::ActuatorCommand out = app.tick(read_source());
        g_sink.mass_g = app.estimate().mass_g;
        g_sink.duty = out.motor_duty;
        g_sink.release = out.release ? 1 : 0;
        g_sink.state = static_cast<uint8_t>(app.dose().state());
        g_sink.fault = static_cast<uint8_t>(app.dose().last_fault());
    }
}
