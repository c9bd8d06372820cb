#include "foveation.h"

#include "error.h"

#include <algorithm>

namespace fovea {

void validateFovea(const Layout& layout, const FoveaRequest& request) {
    const Dims& dims = layout.dims();
    for (int a = 0; a < 3; ++a)
        if (request.centre[a] < 0 || request.centre[a] >= dims[a])
            fail("fovea centre ({},{},{}) lies outside the volume {}x{}x{}", request.centre[0],
                 request.centre[1], request.centre[2], dims[0], dims[1], dims[2]);
    if (request.size < 1) fail("fovea size {}: must be at least 1", request.size);
}

std::vector<Roi> roisPerLayer(const Layout& layout, const FoveaRequest& request) {
    validateFovea(layout, request);
    const int levels = layout.maxLayer();
    // Sizes beyond any layer's extent change nothing once clamped; capping keeps the sums exact.
    const int64_t half = std::min<int64_t>(request.size, int64_t{1} << 40) / 2;
    std::vector<Roi> rois(static_cast<size_t>(levels + 1));
    for (int i = 0; i <= levels; ++i) {
        const Dims extent = layout.layerDims(i);
        Roi& roi = rois[static_cast<size_t>(i)];
        for (int a = 0; a < 3; ++a) {
            const int64_t c = request.centre[a] >> (levels - i);
            // The equations miss the centre for s < 2, and for even centres at s = 2 or 3: the
            // ROI always holds at least the aligned 2-voxel cell of the centre.
            const int64_t begin = std::min((c - half) & ~int64_t{1}, c & ~int64_t{1});
            const int64_t end = std::max(((c + half) & ~int64_t{1}) - 1, c | 1);
            roi.begin[a] = std::clamp<int64_t>(begin, 0, extent[a] - 1);
            roi.end[a] = std::clamp<int64_t>(end, 0, extent[a] - 1);
        }
    }
    return rois;
}

BlockRange blocksCovering(const Layout& layout, int layer, const Roi& roi) {
    BlockRange range;
    if (roi.empty()) return range;
    const int64_t k = layout.k();
    range.level = layer == 0 ? kAverageLevel : layer - 1;
    const int coarsen = layer == 0 ? 0 : 1; // layer i's voxel v comes from cell v / 2 of level i-1
    for (int a = 0; a < 3; ++a) {
        range.begin[a] = (roi.begin[a] >> coarsen) / k;
        range.end[a] = (roi.end[a] >> coarsen) / k;
    }
    return range;
}

} // namespace fovea
