// Hamming-window FIR low-pass design and a circular-buffer convolution.
#include "feeder/fir.hpp"
#include "feeder/trig.hpp"

#include <math.h>

namespace feeder {

namespace {
constexpr float kPi = 3.14159265358979f;
}

bool FirLowpass::design(int taps, float cutoff_hz, float rate_hz) {
    taps_ = 0;
    if (taps < 1 || taps > kMaxTaps || (taps % 2) == 0) return false;
    if (!(rate_hz > 0.0f) || !(cutoff_hz > 0.0f) || cutoff_hz >= 0.5f * rate_hz) return false;
    const float fc = cutoff_hz / rate_hz;  // cycles per sample
    const int m = taps - 1;
    float sum = 0.0f;
    // compute one half and mirror it: exact symmetry, hence exactly linear phase in float
    for (int n = 0; n <= m / 2; ++n) {
        const float k = static_cast<float>(n) - 0.5f * static_cast<float>(m);
        const float sinc = (k == 0.0f) ? 2.0f * fc : sin_rad(2.0f * kPi * fc * k) / (kPi * k);
        const float w =
            (m == 0) ? 1.0f : 0.54f - 0.46f * cos_rad(2.0f * kPi * static_cast<float>(n) / static_cast<float>(m));
        h_[n] = sinc * w;
        h_[m - n] = h_[n];
    }
    for (int n = 0; n < taps; ++n) sum += h_[n];
    for (int n = 0; n < taps; ++n) h_[n] /= sum;
    taps_ = taps;
    reset();
    return true;
}

void FirLowpass::reset() {
    for (float& v : x_) v = 0.0f;
    head_ = 0;
    primed_ = false;
}

float FirLowpass::step(float x) {
    if (taps_ == 0) return x;
    if (!primed_) {
        for (int i = 0; i < taps_; ++i) x_[i] = x;
        primed_ = true;
    }
    x_[head_] = x;
    float y = 0.0f;
    int idx = head_;
    for (int i = 0; i < taps_; ++i) {
        y += h_[i] * x_[idx];
        idx = (idx == 0) ? taps_ - 1 : idx - 1;
    }
    head_ = (head_ + 1 == taps_) ? 0 : head_ + 1;
    return y;
}

}  // namespace feeder
