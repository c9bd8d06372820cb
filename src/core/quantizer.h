#pragma once

#include <cstdint>

namespace fovea {

// The lossy mode's quantizer: voxel v is coded as q = ⌊(v + e) / (2e + 1)⌋ and reconstructed as
// q·(2e + 1), so |v - q·(2e + 1)| <= e for every voxel, and so for every average of voxels at a
// coarser layer. e = 0 is the identity.
inline int64_t floorDiv(int64_t a, int64_t b) {
    const int64_t q = a / b;
    return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}

inline int32_t quantizeVoxel(int32_t voxel, int32_t maxError) {
    return static_cast<int32_t>(floorDiv(int64_t{voxel} + maxError, 2 * int64_t{maxError} + 1));
}

inline int64_t dequantizeVoxel(int64_t coded, int32_t step, int32_t base) {
    return coded * step + base;
}

} // namespace fovea
