#pragma once

#include "layout.h"

#include <array>
#include <cstdint>

namespace fovea {

// The lossy mode's per-level quantizer. A detail coefficient d of level j is coded as the index
// i = round(d / q_j) (ties away from zero) and rebuilt as i·q_j; average blocks stay exact.
// The steps q_j are chosen per root: preparation rebuilds the root from the quantized
// coefficients, and while any voxel lies more than the stated error from the original it halves
// the steps (keeping them odd) and tries again (all steps 1 is lossless), so the bound holds for
// every voxel.
inline int64_t quantizeDetail(int64_t d, int64_t step) {
    if (step <= 1) return d;
    const int64_t magnitude = (d < 0 ? -d : d) + step / 2;
    return d < 0 ? -(magnitude / step) : magnitude / step;
}

inline constexpr int32_t kMaxQuantizerStep = 65535; // steps travel as u16 in a node's code
inline constexpr int32_t kMaxStatedError = 20000;

// First steps to try for a bound of maxError voxel units: the finest level, which holds 7/8 of
// the coefficients, gets most of the error budget, the next level some, coarser levels none (a
// coarse error reaches every voxel below it). Steps are odd: the lifting's low band floors a
// pair's mean and the inverse restores the dropped half from the detail's parity; under an even
// step every rebuilt detail is even, and every pair whose detail was odd would lose that half.
inline int32_t oddStep(int32_t step) {
    return std::max<int32_t>(1, step) | 1;
}
inline std::array<int32_t, kMaxLayers> initialSteps(int32_t maxError, int levels) {
    std::array<int32_t, kMaxLayers> steps;
    steps.fill(1);
    if (maxError <= 0 || levels == 0) return steps;
    steps[static_cast<size_t>(levels - 1)] = oddStep(maxError * 6 / 5);
    if (levels >= 2) steps[static_cast<size_t>(levels - 2)] = oddStep(maxError / 3);
    return steps;
}

} // namespace fovea
