#include "layered_volume.h"

#include "error.h"
#include "parallel.h"

#include <algorithm>
#include <atomic>
#include <bit>
#include <cassert>
#include <cmath>
#include <cstring>
#include <limits>
#include <type_traits>
#include <utility>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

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
    // The two lists of changed bricks (swapped every update) get room for every brick now,
    // written once: an update never grows them nor pays the first touch of their pages (about
    // 9 us a page on our machines; 0.5 ms of a region-based iteration 2 on the MRI head).
    changedBy_.resize(1);
    for (std::vector<uint32_t>* list : {&changedBy_[0], &bricksChanged_}) {
        list->assign(bricks, 0);
        list->clear();
    }
    bricksStamp_ = contentStamp_;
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
        // The cells before a dirty one (its - neighbours, diagonals too) whose last bricks'
        // + border it holds, each once with the directions it was reached from.
        if (cellAfterDirty_.size() != cells_.size()) cellAfterDirty_.assign(cells_.size(), 0);
        beforeDirty_.clear();
        const Dims& dims = layout_.dims();
        for (const int64_t cell : dirtyCells_) {
            const int64_t c[3] = {cell % cellGrid_[0], cell / cellGrid_[0] % cellGrid_[1],
                                  cell / (cellGrid_[0] * cellGrid_[1])};
            // A cell past the extent (the padding) is never read.
            if (c[0] * cellSide_ >= dims[0] || c[1] * cellSide_ >= dims[1] ||
                c[2] * cellSide_ >= dims[2])
                continue;
            for (int e = 1; e < 8; ++e) {
                const int64_t n[3] = {c[0] - (e & 1), c[1] - (e >> 1 & 1), c[2] - (e >> 2 & 1)};
                if (n[0] < 0 || n[1] < 0 || n[2] < 0) continue;
                const size_t ni = cellIndex(n[0], n[1], n[2]);
                if (cellDirty_[ni]) continue; // done whole anyway
                if (!cellAfterDirty_[ni]) beforeDirty_.push_back(static_cast<int64_t>(ni));
                cellAfterDirty_[ni] = static_cast<uint8_t>(cellAfterDirty_[ni] | 1 << e);
            }
        }
        // A handful of changed cells is not worth a thread.
        const int shares = dirtyCells_.size() < 8 ? 1 : std::clamp(threads, 1, 64);
        // (Each on its own: the constructor makes the first changed list, not its scratch.)
        if (changedBy_.size() < static_cast<size_t>(shares))
            changedBy_.resize(static_cast<size_t>(shares));
        if (scratch_.size() < static_cast<size_t>(shares))
            scratch_.resize(static_cast<size_t>(shares));
        // Room for every brick the update may change, so the lists do not grow by copies (pages
        // of the room not written are never touched).
        const int64_t perCell = std::max<int64_t>(1, cellSide_ >> kBrickShift);
        const size_t most =
            std::min(brickBins_.size(), (dirtyCells_.size() + beforeDirty_.size()) *
                                            static_cast<size_t>(perCell * perCell * perCell + 8));
        onThreads(shares, [&](int share) {
            std::vector<uint32_t>& changed = changedBy_[static_cast<size_t>(share)];
            changed.clear();
            changed.reserve(shares == 1 ? most : most / static_cast<size_t>(shares) + 64);
            updateBricks(share, shares);
        });
        // One share's list is taken as it is (the buffers swap, so neither is made afresh).
        bricksChanged_.clear();
        if (shares == 1) bricksChanged_.swap(changedBy_[0]);
        for (int share = 0; share < shares && shares > 1; ++share) {
            const std::vector<uint32_t>& part = changedBy_[static_cast<size_t>(share)];
            bricksChanged_.insert(bricksChanged_.end(), part.begin(), part.end());
        }
        bricksFrom_ = bricksStamp_;
        bricksStamp_ = contentStamp_;
        for (int64_t c : dirtyCells_) cellDirty_[static_cast<size_t>(c)] = 0;
        dirtyCells_.clear();
        for (int64_t c : beforeDirty_) cellAfterDirty_[static_cast<size_t>(c)] = 0;
        beforeDirty_.clear();
    }
    return brickBins_;
}

LayeredVolume::BrickUpdate LayeredVolume::lastBrickUpdate() const {
    const std::lock_guard lock(bricksLock_.mutex);
    if (!dirtyCells_.empty() || bricksStamp_ != contentStamp_ || bricksFrom_ == 0) return {};
    return {bricksFrom_, &bricksChanged_};
}

namespace {

// The sizes of a grid of positions (g per axis), of the bricks over it (nb per axis) and the
// positions a brick steps (p: it reads p + 1).
struct RuntimeShape {
    int64_t g_[3], p_[3], nb_[3];
    int64_t g(int a) const { return g_[a]; }
    int64_t p(int a) const { return p_[a]; }
    int64_t nb(int a) const { return nb_[a]; }
};

// Each brick's min and max over its box of a grid (NaN: nothing held), one axis after the
// other: z over whole planes, then y over rows, then x. (w < l ? w : l keeps l where w is NaN.)
struct BoxPasses {
    const float* grid;
    float *lo1, *hi1; // nb(2) planes of g(1) rows
    float *lo2, *hi2; // nb(2) · nb(1) rows
    float *lo, *hi;   // per brick, x fastest

