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

@@ROWS@@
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
