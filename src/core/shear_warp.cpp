#include "shear_warp.h"

#include "error.h"
#include "parallel.h"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <limits>
#include <memory>
#include <mutex>
#include <system_error>
#include <thread>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace fovea {

namespace {
inline int64_t floorToInt(double x);
// Floats per normal code in the shading table: colour factor d, specular s, then 1 and 0, so
// that one load and two shuffles give (d, d, d, 1) and (s, s, s, 0).
constexpr unsigned kShadeStride = 4;

// Per-render tables come from here and go back when the render is done: freed, blocks this
// large go back to the system, and every frame would fault them in afresh.
template <typename T> struct Pool {
    std::mutex mutex;
    std::vector<std::vector<T>> free;
};
template <typename T> Pool<T>& pool() {
    static Pool<T> p;
    return p;
}
template <typename T> std::vector<T> takeBuffer() {
    Pool<T>& p = pool<T>();
    const std::lock_guard lock(p.mutex);
    if (p.free.empty()) return {};
    std::vector<T> v = std::move(p.free.back());
    p.free.pop_back();
    return v;
}
template <typename T> void giveBuffer(std::vector<T>& v) {
    if (v.capacity() == 0) return;
    Pool<T>& p = pool<T>();
    const std::lock_guard lock(p.mutex);
    if (p.free.size() < 8) p.free.push_back(std::move(v));
}

// Per normal code: the factor on the colour, then the specular term (then 1 and 0:
// kShadeStride), for the light and inverse squared spacing in `key` (lx, ly, lz over the spacing;
// 1 / spacing²). Code 0 (no gradient) and codes decodeNormal refuses leave the colour as it is.
// The last table is kept: successive frames of one view (progressive updates) light alike, and a
// table made afresh per frame costs more than many a progressive update. 256 KiB for 7 + 7-bit
// codes: four floats a code made shaded frames 3% faster than two (128 KiB), the vector lighting
// needing no mask for alpha; 8 + 8 bits' 512 KiB (two floats) made them 2% slower; packing into
// 16-bit fixed point was no faster and costs two conversions per sample (docs/rendering.md,
// Speed).
struct ShadeCache {
    std::mutex mutex;
    std::array<float, 6> key{};
    std::shared_ptr<const std::vector<float>> table;
};
ShadeCache& shadeCache() {
    static ShadeCache c;
    return c;
}
// The kept table if it is this key's, else null.
std::shared_ptr<const std::vector<float>> keptShadeTable(const std::array<float, 6>& key) {
    ShadeCache& c = shadeCache();
    const std::lock_guard lock(c.mutex);
    return c.table && c.key == key ? c.table : nullptr;
}
std::shared_ptr<const std::vector<float>> shadeTableFor(const std::array<float, 6>& key) {
    if (auto kept = keptShadeTable(key)) return kept;
    auto table = std::make_shared<std::vector<float>>(kShadeStride * kNormalCodes, 0.0f);
    std::vector<float>& t = *table;
    for (size_t c = 0; c < kNormalCodes; ++c) {
        t[kShadeStride * c] = 1.0f;
        t[kShadeStride * c + 2] = 1.0f;
    }
    const auto [lx, ly, lz, wx, wy, wz] = key;
    constexpr float half = (kNormalAxisSteps - 1) / 2.0f;
    for (int qx = 1; qx <= kNormalAxisSteps; ++qx) {
        const float ox = static_cast<float>(qx - 1) / half - 1;
        float* row = t.data() + kShadeStride * (qx << kNormalAxisBits);
        for (int qy = 1; qy <= kNormalAxisSteps; ++qy) {
            const float oy = static_cast<float>(qy - 1) / half - 1;
            const float z = 1 - std::fabs(ox) - std::fabs(oy);
            const bool fold = z < 0;
            const float x = fold ? (1 - std::fabs(oy)) * (ox < 0 ? -1.0f : 1.0f) : ox;
            const float y = fold ? (1 - std::fabs(ox)) * (oy < 0 ? -1.0f : 1.0f) : oy;
            const float c = std::min(1.0f, std::fabs(x * lx + y * ly + z * lz) /
                                               std::sqrt(x * x * wx + y * y * wy + z * z * wz));
            const float c2 = c * c, c4 = c2 * c2, c16 = c4 * c4 * c4 * c4;
            static_assert(kShadeShininess == 20, "the power below is c^20");
            row[kShadeStride * qy] = static_cast<float>(kShadeAmbient + kShadeDiffuse * c);
            row[kShadeStride * qy + 1] = static_cast<float>(kShadeSpecular) * c16 * c4;
        }
    }
    ShadeCache& c = shadeCache();
    const std::lock_guard lock(c.mutex);
    c.key = key;
    c.table = std::move(table);
    return c.table;
}

// The classify table for these arguments; the last one is kept, as the shading table is:
// successive frames of one view and transfer function classify alike, and 4096 entries with
// their logarithms made afresh cost a progressive update a good part of its time.
std::shared_ptr<const ClassifyTable> classifyTableFor(const TransferFunction& tf,
                                                      const VolumeInfo& info, double valueMin,
                                                      double valueMax, double stepMm,
                                                      double referenceMm) {
    struct Key {
        TransferFunction tf;
        double scale = 0, offset = 0, valueMin = 0, valueMax = 0, stepMm = 0, referenceMm = 0;
        bool operator==(const Key& o) const {
            if (tf.units != o.tf.units || tf.mode != o.tf.mode ||
                tf.points.size() != o.tf.points.size() || scale != o.scale || offset != o.offset ||
                valueMin != o.valueMin || valueMax != o.valueMax || stepMm != o.stepMm ||
                referenceMm != o.referenceMm)
                return false;
            for (size_t i = 0; i < tf.points.size(); ++i) {
                const auto &a = tf.points[i], &b = o.tf.points[i];
                if (a.value != b.value || a.r != b.r || a.g != b.g || a.b != b.b || a.a != b.a)
                    return false;
            }
            return true;
        }
    };
    static std::mutex mutex;
    static Key lastKey;
    static std::shared_ptr<const ClassifyTable> last;
    Key key{tf, info.scale, info.offset, valueMin, valueMax, stepMm, referenceMm};
    {
        const std::lock_guard lock(mutex);
        if (last && lastKey == key) return last;
    }
    auto table =
        std::make_shared<const ClassifyTable>(tf, info, valueMin, valueMax, stepMm, referenceMm);
    const std::lock_guard lock(mutex);
    lastKey = std::move(key);
    last = std::move(table);
    return last;
}
} // namespace

namespace {
// The last frame's brick masks (one entry, as for the tables above).
struct VisibleKey {
    uint64_t stamp = 0;
    std::shared_ptr<const ClassifyTable> table; // kept alive, so its address stays its own
    std::array<int, 3> axis{};
    bool skip = false;
    bool operator==(const VisibleKey& o) const {
        return stamp == o.stamp && table == o.table && axis == o.axis && skip == o.skip;
    }
};
struct VisibleCache {
    std::mutex mutex;
    VisibleKey key;
    std::vector<uint64_t> visible;
    std::vector<int64_t> lo, hi;
};
VisibleCache& visibleCache() {
    static VisibleCache c;
    return c;
}
bool lastVisible(const VisibleKey& key, std::vector<uint64_t>& visible, std::vector<int64_t>& lo,
                 std::vector<int64_t>& hi) {
    VisibleCache& c = visibleCache();
    const std::lock_guard lock(c.mutex);
    if (!(c.key == key) || !key.table) return false;
    visible.assign(c.visible.begin(), c.visible.end());
    lo.assign(c.lo.begin(), c.lo.end());
    hi.assign(c.hi.begin(), c.hi.end());
    return true;
}
// The cache's masks themselves where they are this key's (no copy: a progressive update's
// masks are the last frame's, updated, and that frame's are not asked for again), leaving the
// cache empty; false, taking nothing, where they are not.
bool takeVisible(const VisibleKey& key, std::vector<uint64_t>& visible, std::vector<int64_t>& lo,
                 std::vector<int64_t>& hi) {
    VisibleCache& c = visibleCache();
    const std::lock_guard lock(c.mutex);
    if (!(c.key == key) || !key.table) return false;
    std::swap(c.visible, visible);
    std::swap(c.lo, lo);
    std::swap(c.hi, hi);
    c.key = VisibleKey{};
    return true;
}
// Hands a finished frame's masks to the cache (no copy), and the cache's old ones back.
void keepVisible(const VisibleKey& key, std::vector<uint64_t>& visible, std::vector<int64_t>& lo,
                 std::vector<int64_t>& hi) {
    VisibleCache& c = visibleCache();
    const std::lock_guard lock(c.mutex);
    c.key = key;
    std::swap(c.visible, visible);
    std::swap(c.lo, lo);
    std::swap(c.hi, hi);
}
} // namespace

namespace {
// Where a progressive update's changed bricks go in the kept masks (see the constructor).
struct BrickPlaces {
    uint32_t bgx, bgxy; // brick grid: x, x·y
    int64_t xEnd;       // bricks along x inside the extent
    int64_t bx, by, bz; // a brick's first bit, per brick along x, y, z
    int64_t rx, ry, rz; // a brick's mask row, per brick along x, y, z
    int64_t pad;        // bits before a mask row's first brick
    uint64_t* words;    // the masks
    uint8_t* rows;      // per mask row: redone
};
// Sets or clears each changed brick's bits: a function of its own so that its loop keeps its
// few values in registers (in the constructor most of them lived on the stack). Changed bricks
// come in runs along x (a cell's rows of bricks): the next of a run is one brick on, in the same
// mask row where x is the i axis (kXIsI), else in the next.
template <bool kXIsI, bool kSkip>
__attribute__((noinline)) void
updateChangedBricks(const BrickPlaces& g, const std::vector<uint32_t>& changed,
                    const uint32_t* bins, const ClassifyTable& table) {
    const int64_t step = kXIsI ? int64_t{1} << LayeredVolume::kBrickShift : g.bx;
    uint64_t* const words = g.words;
    const int64_t xEnd = g.xEnd;
    int64_t x = xEnd, bit = 0, row = 0;
    uint32_t prev = ~uint32_t{0};
    for (const uint32_t b : changed) {
        if (b == prev + 1 && x + 1 < xEnd) {
            ++x;
            bit += step;
            if constexpr (!kXIsI) {
                row += g.rx;
                g.rows[row] = 1;
            }
        } else {
            x = b % g.bgx;
            const int64_t y = b % g.bgxy / g.bgx, z = b / g.bgxy;
            bit = x * g.bx + y * g.by + z * g.bz + g.pad;
            row = x * g.rx + y * g.ry + z * g.rz;
            g.rows[row] = 1;
        }
        prev = b;
        const uint32_t v = bins[b];
        const int first = static_cast<int>(v & 0xffff), last = static_cast<int>(v >> 16);
        const bool on = first <= last && (!kSkip || !table.transparentBins(first, last));
        const uint64_t mask = uint64_t{0xf} << (bit & 63); // a brick's 4 bits, one word
        uint64_t& word = words[bit >> 6];
        word = on ? word | mask : word & ~mask;
    }
}
} // namespace

ShearWarp::~ShearWarp() {
    if (!visible_.empty())
        keepVisible(
            VisibleKey{
                contentStamp_, tableRef_, {axis_[0], axis_[1], axis_[2]}, options_.skipEmpty},
            visible_, visibleLo_, visibleHi_);
    giveBuffer(cells_);
    giveBuffer(visible_);
    giveBuffer(visibleLo_);
    giveBuffer(visibleHi_);
}