    void run(const RuntimeShape& s) const {
        constexpr float inf = std::numeric_limits<float>::infinity();
        const int64_t g0 = s.g(0), plane = s.g(1) * g0;
        for (int64_t bz = 0; bz < s.nb(2); ++bz) {
            float* __restrict__ l = lo1 + bz * plane;
            float* __restrict__ h = hi1 + bz * plane;
            for (int64_t i = 0; i < plane; ++i) {
                l[i] = inf;
                h[i] = -inf;
            }
            for (int64_t z = bz * s.p(2); z <= (bz + 1) * s.p(2); ++z) {
                const float* __restrict__ w = grid + z * plane;
                for (int64_t i = 0; i < plane; ++i) {
                    l[i] = w[i] < l[i] ? w[i] : l[i];
                    h[i] = w[i] > h[i] ? w[i] : h[i];
                }
            }
        }
        for (int64_t bz = 0; bz < s.nb(2); ++bz)
            for (int64_t by = 0; by < s.nb(1); ++by) {
                float* __restrict__ l = lo2 + (bz * s.nb(1) + by) * g0;
                float* __restrict__ h = hi2 + (bz * s.nb(1) + by) * g0;
                const float* __restrict__ rl = lo1 + bz * plane + by * s.p(1) * g0;
                const float* __restrict__ rh = hi1 + bz * plane + by * s.p(1) * g0;
                for (int64_t x = 0; x < g0; ++x) {
                    l[x] = rl[x];
                    h[x] = rh[x];
                }
                for (int64_t y = 1; y <= s.p(1); ++y)
                    for (int64_t x = 0; x < g0; ++x) {
                        l[x] = rl[y * g0 + x] < l[x] ? rl[y * g0 + x] : l[x];
                        h[x] = rh[y * g0 + x] > h[x] ? rh[y * g0 + x] : h[x];
                    }
            }
        for (int64_t row = 0; row < s.nb(2) * s.nb(1); ++row)
            for (int64_t bx = 0; bx < s.nb(0); ++bx) {
                const float* rl = lo2 + row * g0 + bx * s.p(0);
                const float* rh = hi2 + row * g0 + bx * s.p(0);
                float l = rl[0], h = rh[0];
                for (int64_t x = 1; x <= s.p(0); ++x) {
                    l = rl[x] < l ? rl[x] : l;
                    h = rh[x] > h ? rh[x] : h;
                }
                lo[row * s.nb(0) + bx] = l;
                hi[row * s.nb(0) + bx] = h;
            }
    }
};

// At least n floats; never shrunk, so that a cell after a smaller one does not zero its room.
inline void growScratch(std::vector<float>& scratch, int64_t n) {
    if (scratch.size() < static_cast<size_t>(n)) scratch.resize(static_cast<size_t>(n));
}

// Four floats: one per brick of a row of a 16-voxel cell (bricks 0 .. 3 along x).
#if defined(__SSE2__)
struct F4 {
    __m128 v;
    static F4 load(const float* p) { return {_mm_loadu_ps(p)}; }
    static F4 all(float x) { return {_mm_set1_ps(x)}; }
    static F4 of(float a, float b, float c, float d) { return {_mm_setr_ps(a, b, c, d)}; }
    // Lanes 0 and 2 of a, then of b: the even positions of 8 floats.
    static F4 evens(F4 a, F4 b) { return {_mm_shuffle_ps(a.v, b.v, _MM_SHUFFLE(2, 0, 2, 0))}; }
    static F4 odds(F4 a, F4 b) { return {_mm_shuffle_ps(a.v, b.v, _MM_SHUFFLE(3, 1, 3, 1))}; }
    // (w1, w2, w3, x): the lanes one on, x last.
    static F4 shiftIn(F4 w, float x) {
        const __m128 t = _mm_move_ss(w.v, _mm_set_ss(x));
        return {_mm_shuffle_ps(t, t, _MM_SHUFFLE(0, 3, 2, 1))};
    }
    // Rows a, b, c, d to columns: a = (a0, b0, c0, d0), b = (a1, b1, c1, d1), ...
    static void transpose(F4& a, F4& b, F4& c, F4& d) { _MM_TRANSPOSE4_PS(a.v, b.v, c.v, d.v); }
    void store(float* p) const { _mm_storeu_ps(p, v); }
};
// w < l ? w : l per lane (minps): l stays where w is NaN.
inline F4 min4(F4 w, F4 l) {
    return {_mm_min_ps(w.v, l.v)};
}
inline F4 max4(F4 w, F4 h) {
    return {_mm_max_ps(w.v, h.v)};
}
#else
struct F4 {
    float v[4];
    static F4 load(const float* p) { return {{p[0], p[1], p[2], p[3]}}; }
    static F4 all(float x) { return {{x, x, x, x}}; }
    static F4 of(float a, float b, float c, float d) { return {{a, b, c, d}}; }
    static F4 evens(F4 a, F4 b) { return {{a.v[0], a.v[2], b.v[0], b.v[2]}}; }
    static F4 odds(F4 a, F4 b) { return {{a.v[1], a.v[3], b.v[1], b.v[3]}}; }
    static F4 shiftIn(F4 w, float x) { return {{w.v[1], w.v[2], w.v[3], x}}; }
    static void transpose(F4& a, F4& b, F4& c, F4& d) {
        const F4 r[4] = {a, b, c, d};
        F4* out[4] = {&a, &b, &c, &d};
        for (int i = 0; i < 4; ++i)
            for (int j = 0; j < 4; ++j) out[i]->v[j] = r[j].v[i];
    }
    void store(float* p) const { std::copy(v, v + 4, p); }
};
inline F4 min4(F4 w, F4 l) {
    for (int i = 0; i < 4; ++i) l.v[i] = w.v[i] < l.v[i] ? w.v[i] : l.v[i];
    return l;
}
inline F4 max4(F4 w, F4 h) {
    for (int i = 0; i < 4; ++i) h.v[i] = w.v[i] > h.v[i] ? w.v[i] : h.v[i];
    return h;
}
#endif

// ClassifyTable::binOf of 4 bricks' min and max, as first | last << 16, kEmptyBrick where
// min > max (nothing held); which of them differ from 4 bins stored.
struct Bins4 {
#if defined(__SSE2__)
    __m128 base, scale, half, top;
    __m128i empty;
    explicit Bins4(ClassifyTable::Binning b)
        : base(_mm_set1_ps(b.lo)), scale(_mm_set1_ps(b.scale)), half(_mm_set1_ps(0.5f)),
          top(_mm_set1_ps(static_cast<float>(ClassifyTable::kBins - 1))),
          empty(_mm_set1_epi32(static_cast<int>(LayeredVolume::kEmptyBrick))) {}
    // Bit i set where brick i's bins differ from old[i]; out: the bins.
    unsigned operator()(const float* lo, const float* hi, const uint32_t* old,
                        uint32_t out[4]) const {
        const __m128 l = _mm_loadu_ps(lo), h = _mm_loadu_ps(hi);
        // (v - lo) · scale + 0.5, clamped to [0, kBins - 1], truncated: binOf's steps in order.
        auto bin = [&](__m128 v) {
            const __m128 f = _mm_add_ps(_mm_mul_ps(_mm_sub_ps(v, base), scale), half);
            return _mm_cvttps_epi32(_mm_min_ps(_mm_max_ps(f, _mm_setzero_ps()), top));
        };
        __m128i bins = _mm_or_si128(bin(l), _mm_slli_epi32(bin(h), 16));
        const __m128i none = _mm_castps_si128(_mm_cmpgt_ps(l, h));
        bins = _mm_or_si128(_mm_andnot_si128(none, bins), _mm_and_si128(none, empty));
        _mm_storeu_si128(reinterpret_cast<__m128i*>(out), bins);
        const __m128i same =
            _mm_cmpeq_epi32(bins, _mm_loadu_si128(reinterpret_cast<const __m128i*>(old)));
        return ~static_cast<unsigned>(_mm_movemask_ps(_mm_castsi128_ps(same))) & 15u;
    }
#else
    ClassifyTable::Binning b;
    explicit Bins4(ClassifyTable::Binning binning) : b(binning) {}
    unsigned operator()(const float* lo, const float* hi, const uint32_t* old,
                        uint32_t out[4]) const {
        unsigned differ = 0;
        for (int i = 0; i < 4; ++i) {
            out[i] = lo[i] <= hi[i]
                         ? static_cast<uint32_t>(ClassifyTable::binOf(lo[i], b)) |
                               static_cast<uint32_t>(ClassifyTable::binOf(hi[i], b)) << 16
                         : LayeredVolume::kEmptyBrick;
            differ |= out[i] != old[i] ? 1u << i : 0u;
        }
        return differ;
    }
#endif
};

// The bricks of a 16-voxel cell by parts. A brick reads voxels 4b .. 4b + 4 along each axis:
// its cell's, and for the last brick (b = 3) the next cell's first. So its box is the union of
// up to 8 parts, one per cell read (the cell + d, d's bits x, y, z: along the axes of d the next
// cell's first plane, along the others the cell's voxels of the brick), and each part reads one
// tile, at the tile's own resolution (a brick of a shift-2 tile reads 2 values an axis, of a
// shift-4 tile one), not on a grid as fine as the finest tile around. The parts whose cells one
// tile holds are read as one: there the last brick's values run on into the next cell's.
// A tile's values are numbers (never NaN): what is not held is a part not read, and a brick no
// part reads keeps min +inf and max -inf, which bin as kEmptyBrick.
struct PartAxis {
    int64_t b0, b1;       // the bricks it reads for (local, inclusive)
    int64_t lo[4], hi[4]; // without a pattern, per brick in b0 .. b1: the values read
    int64_t first, last;  // the values read along the axis (tile indices), lo[b0] .. hi[b1]
    // 2 min(shift, 4) + ext where the bricks read a fixed pattern of values from `first` (the
    // cell's first: the extent does not cut the cell, and every brick is done or the axis is x,
    // where a row's 4 bricks cost as one; ext: brick 3 reads on into the next cell's first
    // value), else -1: by lo and hi.
    int pattern;
};

// The values brick b of a pattern reads, after the cell's first: a tile at 2^s voxels a value
// (s at most 4: then one value over the cell), ext as in PartAxis::pattern.
constexpr int patternLo(int s, int b) {
    return (4 * b) >> s;
}
constexpr int patternHi(int s, bool ext, int b) {
    return b < 3 ? (4 * b + 4) >> s : (ext ? 16 >> s : 15 >> s);
}

// A row of a pattern along x to its 4 bricks' min and max (src: the cell's first value).
template <int S, bool Ext> inline void xPattern(const float* src, F4& l, F4& h) {
    constexpr int next = 16 >> S; // the next cell's first value
    if constexpr (S == 0) {       // brick b reads values 4b .. 4b + 4
        F4 a = F4::load(src), b = F4::load(src + 4), c = F4::load(src + 8), d = F4::load(src + 12);
        F4::transpose(a, b, c, d); // a = (v0, v4, v8, v12), b = (v1, v5, v9, v13), ...
        const F4 n = F4::shiftIn(a, Ext ? src[next] : src[15]);
        l = min4(n, min4(min4(a, b), min4(c, d)));
        h = max4(n, max4(max4(a, b), max4(c, d)));
    } else if constexpr (S == 1) { // 2b .. 2b + 2
        const F4 lo = F4::load(src), hi = F4::load(src + 4);
        const F4 e = F4::evens(lo, hi), o = F4::odds(lo, hi);
        const F4 n = F4::shiftIn(e, Ext ? src[next] : src[7]);
        l = min4(n, min4(e, o));
        h = max4(n, max4(e, o));
    } else if constexpr (S == 2) { // b .. b + 1
        const F4 a = F4::load(src);
        const F4 n = Ext ? F4::load(src + 1) : F4::shiftIn(a, src[3]);
        l = min4(n, a);
        h = max4(n, a);
    } else if constexpr (S == 3) { // 0, 0 .. 1, 1, 1
        const F4 a = F4::of(src[0], src[0], src[1], src[1]);
        const F4 b = F4::of(src[0], src[1], src[1], Ext ? src[next] : src[1]);
        l = min4(b, a);
        h = max4(b, a);
    } else { // one value over the cell
        l = F4::of(src[0], src[0], src[0], Ext ? std::min(src[0], src[next]) : src[0]);
        h = F4::of(src[0], src[0], src[0], Ext ? std::max(src[0], src[next]) : src[0]);
    }
}

// Any row along x (row: the tile's row), brick by brick over its values; lanes of bricks not
// read for hold nothing.
inline void xAny(const float* row, const PartAxis& x, F4& l, F4& h) {
    constexpr float inf = std::numeric_limits<float>::infinity();
    float lo[4] = {inf, inf, inf, inf}, hi[4] = {-inf, -inf, -inf, -inf};
    for (int64_t b = x.b0; b <= x.b1; ++b)
        for (int64_t i = x.lo[b]; i <= x.hi[b]; ++i) {
            lo[b] = std::min(lo[b], row[i]);
            hi[b] = std::max(hi[b], row[i]);
        }
    l = F4::load(lo);
    h = F4::load(hi);
}

// Calls f(S, Ext) (std::integral_constant, std::bool_constant) for a pattern (>= 0).
template <typename F> inline void withPattern(int pattern, const F& f) {
    using Yes = std::true_type;
    using No = std::false_type;
    switch (pattern) {
    case 0:
        return f(std::integral_constant<int, 0>{}, No{});
    case 1:
        return f(std::integral_constant<int, 0>{}, Yes{});
    case 2:
        return f(std::integral_constant<int, 1>{}, No{});
    case 3:
        return f(std::integral_constant<int, 1>{}, Yes{});
    case 4:
        return f(std::integral_constant<int, 2>{}, No{});
    case 5:
        return f(std::integral_constant<int, 2>{}, Yes{});
    case 6:
        return f(std::integral_constant<int, 3>{}, No{});
    case 7:
        return f(std::integral_constant<int, 3>{}, Yes{});
    case 8:
        return f(std::integral_constant<int, 4>{}, No{});
    default:
        return f(std::integral_constant<int, 4>{}, Yes{});
    }
}

// Brick B of a pattern: the min (max) of its elements of l (h) (4 lanes each, `stride` floats
// apart, from the cell's first value) to ol (oh), or (Acc) with what is there.
template <int S, bool Ext, bool Acc, int B>
inline void reduceBrick(const float* l, const float* h, int64_t stride, float* ol, float* oh) {
    constexpr int lo = patternLo(S, B), more = patternHi(S, Ext, B) - lo + (Acc ? 1 : 0);
    F4 a = Acc ? F4::load(ol) : F4::load(l + lo * stride);
    F4 c = Acc ? F4::load(oh) : F4::load(h + lo * stride);
    constexpr int from = lo + (Acc ? 0 : 1);
    [&]<int... I>(std::integer_sequence<int, I...>) {
        ((a = min4(F4::load(l + (from + I) * stride), a),
          c = max4(F4::load(h + (from + I) * stride), c)),
         ...);
    }
    (std::make_integer_sequence<int, more>{});
    a.store(ol);
    c.store(oh);
}

// For n groups of elements (`step` floats apart), each brick's min and max along an axis: to
// ol, oh + b·os (+ the group · outStep), or (Acc) with what is there. By the axis's pattern, or
// its lo and hi (elements from `first`) for its bricks b0 .. b1.
template <bool Acc>
void reduce(const PartAxis& ax, int64_t n, int64_t step, int64_t outStep, const float* l,
            const float* h, int64_t stride, float* ol, float* oh, int64_t os) {
    if (ax.pattern >= 0) {
        withPattern(ax.pattern, [&](auto s, auto ext) {
            constexpr int S = decltype(s)::value;
            constexpr bool E = decltype(ext)::value;
            for (int64_t g = 0; g < n; ++g) {
                const float* gl = l + g * step;
                const float* gh = h + g * step;
                float* dl = ol + g * outStep;
                float* dh = oh + g * outStep;
                reduceBrick<S, E, Acc, 0>(gl, gh, stride, dl, dh);
                reduceBrick<S, E, Acc, 1>(gl, gh, stride, dl + os, dh + os);
                reduceBrick<S, E, Acc, 2>(gl, gh, stride, dl + 2 * os, dh + 2 * os);
                reduceBrick<S, E, Acc, 3>(gl, gh, stride, dl + 3 * os, dh + 3 * os);
            }
        });
        return;
    }
    for (int64_t g = 0; g < n; ++g)
        for (int64_t b = ax.b0; b <= ax.b1; ++b) {
            const float* gl = l + g * step;
            const float* gh = h + g * step;
            float* dl = ol + g * outStep + b * os;
            float* dh = oh + g * outStep + b * os;
            const int64_t i0 = ax.lo[b] - ax.first, i1 = ax.hi[b] - ax.first;
            F4 a = Acc ? F4::load(dl) : F4::load(gl + i0 * stride);
            F4 c = Acc ? F4::load(dh) : F4::load(gh + i0 * stride);
            for (int64_t i = i0 + (Acc ? 0 : 1); i <= i1; ++i) {
                a = min4(F4::load(gl + i * stride), a);
                c = max4(F4::load(gh + i * stride), c);
            }
            a.store(dl);
            c.store(dh);
        }
}

// The room of a part's passes: values a part reads along an axis (at full resolution 0 .. 16).
constexpr int64_t kPartMost = 17;

// A row of values along an axis (row: the value `first`) to the 4 bricks' min and max along it.
template <typename F> inline void withRow(const PartAxis& ax, const F& f) {
    if (ax.pattern >= 0) {
        withPattern(ax.pattern, [&](auto s, auto ext) {
            f([](const float* r, F4& l, F4& h) {
                xPattern<decltype(s)::value, decltype(ext)::value>(r, l, h);
            });
        });
    } else if (ax.b0 == 3 && ax.first == ax.last) { // one value, for brick 3
        constexpr float inf = std::numeric_limits<float>::infinity();
        f([](const float* r, F4& l, F4& h) {
            l = F4::of(inf, inf, inf, r[0]);
            h = F4::of(-inf, -inf, -inf, r[0]);
        });
    } else {
        const int64_t first = ax.first;
        f([&ax, first](const float* r, F4& l, F4& h) { xAny(r - first, ax, l, h); });
    }
}

// A plane of a part with patterns along x and y (one tile: the same S) to its 4 × 4 bricks'
// min and max over the plane (yl, yh: 4 lanes along x per brick along y), the rows' bricks
// kept in registers, not stored and read again.
template <int S, bool ExtX, bool ExtY>
inline void xyPattern(const float* plane, int64_t side, float* yl, float* yh) {
    constexpr int ny = patternHi(S, ExtY, 3) + 1;
    F4 l[ny], h[ny];
    for (int y = 0; y < ny; ++y) xPattern<S, ExtX>(plane + y * side, l[y], h[y]);
    [&]<int... B>(std::integer_sequence<int, B...>) {
        (([&] {
             F4 a = l[patternLo(S, B)], c = h[patternLo(S, B)];
             for (int y = patternLo(S, B) + 1; y <= patternHi(S, ExtY, B); ++y) {
                 a = min4(l[y], a);
                 c = max4(h[y], c);
             }
             a.store(yl + 4 * B);
             c.store(yh + 4 * B);
         }()),
         ...);
    }
    (std::make_integer_sequence<int, 4>{});
}

// A part's min and max into the cell's bricks (rl, rh: rows (bz, by) of 4 bricks along x),
// separably: along x (rows of the tile; with patterns along x and y, x and y plane by plane),
// then y, then z.
void addPart(const Tile& t, const PartAxis ax[3], float* rl, float* rh) {
    alignas(16) float xl[kPartMost * kPartMost * 4], xh[kPartMost * kPartMost * 4];
    alignas(16) float yl[kPartMost * 4 * 4], yh[kPartMost * 4 * 4];
    const PartAxis &ay = ax[1], &az = ax[2];
    const int64_t ny = ay.last - ay.first + 1, nz = az.last - az.first + 1;
    assert(ny <= kPartMost && nz <= kPartMost);
    const int64_t side = t.side;
    const float* v = t.values.data() + (az.first * side + ay.first) * side + ax[0].first;
    if (ax[0].pattern >= 0 && ay.pattern >= 0) { // x and y in one go, plane by plane
        withPattern(ax[0].pattern, [&](auto s, auto ext) {
            constexpr int S = decltype(s)::value;
            constexpr bool E = decltype(ext)::value;
            const auto planes = [&](auto extY) {
                for (int64_t z = 0; z < nz; ++z)
                    xyPattern<S, E, decltype(extY)::value>(v + z * side * side, side, yl + 16 * z,
                                                           yh + 16 * z);
            };
            if (ay.pattern & 1) {
                planes(std::true_type{});
            } else {
                planes(std::false_type{});
            }
        });
        reduce<true>(az, 4, 4, 4, yl, yh, 16, rl, rh, 16);
        return;
    }
    withRow(ax[0], [&](const auto& row) {
        for (int64_t z = 0; z < nz; ++z)
            for (int64_t y = 0; y < ny; ++y) {
                F4 l, h;
                row(v + (z * side + y) * side, l, h);
                l.store(xl + 4 * (z * ny + y));
                h.store(xh + 4 * (z * ny + y));
            }
    });
    reduce<false>(ay, nz, 4 * ny, 16, xl, xh, 4, yl, yh, 4);
    reduce<true>(az, ay.b1 - ay.b0 + 1, 4, 4, yl + 4 * ay.b0, yh + 4 * ay.b0, 16, rl + 4 * ay.b0,
                 rh + 4 * ay.b0, 16);
}

// A part in the next cell along x (brick 3 along x only): a face (or an edge, the corner) of
// the next cell, read by columns along y (4 bricks along y each), then along z, into brick 3
// of each row (bz, by).
void addPartAfterX(const Tile& t, const PartAxis ax[3], float* rl, float* rh) {
    alignas(16) float xl[kPartMost * 4], xh[kPartMost * 4];
    alignas(16) float zl[4 * 4], zh[4 * 4];
    const PartAxis &ay = ax[1], &az = ax[2];
    const int64_t ny = ay.last - ay.first + 1, nz = az.last - az.first + 1;
    assert(ny <= kPartMost && nz <= kPartMost);
    const int64_t side = t.side;
    const float* v = t.values.data() + (az.first * side + ay.first) * side + ax[0].first;
    withRow(ay, [&](const auto& row) {
        float column[kPartMost + 3];
        for (int64_t z = 0; z < nz; ++z) {
            for (int64_t y = 0; y < ny; ++y) column[y] = v[(z * side + y) * side];
            F4 l, h;
            row(column, l, h);
            l.store(xl + 4 * z);
            h.store(xh + 4 * z);
        }
    });
    reduce<false>(az, 1, 0, 0, xl, xh, 4, zl, zh, 4);
    for (int64_t bz = az.b0; bz <= az.b1; ++bz)
        for (int64_t by = ay.b0; by <= ay.b1; ++by) {
            float& l = rl[16 * bz + 4 * by + 3];
            float& h = rh[16 * bz + 4 * by + 3];
            l = std::min(l, zl[4 * bz + by]);
            h = std::max(h, zh[4 * bz + by]);
        }
}

} // namespace

