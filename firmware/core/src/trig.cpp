// Sine and cosine: Cody-Waite reduction by pi/2 and fdlibm's float polynomial kernels.
#include "feeder/trig.hpp"

namespace feeder {

namespace {
constexpr float kTwoOverPi = 0.636619747f;
constexpr float kPio2A = 1.5703125f;               // 12 bits of pi/2
constexpr float kPio2B = 4.83751296997070312e-4f;  // the next 12
constexpr float kPio2C = 7.54979012640433e-8f;     // the rest, rounded

// r in [-pi/4, pi/4]
float kernel_sin(float r) {
    const float z = r * r;
    const float p =
        -1.6666667163e-01f +
        z * (8.3333337680e-03f + z * (-1.9841270114e-04f + z * (2.7557314297e-06f + z * -2.5050759689e-08f)));
    return r + r * z * p;
}
float kernel_cos(float r) {
    const float z = r * r;
    const float p = 4.1666667908e-02f + z * (-1.3888889225e-03f + z * (2.4801587642e-05f + z * -2.7557314297e-07f));
    return 1.0f - 0.5f * z + z * z * p;
}
// x = k pi/2 + r; returns r and the quadrant k mod 4
float reduce(float x, int& quadrant) {
    const float kf = x * kTwoOverPi;
    const int k = static_cast<int>(kf >= 0.0f ? kf + 0.5f : kf - 0.5f);
    const float fk = static_cast<float>(k);
    quadrant = k & 3;
    return ((x - fk * kPio2A) - fk * kPio2B) - fk * kPio2C;
}
}  // namespace

float sin_rad(float x) {
    int q = 0;
    const float r = reduce(x, q);
    switch (q) {
        case 0: return kernel_sin(r);
        case 1: return kernel_cos(r);
        case 2: return -kernel_sin(r);
        default: return -kernel_cos(r);
    }
}

float cos_rad(float x) {
    int q = 0;
    const float r = reduce(x, q);
    switch (q) {
        case 0: return kernel_cos(r);
        case 1: return -kernel_sin(r);
        case 2: return -kernel_cos(r);
        default: return kernel_sin(r);
    }
}

}  // namespace feeder
