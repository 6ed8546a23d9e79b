// Windowed-sinc FIR low-pass (Hamming window) with a fixed maximum length: the paper's filter.
#pragma once
#include <stdint.h>

namespace feeder {

class FirLowpass {
public:
    static constexpr int kMaxTaps = 129;

    // Designs a linear-phase low-pass with `taps` coefficients (odd, <= kMaxTaps) and
    // cut-off `cutoff_hz` at sample rate `rate_hz`, normalised to unity DC gain.
    // Returns false (filter left unusable) for a bad design request.
    bool design(int taps, float cutoff_hz, float rate_hz);

    // Feeds one sample, returns the filtered output. Before the delay line is full
    // the missing history is taken as the first sample (no start-up dip to zero).
    float step(float x);

    void reset();
    int taps() const { return taps_; }
    float coefficient(int i) const { return h_[i]; }
    // Group delay in samples: (taps - 1) / 2 for a symmetric filter.
    float delay_samples() const { return 0.5f * static_cast<float>(taps_ - 1); }

private:
    float h_[kMaxTaps] = {};
    float x_[kMaxTaps] = {};
    int taps_ = 0;
    int head_ = 0;
    bool primed_ = false;
};

}  // namespace feeder