void LayeredVolume::updateBricks(int share, int shares) const {
    std::vector<uint32_t>& changed = changedBy_[static_cast<size_t>(share)];
    if (cellSide_ < (int64_t{1} << kBrickShift)) {
        updateBricksByVoxel(share, shares, changed);
        return;
    }
    std::vector<float>& scratch = scratch_[static_cast<size_t>(share)];
    const int64_t perSlice = cellGrid_[0] * cellGrid_[1];
    bool all[8];
    std::fill(all, all + 8, true);
    for (const int64_t cell : dirtyCells_)
        if (cell / perSlice % shares == share) updateCellBricks(cell, all, scratch, changed);
    for (const int64_t cell : beforeDirty_) {
        if (cell / perSlice % shares != share) continue;
        // A brick whose last-position axes are `axes` reads the cells + e for e within them.
        const unsigned after = cellAfterDirty_[static_cast<size_t>(cell)];
        bool needed[8];
        for (unsigned axes = 0; axes < 8; ++axes) {
            needed[axes] = false;
            for (unsigned e = 1; e < 8; ++e) needed[axes] |= (after >> e & 1) && (e & ~axes) == 0;
        }
        updateCellBricks(cell, needed, scratch, changed);
    }
}

void LayeredVolume::updateCellBricks(int64_t cell, const bool needed[8],
                                     std::vector<float>& scratch,
                                     std::vector<uint32_t>& changed) const {
    constexpr int bs = kBrickShift;
    const int64_t c[3] = {cell % cellGrid_[0], cell / cellGrid_[0] % cellGrid_[1],
                          cell / (cellGrid_[0] * cellGrid_[1])};
    const Dims& dims = layout_.dims();
    const int64_t perCell = cellSide_ >> bs; // bricks per cell and axis
    // The cell's bricks to do (local, inclusive): none past the extent (never read), and only
    // the last along an axis where every brick needed is the last along it.
    int64_t b0[3], b1[3];
    for (int a = 0; a < 3; ++a) {
        b0[a] = 0;
        b1[a] = std::min(perCell, ((dims[a] + (1 << bs) - 1) >> bs) - c[a] * perCell) - 1;
        bool lastOnly = true;
        for (unsigned axes = 0; axes < 8; ++axes) lastOnly &= (axes >> a & 1) || !needed[axes];
        if (lastOnly) b0[a] = perCell - 1;
        if (b0[a] > b1[a]) return;
    }
    // The cells read: this one and those after it (+ x, + y, + z, diagonals), delta bits x, y, z.
    const Tile* tiles[8];
    for (int d = 0; d < 8; ++d) {
        const int64_t n[3] = {c[0] + (d & 1), c[1] + (d >> 1 & 1), c[2] + (d >> 2 & 1)};
        tiles[d] = n[0] < cellGrid_[0] && n[1] < cellGrid_[1] && n[2] < cellGrid_[2]
                       ? cellTile(n[0], n[1], n[2])
                       : nullptr;
    }
    if (cellSide_ == 16) {
        updateCellBricksByParts(c, b0, b1, tiles, needed, changed);
        return;
    }
    // Per axis, a grid of positions 2^r voxels apart, r the coarsest that still tells apart
    // every value of the cells spanning the axis here (the cells after along it give one plane,
    // at any resolution), at most a brick: positions 0 .. m - 1 are the cell's, m the next
    // cell's first voxel, and brick b reads positions b·p .. (b + 1)·p.
    int r[3], p[3];
    for (int a = 0; a < 3; ++a) {
        r[a] = bs;
        for (int d = 0; d < 8; ++d)
            if (!(d >> a & 1) && tiles[d]) r[a] = std::min(r[a], tiles[d]->shift);
        p[a] = 1 << (bs - r[a]);
    }
    // Other cells than 16-voxel ones: through a grid of positions (BoxPasses) over just the
    // bricks to do.
    int64_t gb[3], m[3], first[3], last[3], valid[3], g[3], nb[3]; // gb: the grid's first brick
    bool holes = false; // some position holds nothing or lies past the extent
    for (int a = 0; a < 3; ++a) {
        m[a] = cellSide_ >> r[a];
        gb[a] = b0[a];
        nb[a] = b1[a] - b0[a] + 1;
        first[a] = gb[a] * p[a];
        last[a] = (gb[a] + nb[a]) * p[a];
        g[a] = last[a] - first[a] + 1;
        const int64_t base = c[a] * cellSide_;
        valid[a] = std::min(last[a] + 1, (dims[a] - base + (int64_t{1} << r[a]) - 1) >> r[a]);
        holes |= valid[a] <= last[a];
    }
    for (int d = 0; d < 8; ++d) {
        bool reads = true; // the grid reaches this cell
        for (int a = 0; a < 3; ++a) reads &= !(d >> a & 1) || (last[a] == m[a] && m[a] < valid[a]);
        holes |= reads && !tiles[d];
    }
    const int64_t bricks = nb[0] * nb[1] * nb[2];
    constexpr int64_t kMaxCellSide = 128; // 2k, k at most 64
    assert(cellSide_ <= kMaxCellSide);
    // Per cell read and axis, the offsets into its tile of the positions it holds ([from, to)).
    int64_t from[8][3], to[8][3];
    for (int d = 0; d < 8; ++d)
        for (int a = 0; a < 3; ++a) {
            const bool after = d >> a & 1;
            from[d][a] = after ? m[a] : first[a];
            to[d][a] = after ? (last[a] == m[a] ? std::min(valid[a], m[a] + 1) : m[a])
                             : std::min(valid[a], std::min(last[a] + 1, m[a]));
        }
    auto offsets = [&](const Tile& t, int d, int a, int64_t* out) {
        const int64_t stride = a == 0 ? 1 : a == 1 ? t.side : t.side * t.side;
        const int64_t off = c[a] * cellSide_ - t.origin[a];
        if (t.shift == r[a]) { // one value a position (origins are multiples of 2^shift)
            const int64_t at0 = (off >> t.shift) * stride;
            for (int64_t i = from[d][a]; i < to[d][a]; ++i) out[i] = at0 + i * stride;
        } else {
            for (int64_t i = from[d][a]; i < to[d][a]; ++i)
                out[i] = ((off + (i << r[a])) >> t.shift) * stride;
        }
    };
    const int64_t gridSize = g[0] * g[1] * g[2];
    const int64_t size1 = nb[2] * g[1] * g[0], size2 = nb[2] * nb[1] * g[0];
    growScratch(scratch, gridSize + 2 * size1 + 2 * size2 + 2 * bricks);
    float* grid = scratch.data();
    float* lo1 = grid + gridSize;
    float* hi1 = lo1 + size1;
    float* lo2 = hi1 + size1;
    float* hi2 = lo2 + size2;
    float* lo = hi2 + size2;
    float* hi = lo + bricks;
    // NaN where nothing is held (or past the extent): the min and max pass over it.
    if (holes) std::fill(grid, grid + gridSize, std::numeric_limits<float>::quiet_NaN());
    int64_t index[3][kMaxCellSide + 1];
    for (int d = 0; d < 8; ++d) {
        const Tile* t = tiles[d];
        bool empty = !t;
        for (int a = 0; a < 3; ++a) empty |= from[d][a] >= to[d][a];
        if (empty) continue;
        for (int a = 0; a < 3; ++a) offsets(*t, d, a, index[a]);
        const float* v = t->values.data();
        for (int64_t z = from[d][2]; z < to[d][2]; ++z)
            for (int64_t y = from[d][1]; y < to[d][1]; ++y) {
                const float* src = v + index[2][z] + index[1][y];
                float* dst = grid + ((z - first[2]) * g[1] + (y - first[1])) * g[0] - first[0];
                for (int64_t x = from[d][0]; x < to[d][0]; ++x) dst[x] = src[index[0][x]];
            }
    }
    BoxPasses{grid, lo1, hi1, lo2, hi2, lo, hi}.run(
        RuntimeShape{{g[0], g[1], g[2]}, {p[0], p[1], p[2]}, {nb[0], nb[1], nb[2]}});
    const ClassifyTable::Binning binning = ClassifyTable::binning(valueMin_, valueMax_);
    for (int64_t bz = b0[2] - gb[2]; bz < nb[2]; ++bz) {
        const int64_t lz = gb[2] + bz;
        if (lz > b1[2]) break;
        for (int64_t by = b0[1] - gb[1]; by < nb[1]; ++by) {
            const int64_t ly = gb[1] + by;
            if (ly > b1[1]) break;
            const unsigned axesYZ = (ly == perCell - 1 ? 2u : 0u) | (lz == perCell - 1 ? 4u : 0u);
            const size_t row = static_cast<size_t>(
                ((c[2] * perCell + lz) * brickGrid_[1] + c[1] * perCell + ly) * brickGrid_[0] +
                c[0] * perCell);
            const int64_t at = (bz * nb[1] + by) * nb[0];
            for (int64_t bx = b0[0] - gb[0]; bx < nb[0]; ++bx) {
                const int64_t lx = gb[0] + bx;
                if (lx > b1[0]) break;
                if (!needed[axesYZ | (lx == perCell - 1 ? 1u : 0u)]) continue;
                const float l = lo[at + bx], h = hi[at + bx];
                const uint32_t bins =
                    l <= h ? static_cast<uint32_t>(ClassifyTable::binOf(l, binning)) |
                                 static_cast<uint32_t>(ClassifyTable::binOf(h, binning)) << 16
                           : kEmptyBrick;
                const size_t idx = row + static_cast<size_t>(lx);
                if (brickBins_[idx] == bins) continue;
                brickBins_[idx] = bins;
                changed.push_back(static_cast<uint32_t>(idx));
            }
        }
    }
}

