#include "layered_volume.h"

#include "error.h"
#include "parallel.h"

#include <algorithm>
#include <atomic>
#include <cassert>
#include <cmath>
#include <limits>

namespace fovea {

namespace {

uint64_t newContentStamp() {
    static std::atomic<uint64_t> next{1};
    return next++;
}

// In float: every tile's every value goes through here when the tile is made.
inline uint16_t encodeFloat(float x, float y, float z) {
    const float l1 = std::fabs(x) + std::fabs(y) + std::fabs(z);
    if (!(l1 > 0)) return 0;
    const float inv = 1 / l1;
    float px = x * inv, py = y * inv;
    if (z < 0) { // the lower half folds over the diagonals
        const float ox = px;
        px = (1 - std::fabs(py)) * (ox < 0 ? -1.0f : 1.0f);
        py = (1 - std::fabs(ox)) * (py < 0 ? -1.0f : 1.0f);
    }
    // p in [-1, 1] to 1 .. kNormalAxisSteps, p = 0 exactly in the middle.
    constexpr float half = (kNormalAxisSteps - 1) / 2.0f;
    const auto q = [](float p) {
        return static_cast<uint16_t>(
            std::clamp(static_cast<int>((p + 1) * half + 0.5f), 0, kNormalAxisSteps - 1) + 1);
    };
    return static_cast<uint16_t>(q(px) << kNormalAxisBits | q(py));
}

} // namespace

uint16_t encodeNormal(double x, double y, double z) {
    return encodeFloat(static_cast<float>(x), static_cast<float>(y), static_cast<float>(z));
}

std::array<double, 3> decodeNormal(uint16_t code) {
    const int qx = code >> kNormalAxisBits, qy = code & kNormalAxisSteps;
    if (qx == 0 || qy == 0 || qx > kNormalAxisSteps) return {0, 0, 0};
    constexpr double half = (kNormalAxisSteps - 1) / 2.0;
    double px = (qx - 1) / half - 1, py = (qy - 1) / half - 1;
    const double z = 1 - std::fabs(px) - std::fabs(py);
    if (z < 0) {
        const double ox = px;
        px = (1 - std::fabs(py)) * (ox < 0 ? -1 : 1);
        py = (1 - std::fabs(ox)) * (py < 0 ? -1 : 1);
    }
    const double len = std::sqrt(px * px + py * py + z * z);
    return {px / len, py / len, z / len};
}

void computeTileNormals(Tile& tile, const Dims& extent) {
    const int64_t n = tile.side;
    const int s = tile.shift;
    tile.normals.assign(tile.values.size(), 0);
    // Values per axis whose voxel starts inside the extent; the rest are never read.
    int64_t m[3];
    for (int a = 0; a < 3; ++a)
        m[a] = std::clamp<int64_t>((extent[a] - tile.origin[a] + (int64_t{1} << s) - 1) >> s, 0, n);
    const float* v = tile.values.data();
    const int64_t stride[3] = {1, n, n * n};
    // The difference along one axis at the border: one-sided at the tile's, and beyond the
    // extent values count as 0 (whatever the padding holds), so that a cut through the volume
    // is lit as the face it is.
    auto border = [&](const int64_t p[3], int64_t i, int a) {
        const bool hiOut = p[a] + 1 >= m[a] && tile.origin[a] + ((p[a] + 1) << s) >= extent[a];
        const bool loOut = p[a] == 0 && tile.origin[a] == 0;
        const int64_t lo = p[a] > 0 || loOut ? 1 : 0;
        const int64_t hi = p[a] + 1 < m[a] || hiOut ? 1 : 0;
        const float up = hiOut ? 0.0f : v[i + hi * stride[a]];
        const float down = loOut ? 0.0f : v[i - lo * stride[a]];
        return lo + hi == 0 ? 0.0f : (up - down) / static_cast<float>(lo + hi);
    };
    for (int64_t z = 0; z < m[2]; ++z)
        for (int64_t y = 0; y < m[1]; ++y) {
            const bool inner = z > 0 && z + 1 < m[2] && y > 0 && y + 1 < m[1];
            for (int64_t x = 0; x < m[0]; ++x) {
                const int64_t i = (z * n + y) * n + x;
                float g[3];
                if (inner && x > 0 && x + 1 < m[0]) {
                    g[0] = (v[i + 1] - v[i - 1]) * 0.5f;
                    g[1] = (v[i + n] - v[i - n]) * 0.5f;
                    g[2] = (v[i + n * n] - v[i - n * n]) * 0.5f;
                } else {
                    const int64_t p[3] = {x, y, z};
                    for (int a = 0; a < 3; ++a) g[a] = border(p, i, a);
                }
                tile.normals[static_cast<size_t>(i)] = encodeFloat(g[0], g[1], g[2]);
            }
        }
}

LayeredVolume::LayeredVolume(const Layout& layout, const VolumeInfo& info, float valueMin,
                             float valueMax)
    : layout_(layout), info_(info), valueMin_(valueMin), valueMax_(valueMax),
      contentStamp_(newContentStamp()) {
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
    cellDirty_.assign(cells, 0);
    for (int a = 0; a < 3; ++a) brickGrid_[a] = layout.padded()[a] >> kBrickShift;
    const size_t bricks = static_cast<size_t>(voxelCount(brickGrid_));
    brickBins_.assign(bricks, kEmptyBrick);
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
                computeTileNormals(*tile, dims);
                out.place(std::move(tile));
            }
    return out;
}

