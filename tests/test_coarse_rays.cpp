// Rays at each region's own resolution (RenderOptions::coarseRays, ray_lattice.h): the lattice
// helpers, and the progressive renderer's guarantees with them: every update equals a fresh
// render of the same held volume, lattice pixels are the full-resolution rays' exactly, and a
// volume held at full resolution renders as with one ray per pixel.
#include "layered_volume.h"
#include "metrics.h"
#include "node_cache.h"
#include "prep.h"
#include "progressive.h"
#include "ray_lattice.h"
#include "render_test_util.h"
#include "schedule.h"
#include "store.h"
#include "test_util.h"

#include <cstring>
#include <gtest/gtest.h>
#include <memory>
#include <string>

using namespace fovea;
using fovea::testing::exact;
using fovea::testing::makeView;
using fovea::testing::TempDir;
using fovea::testing::testTf;

namespace {

struct Prepared {
    TempDir dir;
    std::string path;
};

std::unique_ptr<Prepared> prepare(Volume volume, LayoutParams layout = {}) {
    auto p = std::make_unique<Prepared>();
    p->path = p->dir.file("v.fvs");
    MemorySource source(std::move(volume));
    PrepOptions options;
    options.layout = layout;
    prepareStore(source, p->path, options);
    return p;
}

RenderOptions coarse(RenderOptions o = exact()) {
    o.coarseRays = true;
    return o;
}

bool sameBits(const Image& a, const Image& b) {
    return a.width() == b.width() && a.height() == b.height() &&
           std::memcmp(a.pixels().data(), b.pixels().data(), a.pixels().size_bytes()) == 0;
}

} // namespace

TEST(RayLattice, latticeHoldsEveryStepAndTheLastColumnAndRow) {
    RayMask rays;
    setLattice(rays, 70, 37, 3);
    int64_t count = 0;
    for (int v = 0; v < 37; ++v)
        for (int u = 0; u < 70; ++u) {
            const bool set = rays.row(v)[u >> 6] >> (u & 63) & 1;
            EXPECT_EQ(set, (u % 8 == 0 || u == 69) && (v % 8 == 0 || v == 36)) << u << "," << v;
            count += set;
        }
    EXPECT_EQ(count, 10 * 6);
    EXPECT_TRUE(rays.any);
    // keepLattice leaves only those of a full mask, and of a mask off the lattice nothing.
    RayMask all;
    all.reset(70, 37);
    all.add(0, 70, 0, 37);
    keepLattice(all, 3);
    EXPECT_EQ(all.bits, rays.bits);
    RayMask off;
    off.reset(70, 37);
    off.add(1, 8, 1, 8);
    keepLattice(off, 3);
    EXPECT_FALSE(off.any);
}

TEST(RayLattice, fillReproducesAPlaneBetweenLatticePixelsAndLeavesThemAlone) {
    // Bilinear interpolation is exact on a function linear in u and v, on any lattice interval
    // (the last ones are shorter on odd sizes).
    for (const int shift : {1, 2, 3}) {
        Image im(45, 29);
        auto plane = [](int u, int v) {
            const float x = 0.01f * static_cast<float>(u) + 0.02f * static_cast<float>(v);
            return Rgba{x, 0.5f * x, 0.25f, 0.1f + 0.5f * x};
        };
        for (int v = 0; v < 29; ++v)
            for (int u = 0; u < 45; ++u)
                im.at(u, v) = onLattice(u, 45, shift) && onLattice(v, 29, shift) ? plane(u, v)
                                                                                 : Rgba{9, 9, 9, 9};
        fillBetweenLattice(im, shift, {0, 0, 45, 29});
        for (int v = 0; v < 29; ++v)
            for (int u = 0; u < 45; ++u) {
                const Rgba want = plane(u, v), got = im.at(u, v);
                EXPECT_NEAR(got.r, want.r, 1e-5) << shift << ": " << u << "," << v;
                EXPECT_NEAR(got.a, want.a, 1e-5) << shift << ": " << u << "," << v;
            }
        // A window rewrites only its own pixels.
        Image part(45, 29);
        for (int v = 0; v < 29; v += 1 << shift)
            for (int u = 0; u < 45; u += 1 << shift) part.at(u, v) = plane(u, v);
        fillBetweenLattice(part, shift, {10, 5, 20, 12});
        EXPECT_EQ(part.at(9, 5), Rgba{});
        EXPECT_EQ(part.at(21, 7), Rgba{});
        if (!onLattice(11, 45, shift) || !onLattice(6, 29, shift)) {
            EXPECT_NE(part.at(11, 6), Rgba{});
        }
    }
}

namespace {

struct Case {
    Scheme scheme;
    double yaw, pitch;
    bool terminate;
};

class CoarseRaysInvariant : public ::testing::TestWithParam<Case> {};

} // namespace