void LayeredVolume::updateCellBricksByParts(const int64_t c[3], const int64_t b0[3],
                                            const int64_t b1[3], const Tile* const tiles[8],
                                            const bool needed[8],
                                            std::vector<uint32_t>& changed) const {
    constexpr int64_t side = 16;
    const Dims& dims = layout_.dims();
    int64_t base[3], lastVoxel[3];
    unsigned active = 0; // the axes along which brick 3 is done and reads the next cell
    // The axes along which the extent does not cut and every brick is done: there the bricks
    // read patterns. Along x a row's 4 bricks cost as one, so there every brick is done anyway.
    bool whole[3];
    for (int a = 0; a < 3; ++a) {
        base[a] = c[a] * side;
        lastVoxel[a] = std::min(side - 1, dims[a] - 1 - base[a]);
        if (b1[a] == 3 && base[a] + side < dims[a]) active |= 1u << a;
        whole[a] = (b0[a] == 0 || a == 0) && lastVoxel[a] == side - 1;
    }
    constexpr float inf = std::numeric_limits<float>::infinity();
    alignas(16) float rl[64], rh[64];
    for (int i = 0; i < 64; i += 4) {
        F4::all(inf).store(rl + i);
        F4::all(-inf).store(rh + i);
    }
    // Per part d and axes e (bits x, y, z, not d's): the parts d | sub, sub within e.
    static constexpr auto kParts = [] {
        std::array<std::array<uint8_t, 8>, 8> out{};
        for (unsigned d = 0; d < 8; ++d)
            for (unsigned e = 0; e < 8; ++e)
                for (unsigned sub = 0; sub < 8; ++sub)
                    if ((sub & ~e) == 0)
                        out[d][e] = static_cast<uint8_t>(out[d][e] | 1u << (d | sub));
        return out;
    }();
    static constexpr unsigned kMostAxesFirst[8] = {7, 6, 5, 3, 4, 2, 1, 0};
    unsigned open = 0xff; // the parts not read yet
    for (unsigned d = 0; d < 8; ++d) {
        const Tile* t = tiles[d];
        if (!(open >> d & 1) || (d & ~active) || !t) continue;
        // The most axes along which the parts beyond this one are the same tile's (and not
        // read yet): those go with it, brick 3 reading on into the next cell's values.
        const unsigned free = active & ~d;
        unsigned mine = 0;
        for (unsigned e = d; e < 8; ++e) mine |= tiles[e] == t ? 1u << e : 0u;
        mine &= open;
        unsigned with = 0;
        for (const unsigned e : kMostAxesFirst)
            if ((e & ~free) == 0 && (kParts[d][e] & ~mine) == 0) {
                with = e;
                break;
            }
        open &= ~static_cast<unsigned>(kParts[d][with]);
        PartAxis ax[3];
        const int s = t->shift;
        for (int a = 0; a < 3; ++a) {
            PartAxis& p = ax[a];
            const int64_t off = base[a] - t->origin[a], cell = off >> s, next = (off + side) >> s;
            if (d >> a & 1) { // the next cell's first plane
                p.b0 = p.b1 = 3;
                p.lo[3] = p.hi[3] = p.first = p.last = next;
                p.pattern = -1;
                continue;
            }
            const bool ext = (with >> a & 1) && next != cell;
            p.b0 = b0[a];
            p.b1 = b1[a];
            if (whole[a]) {
                p.pattern = 2 * std::min(s, 4) + (ext ? 1 : 0);
                p.first = cell;
                p.last = ext ? next : (off + side - 1) >> s;
                continue;
            }
            p.pattern = -1;
            for (int64_t b = p.b0; b <= p.b1; ++b) {
                p.lo[b] = (off + 4 * b) >> s;
                p.hi[b] = b == 3 && ext ? next : (off + std::min(4 * b + 4, lastVoxel[a])) >> s;
            }
            p.first = p.lo[p.b0];
            p.last = p.hi[p.b1];
        }
        if (d & 1) {
            addPartAfterX(*t, ax, rl, rh);
        } else {
            addPart(*t, ax, rl, rh);
        }
    }
    // Bins, and the bricks they change.
    const Bins4 bins4(ClassifyTable::binning(valueMin_, valueMax_));
    unsigned lanes[8]; // per axes (y, z bits) along which a row of bricks is the last: those to do
    unsigned range = 0;
    for (int64_t bx = b0[0]; bx <= b1[0]; ++bx) range |= 1u << bx;
    for (unsigned yz = 0; yz < 8; yz += 2)
        lanes[yz] = range & ((needed[yz] ? 7u : 0u) | (needed[yz | 1] ? 8u : 0u));
    const uint32_t stepY = static_cast<uint32_t>(brickGrid_[0]);
    uint32_t* bricks = brickBins_.data();
    uint32_t done[64]; // the bricks changed, gathered here: the list's end stays in a register
    int n = 0;
    for (int64_t bz = b0[2]; bz <= b1[2]; ++bz) {
        uint32_t row = static_cast<uint32_t>(
            ((c[2] * 4 + bz) * brickGrid_[1] + c[1] * 4 + b0[1]) * brickGrid_[0] + c[0] * 4);
        const unsigned* rowLanes = lanes + (bz == 3 ? 4 : 0);
        for (int64_t by = b0[1]; by <= b1[1]; ++by, row += stepY) {
            unsigned differ = rowLanes[by == 3 ? 2 : 0];
            if (!differ) continue;
            uint32_t* old = bricks + row;
            uint32_t bins[4];
            const unsigned todo = differ;
            differ &= bins4(rl + 4 * (bz * 4 + by), rh + 4 * (bz * 4 + by), old, bins);
            if (differ == 15) { // a whole row changed (most do in a region's first update)
                std::memcpy(old, bins, sizeof bins);
                for (uint32_t bx = 0; bx < 4; ++bx) done[n + bx] = row + bx;
                n += 4;
                continue;
            }
            if (todo == 15 && differ) {
                std::memcpy(old, bins, sizeof bins);
                for (; differ; differ &= differ - 1)
                    done[n++] = row + static_cast<uint32_t>(std::countr_zero(differ));
                continue;
            }
            for (; differ; differ &= differ - 1) {
                const int bx = std::countr_zero(differ);
                old[bx] = bins[bx];
                done[n++] = row + static_cast<uint32_t>(bx);
            }
        }
    }
    changed.insert(changed.end(), done, done + n);
}

