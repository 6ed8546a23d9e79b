// Sine and cosine for the firmware's bounded arguments (|x| below about 6000 rad), in float.
#pragma once

namespace feeder {

// newlib's sinf/cosf carry the Payne-Hanek reduction for arguments up to 1e38 (3.5 KB of code
// and tables in the 48 KB image) that no caller here needs: the estimator's angles are below
// pi, the FIR design's below 2 pi x 128. Three-part Cody-Waite reduction by pi/2 (the first
// two parts have 12 bits, so k x part is exact for |k| < 4096), then fdlibm's kernels on
// [-pi/4, pi/4]: within 2 ulp of the correctly rounded value over that range.
float sin_rad(float x);
float cos_rad(float x);

}  // namespace feeder