ShearWarp::ShearWarp(const LayeredVolume& volume, const TransferFunction& tf, const View& view,
                     const RenderOptions& options)
    : volume_(volume), view_(view), options_(options) {
    const Dims& dims = volume.dims();
    const Camera cam = makeCamera(view, dims, volume.info().spacing);

    // The principal axis: the one the ray crosses slices of fastest, so |si|, |sj| <= 1.
    int principal = 0;
    for (int a = 1; a < 3; ++a)
        if (std::fabs(cam.direction[a]) > std::fabs(cam.direction[principal])) principal = a;
    axis_[0] = (principal + 1) % 3;
    axis_[1] = (principal + 2) % 3;
    axis_[2] = principal;
    const Vec3& d = cam.direction;
    si_ = d[axis_[0]] / d[principal];
    sj_ = d[axis_[1]] / d[principal];
    forward_ = d[principal] > 0;
    for (int a = 0; a < 3; ++a) n_[a] = dims[axis_[a]];

    // Consecutive samples of a ray are one slice apart: 1 / |d_k| mm.
    const double stepMm = 1.0 / std::fabs(d[principal]);
    tableRef_ = classifyTableFor(tf, volume.info(), volume.valueMin(), volume.valueMax(), stepMm,
                                 cam.referenceMm);

    // Intermediate image: every (i - si·k, j - sj·k) of the domain, one pixel per voxel.
    const double spanU = -si_ * static_cast<double>(n_[2] - 1);
    const double spanV = -sj_ * static_cast<double>(n_[2] - 1);
    offU_ = std::floor(std::min(0.0, spanU));
    offV_ = std::floor(std::min(0.0, spanV));
    width_ = static_cast<int>(std::floor(static_cast<double>(n_[0] - 1) + std::max(0.0, spanU)) -
                              offU_) +
             1;
    height_ = static_cast<int>(std::floor(static_cast<double>(n_[1] - 1) + std::max(0.0, spanV)) -
                               offV_) +
              1;

    // Per slice: where ray (0, 0) crosses it, split into integer part and fraction.
    const size_t nk = static_cast<size_t>(n_[2]);
    floorI_.resize(nk);
    floorJ_.resize(nk);
    fracI_.resize(nk);
    fracJ_.resize(nk);
    for (size_t k = 0; k < nk; ++k) {
        const double pi = offU_ + si_ * static_cast<double>(k);
        const double pj = offV_ + sj_ * static_cast<double>(k);
        floorI_[k] = floorToInt(pi);
        floorJ_[k] = floorToInt(pj);
        fracI_[k] = static_cast<float>(pi - static_cast<double>(floorI_[k]));
        fracJ_[k] = static_cast<float>(pj - static_cast<double>(floorJ_[k]));
    }

    // The ray through pixel (px, py) meets slice k = 0 at i = p_i - p_k·si.
    auto comp = [&](const Vec3& v, int a) { return v[axis_[a]]; };
    const Vec3 o = {cam.origin[0] + 0.5 * (cam.du[0] + cam.dv[0]),
                    cam.origin[1] + 0.5 * (cam.du[1] + cam.dv[1]),
                    cam.origin[2] + 0.5 * (cam.du[2] + cam.dv[2])};
    wu0_ = comp(o, 0) - comp(o, 2) * si_ - offU_;
    wux_ = comp(cam.du, 0) - comp(cam.du, 2) * si_;
    wuy_ = comp(cam.dv, 0) - comp(cam.dv, 2) * si_;
    wv0_ = comp(o, 1) - comp(o, 2) * sj_ - offV_;
    wvx_ = comp(cam.du, 1) - comp(cam.du, 2) * sj_;
    wvy_ = comp(cam.dv, 1) - comp(cam.dv, 2) * sj_;

    // A headlight: the light comes from the viewer, so the halfway vector is the light itself.
    std::array<float, 6> shadeKey{};
    if (tf.shading && tableRef_->mode() == RenderMode::EmissionAbsorption) {
        shade_ = true;
        const Spacing& sp = volume.info().spacing;
        double l[3], len = 0;
        for (int a = 0; a < 3; ++a) {
            l[a] = cam.direction[a] * sp[a];
            len += l[a] * l[a];
        }
        len = std::sqrt(len);
        for (double& c : l) c /= len;
        // |n·l| for every code, n in mm: the octahedral vector (decodeNormal before its
        // normalization, which cancels) over the spacing. In float and without branches, so
        // that the kNormalCodes entries cost little when the view changes.
        shadeKey = {
            static_cast<float>(l[0] / sp[0]),        static_cast<float>(l[1] / sp[1]),
            static_cast<float>(l[2] / sp[2]),        static_cast<float>(1 / (sp[0] * sp[0])),
            static_cast<float>(1 / (sp[1] * sp[1])), static_cast<float>(1 / (sp[2] * sp[2]))};
        shadeTableRef_ = keptShadeTable(shadeKey);
    }
    // A shading table to make is made beside the bricks when a second thread may work.
    std::thread helper;
    if (shade_ && !shadeTableRef_) {
        auto makeShadeTable = [this, shadeKey] { shadeTableRef_ = shadeTableFor(shadeKey); };
        try {
            if (options.threads > 1) helper = std::thread(makeShadeTable);
        } catch (const std::system_error&) {
        }
        if (!helper.joinable()) makeShadeTable();
    }

    // The cells of the extent, in (i, j, k) order.
    const int cs = volume.cellShift();
    cellsI_ = (n_[0] + volume.cellSide() - 1) >> cs;
    cellsJ_ = (n_[1] + volume.cellSide() - 1) >> cs;
    const int64_t cellsK = (n_[2] + volume.cellSide() - 1) >> cs;
    cells_ = takeBuffer<CellRef>();
    cells_.assign(static_cast<size_t>(cellsI_ * cellsJ_ * cellsK), CellRef{});
    for (int64_t ck = 0; ck < cellsK; ++ck)
        for (int64_t cj = 0; cj < cellsJ_; ++cj)
            for (int64_t ci = 0; ci < cellsI_; ++ci) {
                int64_t at[3];
                at[axis_[0]] = ci;
                at[axis_[1]] = cj;
                at[axis_[2]] = ck;
                const Tile* t = volume.cellTile(at[0], at[1], at[2]);
                if (!t) continue;
                CellRef& r = cells_[static_cast<size_t>((ck * cellsJ_ + cj) * cellsI_ + ci)];
                const int64_t n = t->side;
                const int64_t stride[3] = {1, n, n * n};
                r.s = t->shift;
                r.si = stride[axis_[0]];
                r.sj = stride[axis_[1]];
                r.sk = stride[axis_[2]];
                // Tile origins are multiples of 2^shift, so (x - origin) >> shift = x >> shift -
                // ...
                r.off = -(t->origin[axis_[0]] >> r.s) * r.si - (t->origin[axis_[1]] >> r.s) * r.sj -
                        (t->origin[axis_[2]] >> r.s) * r.sk;
                r.vals = t->values.data();
                if (!t->normals.empty()) r.normals = t->normals.data();
                r.full = r.s == 0 && n == volume.cellSide();
            }

    // Which bricks can show. A brick holding nothing is never visible: its samples would read
    // values not held, and those are dropped.
    const Dims& bg = volume.brickGrid();
    const int bs = LayeredVolume::kBrickShift;
    brickRowsJ_ = (n_[1] + (1 << bs) - 1) >> bs;
    maskWords_ = (n_[0] + 2 * kMaskPad + 63) / 64 + 1;
    const size_t brickRows = static_cast<size_t>(((n_[2] + (1 << bs) - 1) >> bs) * brickRowsJ_);
    // The masks depend on the held volume, the table and the principal axis only: frames of one
    // volume and transfer function (rotating within a principal axis, or a still view) reuse
    // the last ones rather than going over every brick again.
    contentStamp_ = volume.contentStamp();
    const VisibleKey key{
        contentStamp_, tableRef_, {axis_[0], axis_[1], axis_[2]}, options.skipEmpty};
    visible_ = takeBuffer<uint64_t>();
    visibleLo_ = takeBuffer<int64_t>();
    visibleHi_ = takeBuffer<int64_t>();
    if (!lastVisible(key, visible_, visibleLo_, visibleHi_)) {
        int64_t bEnd[3], bitStride[3];
        for (int a = 0; a < 3; ++a) bEnd[a] = std::min(bg[a], (dims[a] + (1 << bs) - 1) >> bs);
        bitStride[axis_[0]] = int64_t{1} << bs;
        bitStride[axis_[1]] = maskWords_ * 64;
        bitStride[axis_[2]] = brickRowsJ_ * maskWords_ * 64;
        const bool skip = options.skipEmpty;
        const std::vector<uint32_t>& brickBins = volume.brickBins(options.threads);
        // Without branches: which bricks show follows the data, not a pattern.
        auto shows = [&](uint32_t bins) {
            const int first = static_cast<int>(bins & 0xffff), last = static_cast<int>(bins >> 16);
            return first <= last && (!skip || !tableRef_->transparentBins(first, last));
        };
        // Per brick row, the span of bits set ([lo, hi), empty when lo >= hi).
        auto rowSpan = [&](size_t r) {
            const uint64_t* row = visible_.data() + r * static_cast<size_t>(maskWords_);
            int64_t lo = -1, hi = -1;
            for (int64_t w = 0; w < maskWords_; ++w) {
                if (!row[w]) continue;
                if (lo < 0) lo = w * 64 + __builtin_ctzll(row[w]);
                hi = w * 64 + 64 - __builtin_clzll(row[w]);
            }
            visibleLo_[r] = lo >= 0 ? lo : 0;
            visibleHi_[r] = lo >= 0 ? hi : 0;
        };
        // The last frame's masks, where they are this key's but for the content the volume's
        // bricks were updated from: only the bricks whose bins that update changed are redone
        // (a progressive update changes a shell's worth, not the volume). Where fewer than
        // half the bricks are left alike, or anything is unsure, the masks are built afresh.
        const LayeredVolume::BrickUpdate update = volume.lastBrickUpdate();
        VisibleKey from = key;
        from.stamp = update.from;
        const size_t words = brickRows * static_cast<size_t>(maskWords_);
        if (update.changed && update.from != 0 &&
            static_cast<int64_t>(update.changed->size()) * 2 < bEnd[0] * bEnd[1] * bEnd[2] &&
            takeVisible(from, visible_, visibleLo_, visibleHi_) && visible_.size() == words &&
            visibleLo_.size() == brickRows && visibleHi_.size() == brickRows) {
            masksUpdated_ = true;
            std::vector<uint8_t> touched(brickRows, 0);
            // Brick grids fit 32 bits (bricks are numbered by uint32_t).
            const uint32_t bgx = static_cast<uint32_t>(bg[0]);
            int64_t rowStride[3]; // a brick's mask row: (brick k, brick j)
            rowStride[axis_[0]] = 0;
            rowStride[axis_[1]] = 1;
            rowStride[axis_[2]] = brickRowsJ_;
            const BrickPlaces places{bgx,
                                     bgx * static_cast<uint32_t>(bg[1]),
                                     bEnd[0],
                                     bitStride[0],
                                     bitStride[1],
                                     bitStride[2],
                                     rowStride[0],
                                     rowStride[1],
                                     rowStride[2],
                                     kMaskPad,
                                     visible_.data(),
                                     touched.data()};
            // (The bricks changed all lie inside the extent: LayeredVolume bins no others.)
            const std::vector<uint32_t>& changed = *update.changed;
            const ClassifyTable& table = *tableRef_;
            const bool xIsI = axis_[0] == 0;
            if (xIsI && skip)
                updateChangedBricks<true, true>(places, changed, brickBins.data(), table);
            else if (xIsI)
                updateChangedBricks<true, false>(places, changed, brickBins.data(), table);
            else if (skip)
                updateChangedBricks<false, true>(places, changed, brickBins.data(), table);
            else
                updateChangedBricks<false, false>(places, changed, brickBins.data(), table);
            for (size_t r = 0; r < brickRows; ++r)
                if (touched[r]) rowSpan(r);
        } else {
            visible_.assign(words, 0);
            // The bricks of row (bz, by), along x.
            auto brickLine = [&](int64_t bz, int64_t by) {
                const size_t b0 = static_cast<size_t>((bz * bg[1] + by) * bg[0]);
                const int64_t bit0 = bz * bitStride[2] + by * bitStride[1] + kMaskPad;
                // Bits gather in a register while the bricks fill one word (i along x).
                int64_t word = -1;
                uint64_t bits = 0;
                for (int64_t bx = 0; bx < bEnd[0]; ++bx) {
                    const bool on = shows(brickBins[b0 + static_cast<size_t>(bx)]);
                    const int64_t bit = bit0 + bx * bitStride[0];
                    if (bit >> 6 != word) {
                        if (bits) visible_[static_cast<size_t>(word)] |= bits;
                        word = bit >> 6;
                        bits = 0;
                    }
                    bits |= uint64_t{on ? 0xfu : 0u} << (bit & 63);
                }
                if (bits) visible_[static_cast<size_t>(word)] |= bits;
            };
            visibleLo_.assign(brickRows, 0);
            visibleHi_.assign(brickRows, 0);
            const int threads = std::clamp(options.threads, 1, 64);
            if (threads == 1) {
                for (int64_t bz = 0; bz < bEnd[2]; ++bz)
                    for (int64_t by = 0; by < bEnd[1]; ++by) brickLine(bz, by);
                for (size_t r = 0; r < brickRows; ++r) rowSpan(r);
            } else {
                // Shared by brick slices along z, or along y where z is i: either is k or j, so
                // a thread owns whole mask rows (words no other thread writes) and finds their
                // spans.
                const int keyAxis = axis_[0] == 2 ? 1 : 2;
                const bool keyIsK = axis_[2] == keyAxis;
                onThreads(threads, [&](int t) {
                    for (int64_t bz = 0; bz < bEnd[2]; ++bz)
                        for (int64_t by = 0; by < bEnd[1]; ++by)
                            if ((keyAxis == 2 ? bz : by) % threads == t) brickLine(bz, by);
                    for (size_t r = 0; r < brickRows; ++r) {
                        const int64_t row = static_cast<int64_t>(r);
                        if ((keyIsK ? row / brickRowsJ_ : row % brickRowsJ_) % threads == t)
                            rowSpan(r);
                    }
                });
            }
        }
    }

    if (helper.joinable()) helper.join();
    if (shade_) shadeTable_ = shadeTableRef_->data();
}

namespace {

// floor() without a libm call (the baseline x86-64 target has no SSE4.1 round instruction).
inline int64_t floorToInt(double x) {
    const int64_t i = static_cast<int64_t>(x);
    return i - (x < static_cast<double>(i) ? 1 : 0);
}

inline float bilinear(float v00, float v10, float v01, float v11, float fi, float fj) {
    const float top = v00 + fi * (v10 - v00), bottom = v01 + fi * (v11 - v01);
    return top + fj * (bottom - top);
}

} // namespace

namespace {

struct Span {
    int64_t lo = 0, hi = 0; // [lo, hi)
};

// 64 bits of a bit row from bit `pos` on.
inline uint64_t bitsAt(const uint64_t* row, int64_t pos) {
    const int64_t q = pos >> 6;
    const int r = static_cast<int>(pos & 63);
    return r == 0 ? row[q] : (row[q] >> r) | (row[q + 1] << (64 - r));
}

// The bits of the word for [base, base + 64) that lie in [lo, hi).
inline uint64_t spanBits(int64_t base, int64_t lo, int64_t hi) {
    const int64_t a = std::max<int64_t>(lo - base, 0), b = std::min<int64_t>(hi - base, 64);
    if (a >= b) return 0;
    const uint64_t upTo = b == 64 ? ~uint64_t{0} : (uint64_t{1} << b) - 1;
    return upTo & (~uint64_t{0} << a);
}

inline int lowestBit(uint64_t m) {
    return __builtin_ctzll(m);
}

#if defined(__SSE2__)
// Entry `ev` (r, g, b, a) lit with normal code `normal`'s shading entry (d, s, 1, 0): the colour
// min(e.a, e.c·d + s·e.a) per channel (min(e.a, x) is std::min(x, e.a)), alpha kept exact
// ((d, d, d, 1) and (s, s, s, 0)).
inline __m128 litEntry(__m128 ev, const float* shadeTable, unsigned normal) {
    const __m128 ea = _mm_shuffle_ps(ev, ev, _MM_SHUFFLE(3, 3, 3, 3));
    const __m128 ds = _mm_loadu_ps(shadeTable + kShadeStride * normal);
    const __m128 d = _mm_shuffle_ps(ds, ds, _MM_SHUFFLE(2, 0, 0, 0));
    const __m128 sp = _mm_mul_ps(_mm_shuffle_ps(ds, ds, _MM_SHUFFLE(3, 1, 1, 1)), ea);
    return _mm_min_ps(ea, _mm_add_ps(_mm_mul_ps(ev, d), sp));
}
// acc + (1 − acc.a)·e per channel: front-to-back compositing, premultiplied.
inline __m128 overAcc(__m128 av, __m128 e) {
    const __m128 tr =
        _mm_sub_ps(_mm_set1_ps(1.0f), _mm_shuffle_ps(av, av, _MM_SHUFFLE(3, 3, 3, 3)));
    return _mm_add_ps(av, _mm_mul_ps(tr, e));
}
#endif

} // namespace

