// The dose cycle on the dispenser: tare, fill, settle, verify, release, re-tare; its journal and safety.
#pragma once
#include <stdint.h>

#include "feeder/control.hpp"
#include "feeder/estimator.hpp"
#include "feeder/sample.hpp"

namespace feeder {

enum class DoseState : uint8_t { kIdle = 0, kTare, kFill, kSettle, kRelease, kRetare, kRecover };
enum class DoseStatus : uint8_t { kNone = 0, kRunning = 1, kDelivered = 2, kAborted = 3, kFailed = 4 };
// One reason id per way a dose can end badly (Klipper-style: a fixed code, never a string).
enum class FaultCode : uint8_t {
    kNone = 0,
    kMotorStall,     // drive commanded, belt encoder not moving
    kNoFlow,         // belt moving, no mass arriving: hopper bridged or empty
    kLoadcellStuck,  // converter repeating one value
    kLoadcellRange,  // converter at full scale or far outside the calibrated range
    kLoadcellStale,  // converter silent
    kImuStuck,       // IMU repeating one sample
    kImuStale,       // IMU silent
    kReset,          // the dispenser restarted during the dose (brownout, watchdog)
    kTimeout,        // dose exceeded its maximum duration
    kStopped,        // emergency stop
    kOverfill,       // tray mass beyond its capacity
};
const char* fault_name(FaultCode f);

// A dose journal entry; the journal survives resets (flash on the chip, a blob in simulation).
struct JournalEntry {
    uint32_t dose_id = 0;
    int32_t target_mg = 0;
    int32_t delivered_mg = 0;
    uint32_t start_s = 0;            // dispenser uptime (or synced time) when it started
    uint32_t duration_ds = 0;        // tenths of a second
    float tare_g = 0.0f;             // tray mass at the start of the current cycle
    float cycle_delivered_g = 0.0f;  // completed cycles, before the current one
    uint8_t status = 0;              // DoseStatus
    uint8_t fault = 0;               // FaultCode
    uint8_t controller = 0;          // ControllerKind
    uint8_t cycles = 0;
};

struct Journal {
    static constexpr int kCapacity = 16;
    JournalEntry entries[kCapacity];
    uint16_t head = 0;  // next slot to write
    uint16_t count = 0;
    uint32_t sequence = 0;
    // most recent first: i = 0 is the last dose
    const JournalEntry* recent(int i) const;
    JournalEntry* find(uint32_t dose_id);
    JournalEntry& append(const JournalEntry& e);
};

// Where the journal lives. The board writes flash pages; the host keeps a blob across resets.
// save() names the one entry that changed (its index in j.entries, -1: none), so a store can
// write that entry alone (the board's flash journal does: one small record per event).
class JournalStore {
public:
    virtual bool load(Journal& out) = 0;
    virtual bool save(const Journal& j, int changed) = 0;

protected:
    ~JournalStore() = default;
};

struct DoseConfig {
    float tick_hz = 10.0f;
    Pipeline pipeline = Pipeline::kBest;
    ControllerConfig controllers[3]{};  // indexed by ControllerKind
    // paper pipeline: the paper's fixed reference offset against the filter's delay, one per
    // controller (a slower approach overshoots less), each the mean overshoot of that
    // controller's own zero-offset trial doses at full storage. The paper does not say whether
    // its controllers shared one; a shared one is the configuration with all three equal.
    float reference_offset_g = 0.0f;  // P
    float reference_offset_fuzzy_g = 0.0f;
    float reference_offset_str_g = 0.0f;
    float reference_offset_for(ControllerKind k) const {
        return k == ControllerKind::kFuzzy ? reference_offset_fuzzy_g
               : k == ControllerKind::kStr ? reference_offset_str_g
                                           : reference_offset_g;
    }
    // best pipeline: predicted stop and dribble
    float deadzone_duty = 0.0f;  // identified; the drive is compensated for it
    // Mass still to come after cut-off = flow * after_s. Commissioning replaces this default by
    // the unit's identified motor lag plus transport delay (initial_config), then the trial doses
    // refine it; 0.45 s serves only a unit never identified. Physical reason for that magnitude:
    // the belt coasts for about its motor's time constant (0.1-0.4 s for a small geared DC motor
    // and belt) and the feed then falls from the slot to the tray (5-15 cm and its chute,
    // 0.1-0.3 s): 0.2-0.7 s for any unit of this design, 0.45 s the middle, and the learner's
    // prior sigma (0.25 s, AfterFlowLearner::kPriorVarS2) spans that range.
    float after_s = 0.45f;
    bool learn_after = true;     // refine after_s dose by dose from what landed
    uint16_t after_n = 0;        // doses after_s has learned from (kept with it)
    float after_var_s2 = 0.0f;   // its variance, kept with it (0 = unknown: a guess)
    float dribble = 0.12f;       // minimum drive above the dead zone near the end
    float verify_tol_g = 0.15f;  // a shortfall above this is topped up
    int16_t max_topups = 3;
    // both
    float settle_s = 1.2f;  // after the belt stops and the in-flight feed landed
    float tare_s = 1.5f;    // minimum averaging before the tare is taken
    // Estimator uncertainty (1 sigma, g) that sets the budget of the delivered mass, verify minus
    // tare: sqrt(0.04^2 + 0.02^2) = 0.045 g 1 sigma (delivered_budget_g2), a mean absolute error
    // of 0.036 g, a tenth of the 0.35 g critical MAE a dose may have; the rest is left to the cut
    // and the after-flow. Not a property of the unit but the dosing goal's. The tare and the verify
    // share it: averaging noise sigma_n down to sigma takes (sigma_n / sigma)^2 ticks, so for two
    // readings averaged from scratch the split that costs least time is the even one (0.032 g
    // each); a tare that is better already (after idling) leaves the verify the rest. A unit just
    // powered up tares at half the verify's sigma (0.02 g) until its estimator has converged
    // (DoseCycle::watch): its first average of the tray is young. On rough
    // water the budget may be out of reach: then the platform's rocking period decides (see
    // DoseCycle::step), and the time limits.
    float sigma_ready_g = 0.04f;
    float delivered_budget_g2() const { return 1.25f * sigma_ready_g * sigma_ready_g; }
    float tray_capacity_g = 600.0f;
    float cycle_margin_g = 20.0f;  // headroom kept on the tray per cycle
    float max_dose_g = 5000.0f;
    float max_duration_s = 1200.0f;
    float nominal_flow_g_s = 3.0f;  // identified flow at full drive (timeouts, no-flow check)
    float g_per_count = 0.0f;       // identified belt mass per encoder count (0 = unknown)
    float release_s = 2.5f;         // servo held, then the tray settles
};

// What still lands after the belt is told to stop is flow x after_s: the belt's coast (its lag)
// and the feed in flight. A scalar Kalman filter learns after_s dose by dose. Each cut gives
// an observation: the verify finds the tray `miss` grams over the cycle's target after a cut
// at flow f, so the stop should have been predicted miss / f seconds earlier (what the
// estimate overshot by between two looks at the crossing is in it, so it is learned too). The
// miss in grams is as uncertain as the estimate at the cut and at the verify (and the grain of
// what landed between), so in seconds its variance is var_g / f^2: a dose cut at a low flow
// tells less about after_s than one cut at a high flow, and a single noisy dose moves it by
// its weight, not by a fixed share. A small random walk per dose lets it follow a changing
// feed; an observation beyond three of its expected sigmas (a clump after the cut) is
// clipped there.
class AfterFlowLearner {
public:
    static constexpr float kPriorVarS2 = 0.0625f;  // (0.25 s)^2: a value that is only a guess
    static constexpr float kDriftVarS2 = 1.0e-4f;  // (0.01 s)^2 per dose
    static constexpr float kMaxS = 3.0f;
    void reset(float after_s, float var_s2);
    // One cut at `flow_g_s` that ended `miss_g` over its target (negative: short), `var_g2`
    // the variance of that miss. Returns the gain applied (0: nothing learned, e.g. no flow).
    float observe(float miss_g, float flow_g_s, float var_g2);
    float after_s() const { return after_s_; }
    float var_s2() const { return var_s2_; }

private:
    float after_s_ = 0.45f;  // DoseConfig::after_s's default until reset() gives the configured one
    float var_s2_ = kPriorVarS2;
};

struct DoseCommand {
    uint32_t dose_id = 0;
    int32_t target_mg = 0;
    ControllerKind controller = ControllerKind::kFuzzy;
    bool auto_release = true;  // tip the tray when done (the bench holds it to weigh)
};

enum class StartResult : uint8_t { kAccepted = 0, kDuplicate, kBusy, kBadTarget, kFaulted, kNotReady };

// Fault detection from what the sensors do, independent of the dose logic.
class SafetyMonitor {
public:
    void configure(const DoseConfig& cfg);
    void reset();
    // `driving` = the drive was commanded above the dead zone during the last tick.
    FaultCode step(const SensorSample& s, const MassEstimate& e, bool driving, bool filling);

private:
    // What step() reads of the DoseConfig (its defaults until configure()), not a copy of it all:
    // a second DoseConfig, with its three controller configurations, cost the dose cycle 580 B
    // of RAM and 312 B of constructor code on the chip.
    struct Limits {
        Pipeline pipeline = Pipeline::kBest;
        float tray_capacity_g = 600.0f;
        float g_per_count = 0.0f;
    };
    Limits cfg_{};
    int32_t last_counts_ = 0;
    int same_counts_ = 0;
    SensorSample last_imu_{};
    int same_imu_ = 0;
    int load_silent_ = 0, imu_silent_ = 0;
    uint32_t last_enc_ = 0;
    int still_enc_ = 0;
    struct FlowWindow {
        uint32_t enc_start = 0;
        float mass_start = 0.0f;
        float need_g = 0.0f;
        bool open = false;
    };
    FlowWindow flow_[2] = {};
    bool flow_started_ = false;
    uint32_t ticks_ = 0;
    static constexpr int kEncHist = 48;  // > the paper filter's 42-tick delay
    uint32_t enc_hist_[kEncHist] = {};
    uint8_t enc_head_ = 0;
};

class DoseCycle {
public:
    void configure(const DoseConfig& cfg, JournalStore* store);
    // After power-up: loads the journal; a dose that was running is closed as aborted with
    // the mass the tray holds once the estimate has settled (kRecover).
    void boot(uint32_t uptime_s = 0);
    StartResult start(const DoseCommand& cmd, uint32_t now_s = 0);
    void stop_all();         // emergency stop: motor off now, the dose ends aborted now
    bool request_release();  // tip the tray while idle
    // One tick. The returned command is what the motor and servo get this tick.
    ActuatorCommand step(const SensorSample& s, const MassEstimate& e);
    // Instead of step() while something else drives the belt with the cycle idle (the
    // identification profile): the same safety watch on `duty`, the drive of the last period.
    // expect_motion false while the belt may rightly stand under a drive (a dead-zone search):
    // no stall or no-flow verdict then. Returns the fault found (kNone: carry on).
    FaultCode guard(const SensorSample& s, const MassEstimate& e, float duty, bool expect_motion);
    // The after-flow learned before a reset (the board's flash journal), over the configured one.
    void restore_learned(float after_s, uint16_t after_n, float after_var_s2);

