// Feature tracking, the encoder-driven Kalman filter, and the two estimator pipelines.
#include "feeder/estimator.hpp"
#include "feeder/trig.hpp"

#include <math.h>

namespace feeder {

// ---------------------------------------------------------------- FeatureTracker
void FeatureTracker::configure(float tick_hz, float washout_s, float gravity_m_s2) {
    dt_s_ = 1.0f / tick_hz;
    (void)washout_s;
    gravity_ = gravity_m_s2;
    reset();
}

void FeatureTracker::reset() {
    const float g = gravity_;
    best_ = BestFeatures{};
    best_.gravity_m_s2 = g;
    bias_.configure(dt_s_);
    for (int i = 0; i < 3; ++i) acc_hist_[i] = grav_hist_[i] = pxz_hist_[i] = pyz_hist_[i] = w2_hist_[i] = 0.0f;
    last_accel_z_ = 0.0f;
    count_ = 0;
    pitch_wave_.reset();
    roll_wave_.reset();
}

void WavePeriod::reset() {
    half_s_ = 0.0f;
    ticks_ = 0;
    sign_ = 0;
}

void WavePeriod::step(float w, float dt_s) {
    if (ticks_ < 60000) ++ticks_;
    const int8_t now = w > kHysteresisRadS ? 1 : (w < -kHysteresisRadS ? -1 : 0);
    if (now == 0 || now == sign_) return;
    // a reversal: the time since the last one is half a period (the first has no start)
    const float half = static_cast<float>(ticks_) * dt_s;
    if (sign_ != 0) half_s_ = half_s_ > 0.0f ? half_s_ + 0.25f * (half - half_s_) : half;
    sign_ = now;
    ticks_ = 0;
}

namespace {
template <typename T>
void shift3(T (&a)[3], T v) {
    a[2] = a[1];
    a[1] = a[0];
    a[0] = v;
}
}  // namespace

void FeatureTracker::step(const SensorSample& s) {
    BestFeatures& b = best_;
    b.counts = static_cast<float>(s.load_counts);
    // IMU values are held when nothing new arrived, so the window means stay defined
    const bool fresh = s.imu_new || count_ == 0;
    const float th = fresh ? s.pitch_rad : b.theta_rad[0];
    const float ph = fresh ? s.roll_rad : b.phi_rad[0];
    const float wx = fresh ? s.gyro_rad_s[0] : b.wx[0];
    const float wy = fresh ? s.gyro_rad_s[1] : b.wy[0];
    const float wz = fresh ? s.gyro_rad_s[2] : b.wz[0];
    const float az = fresh ? s.accel_m_s2[2] : last_accel_z_;
    last_accel_z_ = az;

    if (count_ == 0) {
        // start the history as if the platform had been in this state for three ticks
        for (int i = 0; i < 3; ++i) {
            b.theta_rad[i] = th;
            b.phi_rad[i] = ph;
            b.wx[i] = wx;
            b.wy[i] = wy;
            b.wz[i] = wz;
        }
    } else {
        shift3(b.theta_rad, th);
        shift3(b.phi_rad, ph);
        shift3(b.wx, wx);
        shift3(b.wy, wy);
        shift3(b.wz, wz);
    }
    // the mean of a derivative over the converter's window is the difference quotient
    b.alx_mean = (b.wx[0] - b.wx[1]) / dt_s_;
    b.aly_mean = (b.wy[0] - b.wy[1]) / dt_s_;

    // Heave regressors at the IMU: what the accelerometer reads along the cell axis beyond
    // gravity, minus the rotation terms whose weights are the IMU's position (fitted).
    shift3(acc_hist_, az);
    shift3(grav_hist_, gravity_ * cos_rad(th) * cos_rad(ph));
    shift3(pxz_hist_, wz * wx);
    shift3(pyz_hist_, wz * wy);
    shift3(w2_hist_, wx * wx + wy * wy);
    if (count_ == 0) {
        for (int i = 1; i < 3; ++i) {
            acc_hist_[i] = acc_hist_[0];
            grav_hist_[i] = grav_hist_[0];
            pxz_hist_[i] = pxz_hist_[0];
            pyz_hist_[i] = pyz_hist_[0];
            w2_hist_[i] = w2_hist_[0];
        }
    }
    const float x[4] = {
        window_mean(acc_hist_[0], acc_hist_[1], acc_hist_[2]) -
            window_mean(grav_hist_[0], grav_hist_[1], grav_hist_[2]),
        window_mean(pxz_hist_[0], pxz_hist_[1], pxz_hist_[2]) - b.aly_mean,
        b.alx_mean + window_mean(pyz_hist_[0], pyz_hist_[1], pyz_hist_[2]),
        window_mean(w2_hist_[0], w2_hist_[1], w2_hist_[2]),
    };
    // Washout of the accelerometer's bias. Heave is an acceleration whose double integral (the
    // platform's height) stays bounded, so a bias shows as a height that runs away
    // quadratically: a Kalman filter on [height, velocity, bias] with the pseudo-measurement
    // "height is about zero" finds it as 1/t^2, and once its gain has decayed the subtraction
    // is a constant that distorts no wave. Its gains do not depend on the data, so one gain
    // sequence serves all four regressors and the model stays linear in their weights.
    bias_.predict_update();
    for (int i = 0; i < 4; ++i) b.heave[i] = bias_.apply(i, x[i]);
    ++count_;
    pitch_wave_.step(wy, dt_s_);  // a held rate (no new IMU sample) reverses nothing
    roll_wave_.step(wx, dt_s_);
}

// ---------------------------------------------------------------- BiasObserver
void BiasObserver::configure(float dt_s) {
    dt_ = dt_s;
    // Priors: height within a few cm, vertical speed within 0.1 m/s, bias (with the gravity
    // model's own error) within 0.2 m/s^2. Input noise 0.03 m/s^2; the bias may creep slowly.
    const float p0[3] = {4.0e-4f, 1.0e-2f, 4.0e-2f};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) p_[i][j] = (i == j) ? p0[i] : 0.0f;
    for (auto& st : x_)
        for (float& v : st) v = 0.0f;
}

