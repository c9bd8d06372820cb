#pragma once

// ShearWarp::warp as it was before its rows were split into runs analytically (a copy, verbatim
// but for the members it read): the plain reference test_warp compares the warp with bit for
// bit, and bench_warp times it beside.
#include "image.h"
#include "shear_warp.h"
#include "view.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace fovea::testing {

inline int64_t floorToInt(double x) {
    const int64_t i = static_cast<int64_t>(x);
    return i - (x < static_cast<double>(i) ? 1 : 0);
}

// ShearWarp::warpRows before the rework, verbatim but for the members it read (the map, the
// view's width).
inline void referenceWarpRows(const ShearWarp::WarpMap& m, int viewWidth, const Image& im,
                              Image& out, int y0, int y1, const PixelWindow* changed) {
    const double wu0_ = m.u0, wux_ = m.ux, wuy_ = m.uy, wv0_ = m.v0, wvx_ = m.vx, wvy_ = m.vy;
    const int w = im.width(), h = im.height();
    auto px = [&](int64_t x, int64_t y) {
        if (x < 0 || y < 0 || x >= w || y >= h) return Rgba{};
        return im.at(static_cast<int>(x), static_cast<int>(y));
    };
    auto span = [&](double a, double b, double lo, double hi, int& first, int& last) {
        double x0 = 0, x1 = viewWidth;
        if (b != 0) {
            x0 = (lo - a) / b;
            x1 = (hi - a) / b;
            if (x0 > x1) std::swap(x0, x1);
        } else if (a < lo || a > hi) {
            x0 = 1, x1 = 0;
        }
        const double width = viewWidth;
        first = std::max(first, static_cast<int>(std::clamp(std::floor(x0) - 1, -1.0, width)));
        last = std::min(last, static_cast<int>(std::clamp(std::ceil(x1) + 2, -1.0, width)));
    };
    for (int y = y0; y < y1; ++y) {
        Rgba* dst = &out.at(0, y);
        int xFirst = 0, xLast = viewWidth;
        if (changed) {
            span(wu0_ + wuy_ * y, wux_, changed->x0 - 1, changed->x1, xFirst, xLast);
            span(wv0_ + wvy_ * y, wvx_, changed->y0 - 1, changed->y1, xFirst, xLast);
            xFirst = std::max(xFirst, 0);
        }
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
        int x = xFirst;
#if defined(__SSE2__)
        const __m128d wu0 = _mm_set1_pd(wu0_), wux = _mm_set1_pd(wux_), wuy = _mm_set1_pd(wuy_ * y);
        const __m128d wv0 = _mm_set1_pd(wv0_), wvx = _mm_set1_pd(wvx_), wvy = _mm_set1_pd(wvy_ * y);
        const __m128d zero = _mm_setzero_pd(), uMax = _mm_set1_pd(w - 1), vMax = _mm_set1_pd(h - 1);
        for (; x + 1 < xLast; x += 2) {
            const __m128d xs = _mm_set_pd(x + 1, x);
            const __m128d u = _mm_add_pd(_mm_add_pd(wu0, _mm_mul_pd(wux, xs)), wuy);
            const __m128d v = _mm_add_pd(_mm_add_pd(wv0, _mm_mul_pd(wvx, xs)), wvy);
            const int inside = _mm_movemask_pd(
                _mm_and_pd(_mm_and_pd(_mm_cmpge_pd(u, zero), _mm_cmpge_pd(v, zero)),
                           _mm_and_pd(_mm_cmple_pd(u, uMax), _mm_cmple_pd(v, vMax))));
            if (!inside) {
                dst[x] = dst[x + 1] = Rgba{};
                continue;
            }
            const __m128i ui = _mm_cvttpd_epi32(u), vi = _mm_cvttpd_epi32(v);
            alignas(16) int32_t cell[8];
            alignas(16) float weight[8];
            _mm_store_si128(reinterpret_cast<__m128i*>(cell), _mm_unpacklo_epi64(ui, vi));
            _mm_store_ps(weight, _mm_movelh_ps(_mm_cvtpd_ps(_mm_sub_pd(u, _mm_cvtepi32_pd(ui))),
                                               _mm_cvtpd_ps(_mm_sub_pd(v, _mm_cvtepi32_pd(vi)))));
            for (int l = 0; l < 2; ++l) {
                if (inside >> l & 1)
                    pixel(x + l, cell[l], cell[2 + l], weight[l], weight[2 + l]);
                else
                    dst[x + l] = Rgba{};
            }
        }
#endif
        for (; x < xLast; ++x) {
            const double u = wu0_ + wux_ * x + wuy_ * y, v = wv0_ + wvx_ * x + wvy_ * y;
            if (!(u >= 0 && v >= 0 && u <= w - 1 && v <= h - 1)) {
                dst[x] = Rgba{};
                continue;
            }
            const int64_t x0 = floorToInt(u), y0r = floorToInt(v);
            pixel(x, x0, y0r, static_cast<float>(u - static_cast<double>(x0)),
                  static_cast<float>(v - static_cast<double>(y0r)));
        }
    }
}

// ShearWarp::warp before the rework, on one thread (rows are independent).
inline void referenceWarp(const ShearWarp& sw, const View& view, const Image& im, Image& out,
                          const PixelWindow* changed = nullptr) {
    if (out.width() != view.width || out.height() != view.height) {
        out = Image(view.width, view.height);
        changed = nullptr;
    }
    if (changed && changed->empty()) return;
    referenceWarpRows(sw.warpMap(), view.width, im, out, 0, view.height, changed);
}

} // namespace fovea::testing