namespace {

// One row of rays in one slice, the samples in full-resolution cells (ShearWarp::CellRef::full):
// renderRows' fast path, a function of its own so that its few values stay in registers (in
// renderRows, with the general path around it, most of them lived on the stack). The same
// operations in the same order as the general path, so the same pixels.
// The normals of a row of a tile without them (fastRow; cell sides are at most 64).
constexpr std::array<uint16_t, 64> kNoNormals{};

template <class Cell> struct FastRow {
    // The cells of rows j0 and j1 (index ci) and where rows j0, j1 of slice k are in a full tile
    // (value (i, j, k) at vals[off + i·fsi + j·fsj + k·fsk]).
    const Cell* cellsA = nullptr;
    const Cell* cellsB = nullptr;
    int64_t fullA = 0, fullB = 0, fsi = 1;
    // Where a row is contiguous, its next slice's rows are prefetched: values from here to
    // there (the next slice in traversal order), or 0.
    int64_t ahead = 0;
    // Four lanes of columns where a row is contiguous and a word holds a cell's columns.
    bool fourLanes = false;
    int cs = 0;
    int64_t ni = 0;
    float fracI = 0, fracJ = 0;
    bool nearI = false, nearJ = false;
    ClassifyTable::Binning binning;
    const Rgba* entries = nullptr;
    const uint8_t* opaque = nullptr;
    const float* shadeTable = nullptr;
    // The row's rays: front and (null without an inner box) back pixels, going and met bits,
    // per-ray thresholds (from u0) or one.
    Rgba* f = nullptr;
    Rgba* b = nullptr;
    uint64_t* go = nullptr;
    uint64_t* met = nullptr;
    int64_t goWords = 0; // per row (go[-1] and go[goWords] are zero words)
    const float* stopRow = nullptr;
    float stopAlpha = 1;
    bool terminate = false;
    int64_t u0 = 0;
    // What a stop writes: the slice (stops), and the cut mask where the parts in front let
    // less than everything through.
    int32_t* stopsRow = nullptr;
    int32_t t = 0;
    const float* transmitRow = nullptr;
    uint64_t* cutRow = nullptr;
};

// The samples of rays [wa, wb) but [ia, ib) of the row still going, in visible bricks
// (`visible`, bit i + visibleOff for column i), that lie in full cells. It walks the rays by the
// voxel column i they sample (ray u = i − fi), 64 columns a word: a word then holds whole cells
// (sides of at most 64 divide 64), so a cell's bits are a shift and a mask, not a search across ray
// words. The bits of the samples left for the general path go to rest (per word of rays, from u0),
// and it returns whether there are any.
template <bool kShade, bool kPerRay, class Cell>
bool fastRow(const FastRow<Cell>& a, int64_t wa, int64_t wb, int64_t ia, int64_t ib,
             const uint64_t* visible, int64_t visibleOff, int64_t fi, uint64_t* rest,
             int64_t& samplesOut, int64_t& stepsOut) {
    // Locals, not a's fields: the pixel stores could alias those, and would reload them.
    const Cell* const cellsA = a.cellsA;
    const Cell* const cellsB = a.cellsB;
    const int64_t fullA = a.fullA, fullB = a.fullB, fsi = a.fsi, ni = a.ni, u0 = a.u0;
    const int cs = a.cs;
    const int64_t cside = int64_t{1} << cs;
    const uint64_t cellMask = cs >= 6 ? ~uint64_t{0} : (uint64_t{1} << cside) - 1;
    const float fracI = a.fracI, fracJ = a.fracJ, stopAlpha = a.stopAlpha;
    const bool nearI = a.nearI, nearJ = a.nearJ, terminate = a.terminate;
    // The row of the nearest normals (j0's or j1's) is the same for every cell of the call.
    const Cell* const cellsN = nearJ ? cellsB : cellsA;
    const int64_t fullN = nearJ ? fullB : fullA;
    const ClassifyTable::Binning binning = a.binning;
    const Rgba* const entries = a.entries;
    const uint8_t* const opaque = a.opaque;
    const float* const shadeTable = a.shadeTable;
    Rgba* const f = a.f;
    Rgba* const b = kPerRay ? a.b : nullptr;
    uint64_t* const go = a.go;
    uint64_t* const met = a.met;
    const int64_t goWords = a.goWords;
    const float* const stopRow = a.stopRow;
    int32_t* const stopsRow = a.stopsRow;
    const int32_t t = a.t;
    const float* const transmitRow = a.transmitRow;
    uint64_t* const cutRow = a.cutRow;
    const int64_t nearOff = nearI ? 1 : 0;
    const bool fourLanes = a.fourLanes;
    const int64_t ahead = a.ahead;
    (void)fourLanes;
    // Rays [wa, wb) sample columns [colA, colB); those of [ia, ib) are the inner box's.
    const int64_t colA = wa + fi, colB = wb + fi, innerA = ia + fi, innerB = ib + fi;
    int64_t samples = 0, steps = 0;
    bool anyRest = false;
    // Done with this part (renderRows' stopRay): ray u, at bit u − u0 of the row's words.
    auto stopRay = [&](int64_t u) {
        const int64_t at = u - u0;
        go[at >> 6] &= ~(uint64_t{1} << (at & 63));
        met[at >> 6] |= uint64_t{1} << (at & 63);
        if (stopsRow) stopsRow[u] = t;
        if (cutRow && transmitRow && transmitRow[u] < 1.0f)
            cutRow[u >> 6] |= uint64_t{1} << (u & 63);
    };
    // Composites bin `bin`, lit by the normal at normalAt, into ray u.
    auto composite = [&](int64_t u, int bin, const uint16_t* normalAt) {
        const int64_t at = u - u0;
        Rgba& acc = b && (met[at >> 6] >> (at & 63) & 1) ? b[u] : f[u];
        float alpha;
        if constexpr (kShade) {
            const unsigned normal = normalAt ? *normalAt : 0u;
#if defined(__SSE2__)
            // The lines below, the colour's three channels at once (min(e.a, x) is
            // std::min(x, e.a), and alpha is kept as it is). A transparent sample is lit and
            // composited too (its entry is 0 and stays 0, so the pixel does not move): no
            // branch on the data, which no predictor would guess.
            const __m128 el = litEntry(_mm_loadu_ps(&entries[bin].r), shadeTable, normal);
            const __m128 av = overAcc(_mm_loadu_ps(&acc.r), el);
            _mm_storeu_ps(&acc.r, av);
            steps += opaque[bin];
            alpha = _mm_cvtss_f32(_mm_shuffle_ps(av, av, _MM_SHUFFLE(3, 3, 3, 3)));
#else
            if (!opaque[bin]) return;
            Rgba e = entries[bin];
            const float d = shadeTable[kShadeStride * normal],
                        sp = shadeTable[kShadeStride * normal + 1] * e.a;
            e = {std::min(e.r * d + sp, e.a), std::min(e.g * d + sp, e.a),
                 std::min(e.b * d + sp, e.a), e.a};
            ++steps;
            const float tr = 1.0f - acc.a;
            acc = {acc.r + tr * e.r, acc.g + tr * e.g, acc.b + tr * e.b, acc.a + tr * e.a};
            alpha = acc.a;
#endif
        } else {
            (void)normalAt;
            const Rgba& e = entries[bin];
            steps += opaque[bin];
            const float tr = 1.0f - acc.a;
            acc = {acc.r + tr * e.r, acc.g + tr * e.g, acc.b + tr * e.b, acc.a + tr * e.a};
            alpha = acc.a;
        }
        if (terminate && alpha >= (kPerRay ? stopRow[at] : stopAlpha)) stopRay(u);
    };
#if defined(__SSE2__)
    // Four samples of rays u ... u + 3, all going into the front image with the one threshold
    // (no per-ray ones): bins `bins4`, nearest normals from `normals4`. Each ray composites as
    // composite() does (the same operations, so the same pixels); only the threshold test is the
    // four rays' at once, one branch rather than four.
    auto compositeFour = [&](int64_t u, const int32_t* bins4, const uint16_t* normals4) {
        Rgba* const px = f + u;
        uint64_t codes = 0;
        if constexpr (kShade) __builtin_memcpy(&codes, normals4, sizeof codes);
        __m128 av[4];
        for (int l = 0; l < 4; ++l) {
            const int bin = bins4[l];
            __m128 el = _mm_loadu_ps(&entries[bin].r);
            if constexpr (kShade)
                el = litEntry(el, shadeTable, static_cast<unsigned>(codes >> 16 * l & 0xffff));
            av[l] = overAcc(_mm_loadu_ps(&px[l].r), el);
            _mm_storeu_ps(&px[l].r, av[l]);
            steps += opaque[bin];
        }
        if (!terminate) return;
        const __m128 alphas =
            _mm_movehl_ps(_mm_unpackhi_ps(av[2], av[3]), _mm_unpackhi_ps(av[0], av[1]));
        for (int stop = _mm_movemask_ps(_mm_cmpge_ps(alphas, _mm_set1_ps(stopAlpha))); stop;
             stop &= stop - 1)
            stopRay(u + lowestBit(static_cast<uint64_t>(stop)));
    };
#endif
    // One sample of ray u from its four values.
    auto sample = [&](int64_t u, float v00, float v10, float v01, float v11,
                      const uint16_t* normalAt) {
        const float val = bilinear(v00, v10, v01, v11, fracI, fracJ);
        // ClassifyTable::binOf, its clamps written as min and max (the same bins) so that
        // they compile to two instructions rather than two branches.
        const int bin =
            static_cast<int>(std::min(std::max((val - binning.lo) * binning.scale + 0.5f, 0.0f),
                                      static_cast<float>(ClassifyTable::kBins - 1)));
        composite(u, bin, normalAt);
    };
    for (int64_t w = colA >> 6; w <= (colB - 1) >> 6; ++w) {
        const int64_t wbase = 64 * w;
        // Most words of a row are done (their rays opaque) a few slices into the head.
        // Ray u0 + at + b samples column wbase + b.
        const int64_t at = wbase - fi - u0;
        uint64_t m = bitsAt(go, at); // go[-1] and go[goWords] are zero words
        if (!m) continue;
        m &= spanBits(wbase, colA, colB);
        if (innerA < innerB) m &= ~spanBits(wbase, innerA, innerB);
        if (m) m &= bitsAt(visible, wbase + visibleOff);
        uint64_t left = 0;
        while (m) {
            const int cellBit = lowestBit(m) & ~static_cast<int>(cside - 1);
            const int64_t cellStart = wbase + cellBit;
            const int64_t ci = cellStart >> cs;
            // This cell's columns, bit c for column cellStart + c.
            uint64_t columns = m >> cellBit & cellMask;
            m &= ~(cellMask << cellBit);
            const Cell& ca = cellsA[ci];
            const Cell& cb = cellsB[ci];
            if (!ca.full || !cb.full) {
                left |= columns << cellBit;
                continue;
            }
            const float* rowA = ca.vals + (ca.off + fullA);
            const float* rowB = cb.vals + (cb.off + fullB);
            const uint16_t* rowN = nullptr;
            if constexpr (kShade) {
                const Cell& c = cellsN[ci];
                if (c.normals) rowN = c.normals + (c.off + fullN);
            }
            if (ahead) {
                // The rows this ray row reads in the next slice are in the same cells, or next
                // to them: asked for now, they have arrived when it gets there.
                const int64_t x = cellStart + ahead;
                __builtin_prefetch(rowA + x);
                __builtin_prefetch(rowA + x + cside - 1);
                if constexpr (kShade)
                    if (rowN) {
                        __builtin_prefetch(rowN + x);
                        __builtin_prefetch(rowN + x + cside - 1);
                    }
            }
            // Up to the cell's last column but one (and the volume's) the four values are in
            // this cell's rows; at its last column in the next cell's too.
            const int64_t fastColumns = std::min(cside - 1, ni - 1 - cellStart);
            const uint64_t run =
                fastColumns <= 0 ? 0 : columns & ((uint64_t{1} << fastColumns) - 1);
            const int64_t u = cellStart - fi; // the ray of the cell's column 0
#if defined(__SSE2__)
            if (fourLanes && run) {
                // Consecutive rays read consecutive voxels: the cell's columns four at a time,
                // bilinear and bin in four lanes (the same operations per lane as sample(), and
                // _mm_max_ps / _mm_min_ps clamp to the same bins as std::max / std::min), then
                // each ray of the run composites its lane.
                // The nearest normals from column 0 on (none: all 0, no test per sample).
                const uint16_t* const normalRow =
                    rowN ? rowN + cellStart + nearOff : kNoNormals.data();
                const __m128 fi4 = _mm_set1_ps(fracI), fj4 = _mm_set1_ps(fracJ);
                const __m128 lo4 = _mm_set1_ps(binning.lo), scale4 = _mm_set1_ps(binning.scale);
                const __m128 half4 = _mm_set1_ps(0.5f), zero4 = _mm_setzero_ps();
                const __m128 top4 = _mm_set1_ps(static_cast<float>(ClassifyTable::kBins - 1));
                for (uint64_t left4 = run; left4;) {
                    const int64_t c0 = lowestBit(left4) & ~3;
                    const uint64_t lanes = left4 >> c0 & 15;
                    left4 &= ~(uint64_t{15} << c0);
                    const float* pa = rowA + cellStart + c0;
                    const float* pb = rowB + cellStart + c0;
                    const __m128 a0 = _mm_loadu_ps(pa), b0 = _mm_loadu_ps(pb);
                    __m128 a1, b1;
                    if (c0 + 4 < cside) {
                        a1 = _mm_loadu_ps(pa + 1);
                        b1 = _mm_loadu_ps(pb + 1);
                    } else {
                        // The row's last four: their + 1 neighbours are in it but for the last
                        // lane's, which no fast sample takes (it is the cell's border).
                        a1 = _mm_shuffle_ps(a0, a0, _MM_SHUFFLE(3, 3, 2, 1));
                        b1 = _mm_shuffle_ps(b0, b0, _MM_SHUFFLE(3, 3, 2, 1));
                    }
                    const __m128 top = _mm_add_ps(a0, _mm_mul_ps(fi4, _mm_sub_ps(a1, a0)));
                    const __m128 bottom = _mm_add_ps(b0, _mm_mul_ps(fi4, _mm_sub_ps(b1, b0)));
                    const __m128 val = _mm_add_ps(top, _mm_mul_ps(fj4, _mm_sub_ps(bottom, top)));
                    const __m128 x = _mm_add_ps(_mm_mul_ps(_mm_sub_ps(val, lo4), scale4), half4);
                    alignas(16) int32_t bins[4];
                    _mm_store_si128(reinterpret_cast<__m128i*>(bins),
                                    _mm_cvttps_epi32(_mm_min_ps(_mm_max_ps(x, zero4), top4)));
                    if (!kPerRay && lanes == 15) {
                        samples += 4;
                        compositeFour(u + c0, bins, normalRow + c0);
                        continue;
                    }
                    for (uint64_t l = lanes; l; l &= l - 1) {
                        ++samples;
                        const int lane = lowestBit(l);
                        composite(u + c0 + lane, bins[lane],
                                  kShade ? normalRow + c0 + lane : nullptr);
                    }
                }
            } else
#endif
            {
                for (uint64_t r = run; r; r &= r - 1) {
                    // Counted here: the baseline x86-64 has no popcount instruction.
                    ++samples;
                    const int c = lowestBit(r);
                    const int64_t x0 = (cellStart + c) * fsi, x1 = x0 + fsi;
                    sample(u + c, rowA[x0], rowA[x1], rowB[x0], rowB[x1],
                           kShade && rowN ? rowN + x0 + nearOff * fsi : nullptr);
                }
            }
            uint64_t cellLeft = columns & ~run;
            if (!cellLeft) continue;
            // What is left is the cell's last column, or the volume's.
            const int64_t border = cellStart + cside - 1;
            if (border + 1 < ni && (cellLeft >> (cside - 1) & 1)) {
                const Cell& na = cellsA[ci + 1];
                const Cell& nb = cellsB[ci + 1];
                if (na.full && nb.full) {
                    cellLeft &= ~(uint64_t{1} << (cside - 1));
                    ++samples;
                    const float* nextA = na.vals + (na.off + fullA);
                    const float* nextB = nb.vals + (nb.off + fullB);
                    const int64_t x0 = border * fsi, x1 = x0 + fsi;
                    const uint16_t* n = nullptr;
                    if constexpr (kShade) {
                        if (nearI) {
                            const Cell& c = nearJ ? nb : na;
                            if (c.normals) n = c.normals + c.off + (nearJ ? fullB : fullA) + x1;
                        } else if (rowN) {
                            n = rowN + x0;
                        }
                    }
                    sample(border - fi, rowA[x0], nextA[x1], rowB[x0], nextB[x1], n);
                }
            }
            left |= cellLeft << cellBit;
        }
        if (left) {
            // Back to the words of rays (its bits are rays of the row, inside them), cleared
            // first: the caller reads them only if there are any.
            if (!anyRest)
                for (int64_t q = (wa - u0) >> 6; q <= (wb - 1 - u0) >> 6; ++q) rest[q] = 0;
            anyRest = true;
            const int64_t q = at >> 6;
            const int r = static_cast<int>(at & 63);
            if (q >= 0) rest[q] |= left << r;
            if (r != 0 && q + 1 < goWords) rest[q + 1] |= left >> (64 - r);
        }
    }
    samplesOut += samples;
    stepsOut += steps;
    return anyRest;
}

} // namespace

