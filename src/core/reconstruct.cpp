#include "reconstruct.h"

#include "error.h"
#include "large_buffer.h"

#include <algorithm>
#include <vector>

namespace fovea {

namespace {

int64_t floorDiv(int64_t a, int64_t b) {
    const int64_t q = a / b;
    return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}

template <typename T> Volume reconstructAs(const Store& store, int layer) {
    const Layout& layout = store.layout();
    const StoreHeader& h = store.header();
    const int levels = layout.maxLayer();
    const int k = layout.k();
    const int shift = levels - layer;
    const int64_t st = int64_t{1} << shift;
    const int64_t side = layout.rootSide();

    Volume out;
    out.info = volumeInfoOf(h);
    out.info.dims = {(h.dims[0] + st - 1) >> shift, (h.dims[1] + st - 1) >> shift,
                     (h.dims[2] + st - 1) >> shift};
    out.info.spacing = {h.spacing[0] * st, h.spacing[1] * st, h.spacing[2] * st};
    out.voxels.resize(static_cast<size_t>(voxelCount(out.info.dims)));

    // Thesis layers hold sums of 8^shift voxels; lifting layers are already floor means.
    int64_t divisor = 1;
    if (h.transform == Transform::Thesis)
        for (int i = 0; i < shift; ++i) divisor *= 8;
    const int64_t lo = voxelTypeMin(h.storedType), hi = voxelTypeMax(h.storedType);

    LargeBuffer<T> cube(static_cast<size_t>(side * side * side));
    std::vector<T> node(static_cast<size_t>(kSubbands * k * k * k));
    const Dims& grid = layout.rootGrid();
    for (int32_t rz = 0; rz < grid[2]; ++rz)
        for (int32_t ry = 0; ry < grid[1]; ++ry)
            for (int32_t rx = 0; rx < grid[0]; ++rx) {
                for (int level = kAverageLevel; level < layer; ++level) {
                    const int32_t n = level == kAverageLevel ? 1 : (int32_t{1} << level);
                    for (int32_t z = 0; z < n; ++z)
                        for (int32_t y = 0; y < n; ++y)
                            for (int32_t x = 0; x < n; ++x) {
                                const NodeKey global{level, rx * n + x, ry * n + y, rz * n + z};
                                std::span<T> c(node.data(),
                                               static_cast<size_t>(layout.coefficientsIn(global)));
                                store.decode(layout.indexOf(global), c);
                                scatterNode<T>(cube, side, levels, k, {level, x, y, z}, c);
                            }
                }
                inverseCube<T>(h.transform, cube, side, levels, layer);
                // Copy this root's part of the layer out, in voxel units.
                const int64_t rootLayerSide = side >> shift;
                for (int64_t z = 0; z < rootLayerSide; ++z) {
                    const int64_t oz = rz * rootLayerSide + z;
                    if (oz >= out.info.dims[2]) break;
                    for (int64_t y = 0; y < rootLayerSide; ++y) {
                        const int64_t oy = ry * rootLayerSide + y;
                        if (oy >= out.info.dims[1]) break;
                        for (int64_t x = 0; x < rootLayerSide; ++x) {
                            const int64_t ox = rx * rootLayerSide + x;
                            if (ox >= out.info.dims[0]) break;
                            const T v = cube[static_cast<size_t>(((z * side + y) * side + x) * st)];
                            const int64_t voxel = floorDiv(static_cast<int64_t>(v), divisor);
                            out.voxels[static_cast<size_t>(out.index(ox, oy, oz))] =
                                static_cast<int32_t>(std::clamp(voxel, lo, hi));
                        }
                    }
                }
            }
    return out;
}

} // namespace

Volume reconstructLayer(const Store& store, int layer) {
    if (layer < 0 || layer > store.layout().maxLayer())
        fail("{}: layer {} does not exist: the store has layers 0 to {}", store.path(), layer,
             store.layout().maxLayer());
    return store.header().coefficientBits == 32 ? reconstructAs<int32_t>(store, layer)
                                                : reconstructAs<int64_t>(store, layer);
}

} // namespace fovea
