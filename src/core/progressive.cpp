#include "progressive.h"

#include "parallel.h"
#include "ray_lattice.h"

#include <algorithm>
#include <array>
#include <cassert>
#include <cstring>
#include <tuple>

namespace fovea {

std::vector<Box> shellBoxes(const Layout& layout, const FoveaRequest& request) {
    const int L = layout.maxLayer();
    const std::vector<Roi> rois = roisPerLayer(layout, request);
    const Dims& dims = layout.dims();
    std::vector<Box> boxes(static_cast<size_t>(L + 1));
    boxes[0] = Box{{0, 0, 0}, dims};
    for (int i = 1; i <= L; ++i) {
        const BlockRange r = blocksCovering(layout, i, rois[static_cast<size_t>(i)]);
        const int64_t fp = layout.footprint({r.level, 0, 0, 0}).size[0];
        const Box& outer = boxes[static_cast<size_t>(i - 1)];
        Box b;
        for (int a = 0; a < 3; ++a) {
            // Inside the extent and inside the next box outward, so the regions nest.
            const int64_t lo = std::max(r.begin[a] * fp, outer.origin[a]);
            const int64_t hi = std::min((r.end[a] + 1) * fp, outer.origin[a] + outer.size[a]);
            b.origin[a] = lo;
            b.size[a] = std::max<int64_t>(0, hi - lo);
        }
        boxes[static_cast<size_t>(i)] = b;
    }
    return boxes;
}

ProgressiveRenderer::ProgressiveRenderer(const TransferFunction& tf, const View& view,
                                         const RenderOptions& options)
    : tf_(tf), view_(view), options_(options) {}

void ProgressiveRenderer::setFovea(const Layout& layout, const FoveaRequest& request) {
    shells_ = shellBoxes(layout, request);
    all_ = true;
}

void ProgressiveRenderer::setView(const View& view) {
    view_ = view;
    all_ = true;
}

void ProgressiveRenderer::setTransferFunction(const TransferFunction& tf) {
    tf_ = tf;
    all_ = true;
}

namespace {

bool intersects(const Box& a, const Box& b) {
    for (int i = 0; i < 3; ++i)
        if (a.origin[i] >= b.origin[i] + b.size[i] || b.origin[i] >= a.origin[i] + a.size[i])
            return false;
    return true;
}

Box intersection(const Box& a, const Box& b) {
    Box r;
    for (int i = 0; i < 3; ++i) {
        r.origin[i] = std::max(a.origin[i], b.origin[i]);
        const int64_t end = std::min(a.origin[i] + a.size[i], b.origin[i] + b.size[i]);
        r.size[i] = std::max<int64_t>(0, end - r.origin[i]);
    }
    return r;
}

// a less b as up to six boxes (they overlap): along each axis, a's slab below b and above it.
// Boxes that lie side by side along `axis` and match along the other two, merged into one
// (their union is a box): fewer, larger boxes mark the same rays with less going over the same
// rows. Along an axis other than the principal one a merged box projects to the union of its
// parts' rectangles, so it marks exactly the rays they do.
void mergeAlong(std::vector<Box>& boxes, int axis) {
    const int b = (axis + 1) % 3, c = (axis + 2) % 3;
    auto key = [&](const Box& x) {
        return std::tuple(x.origin[b], x.size[b], x.origin[c], x.size[c], x.origin[axis]);
    };
    std::sort(boxes.begin(), boxes.end(),
              [&](const Box& x, const Box& y) { return key(x) < key(y); });
    size_t out = 0;
    for (size_t i = 0; i < boxes.size(); ++i) {
        if (out > 0) {
            Box& last = boxes[out - 1];
            const Box& next = boxes[i];
            if (last.origin[b] == next.origin[b] && last.size[b] == next.size[b] &&
                last.origin[c] == next.origin[c] && last.size[c] == next.size[c] &&
                last.origin[axis] + last.size[axis] == next.origin[axis]) {
                last.size[axis] += next.size[axis];
                continue;
            }
        }
        boxes[out++] = boxes[i];
    }
    boxes.resize(out);
}

template <typename F> void eachBoxOfDifference(const Box& a, const Box& b, F&& f) {
    if (!intersects(a, b)) {
        f(a);
        return;
    }
    for (int i = 0; i < 3; ++i) {
        const int64_t aEnd = a.origin[i] + a.size[i], bEnd = b.origin[i] + b.size[i];
        if (a.origin[i] < b.origin[i]) {
            Box r = a;
            r.size[i] = b.origin[i] - a.origin[i];
            f(r);
        }
        if (aEnd > bEnd) {
            Box r = a;
            r.origin[i] = bEnd;
            r.size[i] = aEnd - bEnd;
            f(r);
        }
    }
}

bool sameBox(const Box& a, const Box& b) {
    return a.origin == b.origin && a.size == b.size;
}

bool inside(const Box& a, const Box& b) {
    if (a.size[0] <= 0 || a.size[1] <= 0 || a.size[2] <= 0) return true;
    for (int i = 0; i < 3; ++i)
        if (a.origin[i] < b.origin[i] || a.origin[i] + a.size[i] > b.origin[i] + b.size[i])
            return false;
    return true;
}

// The smallest shift (finest layer) of the tiles held in the cells of `outer` not inside
// `inner` (null: none): the resolution a part between them is held at. 0 where nothing is held.
int finestShift(const LayeredVolume& volume, const Box& outer, const Box* inner) {
    const Dims& g = volume.cellGrid();
    const Dims& dims = volume.dims();
    const int64_t cs = volume.cellSide();
    // Per axis and cell of outer's range: whether its slab lies outside the extent, and
    // whether inside inner's slab (a cell inside inner along every axis is inner's).
    int64_t lo[3], hi[3];
    std::vector<uint8_t> outside[3], within[3];
    for (int a = 0; a < 3; ++a) {
        if (outer.size[a] <= 0) return 0;
        lo[a] = outer.origin[a] / cs;
        hi[a] = std::min(g[a], (outer.origin[a] + outer.size[a] + cs - 1) / cs);
        for (int64_t c = lo[a]; c < hi[a]; ++c) {
            const int64_t c0 = c * cs, c1 = std::min(c0 + cs, dims[a]);
            outside[a].push_back(c0 >= dims[a] ? 1 : 0);
            within[a].push_back(
                inner && c0 >= inner->origin[a] && c1 <= inner->origin[a] + inner->size[a] ? 1 : 0);
        }
    }
    int finest = -1;
    for (int64_t cz = lo[2]; cz < hi[2]; ++cz) {
        const size_t z = static_cast<size_t>(cz - lo[2]);
        if (outside[2][z]) continue;
        for (int64_t cy = lo[1]; cy < hi[1]; ++cy) {
            const size_t y = static_cast<size_t>(cy - lo[1]);
            if (outside[1][y]) continue;
            const bool innerZY = within[2][z] && within[1][y];
            for (int64_t cx = lo[0]; cx < hi[0]; ++cx) {
                const size_t x = static_cast<size_t>(cx - lo[0]);
                if (outside[0][x] || (innerZY && within[0][x])) continue;
                const Tile* tile = volume.cellTile(volume.cellIndex(cx, cy, cz));
                if (tile && (finest < 0 || tile->shift < finest)) finest = tile->shift;
                if (finest == 0) return 0;
            }
        }
    }
    return std::max(finest, 0);
}

PixelWindow unite(const PixelWindow& a, const PixelWindow& b) {
    if (a.empty()) return b;
    if (b.empty()) return a;
    return {std::min(a.x0, b.x0), std::min(a.y0, b.y0), std::max(a.x1, b.x1), std::max(a.y1, b.y1)};
}

// Set bits of a word (__builtin_popcountll is a libgcc call on the baseline x86-64).
inline size_t bitCount(uint64_t x) {
    x -= (x >> 1) & 0x5555555555555555u;
    x = (x & 0x3333333333333333u) + ((x >> 2) & 0x3333333333333333u);
    x = (x + (x >> 4)) & 0x0f0f0f0f0f0f0f0fu;
    return static_cast<size_t>((x * 0x0101010101010101u) >> 56);
}

// `values` as `count` copies of `value` (keeping the allocation), four lanes a store.
template <typename T> void fillWith(std::vector<T>& values, size_t count, T value) {
    static_assert(sizeof(T) == 4);
    if (values.size() != count) { // (resize would write every value twice)
        values.assign(count, value);
        return;
    }
    T* p = values.data();
    size_t i = 0;
#if defined(__SSE2__)
    uint32_t bits;
    std::memcpy(&bits, &value, sizeof bits);
    const __m128i four = _mm_set1_epi32(static_cast<int32_t>(bits));
    for (; i + 16 <= count; i += 16)
        for (int k = 0; k < 16; k += 4)
            _mm_storeu_si128(reinterpret_cast<__m128i*>(p + i + k), four);
    for (; i + 4 <= count; i += 4) _mm_storeu_si128(reinterpret_cast<__m128i*>(p + i), four);
#endif
    for (; i < count; ++i) p[i] = value;
}

// The pixels of the rays of `mask` in `a` and (when not null) `b`, in the mask's order (kept
// only grows: a coarse part's rays are a few thousand a render).
void keepRays(const RayMask& mask, const Image& a, const Image* b, std::vector<Rgba>& kept) {
    size_t rays = 0;
    for (const uint64_t word : mask.bits)
        if (word) rays += bitCount(word);
    if (b) rays *= 2;
    if (kept.size() < rays) kept.resize(rays);
    Rgba* out = kept.data();
    const Rgba* pa = a.pixels().data();
    const Rgba* pb = b ? b->pixels().data() : nullptr;
    const size_t w = static_cast<size_t>(a.width());
    auto keep = [&]<bool kBack>() {
        for (int v = 0; v < mask.height; ++v) {
            const uint64_t* row = mask.row(v);
            const size_t at0 = static_cast<size_t>(v) * w;
            for (int64_t q = 0; q < mask.words; ++q)
                for (uint64_t m = row[q]; m; m &= m - 1) {
                    const size_t at = at0 + static_cast<size_t>(q * 64 + __builtin_ctzll(m));
                    *out++ = pa[at];
                    if constexpr (kBack) *out++ = pb[at];
                }
        }
    };
    if (pb)
        keep.template operator()<true>();
    else
        keep.template operator()<false>();
}

// Whether two pixels differ in any bit.
inline bool differs(const Rgba& x, const Rgba& y) {
#if defined(__SSE2__)
    const __m128i a = _mm_loadu_si128(reinterpret_cast<const __m128i*>(&x));
    const __m128i b = _mm_loadu_si128(reinterpret_cast<const __m128i*>(&y));
    return _mm_movemask_epi8(_mm_cmpeq_epi32(a, b)) != 0xffff;
#else
    return std::memcmp(&x, &y, sizeof x) != 0;
#endif
}

// Of the rays keepRays kept, those whose pixel in `a` (in `b`) is not what it was, bit for bit.
// Their bounding windows too (RayMask::window).
void raysChanged(const RayMask& mask, const Image& a, const Image* b, const std::vector<Rgba>& kept,
                 RayMask& changedA, RayMask& changedB, PixelWindow& windowA, PixelWindow& windowB) {
    windowA = windowB = PixelWindow{mask.width, mask.height, 0, 0};
    auto widen = [](PixelWindow& win, int v, int64_t q, uint64_t bits) {
        win.x0 = std::min(win.x0, static_cast<int>(q * 64) + __builtin_ctzll(bits));
        win.x1 = std::max(win.x1, static_cast<int>(q * 64) + 64 - __builtin_clzll(bits));
        win.y0 = std::min(win.y0, v);
        win.y1 = std::max(win.y1, v + 1);
    };
    // Shaped as the mask, not cleared: every word is written below.
    for (RayMask* m : {&changedA, &changedB}) {
        m->width = mask.width;
        m->height = mask.height;
        m->words = mask.words;
        m->bits.resize(mask.bits.size());
    }
    const Rgba* in = kept.data();
    const Rgba* pa = a.pixels().data();
    const Rgba* pb = b ? b->pixels().data() : nullptr;
    const size_t w = static_cast<size_t>(a.width());
    uint64_t anyA = 0, anyB = 0;
    for (int v = 0; v < mask.height; ++v) {
        const uint64_t* row = mask.row(v);
        const size_t at0 = static_cast<size_t>(v) * w;
        uint64_t* outA = changedA.bits.data() + static_cast<size_t>(v) * mask.words;
        uint64_t* outB = changedB.bits.data() + static_cast<size_t>(v) * mask.words;
        for (int64_t q = 0; q < mask.words; ++q) {
            uint64_t bitsA = 0, bitsB = 0;
            for (uint64_t m = row[q]; m; m &= m - 1) {
                const int bit = __builtin_ctzll(m);
                const size_t at = at0 + static_cast<size_t>(q * 64 + bit);
                bitsA |= static_cast<uint64_t>(differs(pa[at], *in++)) << bit;
                if (pb) bitsB |= static_cast<uint64_t>(differs(pb[at], *in++)) << bit;
            }
            outA[q] = bitsA;
            outB[q] = bitsB;
            if (bitsA) widen(windowA, v, q, bitsA);
            if (bitsB) widen(windowB, v, q, bitsB);
            anyA |= bitsA;
            anyB |= bitsB;
        }
    }
    changedA.any = anyA != 0;
    changedB.any = anyB != 0;
}

// f(a, b) for each run [a, b) of set bits of a mask row in [ua, ub).
template <typename F> void forRunsOfBits(const uint64_t* bits, int ua, int ub, F&& f) {
    for (int q = ua >> 6; q <= (ub - 1) >> 6; ++q)
        for (uint64_t m = bits[q]; m;) {
            const int lo = __builtin_ctzll(m);
            const uint64_t rest = ~(m >> lo);
            const int len = rest ? __builtin_ctzll(rest) : 64 - lo;
            const int a = std::max(q * 64 + lo, ua), e = std::min(q * 64 + lo + len, ub);
            if (a < e) f(a, e);
            m &= len + lo >= 64 ? 0 : ~uint64_t{0} << (lo + len);
        }
}

#if defined(__SSE2__)
// Pixels [ua, ub) of a row composed (with `bits`, only those set in it): the inner image's,
// then for each of `shells` shells inside out, its front over that over its back (the
// operations of composeUnder and composeOver, in their order). With kShells the count known
// (0: not), the shells' rows stay in registers.
template <size_t kShells>
void composeRow(const Rgba* const* fronts, const Rgba* const* backs, size_t shells,
                const Rgba* inner, Rgba* out, int ua, int ub, const uint64_t* bits) {
    std::array<const Rgba*, kShells == 0 ? 1 : kShells> f{}, b{};
    for (size_t n = 0; n < kShells; ++n) {
        f[n] = fronts[n];
        b[n] = backs[n];
    }
    auto span = [&](int a, int e) {
#pragma GCC unroll 2
        for (int u = a; u < e; ++u) {
            __m128 c = loadPixel(inner[u]);
            if constexpr (kShells == 0) {
                for (size_t n = 0; n < shells; ++n)
                    c = overLanes(overLanes(loadPixel(fronts[n][u]), c), loadPixel(backs[n][u]));
            } else {
                for (size_t n = 0; n < kShells; ++n)
                    c = overLanes(overLanes(loadPixel(f[n][u]), c), loadPixel(b[n][u]));
            }
            storePixel(out[u], c);
        }
    };
    if (bits)
        forRunsOfBits(bits, ua, ub, span);
    else
        span(ua, ub);
}
#endif

} // namespace

void ProgressiveRenderer::markPaths(const ShearWarp& sw, size_t p) {
    const int w = sw.intermediateWidth(), h = sw.intermediateHeight();
    Fill& fill = fills_[p];
    std::vector<uint8_t>& path = fill.paths;
    path.assign(static_cast<size_t>(w) * static_cast<size_t>(h),
                static_cast<uint8_t>(RayPath::Misses));
    pathOuter_.reset(w, h);
    sw.markSamplesIn(samples_[p], pathOuter_);
    const bool hasInner = p + 1 < samples_.size();
    if (hasInner) {
        pathInner_.reset(w, h);
        sw.markSamplesIn(samples_[p + 1], pathInner_);
    }
    for (int v = 0; v < h; ++v) {
        uint8_t* row = path.data() + static_cast<size_t>(v) * w;
        for (int64_t q = 0; q < pathOuter_.words; ++q) {
            for (uint64_t m = pathOuter_.row(v)[q]; m; m &= m - 1)
                row[q * 64 + __builtin_ctzll(m)] = static_cast<uint8_t>(RayPath::Around);
            if (hasInner)
                for (uint64_t m = pathInner_.row(v)[q] & pathOuter_.row(v)[q]; m; m &= m - 1)
                    row[q * 64 + __builtin_ctzll(m)] = static_cast<uint8_t>(RayPath::Through);
        }
    }
    // The part's pixels lie in its outer box's projection: outside it, nothing to fill.
    fill.reach = pathOuter_.window();
    fill.made = true;
}

const Image& ProgressiveRenderer::update(const LayeredVolume& volume) {
    assert(!shells_.empty());
    const int L = static_cast<int>(shells_.size()) - 1;
    const size_t parts = static_cast<size_t>(L + 1);
    if (volume_ != &volume || front_.size() != parts) all_ = true;
    volume_ = &volume;
    const Dims& g = volume.cellGrid();
    const size_t cells = static_cast<size_t>(voxelCount(g));
    if (seen_.size() != cells) {
        seen_.assign(cells, 0);
        all_ = true;
    }

    std::vector<uint8_t> dirty(parts, all_ ? 1 : 0);
    // The cells that changed, as runs along x (so a whole slab of changes is a few boxes).
    changed_.clear();
    const int64_t cs = volume.cellSide();
    for (int64_t cz = 0; cz < g[2]; ++cz)
        for (int64_t cy = 0; cy < g[1]; ++cy)
            for (int64_t cx = 0; cx < g[0]; ++cx) {
                const size_t c = volume.cellIndex(cx, cy, cz);
                const uint64_t gen = volume.cellGeneration(cx, cy, cz);
                if (gen == seen_[c]) continue;
                seen_[c] = gen;
                if (!changed_.empty()) {
                    Box& last = changed_.back();
                    if (last.origin[1] == cy * cs && last.origin[2] == cz * cs &&
                        last.origin[0] + last.size[0] == cx * cs) {
                        last.size[0] += cs;
                        continue;
                    }
                }
                changed_.push_back(Box{{cx * cs, cy * cs, cz * cs}, {cs, cs, cs}});
            }
    if (!all_ && changed_.empty()) {
        // Nothing has changed: the image stands (no table, no bricks, no warp).
        stats_ = {};
        stats_.partsTotal = 2 * L + 1;
        stats_.shellRedone.assign(parts, 0);
        return image_;
    }
    const ShearWarp sw(volume, tf_, view_, options_);
    // The runs along x stacked along the other axes (but the principal one, see mergeAlong).
    for (int axis = 1; axis < 3; ++axis)
        if (axis != sw.principalAxis()) mergeAlong(changed_, axis);
    // Each part's samples (sample boxes, ShearWarp::samplesOf): M_0 all of them, M_{i+1} those
    // of M_i in S_{i+1}, part i is M_i less M_{i+1}. A sample straddling the face of S_{i+1}
    // (reading voxels on both sides) belongs to the part inside it, so a part reads nothing of
    // the boxes inside it and one voxel layer of the part around it: refining a shell then
    // redoes some rays of the smaller part inside it (mostly hidden behind the shell), not
    // most of the part around it. Except at the fovea's box S_L: there the shell around takes
    // them, so that the fovea, final first in region-based order, never reads a shell's data.
    samples_.resize(parts);
    samples_[0] = sw.samplesOf(shells_[0], false);
    for (size_t p = 1; p < parts; ++p) {
        const bool straddling = !sameBox(shells_[p], shells_[static_cast<size_t>(L)]);
        samples_[p] = intersection(samples_[p - 1], sw.samplesOf(shells_[p], straddling));
    }
    const int w = sw.intermediateWidth(), h = sw.intermediateHeight();
    // Rays at each part's own resolution (RenderOptions::coarseRays): the lattice of the finest
    // layer held in its cells, through the middle of its coarse voxels. A part whose lattice
    // changes is cast afresh.
    std::vector<RayLattice> lattices(parts);
    std::vector<uint8_t> relattice(parts, 0);
    if (lattices_.size() != parts) lattices_.assign(parts, RayLattice{});
    for (size_t p = 0; p < parts; ++p) {
        if (options_.coarseRays) {
            lattices[p].shift = finestShift(volume, shells_[p],
                                            p < static_cast<size_t>(L) ? &shells_[p + 1] : nullptr);
            std::tie(lattices[p].phaseU, lattices[p].phaseV) =
                sw.latticePhases(lattices[p].shift, samples_[p]);
        }
        relattice[p] = !all_ && !(lattices[p] == lattices_[p]);
    }
    lattices_ = lattices;
    if (all_ || fills_.size() != parts) {
        fills_.resize(parts);
        for (Fill& f : fills_) {
            f.made = false;
            f.acrossFor = RayLattice{-1, 0, 0};
        }
    }
    // Occlusion: parts are rendered from the outside in, each given what the front images of
    // the parts around it let through, so a ray hidden behind them stops early or is not cast.
    // A ray cut short that way is redone once they let more through.
    const size_t pixels = static_cast<size_t>(w) * static_cast<size_t>(h);
    const bool occlude = options_.terminationTransmittance > 0 && sw.mode() != RenderMode::Mip;
    if (occlude) {
        fillWith(transmit_, pixels, 1.0f);
        cut_.resize(parts);
        used_.resize(parts);
        stops_.resize(parts);
        for (size_t p = 0; p < parts; ++p)
            if (all_ || relattice[p] || cut_[p].width != w || cut_[p].height != h ||
                used_[p].size() != pixels || stops_[p].size() != pixels) {
                cut_[p].reset(w, h);
                fillWith(used_[p], pixels, 1.0f);
                fillWith(stops_[p], pixels, kStopsNever);
            }
    }
    // Which parts read changed data. A part reads its own samples' voxels (inside its outer
    // box) and, at the border with the next box inward, that box's outermost voxels; so a
    // change touches part i unless it lies outside S_i or deep inside S_{i+1}. The rays to
    // redo are those whose samples can read what it touches, less (with termination) those that
    // stopped before the change's first slice: they would stop there again.
    const std::vector<int32_t>* noStops = nullptr;
    masks_.resize(parts);
    for (RayMask& mask : masks_) mask.reset(sw.intermediateWidth(), sw.intermediateHeight());
    const int threads = std::clamp(options_.threads, 1, 64);
    // Part i's changed boxes that it reads.
    std::vector<std::vector<Box>> reads(parts);
    if (!all_)
        for (size_t p = 0; p < parts; ++p) {
            const Box s = sw.voxelsRead(samples_[p]);
            const bool hasInner = p < static_cast<size_t>(L);
            const Box skip = hasInner ? sw.voxelsUnread(samples_[p + 1], samples_[p]) : Box{};
            for (const Box& changed : changed_) {
                if (!intersects(changed, s)) continue;
                const Box read = intersection(changed, s);
                if (hasInner && inside(read, skip)) continue;
                if (hasInner)
                    eachBoxOfDifference(read, skip, [&](const Box& b) { reads[p].push_back(b); });
                else
                    reads[p].push_back(read);
            }
        }
    // Marks part i's rays of the rows of `share`; whether it marked any.
    auto markPart = [&](int i, const RowShare& share) {
        const size_t p = static_cast<size_t>(i);
        return sw.markReads(reads[p], masks_[p], occlude ? &stops_[p] : noStops, share);
    };
    if (!all_ && threads == 1) {
        for (int i = 0; i <= L; ++i) {
            markPart(i, {});
            dirty[static_cast<size_t>(i)] = masks_[static_cast<size_t>(i)].any ? 1 : 0;
        }
    } else if (!all_) {
        // Each thread marks its bands of rows of every part.
        std::vector<uint8_t> marked(static_cast<size_t>(threads) * parts, 0);
        onThreads(threads, [&](int t) {
            for (int i = 0; i <= L; ++i)
                marked[static_cast<size_t>(t) * parts + static_cast<size_t>(i)] =
                    markPart(i, RowShare{t, threads}) ? 1 : 0;
        });
        for (size_t p = 0; p < parts; ++p) {
            for (int t = 0; t < threads; ++t)
                dirty[p] |= marked[static_cast<size_t>(t) * parts + p];
            masks_[p].any = dirty[p] != 0;
        }
    }
    // A coarse part casts only its lattice's rays; a part with a new lattice all of them, over
    // cleared images (its fill reached past where its rays meet).
    for (size_t p = 0; p < parts; ++p) {
        if (relattice[p]) {
            setLattice(masks_[p], w, h, lattices[p]);
            dirty[p] = 1;
            front_[p].clear();
            back_[p].clear();
        } else if (lattices[p].shift > 0 && all_) {
            setLattice(masks_[p], w, h, lattices[p]);
        } else if (lattices[p].shift > 0) {
            keepLattice(masks_[p], lattices[p]);
            dirty[p] = masks_[p].any ? 1 : 0;
        }
    }

    if (all_) {
        // Keep the images' memory (first touches of fresh pages are slow): clear them instead.
        front_.resize(parts);
        back_.resize(parts);
        std::vector<Image*> kept;
        for (size_t p = 0; p < parts; ++p)
            for (Image* im : {&front_[p], &back_[p]}) {
                if (im->width() == sw.intermediateWidth() &&
                    im->height() == sw.intermediateHeight())
                    kept.push_back(im);
                else
                    *im = Image();
            }
        if (threads == 1) {
            for (Image* im : kept) im->clear();
        } else {
            onThreads(threads, [&](int t) {
                RowShare{t, threads}.forRuns(0, h, [&](int64_t v0, int64_t v1) {
                    for (Image* im : kept) {
                        const auto px = im->pixels().subspan(static_cast<size_t>(v0) * w,
                                                             static_cast<size_t>(v1 - v0) * w);
                        std::fill(px.begin(), px.end(), Rgba{});
                    }
                });
            });
        }
    }
    stats_ = {};
    stats_.partsTotal = 2 * L + 1;
    bool frontChanged = false; // some part's front image has been redone this update
    // The pixels a partial update may change: each dirty part's rays redone and, around a
    // coarse part's, the pixels filled from them (all it filled where it was cast afresh).
    changedPixels_.reset(w, h);
    for (int i = 0; i <= L; ++i) {
        const size_t p = static_cast<size_t>(i);
        const Box* inner = i < L ? &samples_[p + 1] : nullptr;
        const bool empty = inner && sameBox(*inner, samples_[p]);
        if (occlude && !all_ && frontChanged && !empty) {
            // The rays cut short here that now see more of this part than when they were cast.
            RayMask& mask = masks_[p];
            const RayMask& cut = cut_[p];
            // What the parts in front must let through for a ray to be cast (renderRows).
            const float hidden = static_cast<float>(options_.terminationTransmittance);
            const int32_t* stops = stops_[p].data();
            const float* now = transmit_.data();
            const float* then = used_[p].data();
            uint64_t added = 0;
            for (int v = 0; v < h; ++v) {
                const uint64_t* c = cut.row(v);
                uint64_t* m = mask.bits.data() + static_cast<size_t>(v) * mask.words;
                const size_t at0 = static_cast<size_t>(v) * w;
                for (int64_t q = 0; q < cut.words; ++q) {
                    uint64_t more = 0;
                    for (uint64_t bits = c[q] & ~m[q]; bits; bits &= bits - 1) {
                        const int bit = __builtin_ctzll(bits);
                        const size_t at = at0 + static_cast<size_t>(q * 64 + bit);
                        // (A ray hidden then, not cast, and hidden still would not be cast
                        // again: its pixels stay transparent.)
                        const bool hiddenStill = stops[at] == -1 && now[at] <= hidden;
                        more |= static_cast<uint64_t>(now[at] > then[at] && !hiddenStill) << bit;
                    }
                    m[q] |= more;
                    added |= more;
                }
            }
            if (added) {
                mask.any = true;
                dirty[p] = 1;
            }
        }
        if (dirty[p] && !empty) {
            PartRender part;
            part.rays = all_ && lattices[p].shift == 0 ? nullptr : &masks_[p];
            part.rowStep = 1 << lattices[p].shift;
            part.rowPhase = lattices[p].phaseV;
            if (occlude) {
                part.transmit = &transmit_;
                part.cut = &cut_[p];
                part.stops = &stops_[p];
                // Remember what the parts in front let through when each ray was cast (after
                // a partial render, below, only for the rays it cut: used_ is read only there).
                if (all_ || relattice[p]) used_[p] = transmit_;
            }
            // A coarse part redone in part: which of its rays come out other than they were (most
            // rays through empty space or behind opaque parts do not), for its fill and the
            // composition to redo only the pixels around those.
            const bool track = !all_ && !relattice[p] && lattices[p].shift > 0;
            PixelWindow frontWindow, backWindow; // of the rays that changed
            if (track) keepRays(masks_[p], front_[p], inner ? &back_[p] : nullptr, kept_);
            stats_.render.add(sw.renderShell(samples_[p], inner, front_[p], back_[p], part));
            if (occlude && !all_ && !relattice[p]) {
                const RayMask& mask = masks_[p];
                const RayMask& cut = cut_[p];
                const float* now = transmit_.data(); // not changed by the render
                float* then = used_[p].data();
                for (int v = 0; v < h; ++v) {
                    const uint64_t* m = mask.row(v);
                    const uint64_t* c = cut.row(v);
                    const size_t at0 = static_cast<size_t>(v) * w;
                    for (int64_t q = 0; q < mask.words; ++q)
                        for (uint64_t bits = m[q] & c[q]; bits; bits &= bits - 1) {
                            const size_t at =
                                at0 + static_cast<size_t>(q * 64 + __builtin_ctzll(bits));
                            then[at] = now[at];
                        }
                }
            }
            stats_.partsRendered += inner ? 2 : 1;
            frontChanged = true;
            if (track)
                raysChanged(masks_[p], front_[p], inner ? &back_[p] : nullptr, kept_,
                            frontRaysChanged_, backRaysChanged_, frontWindow, backWindow);
            if (!all_ && lattices[p].shift == 0) addRays(masks_[p], changedPixels_);
            if (lattices[p].shift > 0) {
                // The pixels a changed lattice ray is interpolated into: within 2^s - 1 of it.
                PixelWindow fill{0, 0, w, h};
                const int reach = (1 << lattices[p].shift) - 1;
                if (track) {
                    fill = unite(frontWindow, backWindow);
                    fill = fill.empty() ? PixelWindow{}
                                        : PixelWindow{fill.x0 - reach, fill.y0 - reach,
                                                      fill.x1 + reach, fill.y1 + reach};
                    addAroundRays(frontRaysChanged_, reach, changedPixels_);
                    addAroundRays(backRaysChanged_, reach, changedPixels_);
                }
                Fill& state = fills_[p];
                if (!state.made) markPaths(sw, p);
                const PixelWindow& in = state.reach;
                fill = {std::max(fill.x0, in.x0), std::max(fill.y0, in.y0),
                        std::min(fill.x1, in.x1), std::min(fill.y1, in.y1)};
                if (!(state.acrossFor == lattices[p])) {
                    state.acrossFor = lattices[p];
                    state.across = acrossWeights(lattices[p], w, h, state.paths,
                                                 pixelsAcrossPaths(lattices[p], w, h, state.paths));
                }
                // Bands of rows of each image, shared over the threads: a pixel's fill reads
                // lattice pixels only, so any split gives the same pixels.
                constexpr int kFillRows = 32;
                const int bands = std::max(
                    0, (std::min(fill.y1, h) - std::max(fill.y0, 0) + kFillRows - 1) / kFillRows);
                const int images = inner ? 2 : 1;
                parallelFor(int64_t{bands} * images, threads, [&](int64_t item) {
                    const bool isFront = item % images == 0;
                    Image& im = isFront ? front_[p] : back_[p];
                    // After a partial render only the pixels around the rays that changed.
                    const RayMask* changedRays = !track    ? nullptr
                                                 : isFront ? &frontRaysChanged_
                                                           : &backRaysChanged_;
                    const int y0 =
                        std::max(fill.y0, 0) + static_cast<int>(item / images) * kFillRows;
                    const PixelWindow band{fill.x0, y0, fill.x1, std::min(y0 + kFillRows, fill.y1)};
                    fillBetweenLattice(im, lattices[p], band, changedRays);
                    refillAcrossPaths(im, band, state.across);
                });
                if (!all_ && !track) changedPixels_.add(fill.x0, fill.x1, fill.y0, fill.y1);
            }
        }
        if (occlude && !empty && i < L) {
            // Only the parts inside read what this one lets through, at their rays: within
            // the rays meeting the next box inward (widened by the few pixels a render's
            // window of rays reaches past them).
            constexpr int kMargin = 4;
            const PixelWindow next = sw.raysMeeting(samples_[p + 1]);
            const int x0 = std::max(next.x0 - kMargin, 0), x1 = std::min(next.x1 + kMargin, w);
            const Rgba* f = front_[p].pixels().data();
            float* t = transmit_.data();
            for (int v = std::max(next.y0 - kMargin, 0); v < std::min(next.y1 + kMargin, h); ++v) {
                size_t at = static_cast<size_t>(v) * w + static_cast<size_t>(x0);
                const size_t end = static_cast<size_t>(v) * w + static_cast<size_t>(x1);
#if defined(__SSE2__)
                // Four pixels' alphas gathered into one register: the same operations per lane.
                const __m128 one = _mm_set1_ps(1.0f);
                for (; at + 4 <= end; at += 4) {
                    const __m128 ba01 = _mm_unpackhi_ps(loadPixel(f[at]), loadPixel(f[at + 1]));
                    const __m128 ba23 = _mm_unpackhi_ps(loadPixel(f[at + 2]), loadPixel(f[at + 3]));
                    const __m128 alpha = _mm_movehl_ps(ba23, ba01);
                    _mm_storeu_ps(t + at, _mm_mul_ps(_mm_loadu_ps(t + at), _mm_sub_ps(one, alpha)));
                }
#endif
                for (; at < end; ++at) t[at] *= 1.0f - f[at].a;
            }
        }
        if (!dirty[p]) continue;
        if (empty) {
            // An empty shell (the ROI reached the layer's border): no samples, nothing to cast.
            for (Image* im : {&front_[p], &back_[p]}) {
                if (im->width() != sw.intermediateWidth() ||
                    im->height() != sw.intermediateHeight())
                    *im = Image(sw.intermediateWidth(), sw.intermediateHeight());
                else
                    im->clear();
            }
            continue;
        }
    }
    stats_.shellRedone = dirty;
    const bool full = all_;
    all_ = false;

    // F_0 over ... over F_{L-1} over I over B_{L-1} ... over B_0, inside out; after a partial
    // update only over the window of the rays redone (pixel by pixel the same operations, so
    // the same image), and only the view's pixels that read it are warped again.
    const bool mip = sw.mode() == RenderMode::Mip;
    std::vector<size_t> shown; // the shells with samples, inside out
    for (int i = L - 1; i >= 0; --i)
        if (!sameBox(samples_[static_cast<size_t>(i) + 1], samples_[static_cast<size_t>(i)]))
            shown.push_back(static_cast<size_t>(i));
    // The composition of pixels [ua, ub) of row v, pixel by pixel: what composeUnder,
    // composeOver (composeMax) do image by image, the same operations in the same order.
    // With `bits`, only the pixels set in that mask row.
    auto composeSpan = [&](int v, int ua, int ub, const uint64_t* bits) {
#if defined(__SSE2__)
        constexpr size_t kMaxShown = kMaxLayers; // shells below L, at most this deep
        if (!mip && shown.size() <= kMaxShown) {
            // The row's pixels of each image, inside out.
            std::array<const Rgba*, kMaxShown> fronts, backs;
            for (size_t n = 0; n < shown.size(); ++n) {
                fronts[n] = &front_[shown[n]].at(0, v);
                backs[n] = &back_[shown[n]].at(0, v);
            }
            const Rgba* in = &front_[static_cast<size_t>(L)].at(0, v);
            Rgba* out = &composed_.at(0, v);
            const size_t n = shown.size();
            const Rgba* const* f = fronts.data();
            const Rgba* const* b = backs.data();
            // Shells with samples are few (those the fovea's ROI did not reach the border in).
            switch (n) {
            case 1:
                composeRow<1>(f, b, n, in, out, ua, ub, bits);
                break;
            case 2:
                composeRow<2>(f, b, n, in, out, ua, ub, bits);
                break;
            case 3:
                composeRow<3>(f, b, n, in, out, ua, ub, bits);
                break;
            case 4:
                composeRow<4>(f, b, n, in, out, ua, ub, bits);
                break;
            default:
                composeRow<0>(f, b, n, in, out, ua, ub, bits);
                break;
            }
            return;
        }
#endif
        auto span = [&](int a, int e) {
            for (int u = a; u < e; ++u) {
                Rgba c = front_[static_cast<size_t>(L)].at(u, v);
                for (const size_t p : shown) {
                    const Rgba& f = front_[p].at(u, v);
                    const Rgba& b = back_[p].at(u, v);
                    if (mip) {
                        c = {std::max(c.r, f.r), std::max(c.g, f.g), std::max(c.b, f.b),
                             std::max(c.a, f.a)};
                        c = {std::max(c.r, b.r), std::max(c.g, b.g), std::max(c.b, b.b),
                             std::max(c.a, b.a)};
                    } else {
                        c = over(over(f, c), b);
                    }
                }
                composed_.at(u, v) = c;
            }
        };
        if (bits)
            forRunsOfBits(bits, ua, ub, span);
        else
            span(ua, ub);
    };
    auto composeWindow = [&](const PixelWindow& win, const RowShare& share) {
        share.forRows(win.y0, win.y1, [&](int64_t v) {
            composeSpan(static_cast<int>(v), win.x0, win.x1, nullptr);
        });
    };
    if (full && threads > 1) {
        // Rows shared over the threads, into the kept image.
        if (composed_.width() != w || composed_.height() != h) composed_ = Image(w, h);
        onThreads(threads, [&](int t) { composeWindow({0, 0, w, h}, RowShare{t, threads}); });
        sw.warp(composed_, image_);
        return image_;
    }
    if (full) {
        composed_ = front_[static_cast<size_t>(L)];
        for (int i = L - 1; i >= 0; --i) {
            const size_t p = static_cast<size_t>(i);
            // An empty shell's images are transparent: composing them changes nothing.
            if (sameBox(samples_[p + 1], samples_[p])) continue;
            if (mip) {
                composeMax(composed_, front_[p]);
                composeMax(composed_, back_[p]);
            } else {
                composeUnder(composed_, front_[p]);
                composeOver(composed_, back_[p]);
            }
        }
        sw.warp(composed_, image_);
        return image_;
    }
    // Only the pixels this update may have changed are composed again (a coarse part's rays
    // lie all over the image, so their window is most of it).
    const PixelWindow window = changedPixels_.window();
    if (window.empty()) return image_;
    auto composeChanged = [&](const RowShare& share) {
        share.forRows(window.y0, window.y1, [&](int64_t row) {
            const int v = static_cast<int>(row);
            composeSpan(v, window.x0, window.x1, changedPixels_.row(v));
        });
    };
    if (threads == 1)
        composeChanged({});
    else
        onThreads(threads, [&](int t) { composeChanged(RowShare{t, threads}); });
    sw.warp(composed_, image_, &window);
    return image_;
}

} // namespace fovea