// Rays are taken a row of the intermediate image at a time and, within the row, slice by slice
// in traversal order: in slice k every ray of row v reads the same two voxel rows (j, j + 1),
// so which rays have a visible sample there is the brick row's bits, shifted by the slice's
// offset and masked by the rays still compositing, a few word operations per slice. Each ray
// still composites its own samples front to back, so the result is the ray-by-ray one.
// Membership of a sample in a box depends only on its integer coordinates (i, j, k): the boxes
// become, per slice, a span of u.
template <bool kShade, bool kPerRay>
void ShearWarp::renderRows(int firstBand, int bandStep, int rowStep, int rowFirst, int rowEnd,
                           const Box& outer, const Box* innerBox, Image& front, Image& back,
                           const PartRender& part, bool cleared, RenderStats& stats) const {
    // A render without per-ray thresholds has no inner box: known here, its code goes.
    const Box* const inner = kPerRay ? innerBox : nullptr;
    const RayMask* rays = part.rays;
    // Only rays within the outer box's projection can meet it.
    double uLo = std::numeric_limits<double>::max(), uHi = std::numeric_limits<double>::lowest();
    double vLo = uLo, vHi = uHi;
    for (int corner = 0; corner < 8; ++corner) {
        double p[3];
        for (int a = 0; a < 3; ++a) {
            const int obj = axis_[a];
            p[a] = static_cast<double>((corner >> a) & 1 ? outer.origin[obj] + outer.size[obj]
                                                         : outer.origin[obj]);
        }
        const double u = p[0] - si_ * p[2] - offU_, v = p[1] - sj_ * p[2] - offV_;
        uLo = std::min(uLo, u);
        uHi = std::max(uHi, u);
        vLo = std::min(vLo, v);
        vHi = std::max(vHi, v);
    }
    const int64_t u0 = std::max(0, static_cast<int>(std::floor(uLo)) - 1);
    const int64_t u1 = std::min(width_, static_cast<int>(std::ceil(uHi)) + 2);
    const int v0 = std::max({0, static_cast<int>(std::floor(vLo)) - 1, rowFirst});
    const int v1 = std::min({height_, static_cast<int>(std::ceil(vHi)) + 2, rowEnd});
    if (u0 >= u1 || v0 >= v1) return;

    // The samples of a box (samplesOf), per axis in i, j, k, cut to the domain.
    auto ranges = [&](const Box& box, Span r[3]) {
        for (int ax = 0; ax < 3; ++ax) {
            const int obj = axis_[ax];
            r[ax] = {std::max<int64_t>(box.origin[obj], 0),
                     std::min(box.origin[obj] + std::max<int64_t>(box.size[obj], 0), n_[ax])};
        }
    };
    Span O[3], I[3];
    ranges(outer, O);
    if (inner) ranges(*inner, I);

    const LayeredVolume& vol = volume_;
    const ClassifyTable& table = *tableRef_;
    const bool mip = table.mode() == RenderMode::Mip;
    const Rgba* entries = &table.entry(0);
    const uint8_t* opaque = table.opaqueBins();
    // Counted locally: through the reference every store would have to reach memory.
    int64_t samples = 0, steps = 0;
    // Closed-form runs already computed, by bin and length (key 0: empty; a run has length > 1).
    constexpr int kRunCacheBits = 10;
    std::vector<uint32_t> runKey(size_t{1} << kRunCacheBits, 0);
    std::vector<Rgba> runValue(runKey.size());
    const float stopAlpha = static_cast<float>(1.0 - options_.terminationTransmittance);
    const bool terminate = options_.terminationTransmittance > 0 && !mip;
    const int cs = vol.cellShift();
    const int64_t cside = vol.cellSide();
    const int64_t ni = n_[0], nj = n_[1], nk = n_[2];
    const int64_t csI = 1, csJ = cellsI_, csK = cellsI_ * cellsJ_;
    // Strides of every full-resolution tile of the cell's side (CellRef::full), in i, j, k.
    int64_t fullStride[3];
    {
        const int64_t n = cside, stride[3] = {1, n, n * n};
        for (int a = 0; a < 3; ++a) fullStride[a] = stride[axis_[a]];
    }
    const int64_t fsi = fullStride[0], fsj = fullStride[1], fsk = fullStride[2];
    const int64_t* fI = floorI_.data();
    const int64_t* fJ = floorJ_.data();
    const bool fwd = forward_;
    auto kOf = [&](int64_t t) { return fwd ? t : nk - 1 - t; };
    const int64_t tA = fwd ? O[2].lo : nk - O[2].hi, tB = fwd ? O[2].hi : nk - O[2].lo;

    // Rows go through the slices a band at a time: in one slice the band reads neighbouring
    // voxel rows of the same tiles, which keeps the reads in cache (and in the TLB).
    constexpr int kRows = kBandRows;
    const int64_t words = (u1 - u0 + 63) / 64;
    // Row r's going bits at goAll[1 + r·goStride ...]: a zero word before and after each row, so
    // that fastRow reads 64 bits from any position from 64 before a row to its end unchecked.
    const int64_t goStride = words + 1;
    std::vector<uint64_t> goAll(static_cast<size_t>(1 + kRows * goStride));
    std::vector<uint64_t> metAll(static_cast<size_t>(kRows * words));
    // Per ray of the band, the opacity at which what it composites now can stop: stopAlpha for
    // the ray alone, less where the parts in front (part.transmit) or its own front image already
    // let little through.
    std::vector<float> stopAll(static_cast<size_t>(kRows * words * 64), stopAlpha);
    const float* transmit = part.transmit ? part.transmit->data() : nullptr;
    const float stopTransmit = static_cast<float>(options_.terminationTransmittance);
    RayMask* cutMask = part.cut;
    int32_t* stopsAll = part.stops ? part.stops->data() : nullptr;
    assert(kPerRay == (innerBox || transmit));
    struct Wake {
        int32_t row, u;
    };
    std::vector<std::vector<Wake>> wake(static_cast<size_t>(nk) + 1);
    auto bitOf = [&](int64_t u) { return uint64_t{1} << ((u - u0) & 63); };
    auto wordOf = [&](int64_t u) { return static_cast<size_t>((u - u0) >> 6); };

    // Rays asleep in a closed-form run, to be woken at a later slice.
    int64_t asleep = 0;
    // The fast path's (fastRow) values that hold for the whole render, and the bits per word it
    // leaves to the general path.
    FastRow<CellRef> fast;
    fast.fsi = fsi;
    fast.ahead = fsi != 1 ? 0 : forward_ ? fsk : -fsk;
    fast.fourLanes = fsi == 1 && cs >= 2 && cs <= 6;
    assert(cs <= 6); // fastRow: a word of columns holds whole cells
    fast.cs = cs;
    fast.ni = ni;
    fast.binning = ClassifyTable::binning(vol.valueMin(), vol.valueMax());
    assert(table.bin(0.5f * (vol.valueMin() + vol.valueMax())) ==
               ClassifyTable::binOf(0.5f * (vol.valueMin() + vol.valueMax()), fast.binning) &&
           table.bin(vol.valueMax()) == ClassifyTable::binOf(vol.valueMax(), fast.binning));
    fast.entries = entries;
    fast.opaque = opaque;
    fast.shadeTable = shadeTable_;
    fast.stopAlpha = stopAlpha;
    fast.terminate = terminate;
    fast.u0 = u0;
    std::vector<uint64_t> restAll(static_cast<size_t>(words));
    // Per row of cells (cj, ck), whether any of its cells is full: rows of rays that read none
    // (a coarse region, in progressive renders) go straight to the general path.
    std::vector<uint8_t> anyFull(cells_.size() /
                                 static_cast<size_t>(std::max<int64_t>(cellsI_, 1)));
    for (size_t row = 0, c = 0; row < anyFull.size(); ++row)
        for (int64_t ci = 0; ci < cellsI_; ++ci, ++c) anyFull[row] |= cells_[c].full ? 1 : 0;
    // Row m of the rows visited is rowFirst + m · rowStep (a coarse part's lattice rows: those
    // between hold no ray); band b holds rows m = b · kRows ..., its row r is vb + r · rowStep.
    const int mLo = (v0 - rowFirst + rowStep - 1) / rowStep;
    const int mHi = v1 > rowFirst ? (v1 - rowFirst + rowStep - 1) / rowStep : 0;
    for (int band = firstBand; band * kRows < mHi; band += bandStep) {
        const int m0 = std::max(mLo, band * kRows), m1 = std::min(mHi, band * kRows + kRows);
        const int vb = rowFirst + m0 * rowStep;
        const int rows = m1 - m0;
        if (rows <= 0) continue;
        int64_t hitLo[kRows], hitHi[kRows];
        // The rays of each row this render redoes: all, or those of the mask. The others are
        // never set going and never turned to the back image ("met"), so keep their pixels.
        bool anyRay = false;
        for (int r = 0; r < rows; ++r) {
            uint64_t* go = goAll.data() + 1 + r * goStride;
            uint64_t* met = metAll.data() + r * words;
            for (int64_t q = 0; q < words; ++q) {
                const int64_t base = u0 + 64 * q;
                const uint64_t sel =
                    (rays ? bitsAt(rays->row(vb + r * rowStep), base) : ~uint64_t{0}) &
                    spanBits(base, u0, u1);
                go[q] = sel;
                met[q] = ~sel;
                anyRay |= sel != 0;
            }
            Rgba* f = &front.at(0, vb + r * rowStep);
            Rgba* b = inner ? &back.at(0, vb + r * rowStep) : nullptr;
            float* stop = stopAll.data() + r * words * 64;
            uint64_t* cutRow = cutMask ? cutMask->bits.data() +
                                             static_cast<size_t>(vb + r * rowStep) * cutMask->words
                                       : nullptr;
            if (!transmit && !cutRow && inner) std::fill(stop, stop + words * 64, stopAlpha);
            int32_t* stopsRow =
                stopsAll ? stopsAll + (vb + r * rowStep) * int64_t{width_} : nullptr;
            const float* transmitRow =
                transmit ? transmit + (vb + r * rowStep) * int64_t{width_} : nullptr;
            // Each ray redone, once: not stopped yet, its threshold (or, hidden by the parts in
            // front, not cast: its pixels transparent) and its pixels cleared.
            const bool clearRays = rays && !cleared;
            if (stopsRow || transmitRow || cutRow || clearRays)
                for (int64_t q = 0; q < words; ++q)
                    for (uint64_t m = go[q]; m; m &= m - 1) {
                        const int bit = lowestBit(m);
                        const int64_t u = u0 + 64 * q + bit;
                        if (stopsRow) stopsRow[u] = kStopsNever;
                        if (transmitRow || cutRow) {
                            if (cutRow) cutRow[u >> 6] &= ~(uint64_t{1} << (u & 63));
                            const float tr = transmitRow ? transmitRow[u] : 1.0f;
                            if (tr >= 1.0f) {
                                stop[u - u0] = stopAlpha;
                            } else if (terminate && tr <= stopTransmit) {
                                if (stopsRow) stopsRow[u] = -1;
                                go[q] &= ~(uint64_t{1} << bit);
                                met[q] |= uint64_t{1} << bit;
                                if (cutRow) cutRow[u >> 6] |= uint64_t{1} << (u & 63);
                                f[u] = Rgba{};
                                if (b) b[u] = Rgba{};
                                continue;
                            } else {
                                stop[u - u0] = 1.0f - stopTransmit / tr;
                            }
                        }
                        if (clearRays) {
                            f[u] = Rgba{};
                            if (b) b[u] = Rgba{};
                        }
                    }
            if (!rays && !cleared) {
                std::fill(f + u0, f + u1, Rgba{});
                if (b) std::fill(b + u0, b + u1, Rgba{});
            }
            hitLo[r] = u1;
            hitHi[r] = u0;
        }
        if (!anyRay) continue;
        for (int64_t t = tA; t < tB; ++t) {
            auto& woken = wake[static_cast<size_t>(t)];
            asleep -= static_cast<int64_t>(woken.size());
            for (const Wake& w : woken)
                goAll[static_cast<size_t>(1 + w.row * goStride) + wordOf(w.u)] |= bitOf(w.u);
            woken.clear();
            // Every ray of the band done or asleep: on to the slice the next one wakes at, or
            // done with the band. (A ray done in front of the inner box is not taken up there.)
            bool going = false;
            for (int64_t q = 1; q < 1 + rows * goStride && !going; ++q) going = goAll[q] != 0;
            if (!going) {
                if (asleep == 0) break;
                int64_t next = t + 1;
                while (wake[static_cast<size_t>(next)].empty()) ++next;
                t = next - 1;
                continue;
            }
            const int64_t k = kOf(t);
            // What holds for every row of the band in this slice.
            const int64_t fi = fI[k], fj = fJ[k];
            const int64_t ua = std::max(u0, O[0].lo - fi), ub = std::min(u1, O[0].hi - fi);
            if (ua >= ub) continue;
            const float fracI = fracI_[static_cast<size_t>(k)];
            const float fracJ = fracJ_[static_cast<size_t>(k)];
            const bool nearI = fracI >= 0.5f, nearJ = fracJ >= 0.5f;
            const int64_t sliceCell = (k >> cs) * csK, sliceCellRows = (k >> cs) * cellsJ_;
            const int64_t sliceBricks = (k >> LayeredVolume::kBrickShift) * brickRowsJ_;
            const int64_t sliceFull = k * fsk;
            fast.fracI = fracI;
            fast.fracJ = fracJ;
            fast.nearI = nearI;
            fast.nearJ = nearJ;
            fast.t = static_cast<int32_t>(t);
            for (int r = 0; r < rows; ++r) {
                const int v = vb + r * rowStep;
                uint64_t* go = goAll.data() + 1 + r * goStride;
                uint64_t* met = metAll.data() + r * words;
                const float* stopRow = stopAll.data() + r * words * 64;
                Rgba* f = &front.at(0, v);
                Rgba* b = inner ? &back.at(0, v) : nullptr;
                // Done with this part; a ray that has not met the inner box yet is taken up
                // again when it does, unless it is opaque in front of it: what lies behind it
                // cannot show (it moves the pixel by at most the termination threshold).
                auto stopRay = [&](int64_t word, int bitNo, int64_t ray) {
                    go[static_cast<size_t>(word)] &= ~(uint64_t{1} << bitNo);
                    met[static_cast<size_t>(word)] |= uint64_t{1} << bitNo;
                    if (stopsAll) stopsAll[v * int64_t{width_} + ray] = static_cast<int32_t>(t);
                    // Stopped maybe only because of the parts in front.
                    if (cutMask && transmit && transmit[v * int64_t{width_} + ray] < 1.0f)
                        cutMask->bits[static_cast<size_t>(v * cutMask->words + (ray >> 6))] |=
                            uint64_t{1} << (ray & 63);
                };
                const int64_t j0 = v + fj;
                if (j0 < O[1].lo || j0 >= O[1].hi) continue;
                hitLo[r] = std::min(hitLo[r], ua);
                hitHi[r] = std::max(hitHi[r], ub);
                // A row with no ray going (all done, asleep or, on a coarse part's lattice, none
                // cast) has nothing to take here: a sleeping ray is never inside the inner box.
                bool live = false;
                for (int64_t q = 0; q < words && !live; ++q) live = go[q] != 0;
                if (!live) continue;
                // Samples inside the inner box are not this part's; a ray meeting it turns to its
                // back image, afresh.
                int64_t ia = 0, ib = 0;
                if (inner && j0 >= I[1].lo && j0 < I[1].hi && k >= I[2].lo && k < I[2].hi) {
                    ia = std::max(ua, I[0].lo - fi);
                    ib = std::min(ub, I[0].hi - fi);
                    for (int64_t q = (ia - u0) >> 6; ia < ib && q <= (ib - 1 - u0) >> 6; ++q) {
                        const uint64_t m = spanBits(u0 + 64 * q, ia, ib);
                        const uint64_t turn = m & ~met[static_cast<size_t>(q)];
                        go[static_cast<size_t>(q)] |= turn;
                        met[static_cast<size_t>(q)] |= m;
                        // Behind its own front image too: it lets through tr·(1 − front α).
                        if (terminate)
                            for (uint64_t w = turn; w; w &= w - 1) {
                                const int64_t u = u0 + 64 * q + lowestBit(w);
                                const float tr =
                                    (transmit ? transmit[v * int64_t{width_} + u] : 1.0f) *
                                    (1.0f - f[u].a);
                                stopAll[static_cast<size_t>(r * words * 64 + (u - u0))] =
                                    tr >= 1.0f ? stopAlpha : 1.0f - stopTransmit / tr;
                            }
                    }
                }
                const size_t brickRow =
                    static_cast<size_t>(sliceBricks + (j0 >> LayeredVolume::kBrickShift));
                const uint64_t* row = visible_.data() + brickRow * static_cast<size_t>(maskWords_);
                // Only the rays over the brick row's visible stretch can take a sample.
                const int64_t wa = std::max(ua, visibleLo_[brickRow] - kMaskPad - fi);
                const int64_t wb = std::min(ub, visibleHi_[brickRow] - kMaskPad - fi);
                if (wa >= wb) continue;
                const int64_t j1 = std::min(j0 + 1, nj - 1);
                // The cells of rows j0 and j1. Samples in full-resolution cells (both rows) go
                // through fastRow; anything else (coarse, not held, clamped at the volume's end
                // along i, MIP) takes the general path below.
                const int64_t rowCell = (j0 >> cs) * csJ + sliceCell;
                const int64_t rowCellB = (j1 >> cs) * csJ + sliceCell;
                // The samples in full cells first; the rest below.
                uint64_t* rest = restAll.data();
                bool anyRest = false;
                if (mip || !anyFull[static_cast<size_t>((j0 >> cs) + sliceCellRows)] ||
                    !anyFull[static_cast<size_t>((j1 >> cs) + sliceCellRows)]) {
                    for (int64_t q = (wa - u0) >> 6; q <= (wb - 1 - u0) >> 6; ++q) {
                        const int64_t base = u0 + 64 * q;
                        uint64_t m = go[static_cast<size_t>(q)];
                        if (m) {
                            m &= spanBits(base, wa, wb);
                            if (ia < ib) m &= ~spanBits(base, ia, ib);
                            if (m) m &= bitsAt(row, base + fi + kMaskPad);
                        }
                        rest[q] = m;
                        anyRest |= m != 0;
                    }
                } else {
                    fast.cellsA = cells_.data() + rowCell;
                    fast.cellsB = cells_.data() + rowCellB;
                    fast.fullA = j0 * fsj + sliceFull;
                    fast.fullB = j1 * fsj + sliceFull;
                    fast.f = f;
                    fast.b = b;
                    fast.go = go;
                    fast.met = met;
                    fast.goWords = words;
                    fast.stopRow = stopRow;
                    fast.stopsRow = stopsAll ? stopsAll + v * int64_t{width_} : nullptr;
                    fast.transmitRow = transmit ? transmit + v * int64_t{width_} : nullptr;
                    fast.cutRow =
                        cutMask ? cutMask->bits.data() + static_cast<size_t>(v) * cutMask->words
                                : nullptr;
                    anyRest = fastRow<kShade, kPerRay>(fast, wa, wb, ia, ib, row, kMaskPad, fi,
                                                       rest, samples, steps);
                }
                if (!anyRest) continue;
                struct Rows {
                    const float* a = nullptr;
                    const float* b = nullptr;
                    const uint16_t* na = nullptr;
                    const uint16_t* nb = nullptr;
                    int64_t ra = 0, rb = 0, si = 0;
                };
                auto rowsOf = [&](int64_t ci, Rows& out) {
                    const CellRef& ca = cells_[static_cast<size_t>(rowCell + ci * csI)];
                    const CellRef& cb = cells_[static_cast<size_t>(rowCellB + ci * csI)];
                    if (!ca.vals || !cb.vals || ca.s != 0 || cb.s != 0 || ca.si != cb.si)
                        return false;
                    out = {ca.vals,
                           cb.vals,
                           ca.normals,
                           cb.normals,
                           j0 * ca.sj + k * ca.sk + ca.off,
                           j1 * cb.sj + k * cb.sk + cb.off,
                           ca.si};
                    return true;
                };
                int64_t cur = -1, lastIn = -1, border = -1;
                Rows r1, r2;
                // A coarse cell whose tile also holds the cell of row j1: up to coarseLast its
                // samples read four values of that one tile.
                const CellRef* coarse = nullptr;
                int64_t coarseLast = -1;
                // Its value rows for j0 and j1 (equal where both are in one coarse voxel).
                int64_t coarseRowA = 0, coarseRowB = 0;
                // And the bounds of a closed-form run in it but for the coarse voxel along i,
                // found at its first run (most cells of a lattice row have none).
                bool coarseBounds = false;
                int64_t coarseILo = 0, coarseIHi = 0, coarseJLo = 0, coarseJHi = 0;
                int64_t coarseKLo = 0, coarseKHi = 0;
                // One fast-path sample of ray `u` (bit `bitNo` of word q) from its four values and
                // the row of its nearest normal: the general code below with everything a coarse
                // or border sample needs left out (the same operations in the same order, so the
                // same pixels).
                for (int64_t q = (wa - u0) >> 6; q <= (wb - 1 - u0) >> 6; ++q) {
                    const int64_t base = u0 + 64 * q;
                    uint64_t m = rest[q];
                    while (m) {
                        const int bit = lowestBit(m);
                        const int64_t u = base + bit;
                        const int64_t i0 = u + fi;
                        const int64_t ci = i0 >> cs;
                        if (ci != cur) {
                            cur = ci;
                            lastIn = border = coarseLast = -1;
                            coarse = nullptr;
                            const CellRef& ca = cells_[static_cast<size_t>(rowCell + ci * csI)];
                            const CellRef& cb = cells_[static_cast<size_t>(rowCellB + ci * csI)];
                            const int64_t cellEnd = (ci << cs) + cside;
                            if (rowsOf(ci, r1)) {
                                lastIn = std::min(cellEnd - 2, ni - 2);
                                if (cellEnd < ni && rowsOf(ci + 1, r2)) border = cellEnd - 1;
                            } else if (ca.vals && ca.s > 0 && ca.vals == cb.vals) {
                                coarse = &ca;
                                coarseLast = std::min(cellEnd - 2, ni - 2);
                                coarseRowA = (j0 >> ca.s) * ca.sj + (k >> ca.s) * ca.sk + ca.off;
                                coarseRowB = (j1 >> ca.s) * ca.sj + (k >> ca.s) * ca.sk + ca.off;
                                coarseBounds = false;
                            }
                        }
                        m &= m - 1;
                        float val;
                        int64_t count = 1;
                        // Where the sample's normal is, read only if the sample shows.
                        const uint16_t* normalAt = nullptr;
                        if (i0 <= lastIn) {
                            const int64_t x0 = i0 * r1.si, x1 = x0 + r1.si;
                            val = bilinear(r1.a[r1.ra + x0], r1.a[r1.ra + x1], r1.b[r1.rb + x0],
                                           r1.b[r1.rb + x1], fracI, fracJ);
                            if constexpr (kShade) {
                                const uint16_t* n = nearJ ? r1.nb : r1.na;
                                if (n) normalAt = n + (nearJ ? r1.rb : r1.ra) + (nearI ? x1 : x0);
                            }
                        } else if (i0 == border) {
                            const int64_t x0 = i0 * r1.si, x1 = (i0 + 1) * r2.si;
                            val = bilinear(r1.a[r1.ra + x0], r2.a[r2.ra + x1], r1.b[r1.rb + x0],
                                           r2.b[r2.rb + x1], fracI, fracJ);
                            if constexpr (kShade) {
                                const Rows& rn = nearI ? r2 : r1;
                                const uint16_t* n = nearJ ? rn.nb : rn.na;
                                if (n) normalAt = n + (nearJ ? rn.rb : rn.ra) + (nearI ? x1 : x0);
                            }
                        } else if (i0 <= coarseLast) {
                            // Four reads of one coarse tile: the general path's sample with its
                            // rows and run bounds found once per cell.
                            const CellRef& c = *coarse;
                            const int64_t xa = (i0 >> c.s) * c.si, xb = ((i0 + 1) >> c.s) * c.si;
                            if (coarseRowA != coarseRowB || xa != xb) {
                                val = bilinear(c.vals[coarseRowA + xa], c.vals[coarseRowA + xb],
                                               c.vals[coarseRowB + xa], c.vals[coarseRowB + xb],
                                               fracI, fracJ);
                                if constexpr (kShade)
                                    if (c.normals)
                                        normalAt = c.normals + (nearJ ? coarseRowB : coarseRowA) +
                                                   (nearI ? xb : xa);
                            } else {
                                // Inside one coarse voxel: as in the general path below.
                                val = c.vals[coarseRowA + xa];
                                if constexpr (kShade)
                                    if (c.normals) normalAt = c.normals + coarseRowA + xa;
                                if (!coarseBounds) {
                                    coarseBounds = true;
                                    const int64_t vs = int64_t{1} << c.s;
                                    const int64_t vj = j0 >> c.s << c.s, vk = k >> c.s << c.s;
                                    const int64_t ci0 = ci << cs, cj0 = j0 >> cs << cs,
                                                  ck0 = k >> cs << cs;
                                    coarseILo = std::max(ci0, O[0].lo);
                                    coarseIHi = std::min({ci0 + cside - 2, ni - 2, O[0].hi - 1});
                                    coarseJLo = std::max({vj, cj0, O[1].lo});
                                    coarseJHi = std::min(
                                        {vj + vs - 2, cj0 + cside - 2, nj - 2, O[1].hi - 1});
                                    coarseKLo = std::max({vk, ck0, O[2].lo});
                                    coarseKHi =
                                        std::min({vk + vs - 1, ck0 + cside - 1, O[2].hi - 1});
                                }
                                const int64_t vi = i0 >> c.s << c.s;
                                const int64_t ilo = std::max(vi, coarseILo);
                                const int64_t ihi =
                                    std::min(vi + (int64_t{1} << c.s) - 2, coarseIHi);
                                for (int64_t tt = t + 1; tt < tB; ++tt, ++count) {
                                    const int64_t kk = kOf(tt);
                                    if (kk < coarseKLo || kk > coarseKHi) break;
                                    const int64_t ii = u + fI[kk], jj = v + fJ[kk];
                                    if (ii < ilo || ii > ihi || jj < coarseJLo || jj > coarseJHi)
                                        break;
                                    if (inner && ii >= I[0].lo && ii < I[0].hi && jj >= I[1].lo &&
                                        jj < I[1].hi && kk >= I[2].lo && kk < I[2].hi)
                                        break;
                                }
                            }
                        } else {
                            // General: reads in other cells (maybe not held, maybe another
                            // tile or layer), clamped at the volume's border, or coarse.
                            const int64_t i1 = std::min(i0 + 1, ni - 1);
                            const CellRef *p00 = coarse, *p10 = coarse, *p01 = coarse,
                                          *p11 = coarse;
                            if (i0 > coarseLast) {
                                const int64_t ck = (k >> cs) * csK;
                                p00 = &cells_[static_cast<size_t>(rowCell + ci * csI)];
                                p10 = &cells_[static_cast<size_t>(rowCell + (i1 >> cs) * csI)];
                                p01 =
                                    &cells_[static_cast<size_t>((j1 >> cs) * csJ + ck + ci * csI)];
                                p11 = &cells_[static_cast<size_t>((j1 >> cs) * csJ + ck +
                                                                  (i1 >> cs) * csI)];
                            }
                            const CellRef &c00 = *p00, &c10 = *p10, &c01 = *p01, &c11 = *p11;
                            if (!c00.vals || !c10.vals || !c01.vals || !c11.vals) continue;
                            const int s = c00.s;
                            if (s > 0 && c00.vals == c10.vals && c00.vals == c01.vals &&
                                c00.vals == c11.vals && (i0 >> s) == (i1 >> s) &&
                                (j0 >> s) == (j1 >> s)) {
                                // Inside one coarse voxel: every sample until the ray leaves it
                                // (or the cell, or its part) is the same value, composited in
                                // one closed-form step. The ray sleeps through the rest.
                                val = c00.at(i0, j0, k);
                                if constexpr (kShade)
                                    if (c00.normals) normalAt = c00.normals + c00.index(i0, j0, k);
                                const int64_t vs = int64_t{1} << s;
                                const int64_t vi = i0 >> s << s, vj = j0 >> s << s,
                                              vk = k >> s << s;
                                const int64_t ci0 = i0 >> cs << cs, cj0 = j0 >> cs << cs,
                                              ck0 = k >> cs << cs;
                                const int64_t ilo = std::max({vi, ci0, O[0].lo});
                                const int64_t ihi =
                                    std::min({vi + vs - 2, ci0 + cside - 2, ni - 2, O[0].hi - 1});
                                const int64_t jlo = std::max({vj, cj0, O[1].lo});
                                const int64_t jhi =
                                    std::min({vj + vs - 2, cj0 + cside - 2, nj - 2, O[1].hi - 1});
                                const int64_t klo = std::max({vk, ck0, O[2].lo});
                                const int64_t khi =
                                    std::min({vk + vs - 1, ck0 + cside - 1, O[2].hi - 1});
                                for (int64_t tt = t + 1; tt < tB; ++tt, ++count) {
                                    const int64_t kk = kOf(tt);
                                    if (kk < klo || kk > khi) break;
                                    const int64_t ii = u + fI[kk], jj = v + fJ[kk];
                                    if (ii < ilo || ii > ihi || jj < jlo || jj > jhi) break;
                                    if (inner && ii >= I[0].lo && ii < I[0].hi && jj >= I[1].lo &&
                                        jj < I[1].hi && kk >= I[2].lo && kk < I[2].hi)
                                        break;
                                }
                            } else {
                                val = bilinear(c00.at(i0, j0, k), c10.at(i1, j0, k),
                                               c01.at(i0, j1, k), c11.at(i1, j1, k), fracI, fracJ);
                                if constexpr (kShade) {
                                    const CellRef& cn =
                                        nearJ ? (nearI ? c11 : c01) : (nearI ? c10 : c00);
                                    if (cn.normals)
                                        normalAt = cn.normals +
                                                   cn.index(nearI ? i1 : i0, nearJ ? j1 : j0, k);
                                }
                            }
                        }
                        samples += count;
                        const int bin = table.bin(val);
                        bool done = false;
                        if (!kShade && count == 1 && !mip) {
                            // A transparent entry composites to nothing, exactly, so there is no
                            // branch on the data (which no predictor would guess). Lit, the
                            // normal's lookup would cost more than the branch.
                            const Rgba& e = entries[bin];
                            Rgba& acc =
                                inner && (met[static_cast<size_t>(q)] >> bit & 1) ? b[u] : f[u];
                            steps += opaque[bin];
                            const float tr = 1.0f - acc.a;
                            acc = {acc.r + tr * e.r, acc.g + tr * e.g, acc.b + tr * e.b,
                                   acc.a + tr * e.a};
                            done = terminate && acc.a >= (kPerRay ? stopRow[u - u0] : stopAlpha);
                        } else if (opaque[bin] || mip) {
                            Rgba e = entries[bin];
                            if (count > 1) {
                                // The closed form (two libm calls) once per value and length:
                                // the rays over one coarse voxel take the same runs.
                                const uint32_t key =
                                    static_cast<uint32_t>(bin) << 8 | static_cast<uint32_t>(count);
                                const size_t slot = (key * 2654435761u) >> (32 - kRunCacheBits);
                                if (count < 256 && runKey[slot] == key) {
                                    e = runValue[slot];
                                } else {
                                    e = table.run(val, count);
                                    if (count < 256) {
                                        runKey[slot] = key;
                                        runValue[slot] = e;
                                    }
                                }
                            }
                            if constexpr (kShade) {
                                const unsigned normal = normalAt ? *normalAt : 0u;
                                const float d = shadeTable_[kShadeStride * normal],
                                            sp = shadeTable_[kShadeStride * normal + 1] * e.a;
                                e = {std::min(e.r * d + sp, e.a), std::min(e.g * d + sp, e.a),
                                     std::min(e.b * d + sp, e.a), e.a};
                            }
                            Rgba& acc =
                                inner && (met[static_cast<size_t>(q)] >> bit & 1) ? b[u] : f[u];
                            ++steps;
                            if (mip) {
                                acc = {std::max(acc.r, e.r), std::max(acc.g, e.g),
                                       std::max(acc.b, e.b), std::max(acc.a, e.a)};
                            } else {
                                const float tr = 1.0f - acc.a;
                                acc = {acc.r + tr * e.r, acc.g + tr * e.g, acc.b + tr * e.b,
                                       acc.a + tr * e.a};
                                // Done with this part; a ray that has not met the inner box yet is
                                // taken up again when it does.
                                done =
                                    terminate && acc.a >= (kPerRay ? stopRow[u - u0] : stopAlpha);
                            }
                        }
                        if (done)
                            stopRay(q, bit, u);
                        else if (count > 1)
                            go[static_cast<size_t>(q)] &= ~(uint64_t{1} << bit);
                        if (!done && count > 1 && t + count < tB) {
                            wake[static_cast<size_t>(t + count)].push_back(
                                {r, static_cast<int32_t>(u)});
                            ++asleep;
                        }
                    }
                }
            }
        }
        for (int r = 0; r < rows; ++r) {
            if (hitLo[r] >= hitHi[r]) continue;
            if (!rays) {
                stats.rays += hitHi[r] - hitLo[r];
                continue;
            }
            const uint64_t* row = rays->row(vb + r * rowStep);
            for (int64_t base = hitLo[r]; base < hitHi[r]; base += 64)
                stats.rays +=
                    __builtin_popcountll(bitsAt(row, base) & spanBits(base, hitLo[r], hitHi[r]));
        }
    }
    stats.samples += samples;
    stats.steps += steps;
}
RenderStats ShearWarp::renderShell(const Box& outer, const Box* inner, Image& front, Image& back,
                                   const PartRender& part) const {
    assert(!part.rays || (part.rays->width == width_ && part.rays->height == height_));
    assert(!part.cut || (part.cut->width == width_ && part.cut->height == height_));
    assert(!part.transmit || part.transmit->size() == static_cast<size_t>(width_) * height_);
    assert(!part.stops || part.stops->size() == static_cast<size_t>(width_) * height_);
    // Images made here are all zero: every ray's pixels start cleared.
    bool cleared = true;
    if (front.width() != width_ || front.height() != height_)
        front = Image(width_, height_);
    else
        cleared = false;
    if (inner) {
        if (back.width() != width_ || back.height() != height_)
            back = Image(width_, height_);
        else
            cleared = false;
    }
    const int threads = std::clamp(options_.threads, 1, 64);
    // A lattice's rows (PartRender::rowStep, rowPhase) and, off it, the image's first and last.
    const int rowStep = std::max(1, part.rowStep);
    const int rowPhase = rowStep > 1 ? part.rowPhase & (rowStep - 1) : 0;
    const bool firstRowToo = rowPhase != 0;
    const bool lastRowToo = rowStep > 1 && (height_ - 1 - rowPhase) % rowStep != 0;
    auto rows = [&](int first, int step, RenderStats& stats) {
        auto run = [&](int bandFirst, int bandStep, int rowStepOf, int rowFirst, int rowEnd) {
            // Thresholds per ray only where they can differ: a whole-volume frame keeps one.
            if (inner || part.transmit) {
                if (shade_)
                    renderRows<true, true>(bandFirst, bandStep, rowStepOf, rowFirst, rowEnd, outer,
                                           inner, front, back, part, cleared, stats);
                else
                    renderRows<false, true>(bandFirst, bandStep, rowStepOf, rowFirst, rowEnd, outer,
                                            inner, front, back, part, cleared, stats);
            } else {
                if (shade_)
                    renderRows<true, false>(bandFirst, bandStep, rowStepOf, rowFirst, rowEnd, outer,
                                            inner, front, back, part, cleared, stats);
                else
                    renderRows<false, false>(bandFirst, bandStep, rowStepOf, rowFirst, rowEnd,
                                             outer, inner, front, back, part, cleared, stats);
            }
        };
        run(first, step, rowStep, rowPhase, height_);
        if (firstRowToo && first == 0) run(0, 1, 1, 0, 1);
        if (lastRowToo && first == 0) run(0, 1, 1, height_ - 1, height_);
    };
    if (threads == 1) {
        RenderStats stats;
        rows(0, 1, stats);
        return stats;
    }
    // Interleaved bands of rows keep the threads' loads even (the volume is not uniform).
    std::vector<RenderStats> perThread(static_cast<size_t>(threads));
    onThreads(threads, [&](int t) { rows(t, threads, perThread[static_cast<size_t>(t)]); });
    RenderStats stats;
    for (const auto& p : perThread) stats.add(p);
    return stats;
}