TEST_P(CoarseRaysInvariant, everyUpdateEqualsAFreshRenderAndLatticePixelsAreExact) {
    // What an update skips (rays not on a part's lattice, parts whose data did not change,
    // pixels filled from unchanged lattice rays) must not have changed: after every iteration
    // the image equals a fresh renderer's first image of the same held volume. And a lattice ray
    // is an ordinary ray: where every part has one, the composed pixel is the one of a render
    // with a ray per pixel, bit for bit.
    const Case c = GetParam();
    auto p = prepare(fovea::testing::seededVolume({70, 60, 50}, VoxelType::U8, 7));
    const Store store = Store::open(p->path);
    ASSERT_EQ(store.layout().maxLayer(), 3);
    const FoveaRequest fovea{{30, 25, 20}, 12};
    const View view = makeView(c.yaw, c.pitch, 96, 96);
    RenderOptions base = exact();
    if (c.terminate) base.terminationTransmittance = 1.0 / 64;
    NodeCache cacheA(store), cacheB(store);
    LayeredVolume coarseVolume = makeLayeredVolume(store), fullVolume = makeLayeredVolume(store);
    ProgressiveRenderer coarseRenderer(testTf(), view, coarse(base));
    ProgressiveRenderer fullRenderer(testTf(), view, base);
    coarseRenderer.setFovea(store.layout(), fovea);
    fullRenderer.setFovea(store.layout(), fovea);
    int iteration = 0, coarseUpdates = 0;
    for (const auto& keys : makeSchedule(store.layout(), fovea, c.scheme).iterations) {
        ++iteration;
        for (const NodeKey& key : keys) {
            cacheA.insertFromStore(store, key, &coarseVolume);
            cacheB.insertFromStore(store, key, &fullVolume);
        }
        const Image& image = coarseRenderer.update(coarseVolume);
        fullRenderer.update(fullVolume);
        ProgressiveRenderer fresh(testTf(), view, coarse(base));
        fresh.setFovea(store.layout(), fovea);
        const Image& once = fresh.update(coarseVolume);
        // With termination each is within the threshold of the exact image of its rays; the
        // parts' casts differ in order, so the two may differ by both.
        EXPECT_LE(maxChannelDifference(image, once), c.terminate ? 2.0 / 64 : 1e-5)
            << "iteration " << iteration;
        // Lattice pixels of the coarsest part (on every part's lattice): rays per pixel.
        const Image& a = coarseRenderer.intermediate();
        const Image& b = fullRenderer.intermediate();
        ASSERT_EQ(a.width(), b.width());
        ASSERT_EQ(a.height(), b.height());
        const int step = 1 << store.layout().maxLayer();
        int64_t compared = 0, differing = 0;
        for (int v = 0; v < a.height(); ++v)
            for (int u = 0; u < a.width(); ++u) {
                if (!onLattice(u, a.width(), store.layout().maxLayer()) ||
                    !onLattice(v, a.height(), store.layout().maxLayer()))
                    continue;
                ++compared;
                differing += !(a.at(u, v) == b.at(u, v));
            }
        EXPECT_GT(compared, (a.width() / step) * (a.height() / step));
        EXPECT_EQ(differing, 0) << "iteration " << iteration;
        EXPECT_LE(coarseRenderer.lastUpdate().render.rays, fullRenderer.lastUpdate().render.rays);
        if (iteration > 1 &&
            coarseRenderer.lastUpdate().render.rays < fullRenderer.lastUpdate().render.rays)
            ++coarseUpdates;
    }
    // Not trivially so: updates after the first (partial ones) cast fewer rays too.
    EXPECT_GT(coarseUpdates, 0);
}

INSTANTIATE_TEST_SUITE_P(SchemesAndViews, CoarseRaysInvariant,
                         ::testing::Values(Case{Scheme::RegionBased, 0, 0, false},
                                           Case{Scheme::RegionBased, 30, 20, false},
                                           Case{Scheme::CoarseToFine, 0, 0, false},
                                           Case{Scheme::CoarseToFine, 30, 20, true},
                                           Case{Scheme::FovealPriority, 30, 20, false},
                                           Case{Scheme::FoveaFirst, 110, 15, true}));

TEST(CoarseRays, aVolumeHeldAtFullResolutionRendersAsWithARayPerPixel) {
    // Every node of the store: every part is at full resolution, so it casts every ray.
    auto p = prepare(fovea::testing::seededVolume({45, 38, 33}, VoxelType::U16, 3));
    const Store store = Store::open(p->path);
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    for (int64_t i = 0; i < store.layout().nodeCount(); ++i) {
        const NodeKey k = store.layout().keyOf(i);
        if (store.layout().touchesVolume(k)) cache.insertFromStore(store, k, &volume);
    }
    const FoveaRequest fovea{{20, 20, 15}, 10};
    const View view = makeView(30, 20, 80, 80);
    ProgressiveRenderer a(testTf(), view, coarse()), b(testTf(), view, exact());
    a.setFovea(store.layout(), fovea);
    b.setFovea(store.layout(), fovea);
    EXPECT_TRUE(sameBits(a.update(volume), b.update(volume)));
    EXPECT_EQ(a.lastUpdate().render.rays, b.lastUpdate().render.rays);
}

TEST(CoarseRays, aCoarseVolumeCastsARayPerCoarseVoxel) {
    // Coarse-to-fine's first iteration holds layer 1 everywhere (shift L - 1): about one ray in
    // 4^(L-1) along each axis, and no fewer than one per lattice point the volume covers.
    auto p = prepare(fovea::testing::seededVolume({70, 60, 50}, VoxelType::U8, 7));
    const Store store = Store::open(p->path);
    const int L = store.layout().maxLayer();
    const FoveaRequest fovea{{30, 25, 20}, 12};
    const Schedule schedule = makeSchedule(store.layout(), fovea, Scheme::CoarseToFine);
    const View view = makeView(30, 20, 96, 96);
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    for (const NodeKey& key : schedule.iterations.front())
        cache.insertFromStore(store, key, &volume);
    ProgressiveRenderer a(testTf(), view, coarse()), b(testTf(), view, exact());
    a.setFovea(store.layout(), fovea);
    b.setFovea(store.layout(), fovea);
    a.update(volume);
    b.update(volume);
    const int64_t full = b.lastUpdate().render.rays, some = a.lastUpdate().render.rays;
    const int64_t perAxis = int64_t{1} << (L - 1);
    EXPECT_GT(full, 1000);
    EXPECT_LT(some, 2 * full / (perAxis * perAxis));
    EXPECT_GT(some, full / (2 * perAxis * perAxis) / 2);
}