template <typename Replace>
void LayeredVolume::replaceCells(const Tile& footprint, const Replace& replace) {
    const int64_t reach = footprint.side << footprint.shift; // full-resolution voxels per axis
    Dims first{}, last{};
    for (int a = 0; a < 3; ++a) {
        first[a] = footprint.origin[a] >> cellShift_;
        last[a] =
            std::min(cellGrid_[a], (footprint.origin[a] + reach + cellSide_ - 1) >> cellShift_);
    }
    for (int64_t cz = first[2]; cz < last[2]; ++cz)
        for (int64_t cy = first[1]; cy < last[1]; ++cy)
            for (int64_t cx = first[0]; cx < last[0]; ++cx) {
                const size_t c = cellIndex(cx, cy, cz);
                if (!replace(cells_[c])) continue;
                generations_[c] = nextGeneration_++;
                contentStamp_ = newContentStamp();
                if (!cellDirty_[c]) {
                    cellDirty_[c] = 1;
                    dirtyCells_.push_back(static_cast<int64_t>(c));
                }
            }
}

void LayeredVolume::place(std::shared_ptr<const Tile> tile) {
    assert(tile && tile->side > 0 && tile->layer >= 0 && tile->layer <= layout_.maxLayer());
    replaceCells(*tile, [&](std::shared_ptr<const Tile>& cell) {
        if (cell && cell->layer >= tile->layer) return false;
        cell = tile;
        return true;
    });
}

void LayeredVolume::revert(const Tile& tile, std::shared_ptr<const Tile> coarser) {
    replaceCells(tile, [&](std::shared_ptr<const Tile>& cell) {
        if (cell.get() != &tile) return false;
        cell = coarser;
        return true;
    });
}

const std::vector<uint32_t>& LayeredVolume::brickBins(int threads) const {
    const std::lock_guard lock(bricksLock_.mutex);
    if (!dirtyCells_.empty()) {
        // Each brick once, however many of the cells it reads changed.
        if (++brickStamp_ == 0) {
            std::fill(brickStamps_.begin(), brickStamps_.end(), 0);
            brickStamp_ = 1;
        }
        if (brickStamps_.size() != brickBins_.size()) brickStamps_.assign(brickBins_.size(), 0);
        // A handful of changed cells is not worth a thread.
        const int shares = dirtyCells_.size() < 8 ? 1 : std::clamp(threads, 1, 64);
        onThreads(shares, [&](int share) { updateBricks(share, shares); });
        for (int64_t c : dirtyCells_) cellDirty_[static_cast<size_t>(c)] = 0;
        dirtyCells_.clear();
    }
    return brickBins_;
}

namespace {

// l, h taken down to the min and up to the max of a box's 8 corners among a tile's values (the
// offsets already times the strides): a brick of a coarse tile reads at most two values per axis.
inline void cornersMinMax(const float* v, int64_t x0, int64_t x1, int64_t y0, int64_t y1,
                          int64_t z0, int64_t z1, float& l, float& h) {
    const float corners[8] = {v[z0 + y0 + x0], v[z0 + y0 + x1], v[z0 + y1 + x0], v[z0 + y1 + x1],
                              v[z1 + y0 + x0], v[z1 + y0 + x1], v[z1 + y1 + x0], v[z1 + y1 + x1]};
    for (const float x : corners) {
        l = x < l ? x : l;
        h = x > h ? x : h;
    }
}

} // namespace

