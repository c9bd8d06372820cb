// The shear-warp's 2D warp (ShearWarp::warp) against a plain reference (warp_reference.h: the
// warp as it was before its rows were split into runs), so that every float of every pixel must
// stay the same, for every view, window and image size.
#include "layered_volume.h"
#include "render_test_util.h"
#include "shear_warp.h"
#include "test_util.h"
#include "warp_reference.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <gtest/gtest.h>
#include <random>
#include <string>
#include <vector>

namespace fovea {
namespace {

using testing::makeView;
using testing::referenceWarp;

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
    // Every other image: the edge pattern of readsZeroBeyondTheImageAtItsLastColumnAndRow, so
    // that the views whose map is exact check the edge rule too.
    if (seed % 2 == 0 && w > 1)
        for (int y = 0; y < h; ++y) {
            im.at(w - 1, y) = y % 2 == 0 ? Rgba{-0.0f, -0.0f, -0.0f, -0.0f} : Rgba{-1, -1, -1, -1};
            im.at(0, y) = {-1, -1, -1, -1};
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

TEST(Warp, isTheReferenceBitForBitOnRandomAndAxisViews) {
    // Seeded random views, sizes and zooms, and the axis views (where a coefficient of the map
    // is exactly zero, so u or v is constant along a row, and the map is often exact).
    std::mt19937 rng(2024);
    std::uniform_real_distribution<double> yaw(-180, 180), pitch(-90, 90), zoom(0.3, 4);
    std::uniform_int_distribution<int> side(1, 48), dim(1, 24);
    struct Case {
        double yaw, pitch, zoom;
        int width, height;
        Dims dims;
    };
    std::vector<Case> cases;
    for (const double y : {0.0, 90.0, 180.0, -90.0, 270.0})
        for (const double p : {0.0, 90.0, -90.0, 45.0})
            cases.push_back({y, p, 1, 31, 26, {12, 10, 8}});
    for (int i = 0; i < 150; ++i)
        cases.push_back({yaw(rng),
                         pitch(rng),
                         zoom(rng),
                         side(rng),
                         side(rng),
                         {dim(rng), dim(rng), dim(rng)}});
    uint32_t seed = 100;
    for (const Case& c : cases) {
        View view = makeView(c.yaw, c.pitch, c.width, c.height);
        view.zoom = c.zoom;
        const LayeredVolume volume = volumeOf(c.dims);
        const ShearWarp sw(volume, testing::testTf(), view);
        seed += 3;
        const Image im = randomImage(sw.intermediateWidth(), sw.intermediateHeight(), seed);
        expectWarpsAgree(sw, view, im, seed,
                         "yaw " + std::to_string(c.yaw) + " pitch " + std::to_string(c.pitch) +
                             " zoom " + std::to_string(c.zoom) + " view " +
                             std::to_string(c.width) + "x" + std::to_string(c.height));
        if (::testing::Test::HasFatalFailure()) return;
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