    DoseState state() const { return state_; }
    FaultCode last_fault() const { return last_fault_; }
    bool busy() const { return state_ != DoseState::kIdle; }
    uint32_t current_id() const { return cur_.dose_id; }
    ControllerKind current_controller() const { return static_cast<ControllerKind>(cur_.controller); }
    float delivered_g() const { return delivered_now_g_; }  // this dose so far
    float target_g() const { return static_cast<float>(cur_.target_mg) * 1e-3f; }
    float duty() const { return duty_; }
    uint32_t dose_ticks() const { return dose_ticks_; }  // ticks since the dose started
    const DoseConfig& config() const { return cfg_; }
    float after_s() const { return after_.after_s(); }
    float after_var_s2() const { return after_.var_s2(); }
    uint16_t after_n() const { return after_n_; }
    const Journal& journal() const { return journal_; }
    const JournalEntry* last_result() const { return journal_.recent(0); }
    uint32_t finished_doses() const { return finished_; }
    // what the controller saw and said on the last fill tick (for training and traces); on the
    // paper pipeline also while it settles after the cut (the error the law would see, duty 0):
    // Fuzzy-P is trained on the P controller's whole time response, not its filling alone
    float controller_error_g() const { return ctrl_error_g_; }
    float controller_output() const { return ctrl_out_; }
    bool controller_ran() const { return ctrl_ran_; }  // in the last step(): the two above are this tick's
    bool filling() const { return state_ == DoseState::kFill; }
    const DoseController& controller() const { return ctrl_; }

private:
    void finish(DoseStatus st, FaultCode f);
    FaultCode watch(const SensorSample& s, const MassEstimate& e, float duty, bool expect_motion, bool filling);
    // whether averaging to a variance of share_g2 would take longer than left_s at this noise
    bool out_of_reach(const MassEstimate& e, float share_g2, float left_s) const;
    // the best pipeline's tare waits at most this long: 8 s beyond the paper's 8.6 s FIR wait
    static constexpr float kTareLimitS = 16.6f;
    void persist();
    float ticks_to_s(uint32_t t) const { return static_cast<float>(t) / cfg_.tick_hz; }
    float drive(float u_ctrl) const;
    void begin_fill();

