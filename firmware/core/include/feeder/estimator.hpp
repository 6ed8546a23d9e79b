// Wave-compensated feed-mass estimators, fed one SensorSample a tick: `paper` (Eq. 5 + 0.1 Hz
// FIR, the published baseline) and `best` (rigid-body model + heave + encoder Kalman filter).
#pragma once
#include <stdint.h>

#include "feeder/fir.hpp"
#include "feeder/mass_model.hpp"
#include "feeder/sample.hpp"

namespace feeder {

enum class Pipeline : uint8_t { kPaper = 0, kBest = 1, kUncompensated = 2 };

// Grain of the feed: beyond what the belt's encoder predicts, a tick's mass varies as if it came
// in grains of this many grams (variance = grain x mass, g^2 per g). Physical reason: pellets
// arriving at random (Poisson) would give var = m p (1 + cv^2) for pellets of mass p; shrimp feed
// of 1.5-3 mm is p = 0.01-0.05 g. A belt meters them from its slot in a file, more regular
// than at random, so the grain is below a pellet: 0.01 g, the bottom of that range, for any unit
// of this design (clumps come on top, rarely). Not fitted to a scenario; the check rigs with
// 0.015 g and 0.04 g pellets are in docs/constants.md.
constexpr float kFeedGrainG = 0.01f;

// Relative random walk of the belt's grams per encoder count, per tick the belt moves (1 sigma).
// Physical reason: the mass a belt carries per count wanders with how the feed fills it, a flow
// irregularity of coefficient of variation c over correlation times tau of seconds; such a
// factor changes by c sqrt(2 dt / tau) per tick dt. Belt feeders of this kind have c = 0.05-0.2
// and tau = 1-5 s, 0.01-0.09 at 10 Hz; 0.03 sits in that range (and the hopper's slow gain drop,
// tens of percent over a whole hopper, is far below it). The public rig is at 0.038, the check
// rigs at 0.021 and 0.073 (docs/constants.md).
constexpr float kFlowGainWalkPerTick = 0.03f;

// Grams per encoder count assumed only to scale that walk while the filter has no gain at all
// (a unit not yet identified: no commissioned g_per_count and no online estimate). A belt of this
// design carries a few grams a revolution on an encoder of a few hundred counts: 1e-3 to 1e-2
// g/count. A commissioned unit uses its identified g_per_count instead.
constexpr float kUnidentifiedGPerCount = 0.003f;

// Everything the estimators know about the dispenser: fitted by calibration, stored in flash.
struct EstimatorConfig {
    float tick_hz = 10.0f;
    // scale's linear calibration (mean counts against known mass): counts = a + b * m
    float lin_offset_counts = 0.0f;
    float lin_counts_per_g = 1.0f;
    // paper pipeline
    float paper_c[kPaperCoeffs] = {350.0f, 1.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    int16_t fir_taps = 85;
    float fir_cutoff_hz = 0.1f;
    // best pipeline
    float best_p[kBestCoeffs] = {};
    float noise_g = 0.5f;          // per-sample model residual (1 sigma) seen at calibration
    float washout_s = 20.0f;       // high-pass time constant for the accelerometer heave
    int16_t flow_delay_ticks = 2;  // belt slot to tray: fall time, in ticks
    float g_per_count = 0.0f;      // belt flow per encoder count, 0 = unknown (learned online)
};

// Finds the constant bias of an acceleration whose double integral must stay bounded (heave);
// one shared gain sequence, several channels.
class BiasObserver {
public:
    static constexpr int kChannels = 4;
    void configure(float dt_s);
    void predict_update();         // once per tick, before apply()
    float apply(int ch, float a);  // returns a minus its estimated bias
    float bias(int ch) const { return x_[ch][2]; }
    float bias_var() const { return p_[2][2]; }  // variance of every channel's bias estimate

private:
    float dt_ = 0.1f;
    float p_[3][3] = {};
    float k_[3] = {};
    float x_[kChannels][3] = {};
};

// The period of the platform's rocking about one axis, from the gyro: the mean time between
// reversals of the rate, with a hysteresis band so the gyro's own noise and bias (a few mrad/s
// on MEMS parts) make no reversals on still water, while a platform rocking in waves (0.02 rad
// and more at 1-4 s periods: 0.03 rad/s and more) crosses it on every half cycle. The dose
// cycle uses it as the correlation time of the wave residual of the compensated reading: an
// average shorter than a period is not made of independent samples.
class WavePeriod {
public:
    static constexpr float kHysteresisRadS = 0.01f;
    void reset();
    void step(float rate_rad_s, float dt_s);
    float period_s() const { return 2.0f * half_s_; }  // 0: no rocking seen

private:
    float half_s_ = 0.0f;
    uint16_t ticks_ = 0;  // since the last reversal
    int8_t sign_ = 0;
};

// The estimator's view of inputs common to every pipeline: history of angles and rates,
// derived angular acceleration, and the washed-out heave regressors.
class FeatureTracker {
public:
    void configure(float tick_hz, float washout_s, float gravity_m_s2);
    void reset();
    // Updates with one sample; IMU values are held when the IMU gave nothing new.
    void step(const SensorSample& s);
    const BestFeatures& best() const { return best_; }
    float pitch_rad() const { return best_.theta_rad[0]; }
    float pitch_rate_rad_s() const { return best_.wy[0]; }
    float pitch_accel_rad_s2() const { return best_.aly_mean; }
    const BiasObserver& bias_observer() const { return bias_; }
    bool primed() const { return count_ >= 3; }
    // the slower of the pitch and roll periods (the longer correlation), 0 on still water
    float wave_period_s() const {
        const float p = pitch_wave_.period_s(), r = roll_wave_.period_s();
        return p > r ? p : r;
    }

private:
    float dt_s_ = 0.1f;
    BiasObserver bias_{};
    float gravity_ = 9.80665f;
    BestFeatures best_{};
    float acc_hist_[3] = {}, grav_hist_[3] = {}, pxz_hist_[3] = {}, pyz_hist_[3] = {}, w2_hist_[3] = {};
    float last_accel_z_ = 0.0f;
    uint32_t count_ = 0;
    WavePeriod pitch_wave_{}, roll_wave_{};
};

struct MassEstimate {
    float mass_g = 0.0f;         // filtered estimate of the feed on the tray
    float raw_g = 0.0f;          // this tick's model output before filtering
    float sigma_g = 0.0f;        // 1-sigma uncertainty of mass_g (best only; 0 when unknown)
    float noise_g = 0.0f;        // 1-sigma noise of one raw sample now (best only)
    float flow_g_s = 0.0f;       // estimated inflow rate (best only)
    float wave_period_s = 0.0f;  // the platform's rocking period (WavePeriod), 0 on still water
    bool valid = false;          // false until the filter has enough history
};

// Kalman filter over [mass, grams per encoder count]: the belt encoder predicts the inflow,
// the compensated load cell corrects it; a jump in the reading (feed added by hand, tray
// tipped) restarts the mass state instead of being averaged in slowly.
class FlowKalman {
public:
    void configure(float noise_g, int delay_ticks, float g_per_count, float tick_hz);
    void reset(float mass_g);
    float step(float z_g, uint32_t encoder_counts, bool measured);
    float mass_g() const { return m_; }
    bool started() const { return started_; }
    // Moves the mass state (and nothing else) by dm: a known change of the model's calibration
    // that applies to every sample averaged so far.
    void shift(float dm_g) { m_ += dm_g; }
    float sigma_g() const;
    float g_per_count() const { return gpc_; }
    float flow_g_s() const { return flow_g_s_; }
    float noise_g() const;

private:
    static constexpr int kDelayMax = 8;
    float m_ = 0.0f, gpc_ = 0.0f;
    float p_mm_ = 1.0e4f, p_mg_ = 0.0f, p_gg_ = 0.0f;
    float gpc_prior_ = 0.0f;
    float r_ = 0.25f;                  // measurement variance of a still belt, adapted online
    float kv_ = 0.0f;                  // vibration variance per (encoder counts per tick)^2, learned
    float s_ww_ = 0.0f, s_wv_ = 0.0f;  // its least-squares sums
    float r_now_ = 0.25f;              // this tick's measurement variance: r_ + kv_ * counts^2
    float z_hist_[1] = {};
    bool jump_pending_ = false;
    int8_t jump_sign_ = 0;
    uint32_t last_enc_ = 0;
    bool have_enc_ = false;
    int32_t delta_[kDelayMax] = {};
    int head_ = 0;
    int delay_ = 2;
    float tick_hz_ = 10.0f;
    float flow_g_s_ = 0.0f;
    bool started_ = false;
};

class MassEstimator {
public:
    // Returns false for a configuration the estimator cannot run (bad FIR design, zero gain).
    bool configure(const EstimatorConfig& cfg, Pipeline pipeline, float gravity_m_s2 = 9.80665f);
    void reset();
    MassEstimate step(const SensorSample& s);
    Pipeline pipeline() const { return pipeline_; }
    const EstimatorConfig& config() const { return cfg_; }
    const FeatureTracker& features() const { return tracker_; }
    // Linear-calibration grams of this sample: what an uncompensated scale shows.
    float linear_g(int32_t counts) const;
    // Restarts the filtered estimate at `mass_g` (used after the tray is tipped).
    void restart(float mass_g);

private:
    EstimatorConfig cfg_{};
    Pipeline pipeline_ = Pipeline::kBest;
    FeatureTracker tracker_{};
    FirLowpass fir_{};
    FlowKalman kf_{};
    int32_t last_counts_ = 0;
    uint32_t ticks_ = 0;
    bool comp_ready_ = false;  // best: the heave compensation is good enough to average
};

}  // namespace feeder