void RayMask::reset(int w, int h) {
    width = w;
    height = h;
    words = (w + 63) / 64 + 1;
    bits.assign(static_cast<size_t>(words * h), 0);
    any = false;
}

PixelWindow RayMask::window() const {
    PixelWindow window{width, height, 0, 0};
    for (int v = 0; v < height; ++v) {
        const uint64_t* bitsOf = row(v);
        for (int64_t q = 0; q < words; ++q) {
            if (!bitsOf[q]) continue;
            const int lo = static_cast<int>(q * 64) + __builtin_ctzll(bitsOf[q]);
            window.x0 = std::min(window.x0, lo);
            window.y0 = std::min(window.y0, v);
            window.y1 = std::max(window.y1, v + 1);
            break;
        }
        for (int64_t q = words - 1; q >= 0; --q) {
            if (!bitsOf[q]) continue;
            window.x1 =
                std::max(window.x1, static_cast<int>(q * 64) + 64 - __builtin_clzll(bitsOf[q]));
            break;
        }
    }
    return window;
}

bool RayMask::add(int64_t u0, int64_t u1, int64_t v0, int64_t v1, const RowShare& share) {
    u0 = std::max<int64_t>(u0, 0);
    u1 = std::min<int64_t>(u1, width);
    v0 = std::max<int64_t>(v0, 0);
    v1 = std::min<int64_t>(v1, height);
    if (u0 >= u1 || v0 >= v1) return false;
    bool added = false;
    share.forRows(v0, v1, [&](int64_t v) {
        uint64_t* row = bits.data() + v * words;
        for (int64_t q = u0 >> 6; q <= (u1 - 1) >> 6; ++q) row[q] |= spanBits(q * 64, u0, u1);
        added = true;
    });
    if (share.whole()) any = true;
    return added;
}

