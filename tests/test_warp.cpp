// The shear-warp's 2D warp (ShearWarp::warp) against a plain reference: the warp as it was before
// its rows were split into runs analytically (a copy, verbatim but for the members it read), so
// that every float of every pixel must stay the same, for every view, window and image size.
#include "layered_volume.h"
#include "render_test_util.h"
#include "shear_warp.h"
#include "test_util.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <gtest/gtest.h>
#include <random>
#include <string>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace fovea {
namespace {

using testing::makeView;

int64_t floorToInt(double x) {
    const int64_t i = static_cast<int64_t>(x);
    return i - (x < static_cast<double>(i) ? 1 : 0);
}

// ShearWarp::warpRows before the rework, verbatim but for the members it read (the map, the
// view's width).
void referenceWarpRows(const ShearWarp::WarpMap& m, int viewWidth, const Image& im, Image& out,
                       int y0, int y1, const PixelWindow* changed) {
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
void referenceWarp(const ShearWarp& sw, const View& view, const Image& im, Image& out,
                   const PixelWindow* changed = nullptr) {
    if (out.width() != view.width || out.height() != view.height) {
        out = Image(view.width, view.height);
        changed = nullptr;
    }
    if (changed && changed->empty()) return;
    referenceWarpRows(sw.warpMap(), view.width, im, out, 0, view.height, changed);
}

// Random premultiplied pixels: a third transparent (all four channels +0), some with a channel
// zero, the rest random floats; runs of transparent pixels as around a rendered volume.
Image randomImage(int w, int h, uint32_t seed) {
    Image im(w, h);
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> unit(0.0f, 1.0f);
    std::uniform_int_distribution<int> kind(0, 8);
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
            const int k = kind(rng);
            if (k < 3 || (x / 7 + y / 5) % 4 == 0) continue; // transparent
            const float a = unit(rng);
            Rgba p{unit(rng) * a, unit(rng) * a, unit(rng) * a, a};
            if (k == 3) p.g = 0;
            if (k == 4) p = {1e-30f * a, 3.0f, -0.0f, 1.0f}; // a tiny, a large, a negative zero
            im.at(x, y) = p;
        }
    return im;
}

std::string toString(const Rgba& p) {
    char text[128];
    std::snprintf(text, sizeof text, "(%a, %a, %a, %a)", p.r, p.g, p.b, p.a);
    return text;
}

// Where the two images' floats differ, bit for bit ("" when they do not).
std::string firstDifference(const Image& got, const Image& want) {
    if (got.width() != want.width() || got.height() != want.height())
        return "sizes differ: " + std::to_string(got.width()) + "x" + std::to_string(got.height()) +
               " against " + std::to_string(want.width()) + "x" + std::to_string(want.height());
    for (int y = 0; y < got.height(); ++y)
        for (int x = 0; x < got.width(); ++x)
            if (std::memcmp(&got.at(x, y), &want.at(x, y), sizeof(Rgba)) != 0)
                return "pixel (" + std::to_string(x) + ", " + std::to_string(y) +
                       "): " + toString(got.at(x, y)) + " against " + toString(want.at(x, y));
    return "";
}

LayeredVolume volumeOf(const Dims& dims) {
    const Volume v = testing::seededVolume(dims, VoxelType::U8, 11);
    return LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
}

// Windows (intermediate pixels) at the edges, empty, inside, beyond, and over everything.
std::vector<PixelWindow> windowsOf(int w, int h) {
    return {{0, 0, w, h},
            {-5, -5, w + 5, h + 5},
            {0, 0, 1, h},
            {w - 1, 0, w, h},
            {0, 0, w, 1},
            {0, h - 1, w, h},
            {w - 2, h - 2, w, h},
            {-3, -3, 2, 2},
            {w / 3, h / 4, w / 2, h / 2},
            {w / 2, 0, w / 2 + 1, h},
            {4, 4, 4, 9},
            {w + 1, h + 1, w + 9, h + 9},
            {-9, -9, -1, -1}};
}

// The warp of everything and then of each window changed, for ShearWarp and the reference,
// from the same garbage in `out`: every pixel, written or kept, must agree bit for bit.
void expectWarpsAgree(const ShearWarp& sw, const View& view, const Image& im, uint32_t seed,
                      const std::string& what) {
    Image got, want;
    sw.warp(im, got);
    referenceWarp(sw, view, im, want);
    ASSERT_EQ(firstDifference(got, want), "") << what << ", whole image";
    const int w = im.width(), h = im.height();
    // What a progressive update does: the intermediate image changes in the window, and the
    // image keeps its other pixels (garbage here, so that a pixel redone wrongly shows).
    const Image changed = randomImage(w, h, seed + 1);
    const Image before = randomImage(view.width, view.height, seed + 2);
    Image gotW = before, wantW = before;
    for (const PixelWindow& window : windowsOf(w, h)) {
        gotW = before; // copies into the allocation: fresh pages are slow
        wantW = before;
        sw.warp(changed, gotW, &window);
        referenceWarp(sw, view, changed, wantW, &window);
        ASSERT_EQ(firstDifference(gotW, wantW), "")
            << what << ", window " << window.x0 << " " << window.y0 << " " << window.x1 << " "
            << window.y1;
    }
}

// The pixels whose u is exactly the image's last column or v its last row: they read zero
// beyond the image (the edge rule), so a test of it needs some.
int64_t edgePixels(const ShearWarp& sw, const View& view, int w, int h) {
    const ShearWarp::WarpMap m = sw.warpMap();
    int64_t n = 0;
    for (int y = 0; y < view.height; ++y)
        for (int x = 0; x < view.width; ++x) {
            const double u = m.u0 + m.ux * x + m.uy * y, v = m.v0 + m.vx * x + m.vy * y;
            if (u >= 0 && v >= 0 && u <= w - 1 && v <= h - 1 && (u == w - 1 || v == h - 1)) ++n;
        }
    return n;
}

TEST(Warp, isTheReferenceBitForBitOverViewsWindowsAndThreads) {
    const LayeredVolume volume = volumeOf({40, 36, 30});
    const TransferFunction tf = testing::testTf();
    uint32_t seed = 1;
    for (const int threads : {1, 2})
        for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0},
                                         {30.0, 20.0},
                                         {45.0, 45.0},
                                         {89.0, 0.0},
                                         {120.0, -35.0},
                                         {90.0, 90.0}})
            for (const double zoom : {1.0, 0.6, 2.5}) {
                View view = makeView(yaw, pitch, 67, 58);
                view.zoom = zoom;
                RenderOptions options;
                options.threads = threads;
                const ShearWarp sw(volume, tf, view, options);
                const Image im =
                    randomImage(sw.intermediateWidth(), sw.intermediateHeight(), seed += 3);
                expectWarpsAgree(sw, view, im, seed,
                                 "yaw " + std::to_string(yaw) + " pitch " + std::to_string(pitch) +
                                     " zoom " + std::to_string(zoom) + " threads " +
                                     std::to_string(threads));
            }
}

