#include "layered_volume.h"

#include "error.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>

namespace fovea {

LayeredVolume::LayeredVolume(const Layout& layout, const VolumeInfo& info, float valueMin,
                             float valueMax)
    : layout_(layout), info_(info), valueMin_(valueMin), valueMax_(valueMax) {
    // The finest tile (level L-1 making layer L) covers 2k voxels; with no detail level the
    // roots (k voxels) are the finest.
    cellSide_ = layout.maxLayer() > 0 ? 2 * int64_t{layout.k()} : int64_t{layout.k()};
    cellShift_ = 0;
    while ((int64_t{1} << cellShift_) < cellSide_) ++cellShift_;
    assert((int64_t{1} << cellShift_) == cellSide_);
    for (int a = 0; a < 3; ++a) cellGrid_[a] = layout.padded()[a] >> cellShift_;
    const size_t cells = static_cast<size_t>(voxelCount(cellGrid_));
    cells_.assign(cells, nullptr);
    generations_.assign(cells, 0);
    cellMin_.assign(cells, 0);
    cellMax_.assign(cells, 0);
}

LayeredVolume LayeredVolume::fromVolume(const Volume& volume, const Layout& layout) {
    assert(volume.info.dims == layout.dims());
    float lo = std::numeric_limits<float>::max(), hi = std::numeric_limits<float>::lowest();
    for (int32_t v : volume.voxels) {
        lo = std::min(lo, static_cast<float>(v));
        hi = std::max(hi, static_cast<float>(v));
    }
    if (volume.voxels.empty()) lo = hi = 0;
    return fromVolume(volume, layout, lo, hi);
}

LayeredVolume LayeredVolume::fromVolume(const Volume& volume, const Layout& layout, float valueMin,
                                        float valueMax) {
    assert(volume.info.dims == layout.dims());
    LayeredVolume out(layout, volume.info, valueMin, valueMax);
    const Dims& dims = volume.info.dims;
    const int64_t side = out.cellSide_;
    for (int64_t cz = 0; cz * side < dims[2]; ++cz)
        for (int64_t cy = 0; cy * side < dims[1]; ++cy)
            for (int64_t cx = 0; cx * side < dims[0]; ++cx) {
                auto tile = std::make_shared<Tile>();
                tile->layer = layout.maxLayer();
                tile->shift = 0;
                tile->origin = {cx * side, cy * side, cz * side};
                tile->side = side;
                tile->values.assign(static_cast<size_t>(side * side * side), 0.0f);
                for (int64_t z = 0; z < side; ++z)
                    for (int64_t y = 0; y < side; ++y)
                        for (int64_t x = 0; x < side; ++x) {
                            const int64_t gx = cx * side + x, gy = cy * side + y,
                                          gz = cz * side + z;
                            if (gx < dims[0] && gy < dims[1] && gz < dims[2])
                                tile->values[static_cast<size_t>((z * side + y) * side + x)] =
                                    static_cast<float>(volume.at(gx, gy, gz));
                        }
                out.place(std::move(tile));
            }
    return out;
}

void LayeredVolume::place(std::shared_ptr<const Tile> tile) {
    assert(tile && tile->side > 0 && tile->layer >= 0 && tile->layer <= layout_.maxLayer());
    const int64_t reach = tile->side << tile->shift; // full-resolution voxels per axis
    const Dims& dims = layout_.dims();
    Dims first{}, last{};
    for (int a = 0; a < 3; ++a) {
        first[a] = tile->origin[a] >> cellShift_;
        last[a] = std::min(cellGrid_[a], (tile->origin[a] + reach + cellSide_ - 1) >> cellShift_);
    }
    for (int64_t cz = first[2]; cz < last[2]; ++cz)
        for (int64_t cy = first[1]; cy < last[1]; ++cy)
            for (int64_t cx = first[0]; cx < last[0]; ++cx) {
                const size_t c = static_cast<size_t>((cz * cellGrid_[1] + cy) * cellGrid_[0] + cx);
                if (cells_[c] && cells_[c]->layer >= tile->layer) continue;
                cells_[c] = tile;
                generations_[c] = nextGeneration_++;
                // The held range of the cell inside the original extent: what skipping reads.
                float lo = std::numeric_limits<float>::max();
                float hi = std::numeric_limits<float>::lowest();
                const int s = tile->shift;
                const int64_t c0[3] = {cx << cellShift_, cy << cellShift_, cz << cellShift_};
                int64_t b[3], e[3];
                for (int a = 0; a < 3; ++a) {
                    const int64_t end = std::min(c0[a] + cellSide_, dims[a]);
                    b[a] = (c0[a] - tile->origin[a]) >> s;
                    e[a] = end > c0[a] ? ((end - 1 - tile->origin[a]) >> s) + 1 : b[a];
                }
                const int64_t n = tile->side;
                for (int64_t z = b[2]; z < e[2]; ++z)
                    for (int64_t y = b[1]; y < e[1]; ++y)
                        for (int64_t x = b[0]; x < e[0]; ++x) {
                            const float v = tile->values[static_cast<size_t>((z * n + y) * n + x)];
                            lo = std::min(lo, v);
                            hi = std::max(hi, v);
                        }
                if (lo > hi) lo = hi = 0; // wholly outside the extent: never sampled
                cellMin_[c] = lo;
                cellMax_[c] = hi;
            }
}

void LayeredVolume::clear() {
    std::fill(cells_.begin(), cells_.end(), nullptr);
    for (auto& g : generations_) g = nextGeneration_++;
}

float LayeredVolume::value(int64_t x, int64_t y, int64_t z) const {
    const Tile* t = cellTile(x >> cellShift_, y >> cellShift_, z >> cellShift_);
    if (!t) return std::numeric_limits<float>::quiet_NaN();
    const int s = t->shift;
    const int64_t n = t->side;
    const int64_t ix = (x - t->origin[0]) >> s, iy = (y - t->origin[1]) >> s,
                  iz = (z - t->origin[2]) >> s;
    return t->values[static_cast<size_t>((iz * n + iy) * n + ix)];
}

int LayeredVolume::layerAt(int64_t x, int64_t y, int64_t z) const {
    const Tile* t = cellTile(x >> cellShift_, y >> cellShift_, z >> cellShift_);
    return t ? t->layer : -1;
}

LayeredVolume LayeredVolume::expandedToFullResolution() const {
    LayeredVolume out(layout_, info_, valueMin_, valueMax_);
    const int64_t side = cellSide_;
    for (int64_t cz = 0; cz < cellGrid_[2]; ++cz)
        for (int64_t cy = 0; cy < cellGrid_[1]; ++cy)
            for (int64_t cx = 0; cx < cellGrid_[0]; ++cx) {
                if (!cellTile(cx, cy, cz)) continue;
                auto tile = std::make_shared<Tile>();
                tile->layer = layout_.maxLayer();
                tile->origin = {cx * side, cy * side, cz * side};
                tile->side = side;
                tile->values.resize(static_cast<size_t>(side * side * side));
                for (int64_t z = 0; z < side; ++z)
                    for (int64_t y = 0; y < side; ++y)
                        for (int64_t x = 0; x < side; ++x)
                            tile->values[static_cast<size_t>((z * side + y) * side + x)] =
                                value(cx * side + x, cy * side + y, cz * side + z);
                out.place(std::move(tile));
            }
    return out;
}

Volume LayeredVolume::holdAtFullResolution() const {
    Volume out;
    out.info = info_;
    out.info.dims = layout_.dims();
    const Dims& d = out.info.dims;
    out.voxels.resize(static_cast<size_t>(voxelCount(d)));
    for (int64_t z = 0; z < d[2]; ++z)
        for (int64_t y = 0; y < d[1]; ++y)
            for (int64_t x = 0; x < d[0]; ++x) {
                const float v = value(x, y, z);
                if (std::isnan(v))
                    fail("voxel ({}, {}, {}) is not held: no tile covers it", x, y, z);
                out.voxels[static_cast<size_t>(out.index(x, y, z))] = static_cast<int32_t>(v);
            }
    return out;
}

} // namespace fovea