Box ShearWarp::samplesOf(const Box& voxels, bool straddling) const {
    Box r;
    bool empty = false;
    for (int a = 0; a < 3; ++a) empty |= voxels.size[a] <= 0;
    for (int ax = 0; ax < 3; ++ax) {
        const int obj = axis_[ax];
        int64_t lo = std::max<int64_t>(voxels.origin[obj], 0);
        int64_t hi = std::min(voxels.origin[obj] + voxels.size[obj], n_[ax]);
        if (ax < 2 && !empty) {
            // A sample at x reads x + 1 too (x = n - 1 reads itself twice).
            if (straddling)
                lo = std::max<int64_t>(lo - 1, 0);
            else if (hi < n_[ax])
                hi -= 1;
        }
        r.origin[obj] = lo;
        r.size[obj] = empty ? 0 : std::max<int64_t>(hi - lo, 0);
    }
    return r;
}

std::pair<int, int> ShearWarp::latticePhases(int shift, const Box& samples) const {
    if (shift <= 0) return {0, 0};
    const int64_t step = int64_t{1} << shift;
    const int64_t lo = std::clamp<int64_t>(samples.origin[axis_[2]], 0, n_[2] - 1);
    const int64_t hi =
        std::clamp<int64_t>(samples.origin[axis_[2]] + samples.size[axis_[2]] - 1, lo, n_[2] - 1);
    const size_t k = static_cast<size_t>((lo + hi) / 2);
    // Ray u samples slice k at u + floorI_[k] + fracI_[k]; a coarse voxel's middle is at
    // m · step + (step - 1) / 2.
    auto phase = [&](int64_t floorAt, float frac) {
        const double want = 0.5 * static_cast<double>(step - 1) - static_cast<double>(floorAt) -
                            static_cast<double>(frac);
        const int64_t p = static_cast<int64_t>(std::lround(want));
        return static_cast<int>(((p % step) + step) % step);
    };
    return {phase(floorI_[k], fracI_[k]), phase(floorJ_[k], fracJ_[k])};
}