TEST(Warp, isTheReferenceBitForBitWhenMagnified) {
    // 64³ into 1024 x 1024: 16 image pixels per intermediate pixel along each axis.
    const LayeredVolume volume = volumeOf({64, 64, 64});
    for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}, {45.0, 45.0}}) {
        const View view = makeView(yaw, pitch, 1024, 1024);
        const ShearWarp sw(volume, testing::testTf(), view);
        const Image im = randomImage(sw.intermediateWidth(), sw.intermediateHeight(), 77);
        expectWarpsAgree(sw, view, im, 78, "magnified, yaw " + std::to_string(yaw));
    }
}

TEST(Warp, isTheReferenceBitForBitOnTinyImages) {
    // Tiny views, and tiny intermediate images under an ordinary view (the warp reads the
    // image's own size): nearly every pixel meets an edge.
    const LayeredVolume volume = volumeOf({9, 7, 5});
    for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}, {89.0, 0.0}}) {
        for (const auto& [vw, vh] : {std::pair{1, 1}, {3, 2}, {2, 3}, {5, 1}}) {
            const View view = makeView(yaw, pitch, vw, vh);
            const ShearWarp sw(volume, testing::testTf(), view);
            expectWarpsAgree(sw, view,
                             randomImage(sw.intermediateWidth(), sw.intermediateHeight(), 5), 6,
                             "view " + std::to_string(vw) + "x" + std::to_string(vh));
        }
        const View view = makeView(yaw, pitch, 23, 19);
        const ShearWarp sw(volume, testing::testTf(), view);
        for (const auto& [iw, ih] : {std::pair{1, 1}, {3, 2}, {2, 3}, {1, 4}})
            expectWarpsAgree(sw, view, randomImage(iw, ih, 9), 10,
                             "intermediate " + std::to_string(iw) + "x" + std::to_string(ih));
    }
}

TEST(Warp, readsZeroBeyondTheImageAtItsLastColumnAndRow) {
    // At yaw 0 / pitch 0 with one image pixel per voxel the map is exact: whole columns of
    // pixels land on the image's last column (u = w - 1) and on rows (v integer), where two of
    // the four pixels read lie beyond the image and must read zero. Their weight is zero, so
    // only a sign of zero shows what was read: with the last column -0 on even rows and -1 on
    // odd ones and the first column -1, zero beyond gives top = -0 + 0·(0 - -0) = +0 and then
    // +0 + 0·(-1 - +0) = +0, where reading the next row's first pixel gives -0 + 0·(-1) = -0 and
    // then -0 + 0·(-1) = -0. (Reading past the last row is past the buffer: ASan's to catch.)
    const LayeredVolume volume = volumeOf({32, 24, 16});
    const View view = makeView(0, 0, 32, 32);
    const ShearWarp sw(volume, testing::testTf(), view);
    const int w = sw.intermediateWidth(), h = sw.intermediateHeight();
    ASSERT_GT(edgePixels(sw, view, w, h), 0) << "no pixel meets the edge: the test tests nothing";
    Image im = randomImage(w, h, 3);
    for (int y = 0; y < h; ++y) {
        im.at(w - 1, y) = y % 2 == 0 ? Rgba{-0.0f, -0.0f, -0.0f, -0.0f} : Rgba{-1, -1, -1, -1};
        im.at(0, y) = {-1, -1, -1, -1};
    }
    expectWarpsAgree(sw, view, im, 4, "exact map");
    Image got;
    sw.warp(im, got);
    const ShearWarp::WarpMap m = sw.warpMap();
    int64_t positiveZeros = 0;
    for (int y = 0; y < view.height; ++y)
        for (int x = 0; x < view.width; ++x) {
            const double u = m.u0 + m.ux * x + m.uy * y, v = m.v0 + m.vx * x + m.vy * y;
            if (u == w - 1 && v >= 0 && v < h - 1 && std::floor(v) == v &&
                static_cast<int64_t>(v) % 2 == 0) {
                EXPECT_FALSE(std::signbit(got.at(x, y).a)) << x << " " << y;
                ++positiveZeros;
            }
        }
    EXPECT_GT(positiveZeros, 0);
}

} // namespace
} // namespace fovea