    DoseConfig cfg_{};
    JournalStore* store_ = nullptr;
    Journal journal_{};
    JournalEntry cur_{};
    JournalEntry* cur_slot_ = nullptr;
    DoseController ctrl_{};
    SafetyMonitor safety_{};
    DoseState state_ = DoseState::kIdle;
    FaultCode last_fault_ = FaultCode::kNone;
    bool auto_release_ = true;
    bool release_requested_ = false;
    bool release_then_idle_ = false;
    uint32_t state_ticks_ = 0, dose_ticks_ = 0, no_motion_ticks_ = 0;
    uint16_t still_ticks_ = 0;  // tray left alone: belt still, no release
    float cycle_target_g_ = 0.0f, tare_g_ = 0.0f, delivered_now_g_ = 0.0f;
    float cut_mass_g_ = 0.0f, cut_flow_g_s_ = 0.0f, cut_sigma_g_ = 0.0f;
    float tare_sigma_g_ = 0.0f;    // the estimate's sigma when this cycle's tare was taken
    uint16_t converge_ticks_ = 0;  // valid estimates of a still tray in a row
    bool converged_ = false;       // the estimator converged since boot (see watch())
    AfterFlowLearner after_{};
    uint16_t after_n_ = 0;
    float last_good_mass_g_ = 0.0f, last_good_flow_g_s_ = 0.0f;
    // the last ticks' mass and encoder, for faults that are recognised only after repeats
    static constexpr int kHist = 13;
    float hist_mass_[kHist] = {};
    uint32_t hist_enc_[kHist] = {};
    uint8_t hist_head_ = 0, hist_count_ = 0;
    int16_t topups_ = 0;
    bool cut_ = false;
    bool last_cycle_ = true;
    // A fault that leaves the sensors trustworthy (no flow, a stalled belt) stops the motor at
    // once, but the dose ends only after the tray has settled: kNone while no such end is pending.
    FaultCode settling_fault_ = FaultCode::kNone;
    float duty_ = 0.0f;
    float ctrl_error_g_ = 0.0f, ctrl_out_ = 0.0f;
    bool ctrl_ran_ = false;
    uint32_t last_enc_ = 0;
    uint32_t finished_ = 0;
};

}  // namespace feeder
