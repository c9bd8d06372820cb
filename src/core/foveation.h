#pragma once

#include "layout.h"

#include <array>
#include <cstdint>
#include <vector>

namespace fovea {

// A viewer's request: the fovea's centre in full-resolution voxels of the original extent, and
// its size s (the side of ROI_L, in voxels of every layer's own grid).
struct FoveaRequest {
    std::array<int64_t, 3> centre{0, 0, 0};
    int64_t size = 1;
};

// An inclusive box of one layer's voxels.
struct Roi {
    Dims begin{0, 0, 0};
    Dims end{-1, -1, -1}; // inclusive; end < begin on an axis means empty
    bool empty() const { return end[0] < begin[0] || end[1] < begin[1] || end[2] < begin[2]; }
};

// Throws Error when the centre lies outside the original extent or the size is below 1.
void validateFovea(const Layout& layout, const FoveaRequest& request);

// ROI_i for i = 0 .. L (thesis §3.2.2, DESIGN.md): centre c_i = ⌊c / 2^(L-i)⌋,
// begin = (c_i - ⌊s/2⌋) & ~1, end = ((c_i + ⌊s/2⌋) & ~1) - 1, clamped to layer i's padded grid,
// and widened where needed to hold the 2-voxel cell of c_i (small sizes; see docs/foveation.md).
std::vector<Roi> roisPerLayer(const Layout& layout, const FoveaRequest& request);

// The block range (inclusive, in the level's block grid) of the nodes that hold the coefficients
// ROI_i needs: for i >= 1 detail level i-1 at ROI_i / 2 (each cell of layer i-1 makes a 2x2x2 of
// layer i), for i = 0 the average blocks at ROI_0.
struct BlockRange {
    int level = kAverageLevel;
    Dims begin{0, 0, 0};
    Dims end{-1, -1, -1};
};
BlockRange blocksCovering(const Layout& layout, int layer, const Roi& roi);

} // namespace fovea