void LayeredVolume::updateBricksByVoxel(int share, int shares,
                                        std::vector<uint32_t>& changed) const {
    constexpr int64_t side = int64_t{1} << kBrickShift;
    const Dims& dims = layout_.dims();
    const ClassifyTable::Binning binning = ClassifyTable::binning(valueMin_, valueMax_);
    for (const int64_t cell : dirtyCells_) {
        const int64_t c[3] = {cell % cellGrid_[0], cell / cellGrid_[0] % cellGrid_[1],
                              cell / (cellGrid_[0] * cellGrid_[1])};
        // The bricks whose reads [4b, 4b + 4] meet the cell's voxels.
        int64_t b0[3], b1[3];
        for (int a = 0; a < 3; ++a) {
            b0[a] = std::max<int64_t>(0, (c[a] * cellSide_ - 1) >> kBrickShift);
            b1[a] = std::min(std::min(brickGrid_[a], (dims[a] + side - 1) >> kBrickShift),
                             (((c[a] + 1) * cellSide_ - 1) >> kBrickShift) + 1);
        }
        for (int64_t bz = b0[2]; bz < b1[2]; ++bz) {
            if (bz % shares != share) continue; // a brick spans cells: shared by brick slice
            for (int64_t by = b0[1]; by < b1[1]; ++by)
                for (int64_t bx = b0[0]; bx < b1[0]; ++bx) {
                    float l = std::numeric_limits<float>::infinity(), h = -l;
                    for (int64_t z = bz * side; z <= std::min(bz * side + side, dims[2] - 1); ++z)
                        for (int64_t y = by * side; y <= std::min(by * side + side, dims[1] - 1);
                             ++y)
                            for (int64_t x = bx * side;
                                 x <= std::min(bx * side + side, dims[0] - 1); ++x) {
                                const float w = value(x, y, z);
                                l = w < l ? w : l;
                                h = w > h ? w : h;
                            }
                    const uint32_t bins =
                        l <= h ? static_cast<uint32_t>(ClassifyTable::binOf(l, binning)) |
                                     static_cast<uint32_t>(ClassifyTable::binOf(h, binning)) << 16
                               : kEmptyBrick;
                    const size_t idx =
                        static_cast<size_t>((bz * brickGrid_[1] + by) * brickGrid_[0] + bx);
                    if (brickBins_[idx] == bins) continue;
                    brickBins_[idx] = bins;
                    changed.push_back(static_cast<uint32_t>(idx));
                }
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
    bricksStamp_ = contentStamp_;
    bricksFrom_ = 0; // not an update of the bins before
    bricksChanged_.clear();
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