void BiasObserver::predict_update() {
    const float dt = dt_;
    // F = [[1, dt, -dt^2/2], [0, 1, -dt], [0, 0, 1]]; input a enters as [dt^2/2, dt, 0]
    const float f[3][3] = {{1.0f, dt, -0.5f * dt * dt}, {0.0f, 1.0f, -dt}, {0.0f, 0.0f, 1.0f}};
    float fp[3][3];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) fp[i][j] = f[i][0] * p_[0][j] + f[i][1] * p_[1][j] + f[i][2] * p_[2][j];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) p_[i][j] = fp[i][0] * f[j][0] + fp[i][1] * f[j][1] + fp[i][2] * f[j][2];
    const float qa = 0.03f * 0.03f;  // input noise, (m/s^2)^2
    const float g0 = 0.5f * dt * dt, g1 = dt;
    p_[0][0] += qa * g0 * g0;
    p_[0][1] += qa * g0 * g1;
    p_[1][0] += qa * g0 * g1;
    p_[1][1] += qa * g1 * g1;
    p_[2][2] += 4.0e-10f;  // bias creep
    // pseudo-measurement: height = 0 with a few centimetres of spread
    const float r = 4.0e-4f;
    const float s = p_[0][0] + r;
    for (int i = 0; i < 3; ++i) k_[i] = p_[i][0] / s;
    float np[3][3];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) np[i][j] = p_[i][j] - k_[i] * p_[0][j];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) p_[i][j] = 0.5f * (np[i][j] + np[j][i]);
}

