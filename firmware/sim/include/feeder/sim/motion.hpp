// Platform motion generators: still, the paper's inverted slider-crank, and a JONSWAP random sea.
#pragma once
#include <cstdint>
#include <random>
#include <vector>

#include "feeder/sim/scenario.hpp"

namespace feeder::sim {

// Platform state at one instant: angles, their first two derivatives, heave of the
// rotation centre (world z) and its derivatives.
struct MotionState {
    double pitch = 0, pitch_rate = 0, pitch_acc = 0;
    double roll = 0, roll_rate = 0, roll_acc = 0;
    double heave = 0, heave_rate = 0, heave_acc = 0;
};

// theta = atan2(r sin(psi), d + r cos(psi)), psi = w t + phase, with exact derivatives.
MotionState slider_crank(double r, double d, double omega, double psi);

// One degree of freedom of the random sea: a sum of cosines advanced by rotating phasors, so
// a step costs a complex multiply per component instead of a cosine.
class SpectralProcess {
public:
    // Builds `components` cosines from S_jonswap(w) |H(w)|^2 and scales them to `rms`.
    void build(const Platform& p, const DofSpectrum& dof, std::mt19937_64& rng, double dt_s);
    // Value, first and second derivative at the current time, then advances by dt.
    void sample(double& x, double& v, double& a) const;
    void advance();
    double rms() const { return rms_; }

private:
    std::vector<double> amp_, omega_, re_, im_, rot_re_, rot_im_;
    int steps_ = 0;
    double rms_ = 0;
};

class MotionModel {
public:
    MotionModel(const Scenario& s, uint64_t seed, bool random_phase);
    MotionState at_step() const;  // state at the current physics step
    void advance();               // to the next physics step
private:
    Platform p_;
    double dt_ = 0.001, t_ = 0, phase_ = 0;
    SpectralProcess pitch_, roll_, heave_;
};

// JONSWAP spectral density (shape only; scaling happens afterwards).
double jonswap(double omega, double hs_m, double tp_s, double gamma);

}  // namespace feeder::sim
