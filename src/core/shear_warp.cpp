#include "shear_warp.h"

#include "error.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>
#include <thread>

namespace fovea {

namespace {
inline int64_t floorToInt(double x);
} // namespace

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
    table_ = ClassifyTable(tf, volume.info(), volume.valueMin(), volume.valueMax(), stepMm,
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

    // Which bricks can show. A brick holding nothing is never visible: its samples would read
    // values not held, and those are dropped.
    const Dims& bg = volume.brickGrid();
    const int bs = LayeredVolume::kBrickShift;
    brickRowsJ_ = bg[axis_[1]];
    maskWords_ = (n_[0] + 2 * kMaskPad + 63) / 64 + 1;
    visible_.assign(static_cast<size_t>(bg[axis_[2]] * brickRowsJ_ * maskWords_), 0);
    int64_t bEnd[3];
    for (int a = 0; a < 3; ++a) bEnd[a] = std::min(bg[a], (dims[a] + (1 << bs) - 1) >> bs);
    for (int64_t bz = 0; bz < bEnd[2]; ++bz)
        for (int64_t by = 0; by < bEnd[1]; ++by)
            for (int64_t bx = 0; bx < bEnd[0]; ++bx) {
                const size_t b = static_cast<size_t>((bz * bg[1] + by) * bg[0] + bx);
                const float lo = volume.brickMin(b), hi = volume.brickMax(b);
                if (!(lo <= hi)) continue;
                if (options.skipEmpty && table_.transparent(lo, hi)) continue;
                const int64_t at[3] = {bx, by, bz};
                const int64_t bi = at[axis_[0]], bj = at[axis_[1]], bk = at[axis_[2]];
                const int64_t bit = (bi << bs) + kMaskPad;
                visible_[static_cast<size_t>((bk * brickRowsJ_ + bj) * maskWords_ + (bit >> 6))] |=
                    uint64_t{0xf} << (bit & 63);
            }

    // A headlight: the light comes from the viewer, so the halfway vector is the light itself.
    if (tf.shading && table_.mode() == RenderMode::EmissionAbsorption) {
        shade_ = true;
        const Spacing& sp = volume.info().spacing;
        double l[3], len = 0;
        for (int a = 0; a < 3; ++a) {
            l[a] = cam.direction[a] * sp[a];
            len += l[a] * l[a];
        }
        len = std::sqrt(len);
        for (double& c : l) c /= len;
        diffuse_.assign(65536, 1.0f);
        specular_.assign(65536, 0.0f);
        for (int code = 1; code < 65536; ++code) {
            const std::array<double, 3> n = decodeNormal(static_cast<uint16_t>(code));
            // Normals are in voxel units; the gradient in mm divides by the spacing.
            double m[3], mlen = 0;
            for (int a = 0; a < 3; ++a) {
                m[a] = n[a] / sp[a];
                mlen += m[a] * m[a];
            }
            if (!(mlen > 0)) continue;
            const double c = std::fabs(m[0] * l[0] + m[1] * l[1] + m[2] * l[2]) / std::sqrt(mlen);
            const double c2 = c * c, c4 = c2 * c2, c16 = c4 * c4 * c4 * c4;
            diffuse_[static_cast<size_t>(code)] = static_cast<float>(kAmbient + kDiffuse * c);
            specular_[static_cast<size_t>(code)] = static_cast<float>(kSpecular * c16 * c4);
        }
    }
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

// A row of one tile as a slice's samples read it: value(i) for full-resolution i.
struct Ref {
    const float* vals = nullptr; // null: the cell holds nothing
    const uint16_t* normals = nullptr;
    const Tile* tile = nullptr;
    int64_t off = 0, si = 0;
    int s = 0;
    float at(int64_t i) const { return vals[(i >> s) * si + off]; }
    uint16_t normal(int64_t i) const { return normals ? normals[(i >> s) * si + off] : 0; }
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

inline int lowestBit(uint64_t m) { return __builtin_ctzll(m); }

} // namespace

// Rays are taken a row of the intermediate image at a time and, within the row, slice by slice
// in traversal order: in slice k every ray of row v reads the same two voxel rows (j, j + 1),
// so which rays have a visible sample there is the brick row's bits, shifted by the slice's
// offset and masked by the rays still compositing, a few word operations per slice. Each ray
// still composites its own samples front to back, so the result is the ray-by-ray one.
// Membership of a sample in a box depends only on its integer coordinates (i, j, k): the boxes
// become, per slice, a span of u.
template <bool kShade>
void ShearWarp::renderRows(int v0, int v1, const Box& outer, const Box* inner, Image& front,
                           Image& back, RenderStats& stats) const {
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
    v0 = std::max(v0, static_cast<int>(std::floor(vLo)) - 1);
    v1 = std::min(v1, static_cast<int>(std::ceil(vHi)) + 2);
    if (u0 >= u1 || v0 >= v1) return;

    // The samples of a box, per axis in i, j, k. Along i and j a sample reads the voxel after it
    // too, so it belongs only if that voxel is in the box as well: a box's samples then read
    // nothing outside it, and data changing outside a box never changes its image. Along k
    // (slices) membership is exact. Both are cut to the domain.
    auto ranges = [&](const Box& box, Span r[3]) {
        for (int ax = 0; ax < 3; ++ax) {
            const int obj = axis_[ax];
            const int64_t end = box.origin[obj] + box.size[obj];
            const int64_t hi = ax == 2 || end >= n_[ax] ? end : end - 1;
            r[ax] = {std::max<int64_t>(box.origin[obj], 0),
                     std::min(std::max(hi, box.origin[obj]), n_[ax])};
        }
    };
    Span O[3], I[3];
    ranges(outer, O);
    if (inner) ranges(*inner, I);

    const LayeredVolume& vol = volume_;
    const ClassifyTable& table = table_;
    const bool mip = table.mode() == RenderMode::Mip;
    const float stopAlpha = static_cast<float>(1.0 - options_.terminationTransmittance);
    const bool terminate = options_.terminationTransmittance > 0 && !mip;
    const int cs = vol.cellShift();
    const int64_t cside = vol.cellSide();
    const int64_t ni = n_[0], nj = n_[1], nk = n_[2];
    const int64_t cellsI = (ni + cside - 1) >> cs;
    const Dims& grid = vol.cellGrid();
    const int64_t cellStride[3] = {1, grid[0], grid[0] * grid[1]};
    const int64_t csI = cellStride[axis_[0]], csJ = cellStride[axis_[1]],
                  csK = cellStride[axis_[2]];
    const int ax0 = axis_[0], ax1 = axis_[1], ax2 = axis_[2];
    const int64_t* fI = floorI_.data();
    const int64_t* fJ = floorJ_.data();
    const bool fwd = forward_;
    auto kOf = [&](int64_t t) { return fwd ? t : nk - 1 - t; };
    const int64_t tA = fwd ? O[2].lo : nk - O[2].hi, tB = fwd ? O[2].hi : nk - O[2].lo;

    auto makeRef = [&](int64_t ci, int64_t jj, int64_t k) {
        Ref r;
        const Tile* t = vol.cellTile(static_cast<size_t>(ci * csI + (jj >> cs) * csJ +
                                                         (k >> cs) * csK));
        if (!t) return r;
        const int64_t n = t->side;
        const int64_t stride[3] = {1, n, n * n};
        r.tile = t;
        r.s = t->shift;
        r.si = stride[ax0];
        // Tile origins are multiples of 2^shift, so (i - origin) >> shift = i >> shift - ...
        r.off = ((jj - t->origin[ax1]) >> r.s) * stride[ax1] +
                ((k - t->origin[ax2]) >> r.s) * stride[ax2] - (t->origin[ax0] >> r.s) * r.si;
        r.vals = t->values.data();
        if (!t->normals.empty()) r.normals = t->normals.data();
        return r;
    };

    const int64_t words = (u1 - u0 + 63) / 64;
    std::vector<uint64_t> go(static_cast<size_t>(words)), met(static_cast<size_t>(words));
    std::vector<std::vector<int32_t>> wake(static_cast<size_t>(nk) + 1);
    auto bitOf = [&](int64_t u) { return uint64_t{1} << ((u - u0) & 63); };
    auto wordOf = [&](int64_t u) { return static_cast<size_t>((u - u0) >> 6); };

    for (int v = v0; v < v1; ++v) {
        Rgba* f = &front.at(0, v);
        Rgba* b = inner ? &back.at(0, v) : nullptr;
        std::fill(f + u0, f + u1, Rgba{});
        if (b) std::fill(b + u0, b + u1, Rgba{});
        std::fill(go.begin(), go.end(), ~uint64_t{0});
        std::fill(met.begin(), met.end(), 0);
        int64_t hitLo = u1, hitHi = u0;
        for (int64_t t = tA; t < tB; ++t) {
            auto& woken = wake[static_cast<size_t>(t)];
            for (const int32_t u : woken) go[wordOf(u)] |= bitOf(u);
            woken.clear();
            const int64_t k = kOf(t);
            const int64_t j0 = v + fJ[k];
            if (j0 < O[1].lo || j0 >= O[1].hi) continue;
            const int64_t fi = fI[k];
            const int64_t ua = std::max(u0, O[0].lo - fi), ub = std::min(u1, O[0].hi - fi);
            if (ua >= ub) continue;
            hitLo = std::min(hitLo, ua);
            hitHi = std::max(hitHi, ub);
            // Samples inside the inner box are not this part's; a ray meeting it turns to its
            // back image, afresh.
            int64_t ia = 0, ib = 0;
            if (inner && j0 >= I[1].lo && j0 < I[1].hi && k >= I[2].lo && k < I[2].hi) {
                ia = std::max(ua, I[0].lo - fi);
                ib = std::min(ub, I[0].hi - fi);
                for (int64_t q = (ia - u0) >> 6; ia < ib && q <= (ib - 1 - u0) >> 6; ++q) {
                    const uint64_t m = spanBits(u0 + 64 * q, ia, ib);
                    go[static_cast<size_t>(q)] |= m & ~met[static_cast<size_t>(q)];
                    met[static_cast<size_t>(q)] |= m;
                }
            }
            const uint64_t* row =
                visible_.data() + ((k >> 2) * brickRowsJ_ + (j0 >> 2)) * maskWords_;
            const int64_t j1 = std::min(j0 + 1, nj - 1);
            const float fracI = fracI_[static_cast<size_t>(k)];
            const float fracJ = fracJ_[static_cast<size_t>(k)];
            const bool nearI = fracI >= 0.5f, nearJ = fracJ >= 0.5f;
            int64_t cur = -1;
            Ref a0, b0, a1, b1;
            for (int64_t q = (ua - u0) >> 6; q <= (ub - 1 - u0) >> 6; ++q) {
                const int64_t base = u0 + 64 * q;
                uint64_t m = go[static_cast<size_t>(q)] & spanBits(base, ua, ub);
                if (ia < ib) m &= ~spanBits(base, ia, ib);
                if (!m) continue;
                m &= bitsAt(row, base + fi + kMaskPad);
                while (m) {
                    const int bit = lowestBit(m);
                    m &= m - 1;
                    const int64_t u = base + bit;
                    const int64_t i0 = u + fi, i1 = std::min(i0 + 1, ni - 1);
                    const int64_t ci = i0 >> cs;
                    if (ci != cur) {
                        cur = ci;
                        a0 = makeRef(ci, j0, k);
                        b0 = makeRef(ci, j1, k);
                        if (ci + 1 < cellsI) {
                            a1 = makeRef(ci + 1, j0, k);
                            b1 = makeRef(ci + 1, j1, k);
                        } else {
                            a1 = a0;
                            b1 = b0;
                        }
                    }
                    const bool next = (i1 >> cs) != ci;
                    const Ref& ra = next ? a1 : a0;
                    const Ref& rb = next ? b1 : b0;
                    if (!a0.vals || !b0.vals || !ra.vals || !rb.vals) continue; // not held
                    float val;
                    int64_t count = 1;
                    uint16_t normal = 0;
                    if ((a0.s | b0.s | ra.s | rb.s) == 0) {
                        val = bilinear(a0.vals[i0 * a0.si + a0.off], ra.vals[i1 * ra.si + ra.off],
                                       b0.vals[i0 * b0.si + b0.off], rb.vals[i1 * rb.si + rb.off],
                                       fracI, fracJ);
                        if constexpr (kShade) {
                            const Ref& r = nearJ ? (nearI ? rb : b0) : (nearI ? ra : a0);
                            normal = r.normal(nearI ? i1 : i0);
                        }
                    } else if (a0.tile == b0.tile && a0.tile == ra.tile && a0.tile == rb.tile &&
                               (i0 >> a0.s) == (i1 >> a0.s) && (j0 >> a0.s) == (j1 >> a0.s)) {
                        // Inside one coarse voxel: every sample until the ray leaves it (or the
                        // cell, or its part) is the same value, composited in one closed-form
                        // step. The ray sleeps through the rest.
                        val = a0.at(i0);
                        if constexpr (kShade) normal = a0.normal(i0);
                        const int s = a0.s;
                        const int64_t vs = int64_t{1} << s;
                        const int64_t vi = i0 >> s << s, vj = j0 >> s << s, vk = k >> s << s;
                        const int64_t ci0 = i0 >> cs << cs, cj0 = j0 >> cs << cs,
                                      ck0 = k >> cs << cs;
                        const int64_t ilo = std::max({vi, ci0, O[0].lo});
                        const int64_t ihi = std::min({vi + vs - 2, ci0 + cside - 2, ni - 2,
                                                      O[0].hi - 1});
                        const int64_t jlo = std::max({vj, cj0, O[1].lo});
                        const int64_t jhi = std::min({vj + vs - 2, cj0 + cside - 2, nj - 2,
                                                      O[1].hi - 1});
                        const int64_t klo = std::max({vk, ck0, O[2].lo});
                        const int64_t khi = std::min({vk + vs - 1, ck0 + cside - 1, O[2].hi - 1});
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
                        val = bilinear(a0.at(i0), ra.at(i1), b0.at(i0), rb.at(i1), fracI, fracJ);
                        if constexpr (kShade) {
                            const Ref& r = nearJ ? (nearI ? rb : b0) : (nearI ? ra : a0);
                            normal = r.normal(nearI ? i1 : i0);
                        }
                    }
                    stats.samples += count;
                    const Rgba& one = table.sample(val);
                    const bool sleep = count > 1;
                    if (sleep) {
                        go[static_cast<size_t>(q)] &= ~(uint64_t{1} << bit);
                        if (t + count < tB) wake[static_cast<size_t>(t + count)].push_back(
                            static_cast<int32_t>(u));
                    }
                    if (one.a == 0 && !mip) continue;
                    Rgba e = sleep ? table.run(val, count) : one;
                    if constexpr (kShade) {
                        const float d = diffuse_[normal], sp = specular_[normal] * e.a;
                        e = {std::min(e.r * d + sp, e.a), std::min(e.g * d + sp, e.a),
                             std::min(e.b * d + sp, e.a), e.a};
                    }
                    Rgba& acc = inner && (met[static_cast<size_t>(q)] >> bit & 1) ? b[u] : f[u];
                    ++stats.steps;
                    if (mip) {
                        acc = {std::max(acc.r, e.r), std::max(acc.g, e.g), std::max(acc.b, e.b),
                               std::max(acc.a, e.a)};
                        continue;
                    }
                    const float tr = 1.0f - acc.a;
                    acc = {acc.r + tr * e.r, acc.g + tr * e.g, acc.b + tr * e.b, acc.a + tr * e.a};
                    if (terminate && acc.a >= stopAlpha) {
                        // Done with this part; a ray that has not met the inner box yet is
                        // taken up again when it does.
                        go[static_cast<size_t>(q)] &= ~(uint64_t{1} << bit);
                        if (sleep && t + count < tB) wake[static_cast<size_t>(t + count)].pop_back();
                    }
                }
            }
        }
        for (auto& w : wake) w.clear();
        if (hitLo < hitHi) stats.rays += hitHi - hitLo;
    }
}
RenderStats ShearWarp::renderShell(const Box& outer, const Box* inner, Image& front,
                                   Image& back) const {
    if (front.width() != width_ || front.height() != height_) front = Image(width_, height_);
    if (inner && (back.width() != width_ || back.height() != height_))
        back = Image(width_, height_);
    const int threads = std::clamp(options_.threads, 1, 64);
    if (threads == 1) {
        RenderStats stats;
        renderRows(0, height_, outer, inner, front, back, stats);
        return stats;
    }
    // Interleaved bands of rows keep the threads' loads even (the volume is not uniform).
    std::vector<RenderStats> part(static_cast<size_t>(threads));
    std::vector<std::thread> pool;
    constexpr int kBand = 8;
    for (int w = 0; w < threads; ++w)
        pool.emplace_back([&, w] {
            for (int v0 = w * kBand; v0 < height_; v0 += threads * kBand)
                renderRows(v0, std::min(height_, v0 + kBand), outer, inner, front, back,
                           part[static_cast<size_t>(w)]);
        });
    for (auto& th : pool) th.join();
    RenderStats stats;
    for (const auto& p : part) stats.add(p);
    return stats;
}

RenderStats ShearWarp::renderAll(Image& intermediate) const {
    const Box all{{0, 0, 0}, volume_.dims()};
    Image unused;
    return renderShell(all, nullptr, intermediate, unused);
}

void ShearWarp::warp(const Image& im, Image& out) const {
    if (out.width() != view_.width || out.height() != view_.height)
        out = Image(view_.width, view_.height);
    auto px = [&](int64_t x, int64_t y) {
        if (x < 0 || y < 0 || x >= im.width() || y >= im.height()) return Rgba{};
        return im.at(static_cast<int>(x), static_cast<int>(y));
    };
    for (int y = 0; y < view_.height; ++y)
        for (int x = 0; x < view_.width; ++x) {
            const double u = wu0_ + wux_ * x + wuy_ * y, v = wv0_ + wvx_ * x + wvy_ * y;
            const double fu = std::floor(u), fv = std::floor(v);
            // Outside [0, size - 1] lies outside the volume (the domain ends at the last voxel
            // centre, as the ray caster's does): no fringe from interpolating with nothing.
            if (u < 0 || v < 0 || u > im.width() - 1 || v > im.height() - 1) {
                out.at(x, y) = Rgba{};
                continue;
            }
            const int64_t x0 = static_cast<int64_t>(fu), y0 = static_cast<int64_t>(fv);
            const float wx = static_cast<float>(u - fu), wy = static_cast<float>(v - fv);
            const Rgba a = px(x0, y0), b = px(x0 + 1, y0), c = px(x0, y0 + 1),
                       d = px(x0 + 1, y0 + 1);
            auto mix = [&](float p, float q, float r, float s) {
                const float top = p + wx * (q - p), bottom = r + wx * (s - r);
                return top + wy * (bottom - top);
            };
            out.at(x, y) = {mix(a.r, b.r, c.r, d.r), mix(a.g, b.g, c.g, d.g),
                            mix(a.b, b.b, c.b, d.b), mix(a.a, b.a, c.a, d.a)};
        }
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