float BiasObserver::apply(int ch, float a) {
    float* st = x_[ch];
    const float dt = dt_;
    // propagate with the measured input, then correct towards zero height
    const float z = st[0] + dt * st[1] + 0.5f * dt * dt * (a - st[2]);
    const float v = st[1] + dt * (a - st[2]);
    const float e = -z;
    st[0] = z + k_[0] * e;
    st[1] = v + k_[1] * e;
    st[2] = st[2] + k_[2] * e;
    return a - st[2];
}

// ---------------------------------------------------------------- FlowKalman
void FlowKalman::configure(float noise_g, int delay_ticks, float g_per_count, float tick_hz) {
    r_ = noise_g * noise_g;
    if (r_ < 1.0e-4f) r_ = 1.0e-4f;
    r_now_ = r_;
    kv_ = s_ww_ = s_wv_ = 0.0f;
    delay_ = delay_ticks < 0 ? 0 : (delay_ticks >= kDelayMax ? kDelayMax - 1 : delay_ticks);
    gpc_prior_ = g_per_count;
    tick_hz_ = tick_hz;
    reset(0.0f);
    started_ = false;
}

void FlowKalman::reset(float mass_g) {
    m_ = mass_g;
    p_mm_ = r_now_;
    p_mg_ = 0.0f;
    if (!started_) {
        gpc_ = gpc_prior_;
        // unknown flow gain: wide prior; a known one still drifts with the hopper and the feed
        p_gg_ = gpc_prior_ > 0.0f ? 0.04f * gpc_prior_ * gpc_prior_ : 2.5e-5f;
    }
    jump_pending_ = false;
    started_ = true;
}

float FlowKalman::sigma_g() const { return sqrtf(p_mm_ > 0.0f ? p_mm_ : 0.0f); }
float FlowKalman::noise_g() const { return sqrtf(r_now_); }

