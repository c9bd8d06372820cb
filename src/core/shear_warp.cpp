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

    // A sample reads its own cell and the next along i and j: skip a cell only when it and
    // those neighbours hold nothing visible. Cells holding nothing are skipped too.
    const Dims& g = volume.cellGrid();
    skip_.assign(static_cast<size_t>(voxelCount(g)), 0);
    for (int64_t cz = 0; cz < g[2]; ++cz)
        for (int64_t cy = 0; cy < g[1]; ++cy)
            for (int64_t cx = 0; cx < g[0]; ++cx) {
                const size_t c = volume.cellIndex(cx, cy, cz);
                if (!volume.cellTile(cx, cy, cz)) {
                    skip_[c] = 1;
                    continue;
                }
                if (!options.skipEmpty) continue;
                float lo = volume.cellMin(c), hi = volume.cellMax(c);
                for (int nb = 1; nb < 8; ++nb) {
                    const int64_t x = cx + (nb & 1), y = cy + ((nb >> 1) & 1),
                                  z = cz + ((nb >> 2) & 1);
                    if (x >= g[0] || y >= g[1] || z >= g[2] || !volume.cellTile(x, y, z)) continue;
                    const size_t cn = volume.cellIndex(x, y, z);
                    lo = std::min(lo, volume.cellMin(cn));
                    hi = std::max(hi, volume.cellMax(cn));
                }
                skip_[c] = table_.transparent(lo, hi) ? 1 : 0;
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

// One ray of the intermediate image, through pixel (u, v): it samples slice k at i = u + I[k],
// j = v + J[k] (the integer parts; the fractions are the same for every ray of the slice), in
// traversal order t = 0 .. n_k - 1. Membership of a sample in a box depends only on those
// integer parts, so every part of a split ray agrees exactly on which samples are its own.
struct ShearWarp::Ray {
    const ShearWarp& sw;
    int64_t u, v;

    int64_t kOf(int64_t t) const { return sw.forward_ ? t : sw.n_[2] - 1 - t; }
    int64_t tOf(int64_t k) const { return sw.forward_ ? k : sw.n_[2] - 1 - k; }
    int64_t coord(int axis, int64_t k) const {
        return axis == 0   ? u + sw.floorI_[static_cast<size_t>(k)]
               : axis == 1 ? v + sw.floorJ_[static_cast<size_t>(k)]
                           : k;
    }

    // The slices [k0, k1) where lo <= coordinate < hi along i, j (axis 0, 1) or k (axis 2).
    std::pair<int64_t, int64_t> kRange(int axis, int64_t lo, int64_t hi) const {
        const int64_t nk = sw.n_[2];
        if (axis == 2) return {std::clamp<int64_t>(lo, 0, nk), std::clamp<int64_t>(hi, lo, nk)};
        const double s = axis == 0 ? sw.si_ : sw.sj_;
        const double off =
            static_cast<double>(axis == 0 ? u : v) + (axis == 0 ? sw.offU_ : sw.offV_);
        auto in = [&](int64_t k) {
            const int64_t c = coord(axis, k);
            return lo <= c && c < hi;
        };
        if (s == 0)
            return in(0) ? std::pair<int64_t, int64_t>{0, nk} : std::pair<int64_t, int64_t>{0, 0};
        // The real boundaries, then exact by the integer test (off by at most a slice).
        const double a = (static_cast<double>(lo) - off) / s,
                     b = (static_cast<double>(hi) - off) / s;
        const double kl = std::clamp(std::min(a, b), -2.0, static_cast<double>(nk) + 2);
        const double kh = std::clamp(std::max(a, b), -2.0, static_cast<double>(nk) + 2);
        int64_t k0 = std::clamp<int64_t>(floorToInt(kl) - 1, 0, nk);
        int64_t k1 = std::clamp<int64_t>(floorToInt(kh) + 3, 0, nk);
        while (k0 < k1 && !in(k0)) ++k0;
        while (k1 > k0 && !in(k1 - 1)) --k1;
        return {k0, k1};
    }

    // The same as a range of t.
    std::pair<int64_t, int64_t> tRange(int axis, int64_t lo, int64_t hi) const {
        const auto [k0, k1] = kRange(axis, lo, hi);
        if (k0 >= k1) return {0, 0};
        return sw.forward_ ? std::pair{k0, k1} : std::pair{sw.n_[2] - k1, sw.n_[2] - k0};
    }

    // The samples that belong to a box (full-resolution object coordinates). Along i and j a
    // sample reads the voxel after it too, so one belongs only if that voxel is in the box as
    // well: a box's samples then read nothing outside it, and data changing outside a box never
    // changes its image. Along k (slices) membership is exact.
    std::pair<int64_t, int64_t> boxRange(const Box& box) const {
        int64_t b0 = 0, e0 = sw.n_[2];
        for (int ax = 0; ax < 3; ++ax) {
            const int obj = sw.axis_[ax];
            const int64_t end = box.origin[obj] + box.size[obj];
            const int64_t hi = ax == 2 || end >= sw.n_[ax] ? end : end - 1;
            const auto [rb, re] = tRange(ax, box.origin[obj], std::max(hi, box.origin[obj]));
            b0 = std::max(b0, rb);
            e0 = std::min(e0, re);
        }
        return {b0, std::max(b0, e0)};
    }

    // The samples inside the volume: i and j in [0, n) (the last voxel's neighbour is clamped).
    std::pair<int64_t, int64_t> domainRange() const {
        const auto [bi, ei] = tRange(0, 0, sw.n_[0]);
        const auto [bj, ej] = tRange(1, 0, sw.n_[1]);
        const int64_t b0 = std::max(bi, bj), e0 = std::min(ei, ej);
        return {b0, std::max(b0, e0)};
    }

    // The end (exclusive, capped at tEnd) of the samples from t on whose i stays in [i0, i1],
    // j in [j0, j1] and k in [k0, k1]; t itself qualifies. Each coordinate is monotonic along
    // the ray, so an estimate from the slopes is settled exactly by stepping.
    int64_t runEnd(int64_t t, int64_t tEnd, int64_t i0, int64_t i1, int64_t j0, int64_t j1,
                   int64_t k0, int64_t k1) const {
        auto ok = [&](int64_t tt) {
            const int64_t k = kOf(tt);
            if (k < k0 || k > k1) return false;
            const int64_t i = coord(0, k), j = coord(1, k);
            return i >= i0 && i <= i1 && j >= j0 && j <= j1;
        };
        const int64_t k = kOf(t);
        double m = static_cast<double>(sw.forward_ ? k1 - k : k - k0);
        const double dir = sw.forward_ ? 1.0 : -1.0;
        auto limit = [&](int axis, double s, int64_t lo, int64_t hi) {
            const double p = static_cast<double>(axis == 0 ? u : v) +
                             (axis == 0 ? sw.offU_ + sw.si_ * static_cast<double>(k)
                                        : sw.offV_ + sw.sj_ * static_cast<double>(k));
            if (s > 0) m = std::min(m, (static_cast<double>(hi + 1) - p) / s);
            if (s < 0) m = std::min(m, (p - static_cast<double>(lo)) / -s);
        };
        limit(0, sw.si_ * dir, i0, i1);
        limit(1, sw.sj_ * dir, j0, j1);
        int64_t end = std::min(tEnd, t + 1 + std::max<int64_t>(0, floorToInt(m)));
        while (end > t + 1 && !ok(end - 1)) --end;
        while (end < tEnd && ok(end)) ++end;
        return end;
    }

    // Composites samples [t0, t1) front to back into `acc`.
    void march(int64_t t0, int64_t t1, Rgba& acc, RenderStats& stats) const {
        const LayeredVolume& vol = sw.volume_;
        const ClassifyTable& table = sw.table_;
        const bool mip = table.mode() == RenderMode::Mip;
        const float stopAlpha = static_cast<float>(1.0 - sw.options_.terminationTransmittance);
        const bool terminate = sw.options_.terminationTransmittance > 0 && !mip;
        const int cs = vol.cellShift();
        const int64_t cside = vol.cellSide();
        const int64_t ni = sw.n_[0], nj = sw.n_[1], nk = sw.n_[2];
        const int ax0 = sw.axis_[0], ax1 = sw.axis_[1], ax2 = sw.axis_[2];
        const int64_t* fI = sw.floorI_.data();
        const int64_t* fJ = sw.floorJ_.data();
        const float* rI = sw.fracI_.data();
        const float* rJ = sw.fracJ_.data();
        const Dims& grid = vol.cellGrid();
        int64_t cellStride[3];
        cellStride[0] = 1;
        cellStride[1] = grid[0];
        cellStride[2] = grid[0] * grid[1];
        const int64_t csI = cellStride[ax0], csJ = cellStride[ax1], csK = cellStride[ax2];
        const int64_t kStep = sw.forward_ ? 1 : -1, kBase = sw.forward_ ? 0 : nk - 1;
        auto composite = [&](const Rgba& s) {
            if (mip) {
                acc = {std::max(acc.r, s.r), std::max(acc.g, s.g), std::max(acc.b, s.b),
                       std::max(acc.a, s.a)};
            } else {
                const float tr = 1.0f - acc.a;
                acc = {acc.r + tr * s.r, acc.g + tr * s.g, acc.b + tr * s.b, acc.a + tr * s.a};
            }
        };
        int64_t t = t0;
        while (t < t1) {
            if (terminate && acc.a >= stopAlpha) return;
            const int64_t k = kBase + kStep * t;
            const int64_t i0 = u + fI[k], j0 = v + fJ[k];
            const size_t c =
                static_cast<size_t>((i0 >> cs) * csI + (j0 >> cs) * csJ + (k >> cs) * csK);
            const int64_t ci = i0 >> cs << cs, cj = j0 >> cs << cs, ck = k >> cs << cs;
            if (sw.skip_[c]) {
                // Nothing visible while the ray stays in this cell.
                t = runEnd(t, t1, ci, ci + cside - 1, cj, cj + cside - 1, ck, ck + cside - 1);
                continue;
            }
            const Tile* tile = vol.cellTile(c);
            const int s = tile->shift;
            const int64_t n = tile->side;
            const int64_t oi = tile->origin[ax0], oj = tile->origin[ax1], ok = tile->origin[ax2];
            int64_t stride[3];
            stride[0] = 1;
            stride[1] = n;
            stride[2] = n * n;
            const int64_t si = stride[ax0], sj = stride[ax1], sk = stride[ax2];
            const float* vals = tile->values.data();
            // The last voxel's neighbour along i or j lies in the next cell or outside the
            // volume: those samples take the general path below.
            const int64_t iLast = std::min(ci + cside - 2, ni - 2);
            const int64_t jLast = std::min(cj + cside - 2, nj - 2);
            if (i0 <= iLast && j0 <= jLast) {
                if (s == 0) {
                    // Full resolution: every sample until the ray leaves the cell's interior.
                    const int64_t end = runEnd(t, t1, ci, iLast, cj, jLast, ck, ck + cside - 1);
                    const float* base = vals - oi * si - oj * sj - ok * sk;
                    for (; t < end; ++t) {
                        const int64_t kk = kBase + kStep * t;
                        const float* p = base + (u + fI[kk]) * si + (v + fJ[kk]) * sj + kk * sk;
                        const float val = bilinear(p[0], p[si], p[sj], p[si + sj], rI[kk], rJ[kk]);
                        const Rgba& e = table.sample(val);
                        ++stats.samples;
                        if (e.a == 0 && !mip) continue;
                        composite(e);
                        ++stats.steps;
                        if (terminate && acc.a >= stopAlpha) return;
                    }
                    continue;
                }
                const int64_t ti0 = (i0 - oi) >> s, ti1 = (i0 + 1 - oi) >> s;
                const int64_t tj0 = (j0 - oj) >> s, tj1 = (j0 + 1 - oj) >> s;
                const int64_t tk = (k - ok) >> s;
                const float* base = vals + tk * sk;
                if (ti0 == ti1 && tj0 == tj1) {
                    // Inside one coarse voxel: every sample until the ray leaves it (or the
                    // cell) is the same value, composited in one closed-form step.
                    const float val = base[ti0 * si + tj0 * sj];
                    const int64_t vi = oi + (ti0 << s), vj = oj + (tj0 << s), vk = ok + (tk << s);
                    const int64_t hiI = std::min(vi + (int64_t{1} << s) - 2, iLast);
                    const int64_t hiJ = std::min(vj + (int64_t{1} << s) - 2, jLast);
                    const int64_t loK = std::max(vk, ck);
                    const int64_t hiK = std::min(vk + (int64_t{1} << s) - 1, ck + cside - 1);
                    const int64_t end =
                        runEnd(t, t1, std::max(vi, ci), hiI, std::max(vj, cj), hiJ, loK, hiK);
                    const int64_t count = end - t;
                    composite(count == 1 ? table.sample(val) : table.run(val, count));
                    ++stats.steps;
                    stats.samples += count;
                    t = end;
                    continue;
                }
                const float val =
                    bilinear(base[ti0 * si + tj0 * sj], base[ti1 * si + tj0 * sj],
                             base[ti0 * si + tj1 * sj], base[ti1 * si + tj1 * sj], rI[k], rJ[k]);
                composite(table.sample(val));
                ++stats.steps;
                ++stats.samples;
                ++t;
                continue;
            }
            // General: neighbours in other cells (maybe not held) or clamped at the border.
            const int64_t i1 = std::min(i0 + 1, ni - 1), j1 = std::min(j0 + 1, nj - 1);
            int64_t p[3];
            p[ax2] = k;
            auto at = [&](int64_t ii, int64_t jj) {
                p[ax0] = ii;
                p[ax1] = jj;
                return vol.value(p[0], p[1], p[2]);
            };
            const float val =
                bilinear(at(i0, j0), at(i1, j0), at(i0, j1), at(i1, j1), rI[k], rJ[k]);
            ++t;
            if (std::isnan(val)) continue; // touches a region not held
            composite(table.sample(val));
            ++stats.steps;
            ++stats.samples;
        }
    }
};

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
    const int u0 = std::max(0, static_cast<int>(std::floor(uLo)) - 1);
    const int u1 = std::min(width_, static_cast<int>(std::ceil(uHi)) + 2);
    v0 = std::max(v0, static_cast<int>(std::floor(vLo)) - 1);
    v1 = std::min(v1, static_cast<int>(std::ceil(vHi)) + 2);
    for (int v = v0; v < v1; ++v)
        for (int u = u0; u < u1; ++u) {
            const Ray ray{*this, u, v};
            auto [d0, d1] = ray.domainRange();
            auto [o0, o1] = ray.boxRange(outer);
            const int64_t t0 = std::max(d0, o0), t1 = std::min(d1, o1);
            if (t0 >= t1) {
                front.at(u, v) = Rgba{};
                if (inner) back.at(u, v) = Rgba{};
                continue;
            }
            ++stats.rays;
            Rgba f{}, b{};
            if (inner) {
                auto [s0, s1] = ray.boxRange(*inner);
                s0 = std::clamp(s0, t0, t1);
                s1 = std::clamp(s1, s0, t1);
                if (s0 < s1) {
                    ray.march(t0, s0, f, stats);
                    ray.march(s1, t1, b, stats);
                } else {
                    ray.march(t0, t1, f, stats);
                }
            } else {
                ray.march(t0, t1, f, stats);
            }
            front.at(u, v) = f;
            if (inner) back.at(u, v) = b;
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