Box ShearWarp::voxelsRead(const Box& samples) const {
    Box r = samples;
    for (int ax = 0; ax < 2; ++ax) {
        const int obj = axis_[ax];
        if (samples.size[obj] > 0 && samples.origin[obj] + samples.size[obj] < n_[ax])
            r.size[obj] += 1;
    }
    return r;
}

Box ShearWarp::voxelsUnread(const Box& inner, const Box& outer) const {
    Box r = inner;
    if (inner.size[0] <= 0 || inner.size[1] <= 0 || inner.size[2] <= 0) return Box{};
    for (int ax = 0; ax < 2; ++ax) {
        // Voxel x is read by samples x - 1 and x: unread when each is inner's or not outer's.
        const int obj = axis_[ax];
        const int64_t c = inner.origin[obj], d = c + inner.size[obj];
        const int64_t a = outer.origin[obj], b = a + outer.size[obj];
        const int64_t lo = c > a ? c + 1 : c, hi = d >= b ? d + 1 : d;
        r.origin[obj] = lo;
        r.size[obj] = std::max<int64_t>(hi - lo, 0);
    }
    return r;
}

bool ShearWarp::readsOf(const Box& box, ReadRect& r) const {
    int64_t lo[3], hi[3]; // [lo, hi) in (i, j, k), cut to the domain
    for (int a = 0; a < 3; ++a) {
        const int obj = axis_[a];
        lo[a] = std::max<int64_t>(box.origin[obj], 0);
        hi[a] = std::min(box.origin[obj] + box.size[obj], n_[a]);
        if (lo[a] >= hi[a]) return false;
    }
    // Ray (u, v) samples slice k at i0 = u + floorI[k] and reads i0 and i0 + 1: voxel x is read
    // by u in [x - 1 - floorI[k], x - floorI[k]]. floorI is monotonic in k, so the extremes over
    // the box's slices are at its first and last slice.
    const size_t k0 = static_cast<size_t>(lo[2]), k1 = static_cast<size_t>(hi[2] - 1);
    const int64_t fiMin = std::min(floorI_[k0], floorI_[k1]),
                  fiMax = std::max(floorI_[k0], floorI_[k1]);
    const int64_t fjMin = std::min(floorJ_[k0], floorJ_[k1]),
                  fjMax = std::max(floorJ_[k0], floorJ_[k1]);
    r = {lo[0] - 1 - fiMax, hi[0] - fiMin, lo[1] - 1 - fjMax, hi[1] - fjMin,
         forward_ ? lo[2] : n_[2] - hi[2]};
    return true;
}

namespace {

// Sets the bits of row `row` of a RayMask for the rays u of [ua, ub) with stop[u] >= first (they
// had not stopped before slice `first`); whether it set any.
bool markNotStoppedBefore(const int32_t* stop, uint64_t* row, int64_t ua, int64_t ub,
                          int64_t first) {
    bool marked = false;
    int64_t u = ua;
#if defined(__SSE2__)
    // Four rays a compare: a row of a shell's projection is hundreds of them.
    const __m128i before = _mm_set1_epi32(static_cast<int32_t>(first - 1));
    uint64_t any = 0;
    for (; u + 4 <= ub; u += 4) {
        const __m128i s4 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(stop + u));
        const uint64_t bits =
            static_cast<uint64_t>(_mm_movemask_ps(_mm_castsi128_ps(_mm_cmpgt_epi32(s4, before))));
        const int at = static_cast<int>(u & 63);
        row[u >> 6] |= bits << at;
        // Bits past the word go to the next (rows are padded with one).
        if (at > 60) row[(u >> 6) + 1] |= bits >> (64 - at);
        any |= bits;
    }
    marked = any != 0;
#endif
    for (; u < ub; ++u)
        if (stop[u] >= first) {
            row[u >> 6] |= uint64_t{1} << (u & 63);
            marked = true;
        }
    return marked;
}

} // namespace

bool ShearWarp::markReads(const Box& box, RayMask& rays, const std::vector<int32_t>* stops,
                          const RowShare& share) const {
    ReadRect r;
    if (!readsOf(box, r)) return false;
    if (!stops) return rays.add(r.u0, r.u1, r.v0, r.v1, share);
    const int64_t ua = std::max<int64_t>(r.u0, 0), ub = std::min<int64_t>(r.u1, width_);
    const int64_t va = std::max<int64_t>(r.v0, 0), vb = std::min<int64_t>(r.v1, height_);
    bool marked = false;
    share.forRows(va, vb, [&](int64_t v) {
        marked |= markNotStoppedBefore(stops->data() + v * width_,
                                       rays.bits.data() + v * rays.words, ua, ub, r.first);
    });
    if (marked && share.whole()) rays.any = true;
    return marked;
}

bool ShearWarp::markReads(const std::vector<Box>& boxes, RayMask& rays,
                          const std::vector<int32_t>* stops, const RowShare& share) const {
    if (!stops) {
        bool marked = false;
        for (const Box& box : boxes) marked |= markReads(box, rays, nullptr, share);
        return marked;
    }
    // Each box's rays, clipped. A ray several boxes share is tested once, against the earliest
    // first slice of them (it had not stopped before one exactly when it had not stopped before
    // that one): per row, the boxes' spans are painted latest first slice first into a row of
    // thresholds, then the row's rays are compared with them in one pass.
    std::vector<ReadRect> rects;
    rects.reserve(boxes.size());
    int64_t va = height_, vb = 0;
    for (const Box& box : boxes) {
        ReadRect r;
        if (!readsOf(box, r)) continue;
        r.u0 = std::max<int64_t>(r.u0, 0);
        r.u1 = std::min<int64_t>(r.u1, width_);
        r.v0 = std::max<int64_t>(r.v0, 0);
        r.v1 = std::min<int64_t>(r.v1, height_);
        if (r.u0 >= r.u1 || r.v0 >= r.v1) continue;
        va = std::min(va, r.v0);
        vb = std::max(vb, r.v1);
        rects.push_back(r);
    }
    std::sort(rects.begin(), rects.end(),
              [](const ReadRect& a, const ReadRect& b) { return a.first > b.first; });
    // Per ray of the row, the last slice before the first one it must not have stopped before
    // (first - 1 >= -1); kNone where no box is read: no stop is greater.
    constexpr int32_t kNone = std::numeric_limits<int32_t>::max();
    std::vector<int32_t> before(static_cast<size_t>(width_), kNone);
    auto paint = [&](int64_t u0, int64_t u1, int32_t value) {
        int32_t* p = before.data();
        int64_t u = u0;
#if defined(__SSE2__)
        const __m128i v4 = _mm_set1_epi32(value);
        for (; u + 4 <= u1; u += 4) _mm_storeu_si128(reinterpret_cast<__m128i*>(p + u), v4);
#endif
        for (; u < u1; ++u) p[u] = value;
    };
    // Rows between two consecutive ends of the boxes' rows meet the same boxes: their row of
    // thresholds is painted once.
    std::vector<int64_t> ends;
    for (const ReadRect& r : rects) {
        ends.push_back(r.v0);
        ends.push_back(r.v1);
    }
    std::sort(ends.begin(), ends.end());
    int64_t paintedTo = -1;      // `before` holds the rows [.., paintedTo) meet
    int64_t ua = width_, ub = 0; // and is painted over [ua, ub)
    bool marked = false;
    share.forRows(va, vb, [&](int64_t v) {
        const auto next = std::upper_bound(ends.begin(), ends.end(), v);
        const int64_t to = next == ends.end() ? vb : *next;
        if (to != paintedTo) {
            paintedTo = to;
            if (ua < ub) paint(ua, ub, kNone);
            ua = width_;
            ub = 0;
            for (const ReadRect& r : rects) {
                if (v < r.v0 || v >= r.v1) continue;
                paint(r.u0, r.u1, static_cast<int32_t>(r.first - 1));
                ua = std::min(ua, r.u0);
                ub = std::max(ub, r.u1);
            }
        }
        if (ua >= ub) return;
        const int32_t* stop = stops->data() + v * width_;
        const int32_t* last = before.data();
        uint64_t* row = rays.bits.data() + v * rays.words;
        uint64_t any = 0;
        // A word of the mask at a time, from four rays a compare (groups of four from a
        // multiple of four, so that a group never straddles two words).
        int64_t u = ua;
        while (u < ub) {
            const int64_t q = u >> 6, end = std::min(ub, (q + 1) * 64);
            uint64_t bits = 0;
#if defined(__SSE2__)
            for (; (u & 3) && u < end; ++u) bits |= uint64_t{stop[u] > last[u]} << (u & 63);
            for (; u + 4 <= end; u += 4) {
                const __m128i s4 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(stop + u));
                const __m128i b4 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(last + u));
                bits |= static_cast<uint64_t>(
                            _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpgt_epi32(s4, b4))))
                        << (u & 63);
            }
#endif
            for (; u < end; ++u) bits |= uint64_t{stop[u] > last[u]} << (u & 63);
            row[q] |= bits;
            any |= bits;
        }
        marked |= any != 0;
    });
    if (marked && share.whole()) rays.any = true;
    return marked;
}

PixelWindow ShearWarp::raysMeeting(const Box& samples) const {
    int64_t lo[3], hi[3]; // [lo, hi) in (i, j, k), cut to the domain
    for (int a = 0; a < 3; ++a) {
        const int obj = axis_[a];
        lo[a] = std::max<int64_t>(samples.origin[obj], 0);
        hi[a] = std::min(samples.origin[obj] + samples.size[obj], n_[a]);
        if (lo[a] >= hi[a]) return {};
    }
    // Ray (u, v) samples slice k at (u + floorI[k], v + floorJ[k]); floorI and floorJ are
    // monotonic in k, so their extremes over the box are at its first and last slice.
    const size_t k0 = static_cast<size_t>(lo[2]), k1 = static_cast<size_t>(hi[2] - 1);
    const int64_t u0 = lo[0] - std::max(floorI_[k0], floorI_[k1]),
                  u1 = hi[0] - std::min(floorI_[k0], floorI_[k1]);
    const int64_t v0 = lo[1] - std::max(floorJ_[k0], floorJ_[k1]),
                  v1 = hi[1] - std::min(floorJ_[k0], floorJ_[k1]);
    return {static_cast<int>(std::clamp<int64_t>(u0, 0, width_)),
            static_cast<int>(std::clamp<int64_t>(v0, 0, height_)),
            static_cast<int>(std::clamp<int64_t>(u1, 0, width_)),
            static_cast<int>(std::clamp<int64_t>(v1, 0, height_))};
}

void ShearWarp::markSamplesIn(const Box& samples, RayMask& rays) const {
    int64_t lo[3], hi[3]; // [lo, hi) in (i, j, k), cut to the domain
    for (int a = 0; a < 3; ++a) {
        const int obj = axis_[a];
        lo[a] = std::max<int64_t>(samples.origin[obj], 0);
        hi[a] = std::min(samples.origin[obj] + samples.size[obj], n_[a]);
        if (lo[a] >= hi[a]) return;
    }
    // Ray (u, v) samples slice k at (u + floorI[k], v + floorJ[k]). Row v meets the box in the
    // slices where lo_j <= v + floorJ[k] < hi_j, a run of them (floorJ is monotonic in k); over
    // that run its rays meeting it form one span of u (floorI is monotonic and steps by at most
    // one a slice), from the run's first and last slice.
    const int64_t* fj = floorJ_.data();
    const bool rising = fj[hi[2] - 1] >= fj[lo[2]];
    auto firstAtLeast = [&](int64_t value) { // the first slice of the box with floorJ >= value
        int64_t a = lo[2], b = hi[2];
        while (a < b) {
            const int64_t m = (a + b) / 2;
            if (rising ? fj[m] >= value : fj[m] < value)
                b = m;
            else
                a = m + 1;
        }
        return a;
    };
    for (int64_t v = 0; v < height_; ++v) {
        // Slices with floorJ in [lo_j - v, hi_j - v).
        int64_t ka = firstAtLeast(lo[1] - v), kb = firstAtLeast(hi[1] - v);
        if (!rising) std::swap(ka, kb);
        if (ka >= kb) continue;
        const int64_t fa = floorI_[static_cast<size_t>(ka)],
                      fb = floorI_[static_cast<size_t>(kb - 1)];
        rays.add(lo[0] - std::max(fa, fb), hi[0] - std::min(fa, fb), v, v + 1);
    }
}