float FlowKalman::step(float z, uint32_t enc, bool measured) {
    // encoder delta, delayed by the fall from the belt slot onto the tray
    int32_t d_now = 0;
    if (have_enc_) d_now = static_cast<int32_t>(enc - last_enc_);
    last_enc_ = enc;
    have_enc_ = true;
    delta_[head_] = d_now;
    const int idx = (head_ - delay_ + kDelayMax) % kDelayMax;
    const float de = static_cast<float>(delta_[idx]);
    head_ = (head_ + 1) % kDelayMax;

    if (!started_) reset(z);

    // predict: m += gpc * de ; gpc random walk while the belt moves
    const bool flowing = de > 0.5f;
    m_ += gpc_ * de;
    // P = F P F' + Q, F = [[1, de], [0, 1]]
    const float pmm = p_mm_ + 2.0f * de * p_mg_ + de * de * p_gg_;
    const float pmg = p_mg_ + de * p_gg_;
    float qm = 1.0e-6f;  // idle: the cell's drift only: a still tray is averaged for a long time
    float qg = 0.0f;
    if (flowing) {
        const float inc = gpc_ * de;
        // granularity: feed arrives in pellets and clumps, so the spread of a tick's mass grows
        // with the mass (kFeedGrainG), plus a share of the flow itself. A constant instead would
        // make the filter follow the noisy cell during the slow dribble at the end of a dose.
        qm += kFeedGrainG * inc + 0.05f * inc * inc;
        // the gain's scale: the online estimate, else the commissioned one (an online estimate
        // clipped at zero), else an unidentified unit's order of magnitude
        const float scale = gpc_ > 0.0f ? gpc_ : (gpc_prior_ > 0.0f ? gpc_prior_ : kUnidentifiedGPerCount);
        const float rel = kFlowGainWalkPerTick * scale;
        qg = rel * rel;  // flow noise, hopper gain change
    }
    p_mm_ = pmm + qm;
    p_mg_ = pmg;
    p_gg_ += qg;
    // the belt's flow now (undelayed): what is leaving the slot and will land shortly
    flow_g_s_ = gpc_ * static_cast<float>(d_now) * tick_hz_;

    if (!measured) return m_;

    // Measurement noise: the cell's own (r_, learned while the belt stands still) plus the
    // motor's vibration, which grows with the belt's speed: kv_ * (counts this tick)^2. One
    // number for both would carry the full-speed vibration into the still tray after the
    // stop and make every settled reading look five times noisier than it is.
    const float w = static_cast<float>(d_now) * static_cast<float>(d_now);
    r_now_ = r_ + kv_ * w;
    const float nu = z - m_;
    const float s = p_mm_ + r_now_;
    // A change far beyond the filter's belief on two ticks running, the same way, is a real
    // jump (hand-added feed, a tipped tray): restart there instead of averaging it in slowly.
    // One wild sample alone is not believed.
    const bool wild = nu * nu > 25.0f * s && nu * nu > 1.0f;
    if (wild && jump_pending_ && (nu > 0.0f) == (jump_sign_ > 0)) {
        m_ = z;  // the newer sample: the older one may straddle the jump
        p_mm_ = r_now_;
        p_mg_ = 0.0f;
        jump_pending_ = false;
        z_hist_[0] = z;
        return m_;
    }
    jump_pending_ = wild;
    jump_sign_ = nu > 0.0f ? 1 : -1;
    z_hist_[0] = z;
    if (wild) return m_;  // hold this tick; the next one confirms or refutes the jump

    // measurement noise from the innovations (any spectrum, unlike sample differences),
    // clipped so a single outlier moves it little
    float v = nu * nu - p_mm_;
    if (v > 9.0f * r_now_) v = 9.0f * r_now_;
    if (d_now == 0 && !flowing) {
        r_ += 0.01f * (v - r_);
        if (r_ < 1.0e-4f) r_ = 1.0e-4f;
    } else if (d_now > 0) {
        // least-squares slope of the excess over the still noise against w, old speeds
        // forgotten slowly (a few hundred moving ticks)
        s_ww_ = 0.995f * s_ww_ + w * w;
        s_wv_ = 0.995f * s_wv_ + w * (v - r_);
        kv_ = s_wv_ > 0.0f ? s_wv_ / s_ww_ : 0.0f;
    }

    const float km = p_mm_ / s, kg = p_mg_ / s;
    m_ += km * nu;
    gpc_ += kg * nu;
    if (gpc_ < 0.0f) gpc_ = 0.0f;
    const float pmm2 = (1.0f - km) * p_mm_;
    const float pmg2 = (1.0f - km) * p_mg_;
    const float pgg2 = p_gg_ - kg * p_mg_;
    p_mm_ = pmm2;
    p_mg_ = pmg2;
    p_gg_ = pgg2 > 1.0e-12f ? pgg2 : 1.0e-12f;
    return m_;
}

// ---------------------------------------------------------------- MassEstimator
bool MassEstimator::configure(const EstimatorConfig& cfg, Pipeline pipeline, float gravity_m_s2) {
    cfg_ = cfg;
    pipeline_ = pipeline;
    if (!(cfg.tick_hz > 0.0f) || cfg.lin_counts_per_g == 0.0f) return false;
    tracker_.configure(cfg.tick_hz, cfg.washout_s, gravity_m_s2);
    if (pipeline == Pipeline::kPaper && !fir_.design(cfg.fir_taps, cfg.fir_cutoff_hz, cfg.tick_hz)) return false;
    if (pipeline == Pipeline::kBest && (cfg.best_p[kCountsPerG] == 0.0f || !(cfg.best_p[kCdG] > 0.0f))) return false;
    kf_.configure(cfg.noise_g, cfg.flow_delay_ticks, cfg.g_per_count, cfg.tick_hz);
    reset();
    return true;
}

void MassEstimator::reset() {
    tracker_.reset();
    fir_.reset();
    kf_.configure(cfg_.noise_g, cfg_.flow_delay_ticks, cfg_.g_per_count, cfg_.tick_hz);
    ticks_ = 0;
    comp_ready_ = false;
}