void LayeredVolume::updateBricks(int share, int shares) const {
    constexpr int64_t side = int64_t{1} << kBrickShift;
    const Dims& dims = layout_.dims();
    const int perCell = cellShift_ - kBrickShift; // bricks per cell: 2^perCell per axis
    Dims bEnd{};
    for (int a = 0; a < 3; ++a)
        bEnd[a] = std::min(brickGrid_[a], (dims[a] + side - 1) >> kBrickShift);
    // The first of this share's slices at or after z.
    auto firstOfShare = [&](int64_t z) { return z + ((share - z) % shares + shares) % shares; };
    constexpr float inf = std::numeric_limits<float>::infinity();
    const ClassifyTable::Binning binning = ClassifyTable::binning(valueMin_, valueMax_);
    for (int64_t cell : dirtyCells_) {
        const int64_t c[3] = {cell % cellGrid_[0], cell / cellGrid_[0] % cellGrid_[1],
                              cell / (cellGrid_[0] * cellGrid_[1])};
        // The bricks over the cell, and the ones just before it, whose + border the cell holds.
        int64_t b0[3], b1[3];
        bool none = false;
        for (int a = 0; a < 3; ++a) {
            b0[a] = std::max<int64_t>(0, (c[a] << perCell) - 1);
            b1[a] = std::min(bEnd[a], (c[a] + 1) << perCell);
            none |= b0[a] >= b1[a];
        }
        if (none) continue;
        // The cell's own bricks, where, for the last brick along an axis, its tile holds the
        // next cell along it too: every such brick reads one box of that tile, found from
        // tables per axis (the loop below, without its per-brick lookups: the same bins); where
        // the tile is coarse (a coarse voxel spans a brick or more) at most two values per
        // axis. The others are left to the loop below.
        const Tile* whole = cellTile(c[0], c[1], c[2]);
        bool alongToo[3] = {false, false, false}; // the next cell along the axis holds it too
        for (int a = 0; a < 3 && whole; ++a) {
            int64_t n[3] = {c[0], c[1], c[2]};
            ++n[a];
            alongToo[a] = n[a] >= cellGrid_[a] || cellTile(n[0], n[1], n[2]) == whole;
        }
        for (int d = 3; d < 8 && whole; ++d) { // the cells diagonally after, where both hold it
            const int64_t n[3] = {c[0] + (d & 1), c[1] + (d >> 1 & 1), c[2] + (d >> 2 & 1)};
            bool needed = true;
            for (int a = 0; a < 3; ++a) needed &= !(d >> a & 1) || alongToo[a];
            if (needed && n[0] < cellGrid_[0] && n[1] < cellGrid_[1] && n[2] < cellGrid_[2] &&
                cellTile(n[0], n[1], n[2]) != whole)
                whole = nullptr;
        }
        if (whole) {
            constexpr int64_t kMax = 64; // bricks per cell and axis, at most
            int64_t own0[3], own1[3], first[3][kMax], last[3][kMax];
            const int64_t stride[3] = {1, whole->side, whole->side * whole->side};
            bool fits = true;
            for (int a = 0; a < 3; ++a) {
                own0[a] = c[a] << perCell;
                own1[a] = alongToo[a] ? b1[a] : std::min(b1[a], ((c[a] + 1) << perCell) - 1);
                fits &= own1[a] - own0[a] <= kMax;
                for (int64_t b = own0[a]; b < own1[a] && fits; ++b) {
                    const int64_t lo = b * side, hi = std::min((b + 1) * side, dims[a] - 1);
                    first[a][b - own0[a]] = ((lo - whole->origin[a]) >> whole->shift) * stride[a];
                    last[a][b - own0[a]] = ((hi - whole->origin[a]) >> whole->shift) * stride[a];
                }
            }
            const float* v = whole->values.data();
            const bool coarse = whole->shift >= kBrickShift;
            for (int64_t bz = firstOfShare(own0[2]); bz < own1[2] && fits; bz += shares)
                for (int64_t by = own0[1]; by < own1[1]; ++by)
                    for (int64_t bx = own0[0]; bx < own1[0]; ++bx) {
                        const size_t idx =
                            static_cast<size_t>((bz * brickGrid_[1] + by) * brickGrid_[0] + bx);
                        if (brickStamps_[idx] == brickStamp_) continue;
                        brickStamps_[idx] = brickStamp_;
                        const int64_t x0 = first[0][bx - own0[0]], x1 = last[0][bx - own0[0]];
                        const int64_t y0 = first[1][by - own0[1]], y1 = last[1][by - own0[1]];
                        const int64_t z0 = first[2][bz - own0[2]], z1 = last[2][bz - own0[2]];
                        float l = inf, h = -inf;
                        if (coarse) {
                            cornersMinMax(v, x0, x1, y0, y1, z0, z1, l, h);
                        } else {
                            for (int64_t z = z0; z <= z1; z += stride[2])
                                for (int64_t y = y0; y <= y1; y += stride[1])
                                    for (int64_t x = x0; x <= x1; ++x) {
                                        const float w = v[z + y + x];
                                        l = w < l ? w : l;
                                        h = w > h ? w : h;
                                    }
                        }
                        brickBins_[idx] = static_cast<uint32_t>(ClassifyTable::binOf(l, binning)) |
                                          static_cast<uint32_t>(ClassifyTable::binOf(h, binning))
                                              << 16;
                    }
        }
        for (int64_t bz = firstOfShare(b0[2]); bz < b1[2]; bz += shares)
            for (int64_t by = b0[1]; by < b1[1]; ++by)
                for (int64_t bx = b0[0]; bx < b1[0]; ++bx) {
                    const size_t idx =
                        static_cast<size_t>((bz * brickGrid_[1] + by) * brickGrid_[0] + bx);
                    if (brickStamps_[idx] == brickStamp_) continue;
                    brickStamps_[idx] = brickStamp_;
                    // The voxels a sample in this brick reads: the brick and one more on + sides.
                    const int64_t bc[3] = {bx, by, bz};
                    int64_t lo[3], hi[3]; // inclusive
                    int64_t clo[3], chi[3];
                    for (int a = 0; a < 3; ++a) {
                        lo[a] = bc[a] * side;
                        hi[a] = std::min((bc[a] + 1) * side, dims[a] - 1);
                        clo[a] = lo[a] >> cellShift_;
                        chi[a] = hi[a] >> cellShift_;
                    }
                    float l = inf, h = -inf;
                    // Each tile is read at its own resolution: a coarse tile gives a brick one
                    // or two values, not 125. Where every cell read holds the same tile (inside
                    // a cell, or inside a coarse tile spanning several) it is one box of it.
                    const Tile* t0 = cellTile(clo[0], clo[1], clo[2]);
                    bool oneTile = true;
                    for (int64_t cz = clo[2]; cz <= chi[2] && oneTile; ++cz)
                        for (int64_t cy = clo[1]; cy <= chi[1] && oneTile; ++cy)
                            for (int64_t cx = clo[0]; cx <= chi[0] && oneTile; ++cx)
                                oneTile = cellTile(cx, cy, cz) == t0;
                    auto scan = [&](const Tile& t, const int64_t r0[3], const int64_t r1[3]) {
                        int64_t t0i[3], t1i[3];
                        for (int a = 0; a < 3; ++a) {
                            t0i[a] = (r0[a] - t.origin[a]) >> t.shift;
                            t1i[a] = (r1[a] - t.origin[a]) >> t.shift;
                        }
                        const int64_t n = t.side;
                        if (t1i[0] - t0i[0] <= 1 && t1i[1] - t0i[1] <= 1 && t1i[2] - t0i[2] <= 1) {
                            // A coarse tile gives a brick at most 2 values per axis: the 8
                            // corners (some maybe the same), without the loops.
                            const float* v = t.values.data();
                            const int64_t x0 = t0i[0], x1 = t1i[0];
                            const int64_t y0 = t0i[1] * n, y1 = t1i[1] * n;
                            const int64_t z0 = t0i[2] * n * n, z1 = t1i[2] * n * n;
                            cornersMinMax(v, x0, x1, y0, y1, z0, z1, l, h);
                            return;
                        }
                        for (int64_t z = t0i[2]; z <= t1i[2]; ++z)
                            for (int64_t y = t0i[1]; y <= t1i[1]; ++y) {
                                const float* row = t.values.data() + (z * n + y) * n;
                                for (int64_t x = t0i[0]; x <= t1i[0]; ++x) {
                                    l = row[x] < l ? row[x] : l;
                                    h = row[x] > h ? row[x] : h;
                                }
                            }
                    };
                    if (oneTile) {
                        if (t0) scan(*t0, lo, hi);
                    } else {
                        for (int64_t cz = clo[2]; cz <= chi[2]; ++cz)
                            for (int64_t cy = clo[1]; cy <= chi[1]; ++cy)
                                for (int64_t cx = clo[0]; cx <= chi[0]; ++cx) {
                                    const Tile* t = cellTile(cx, cy, cz);
                                    if (!t) continue; // not held: samples reading it are skipped
                                    const int64_t cc[3] = {cx, cy, cz};
                                    int64_t r0[3], r1[3];
                                    for (int a = 0; a < 3; ++a) {
                                        r0[a] = std::max(lo[a], cc[a] << cellShift_);
                                        r1[a] =
                                            std::min(hi[a], (cc[a] << cellShift_) + cellSide_ - 1);
                                    }
                                    scan(*t, r0, r1);
                                }
                    }
                    brickBins_[idx] =
                        l <= h ? static_cast<uint32_t>(ClassifyTable::binOf(l, binning)) |
                                     static_cast<uint32_t>(ClassifyTable::binOf(h, binning)) << 16
                               : kEmptyBrick;
                }
    }
}

void LayeredVolume::clear() {
    std::fill(cells_.begin(), cells_.end(), nullptr);
    for (auto& g : generations_) g = nextGeneration_++;
    contentStamp_ = newContentStamp();
    std::fill(brickBins_.begin(), brickBins_.end(), kEmptyBrick);
    for (int64_t c : dirtyCells_) cellDirty_[static_cast<size_t>(c)] = 0;
    dirtyCells_.clear();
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
                computeTileNormals(*tile, layout_.dims());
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