RenderStats ShearWarp::renderAll(Image& intermediate) const {
    const Box all{{0, 0, 0}, volume_.dims()};
    Image unused;
    return renderShell(all, nullptr, intermediate, unused);
}

void ShearWarp::warpRows(const Image& im, Image& out, int y0, int y1, const PixelWindow* changed,
                         const double* columns) const {
    const int w = im.width(), h = im.height();
    auto px = [&](int64_t x, int64_t y) {
        if (x < 0 || y < 0 || x >= w || y >= h) return Rgba{};
        return im.at(static_cast<int>(x), static_cast<int>(y));
    };
    // The x for which a + b·x lies in [lo, hi] (widened by a pixel: the extra pixels are
    // recomputed to what they were), as [first, last).
    auto span = [&](double a, double b, double lo, double hi, int& first, int& last) {
        double x0 = 0, x1 = view_.width;
        if (b != 0) {
            x0 = (lo - a) / b;
            x1 = (hi - a) / b;
            if (x0 > x1) std::swap(x0, x1);
        } else if (a < lo || a > hi) {
            x0 = 1, x1 = 0;
        }
        const double width = view_.width;
        first = std::max(first, static_cast<int>(std::clamp(std::floor(x0) - 1, -1.0, width)));
        last = std::min(last, static_cast<int>(std::clamp(std::ceil(x1) + 2, -1.0, width)));
    };
    // The first x of [lo, hi) where `holds` does (hi if none), `holds` being false and then true
    // along x: by galloping from `guess` and bisecting (a guess off by one costs two tests).
    auto firstHolding = [](int lo, int hi, double guess, auto&& holds) {
        const int g = guess >= lo ? (guess < hi - 1 ? static_cast<int>(guess) : hi - 1) : lo;
        int f = lo - 1, t = hi; // holds(f) is false or f < lo; holds(t) is true or t == hi
        if (holds(g)) {
            t = g;
            for (int s = 1; t - s > f; s *= 2) {
                if (!holds(t - s)) {
                    f = t - s;
                    break;
                }
                t -= s;
            }
        } else {
            f = g;
            for (int s = 1; f + s < t; s *= 2) {
                if (holds(f + s)) {
                    t = f + s;
                    break;
                }
                f += s;
            }
        }
        while (t - f > 1) {
            const int m = f + (t - f) / 2;
            (holds(m) ? t : f) = m;
        }
        return t;
    };
    // Each operation of u = wu0 + wux·x + wuy·y rounds monotonically, so u (and v) is monotone
    // in x as computed, and each bound on it holds on a run of x: the pixels inside the image,
    // and those whose four pixels are in it, are runs found once per row, tested exactly.
    const bool affine = std::isfinite(wu0_) && std::isfinite(wux_) && std::isfinite(wuy_) &&
                        std::isfinite(wv0_) && std::isfinite(wvx_) && std::isfinite(wvy_);
    for (int y = y0; y < y1; ++y) {
        Rgba* dst = &out.at(0, y);
        int xFirst = 0, xLast = view_.width;
        if (changed) {
            // Only the pixels whose four intermediate pixels meet the changed window.
            span(wu0_ + wuy_ * y, wux_, changed->x0 - 1, changed->x1, xFirst, xLast);
            span(wv0_ + wvy_ * y, wvx_, changed->y0 - 1, changed->y1, xFirst, xLast);
            xFirst = std::max(xFirst, 0);
        }
        if (xFirst >= xLast) continue;
        const double uy = wuy_ * y, vy = wvy_ * y;
        const double* uColumns = columns;
        const double* vColumns = columns + view_.width;
        auto uAt = [&](int x) { return uColumns[x] + uy; };
        auto vAt = [&](int x) { return vColumns[x] + vy; };
        // Pixel x from its intermediate cell (x0, y0r) and weights, once inside the image.
        auto pixel = [&](int x, int64_t x0, int64_t y0r, float wx, float wy) {
            Rgba a, b, c, d;
            if (x0 + 1 < w && y0r + 1 < h) {
                const Rgba* p = &im.at(static_cast<int>(x0), static_cast<int>(y0r));
                a = p[0];
                b = p[1];
                c = p[w];
                d = p[w + 1];
            } else {
                a = px(x0, y0r);
                b = px(x0 + 1, y0r);
                c = px(x0, y0r + 1);
                d = px(x0 + 1, y0r + 1);
            }
            // Four channels at once (one SSE register each).
            using F4 = float __attribute__((vector_size(16)));
            F4 fa, fb, fc, fd;
            __builtin_memcpy(&fa, &a, sizeof fa);
            __builtin_memcpy(&fb, &b, sizeof fb);
            __builtin_memcpy(&fc, &c, sizeof fc);
            __builtin_memcpy(&fd, &d, sizeof fd);
            const F4 top = fa + wx * (fb - fa), bottom = fc + wx * (fd - fc);
            const F4 mixed = top + wy * (bottom - top);
            dst[x] = {mixed[0], mixed[1], mixed[2], mixed[3]};
        };
        // Pixel x with every test: zero outside the image, zero beyond its edge.
        auto anyPixel = [&](int x) {
            const double u = uAt(x), v = vAt(x);
            // The intermediate image's edge is the volume's: beyond it nothing is, so no fringe
            // of half-transparent pixels fades out past the volume.
            if (!(u >= 0 && v >= 0 && u <= w - 1 && v <= h - 1)) {
                dst[x] = Rgba{};
                return;
            }
            const int64_t x0 = floorToInt(u), y0r = floorToInt(v);
            pixel(x, x0, y0r, static_cast<float>(u - static_cast<double>(x0)),
                  static_cast<float>(v - static_cast<double>(y0r)));
        };
        if (!affine) {
            for (int x = xFirst; x < xLast; ++x) anyPixel(x);
            continue;
        }
        const double uLast = w - 1, vLast = h - 1;
        // Whether pixel x's four pixels lie in the image: 0 <= u < w - 1, 0 <= v < h - 1.
        auto whole = [&](int x) {
            const double u = uAt(x), v = vAt(x);
            return u >= 0 && v >= 0 && u < uLast && v < vLast;
        };
        int in0 = xFirst, in1 = xLast, full0 = xFirst, full1 = xLast;
        // Those pixels are a run too: with both ends in it, so is every pixel (most rows).
        if (!whole(xFirst) || !whole(xLast - 1)) {
            // Narrows [lo, hi) to the x where coordinate c (columns[x] + cy, about
            // columns[0] + cy + cx·x) is at least, at most or below `bound`.
            enum class Bound { atLeast, atMost, below };
            auto narrow = [&](int& lo, int& hi, const double* cols, double cy, double cx,
                              double bound, Bound kind) {
                if (lo >= hi) return;
                auto holds = [&](int x) {
                    const double c = cols[x] + cy;
                    return kind == Bound::atLeast
                               ? c >= bound
                               : (kind == Bound::atMost ? c <= bound : c < bound);
                };
                const bool rising = kind == Bound::atLeast ? cx > 0 : cx < 0; // false, then true
                const double guess = std::ceil((bound - (cols[0] + cy)) / cx);
                if (rising)
                    lo = firstHolding(lo, hi, guess, holds);
                else
                    hi = firstHolding(lo, hi, guess, [&](int x) { return !holds(x); });
            };
            // Inside: 0 <= u <= w - 1 and 0 <= v <= h - 1.
            narrow(in0, in1, uColumns, uy, wux_, 0, Bound::atLeast);
            narrow(in0, in1, uColumns, uy, wux_, uLast, Bound::atMost);
            narrow(in0, in1, vColumns, vy, wvx_, 0, Bound::atLeast);
            narrow(in0, in1, vColumns, vy, wvx_, vLast, Bound::atMost);
            // Of those, the ones whose four pixels lie in the image: u < w - 1 and v < h - 1.
            full0 = in0, full1 = in1;
            narrow(full0, full1, uColumns, uy, wux_, uLast, Bound::below);
            narrow(full0, full1, vColumns, vy, wvx_, vLast, Bound::below);
        }
        if (in0 >= in1) in0 = in1 = xLast;
        if (full0 >= full1) full0 = full1 = in1;
        std::fill(dst + xFirst, dst + in0, Rgba{});
        for (int x = in0; x < full0; ++x) anyPixel(x);
        int x = full0;
#if defined(__SSE2__)
        // Two pixels at once: u, v by the same double operation per lane as uAt, vAt (and
        // u, v >= 0, so truncation is floor); then each pixel's lerps as `pixel`'s, in the same
        // order per channel, on four pixels read without tests.
        const char* bytes = reinterpret_cast<const char*>(im.pixels().data());
        const __m128d wuy = _mm_set1_pd(uy), wvy = _mm_set1_pd(vy), rowLength = _mm_set1_pd(w),
                      pixelBytes = _mm_set1_pd(sizeof(Rgba));
        auto lerp = [&](const Rgba* p, __m128 wx, __m128 wy) {
            const float* f = &p->r;
            const __m128 a = _mm_loadu_ps(f), b = _mm_loadu_ps(f + 4);
            const __m128 c = _mm_loadu_ps(f + 4 * static_cast<ptrdiff_t>(w)),
                         d = _mm_loadu_ps(f + 4 * static_cast<ptrdiff_t>(w) + 4);
            const __m128 top = _mm_add_ps(a, _mm_mul_ps(wx, _mm_sub_ps(b, a)));
            const __m128 bottom = _mm_add_ps(c, _mm_mul_ps(wx, _mm_sub_ps(d, c)));
            return _mm_add_ps(top, _mm_mul_ps(wy, _mm_sub_ps(bottom, top)));
        };
        // The pixel at the low lane's offset, a whole number of bytes (straight from the double
        // into a 64-bit register where there are such).
        auto at = [&](__m128d offset) {
#if defined(__x86_64__)
            return reinterpret_cast<const Rgba*>(bytes + _mm_cvttsd_si64(offset));
#else
            return reinterpret_cast<const Rgba*>(bytes + _mm_cvttsd_si32(offset));
#endif
        };
        // Lane `lane` in all four (pshufd: it writes a register of its own, so no copy).
        auto broadcast = [](__m128 v, int lane) {
            const __m128i i = _mm_castps_si128(v);
            switch (lane) {
            case 0:
                return _mm_castsi128_ps(_mm_shuffle_epi32(i, 0x00));
            case 1:
                return _mm_castsi128_ps(_mm_shuffle_epi32(i, 0x55));
            case 2:
                return _mm_castsi128_ps(_mm_shuffle_epi32(i, 0xaa));
            default:
                return _mm_castsi128_ps(_mm_shuffle_epi32(i, 0xff));
            }
        };
        for (; x + 1 < full1; x += 2) {
            const __m128d u = _mm_add_pd(_mm_loadu_pd(uColumns + x), wuy);
            const __m128d v = _mm_add_pd(_mm_loadu_pd(vColumns + x), wvy);
            const __m128d uf = _mm_cvtepi32_pd(_mm_cvttpd_epi32(u)),
                          vf = _mm_cvtepi32_pd(_mm_cvttpd_epi32(v));
            // (wx0, wx1, wy0, wy1), and each pixel's offset (v0·w + u0)·16 (exact in a double).
            const __m128 weights =
                _mm_movelh_ps(_mm_cvtpd_ps(_mm_sub_pd(u, uf)), _mm_cvtpd_ps(_mm_sub_pd(v, vf)));
            const __m128d offset =
                _mm_mul_pd(_mm_add_pd(_mm_mul_pd(vf, rowLength), uf), pixelBytes);
            const Rgba* p0 = at(offset);
            const Rgba* p1 = at(_mm_unpackhi_pd(offset, offset));
            _mm_storeu_ps(&dst[x].r, lerp(p0, broadcast(weights, 0), broadcast(weights, 2)));
            _mm_storeu_ps(&dst[x + 1].r, lerp(p1, broadcast(weights, 1), broadcast(weights, 3)));
        }
#endif
        for (; x < full1; ++x) anyPixel(x);
        for (x = full1; x < in1; ++x) anyPixel(x);
        std::fill(dst + in1, dst + xLast, Rgba{});
    }
}

void ShearWarp::warp(const Image& im, Image& out, const PixelWindow* changed) const {
    if (out.width() != view_.width || out.height() != view_.height) {
        out = Image(view_.width, view_.height);
        changed = nullptr;
    }
    if (changed && changed->empty()) return;
    // Per image column x, wu0 + wux·x and then wv0 + wvx·x: the part of u and v that every row
    // shares, so a row adds only its wuy·y, wvy·y (the same operations in the same order as
    // evaluating each pixel's u and v whole). Kept per thread: frames reuse it.
    thread_local std::vector<double> columns;
    const int width = view_.width;
    columns.resize(2 * static_cast<size_t>(width));
    for (int x = 0; x < width; ++x) {
        columns[static_cast<size_t>(x)] = wu0_ + wux_ * x;
        columns[static_cast<size_t>(width + x)] = wv0_ + wvx_ * x;
    }
    const double* shared = columns.data(); // a lambda on another thread would see its own
    const int threads = std::clamp(options_.threads, 1, 64);
    if (threads == 1 || view_.height < 2 * threads) {
        warpRows(im, out, 0, view_.height, changed, shared);
        return;
    }
    // Interleaved bands: the pixels a changed window redoes gather in a few rows.
    onThreads(threads, [&](int t) {
        RowShare{t, threads}.forRuns(0, view_.height, [&](int64_t y0, int64_t y1) {
            warpRows(im, out, static_cast<int>(y0), static_cast<int>(y1), changed, shared);
        });
    });
}

Image renderShearWarp(const LayeredVolume& volume, const TransferFunction& tf, const View& view,
                      const RenderOptions& options) {
    const ShearWarp sw(volume, tf, view, options);
    Image intermediate, out;
    sw.renderAll(intermediate);
    sw.warp(intermediate, out);
    return out;
}

} // namespace fovea