void MassEstimator::restart(float mass_g) {
    if (pipeline_ == Pipeline::kBest) kf_.reset(mass_g);
}

float MassEstimator::linear_g(int32_t counts) const {
    return (static_cast<float>(counts) - cfg_.lin_offset_counts) / cfg_.lin_counts_per_g;
}

MassEstimate MassEstimator::step(const SensorSample& s) {
    // a converter that produced nothing new repeats its last value for the models
    SensorSample in = s;
    if (!s.load_new && ticks_ > 0) in.load_counts = last_counts_;
    last_counts_ = in.load_counts;
    float bias_before[BiasObserver::kChannels];
    for (int i = 0; i < BiasObserver::kChannels; ++i) bias_before[i] = tracker_.bias_observer().bias(i);
    tracker_.step(in);
    ++ticks_;

    MassEstimate out;
    switch (pipeline_) {
        case Pipeline::kUncompensated:
            out.raw_g = linear_g(in.load_counts);
            out.mass_g = out.raw_g;
            out.valid = true;
            break;
        case Pipeline::kPaper: {
            PaperFeatures f;
            f.y_g = linear_g(in.load_counts);
            f.theta_rad = tracker_.pitch_rad();
            f.rate_rad_s = tracker_.pitch_rate_rad_s();
            f.accel_rad_s2 = tracker_.pitch_accel_rad_s2();
            out.raw_g = paper_mass(f, cfg_.paper_c);
            out.mass_g = fir_.step(out.raw_g);
            out.valid = ticks_ > static_cast<uint32_t>(fir_.taps());
            break;
        }
        case Pipeline::kBest: {
            out.raw_g = best_mass(tracker_.best(), cfg_.best_p);
            // The heave bias observer refines its estimates every tick (fast after a start, then
            // ever slower). Every sample the filter has averaged was compensated with the older
            // estimates: carry the filtered mass to the newer ones, or the start-up transient stays
            // in the average for as long as the filter remembers (its idle memory is many seconds).
            // A heave bias b moves the axial factor by -W b / g, the mass by (M + m) W b / g.
            if (kf_.started()) {
                float dax = 0.0f;
                for (int i = 0; i < BiasObserver::kChannels; ++i)
                    dax += cfg_.best_p[kW0 + i] * (tracker_.bias_observer().bias(i) - bias_before[i]);
                kf_.shift((cfg_.best_p[kTareG] + kf_.mass_g()) * dax / tracker_.best().gravity_m_s2);
            }
            // Right after a start the observer knows the heave biases only to its prior: samples
            // whose compensation is less certain than their own noise would dominate the average
            // for the filter's whole memory. They are skipped until the observer has converged
            // that far (a second or two), or in any case after ten seconds.
            if (!comp_ready_) {
                float w2 = 0.0f;
                for (int i = 0; i < BiasObserver::kChannels; ++i) w2 += cfg_.best_p[kW0 + i] * cfg_.best_p[kW0 + i];
                const float k = (cfg_.best_p[kTareG] + out.raw_g) / tracker_.best().gravity_m_s2;
                const float noise = kf_.noise_g();
                comp_ready_ = tracker_.primed() && (k * k * w2 * tracker_.bias_observer().bias_var() <= noise * noise ||
                                                    static_cast<float>(ticks_) > 10.0f * cfg_.tick_hz);
            }
            out.mass_g = kf_.step(out.raw_g, in.encoder_counts, s.load_new && comp_ready_);
            out.sigma_g = kf_.sigma_g();
            out.noise_g = kf_.noise_g();
            out.flow_g_s = kf_.flow_g_s();
            out.wave_period_s = tracker_.wave_period_s();
            out.valid = comp_ready_;
            break;
        }
    }
    return out;
}

}  // namespace feeder
