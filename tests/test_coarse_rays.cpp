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
#include "raycast.h"
#include "render_test_util.h"
#include "schedule.h"
#include "store.h"
#include "test_util.h"
#include "view.h"

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <gtest/gtest.h>
#include <memory>
#include <random>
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

TEST(RayLattice, latticeHoldsItsPhasedStepsAndTheFirstAndLastColumnAndRow) {
    const RayLattice lattice{3, 5, 2};
    RayMask rays;
    setLattice(rays, 70, 37, lattice);
    int64_t count = 0;
    for (int v = 0; v < 37; ++v)
        for (int u = 0; u < 70; ++u) {
            const bool set = rays.row(v)[u >> 6] >> (u & 63) & 1;
            const bool want =
                (u % 8 == 5 || u == 0 || u == 69) && (v % 8 == 2 || v == 0 || v == 36);
            EXPECT_EQ(set, want) << u << "," << v;
            EXPECT_EQ(lattice.onColumn(u, 70) && lattice.onRow(v, 37), want) << u << "," << v;
            count += set;
        }
    EXPECT_EQ(count, 10 * 7);
    EXPECT_TRUE(rays.any);
    // Every pixel lies between two lattice columns, at most a step apart.
    for (int u = 0; u < 70; ++u) {
        int a = 0, b = 0;
        lattice.aroundColumn(u, 70, a, b);
        EXPECT_TRUE(a <= u && u <= b && lattice.onColumn(a, 70) && lattice.onColumn(b, 70)) << u;
        EXPECT_LE(b - a, 8) << u;
        EXPECT_EQ(a == b, lattice.onColumn(u, 70)) << u;
    }
    // keepLattice leaves only those of a full mask, and of a mask off the lattice nothing.
    RayMask all;
    all.reset(70, 37);
    all.add(0, 70, 0, 37);
    keepLattice(all, lattice);
    EXPECT_EQ(all.bits, rays.bits);
    RayMask off;
    off.reset(70, 37);
    off.add(6, 13, 3, 10);
    keepLattice(off, lattice);
    EXPECT_FALSE(off.any);
}

namespace {

Rgba plane(int u, int v) {
    const float x = 0.01f * static_cast<float>(u) + 0.02f * static_cast<float>(v);
    return Rgba{x, 0.5f * x, 0.25f, 0.1f + 0.5f * x};
}

} // namespace

TEST(RayLattice, fillReproducesAPlaneBetweenLatticePixelsAndLeavesThemAlone) {
    // Bilinear interpolation is exact on a function linear in u and v, on any lattice interval
    // (the first and last ones are shorter).
    for (const RayLattice lattice :
         {RayLattice{1, 1, 0}, RayLattice{2, 1, 3}, RayLattice{3, 0, 0}, RayLattice{3, 7, 4}}) {
        auto on = [&](int u, int v) { return lattice.onColumn(u, 45) && lattice.onRow(v, 29); };
        Image im(45, 29);
        for (int v = 0; v < 29; ++v)
            for (int u = 0; u < 45; ++u) im.at(u, v) = on(u, v) ? plane(u, v) : Rgba{9, 9, 9, 9};
        fillBetweenLattice(im, lattice, {0, 0, 45, 29});
        for (int v = 0; v < 29; ++v)
            for (int u = 0; u < 45; ++u) {
                const Rgba want = plane(u, v), got = im.at(u, v);
                EXPECT_NEAR(got.r, want.r, 1e-5) << lattice.shift << ": " << u << "," << v;
                EXPECT_NEAR(got.a, want.a, 1e-5) << lattice.shift << ": " << u << "," << v;
            }
        // A window rewrites only its own pixels.
        Image part(45, 29);
        for (int v = 0; v < 29; ++v)
            for (int u = 0; u < 45; ++u)
                if (on(u, v)) part.at(u, v) = plane(u, v);
        fillBetweenLattice(part, lattice, {10, 5, 20, 12});
        for (const auto& [u, v] : {std::pair{9, 5}, {20, 6}, {15, 12}, {15, 4}})
            if (!on(u, v)) {
                EXPECT_EQ(part.at(u, v), Rgba{}) << u << "," << v;
            }
        for (int v = 5; v < 12; ++v)
            for (int u = 10; u < 20; ++u) EXPECT_NEAR(part.at(u, v).a, plane(u, v).a, 1e-5);
    }
}

TEST(RayLattice, fillOfTheRaysRedoneEqualsAFillOfEverything) {
    // After a partial render only the pixels around the lattice rays it redid are filled again
    // (fillBetweenLattice's `changed`): the image must be the whole fill's of the new pixels,
    // bit for bit, on every lattice, changed rays sparse or in a block, near the borders too.
    const int w = 53, h = 31;
    for (const RayLattice lattice :
         {RayLattice{1, 1, 0}, RayLattice{2, 1, 3}, RayLattice{3, 5, 2}, RayLattice{4, 0, 9}}) {
        Image before(w, h);
        for (int v = 0; v < h; ++v)
            for (int u = 0; u < w; ++u)
                if (lattice.onColumn(u, w) && lattice.onRow(v, h)) before.at(u, v) = plane(u, v);
        fillBetweenLattice(before, lattice, {0, 0, w, h});
        for (const int pattern : {0, 1, 2}) {
            Image after = before;
            RayMask changed;
            changed.reset(w, h);
            for (int v = 0; v < h; ++v)
                for (int u = 0; u < w; ++u) {
                    if (!lattice.onColumn(u, w) || !lattice.onRow(v, h)) continue;
                    const bool redo = pattern == 0   ? (u * 7 + v * 3) % 11 == 0
                                      : pattern == 1 ? u >= 20 && u < 34 && v < 12
                                                     : u == 0 || v == h - 1;
                    if (!redo) continue;
                    after.at(u, v) = Rgba{0.3f, 0.1f * static_cast<float>(u % 5), 0.7f, 0.9f};
                    changed.add(u, u + 1, v, v + 1);
                }
            Image whole = after;
            fillBetweenLattice(whole, lattice, {0, 0, w, h});
            fillBetweenLattice(after, lattice, {0, 0, w, h}, &changed);
            for (int v = 0; v < h; ++v)
                for (int u = 0; u < w; ++u)
                    ASSERT_EQ(after.at(u, v), whole.at(u, v))
                        << "shift " << lattice.shift << " pattern " << pattern << " at " << u << ","
                        << v;
        }
    }
}

TEST(RayLattice, pixelsAroundRaysAreThoseWithinReachOfOne) {
    // The pixels a partial update recomposes: every pixel within `reach` of a ray redone along
    // u and along v, none outside the image (widths at and off a word's end).
    for (const int w : {70, 128, 129}) {
        const int h = 37;
        RayMask rays;
        rays.reset(w, h);
        for (int v = 0; v < h; ++v)
            for (int u = 0; u < w; ++u)
                if ((u * 13 + v * 7) % 97 == 0 || (v == 20 && u >= 60))
                    rays.add(u, u + 1, v, v + 1);
        auto in = [](const RayMask& m, int u, int v) { return (m.row(v)[u >> 6] >> (u & 63)) & 1; };
        for (const int reach : {0, 1, 3, 15, 40}) {
            RayMask pixels;
            pixels.reset(w, h);
            addAroundRays(rays, reach, pixels);
            for (int v = 0; v < h; ++v) {
                for (int u = 0; u < w; ++u) {
                    bool near = false;
                    for (int dv = -reach; dv <= reach && !near; ++dv)
                        for (int du = -reach; du <= reach && !near; ++du) {
                            const int x = u + du, y = v + dv;
                            near = x >= 0 && y >= 0 && x < w && y < h && in(rays, x, y);
                        }
                    if (reach <= 15) {
                        ASSERT_EQ(in(pixels, u, v) != 0, near)
                            << "w " << w << " reach " << reach << " at " << u << "," << v;
                    } else if (near) {
                        ASSERT_TRUE(in(pixels, u, v))
                            << "reach " << reach << " at " << u << "," << v;
                    }
                }
                for (int u = w; u < pixels.words * 64; ++u) ASSERT_FALSE(in(pixels, u, v)) << u;
            }
        }
    }
}

TEST(RayLattice, fillDoesNotMixRaysThatGoDifferentWays) {
    // Left of column 20 the rays go around the inner box, right of it through it, and the rows
    // below 5 miss the part: a pixel takes only lattice pixels whose rays go its way, and is
    // transparent where its ray misses the part.
    const RayLattice lattice{2, 0, 0};
    const int w = 41, h = 23;
    Image im(w, h);
    std::vector<uint8_t> paths(static_cast<size_t>(w) * h);
    const Rgba around{0.2f, 0.2f, 0.2f, 0.2f}, through{0.6f, 0.1f, 0.1f, 0.7f};
    for (int v = 0; v < h; ++v)
        for (int u = 0; u < w; ++u) {
            const RayPath path = v < 5    ? RayPath::Misses
                                 : u < 21 ? RayPath::Around
                                          : RayPath::Through;
            paths[static_cast<size_t>(v) * w + u] = static_cast<uint8_t>(path);
            if (lattice.onColumn(u, w) && lattice.onRow(v, h))
                im.at(u, v) = path == RayPath::Misses   ? Rgba{}
                              : path == RayPath::Around ? around
                                                        : through;
        }
    fillBetweenLattice(im, lattice, {0, 0, w, h});
    const std::vector<int32_t> across = pixelsAcrossPaths(lattice, w, h, paths);
    // Only along the borders: the rows of the lattice step around row 5 and column 21.
    EXPECT_LT(across.size(), static_cast<size_t>(4 * (w + h)));
    refillAcrossPaths(im, {0, 0, w, h}, acrossWeights(lattice, w, h, paths, across));
    for (int v = 0; v < h; ++v)
        for (int u = 0; u < w; ++u) {
            const Rgba want = v < 5 ? Rgba{} : u < 21 ? around : through;
            EXPECT_NEAR(im.at(u, v).a, want.a, 1e-6) << u << "," << v;
            EXPECT_NEAR(im.at(u, v).r, want.r, 1e-6) << u << "," << v;
        }
}

TEST(RayLattice, pixelsAcrossPathsAreThoseWithALatticeNeighbourGoingAnotherWay) {
    // Against the definition, pixel by pixel, on discs and a stripe (odd sizes, every phase).
    const int w = 53, h = 41;
    std::vector<uint8_t> paths(static_cast<size_t>(w) * h);
    for (int v = 0; v < h; ++v)
        for (int u = 0; u < w; ++u) {
            const int du = u - 25, dv = v - 19;
            const int r2 = du * du + dv * dv;
            paths[static_cast<size_t>(v) * w + u] =
                static_cast<uint8_t>(r2 < 60                             ? RayPath::Through
                                     : r2 < 300 || (u > 47 && v % 7 < 3) ? RayPath::Around
                                                                         : RayPath::Misses);
        }
    for (const RayLattice lattice :
         {RayLattice{1, 1, 0}, RayLattice{2, 3, 2}, RayLattice{3, 5, 1}}) {
        std::vector<int32_t> want;
        for (int v = 0; v < h; ++v)
            for (int u = 0; u < w; ++u) {
                if (lattice.onColumn(u, w) && lattice.onRow(v, h)) continue;
                int a = 0, b = 0, c = 0, d = 0;
                lattice.aroundColumn(u, w, a, b);
                lattice.aroundRow(v, h, c, d);
                const uint8_t mine = paths[static_cast<size_t>(v) * w + u];
                bool differs = false;
                for (const int x : {a, b})
                    for (const int y : {c, d})
                        differs |= paths[static_cast<size_t>(y) * w + x] != mine;
                if (differs) want.push_back(v * w + u);
            }
        std::vector<int32_t> got = pixelsAcrossPaths(lattice, w, h, paths);
        std::sort(got.begin(), got.end());
        EXPECT_EQ(got, want) << lattice.shift;
        EXPECT_GT(want.size(), 20u);
    }
}

TEST(RayLattice, aLatticeRayIsTheRayOfAFullRenderBitForBit) {
    // renderShell over a lattice (rays of a mask, rows visited rowStep apart from the phase, and
    // the first and last rows) gives every ray it casts the pixels of the render of every ray:
    // shaded and not, with an inner box, at an axis view and obliquely.
    auto p = prepare(fovea::testing::seededVolume({50, 44, 38}, VoxelType::U8, 5));
    const Store store = Store::open(p->path);
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    for (int64_t i = 0; i < store.layout().nodeCount(); ++i) {
        const NodeKey k = store.layout().keyOf(i);
        if (store.layout().touchesVolume(k) && k.level < 1)
            cache.insertFromStore(store, k, &volume);
    }
    int64_t compared = 0;
    for (const bool shading : {false, true})
        for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}, {120.0, -35.0}}) {
            TransferFunction tf = testTf();
            tf.shading = shading;
            const ShearWarp sw(volume, tf, makeView(yaw, pitch, 72, 72));
            const Box outer = sw.samplesOf(Box{{0, 0, 0}, {50, 44, 38}}, false);
            const Box inner = sw.samplesOf(Box{{16, 16, 16}, {16, 16, 16}}, true);
            Image allFront, allBack;
            sw.renderShell(outer, &inner, allFront, allBack);
            for (const RayLattice lattice :
                 {RayLattice{1, 1, 0}, RayLattice{2, 3, 1}, RayLattice{3, 0, 5}}) {
                RayMask rays;
                setLattice(rays, sw.intermediateWidth(), sw.intermediateHeight(), lattice);
                PartRender part;
                part.rays = &rays;
                part.rowStep = 1 << lattice.shift;
                part.rowPhase = lattice.phaseV;
                Image front, back;
                const RenderStats stats = sw.renderShell(outer, &inner, front, back, part);
                EXPECT_GT(stats.rays, 0);
                for (int v = 0; v < sw.intermediateHeight(); ++v)
                    for (int u = 0; u < sw.intermediateWidth(); ++u) {
                        if (!(rays.row(v)[u >> 6] >> (u & 63) & 1)) continue;
                        ++compared;
                        EXPECT_EQ(front.at(u, v), allFront.at(u, v)) << yaw << " " << u << "," << v;
                        EXPECT_EQ(back.at(u, v), allBack.at(u, v)) << yaw << " " << u << "," << v;
                    }
            }
        }
    EXPECT_GT(compared, 1000);
}

namespace {

struct Case {
    Scheme scheme;
    double yaw, pitch;
    bool terminate;
};

class CoarseRaysInvariant : public ::testing::TestWithParam<Case> {};

} // namespace

TEST_P(CoarseRaysInvariant, everyUpdateEqualsAFreshRenderOfTheSameHeldVolume) {
    // What an update skips (rays not on a part's lattice, parts whose data did not change,
    // pixels filled from unchanged lattice rays) must not have changed: after every iteration
    // the image equals a fresh renderer's first image of the same held volume.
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

TEST(CoarseRays, onTheMriHeadLayerRaysLieAboutAsCloseToTheTruthAsFullRays) {
    // The thesis setting (ch2, fovea (100,105,75) size 50), region-based to the end, 128²:
    // against the ray-cast truth, the layer-ray image is within 2 dB of the full-ray one over
    // the whole image and within 1.5 dB in the fovea window; under the surface preset within
    // 0.5 dB (docs/rendering.md: it is about as close there, or closer).
    const auto path = fovea::testing::mriPath("ch2.nii.gz");
    if (!path) GTEST_SKIP() << "ch2.nii.gz (mricron-data) not installed";
    const auto head = fovea::testing::readMri(*path);
    ASSERT_TRUE(head);
    auto p = prepare(*head);
    const Store store = Store::open(p->path);
    const FoveaRequest fovea{{100, 105, 75}, 50};
    const Schedule schedule = makeSchedule(store.layout(), fovea, Scheme::RegionBased);
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    for (const auto& keys : schedule.iterations)
        for (const NodeKey& key : keys) cache.insertFromStore(store, key, &volume);
    for (const char* preset : {"mri-skin", "mri-grey"})
        for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}}) {
            const TransferFunction tf = transferFunctionPreset(preset);
            const View view = makeView(yaw, pitch, 128, 128);
            const Image truth = raycast(*head, tf, view, {});
            const PixelWindow window =
                projectBox(makeCamera(view, store.layout().dims(), store.header().spacing),
                           shellBoxes(store.layout(), fovea).back());
            ASSERT_FALSE(window.empty());
            double db[2][2];
            for (const bool layer : {false, true}) {
                RenderOptions options;
                options.coarseRays = layer;
                ProgressiveRenderer renderer(tf, view, options);
                renderer.setFovea(store.layout(), fovea);
                const Image& image = renderer.update(volume);
                db[layer][0] = psnr(image, truth);
                db[layer][1] = psnr(image, truth, window);
            }
            const std::string what = std::string(preset) + " " + std::to_string(yaw);
            const bool surface = std::string(preset) == "mri-skin";
            EXPECT_GT(db[1][0], db[0][0] - (surface ? 0.5 : 2.0)) << what;
            EXPECT_GT(db[1][1], db[0][1] - (surface ? 0.5 : 1.5)) << what;
            EXPECT_GT(db[1][1], 20.0) << what;
            std::printf("%s: full rays %.2f / %.2f dB, layer rays %.2f / %.2f dB (whole / fovea)\n",
                        what.c_str(), db[0][0], db[0][1], db[1][0], db[1][1]);
        }
}

TEST(CoarseRays, threadsChangeNoBitOfAnyIteration) {
    // The lattice's rows, the fill's bands and the rest are split by rows or items, never by
    // which thread takes them: 2 and 3 threads give one thread's bits, shaded and not.
    auto p = prepare(fovea::testing::seededVolume({70, 60, 50}, VoxelType::U8, 7));
    const Store store = Store::open(p->path);
    const FoveaRequest fovea{{30, 25, 20}, 12};
    int compared = 0;
    for (Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine})
        for (const bool shading : {false, true}) {
            TransferFunction tf = testTf();
            tf.shading = shading;
            const View view = makeView(30, 20, 96, 80);
            std::vector<LayeredVolume> volumes;
            std::vector<std::unique_ptr<NodeCache>> caches;
            std::vector<std::unique_ptr<ProgressiveRenderer>> renderers;
            for (int t = 1; t <= 3; ++t) {
                RenderOptions options = coarse(RenderOptions{});
                options.threads = t;
                volumes.push_back(makeLayeredVolume(store));
                caches.push_back(std::make_unique<NodeCache>(store));
                renderers.push_back(std::make_unique<ProgressiveRenderer>(tf, view, options));
                renderers.back()->setFovea(store.layout(), fovea);
            }
            for (const auto& keys : makeSchedule(store.layout(), fovea, scheme).iterations) {
                for (size_t r = 0; r < renderers.size(); ++r) {
                    for (const NodeKey& key : keys)
                        caches[r]->insertFromStore(store, key, &volumes[r]);
                    renderers[r]->update(volumes[r]);
                }
                for (size_t r = 1; r < renderers.size(); ++r) {
                    EXPECT_TRUE(sameBits(renderers[0]->image(), renderers[r]->image()))
                        << schemeName(scheme) << (shading ? " shaded" : "") << ", threads "
                        << r + 1;
                    EXPECT_EQ(renderers[0]->lastUpdate().render.rays,
                              renderers[r]->lastUpdate().render.rays);
                    ++compared;
                }
            }
        }
    EXPECT_GT(compared, 10);
}

TEST(RayLattice, markSamplesInMarksExactlyTheRaysWithASampleInTheBoxAndRaysMeetingBoundsThem) {
    // Paths come from ShearWarp::markSamplesIn: against the renderer itself, whose pixel is
    // non-zero exactly where its ray has a sample in the box (every voxel opaque, no
    // termination). The box's sheared outline, not its bounding rectangle (which once put a
    // dark seam along the fovea's shell at an oblique view).
    Volume volume = fovea::testing::seededVolume({40, 36, 30}, VoxelType::U8, 3);
    for (auto& v : volume.voxels) v = 200;
    volume.voxels[0] = 0;
    const LayeredVolume held = LayeredVolume::fromVolume(volume, Layout(volume.info.dims, {}));
    int64_t marked = 0;
    for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}, {120.0, -35.0}}) {
        const ShearWarp sw(held, testTf(), makeView(yaw, pitch, 64, 64), exact());
        const Box box = sw.samplesOf(Box{{5, 7, 3}, {20, 15, 12}}, false);
        RayMask rays;
        rays.reset(sw.intermediateWidth(), sw.intermediateHeight());
        sw.markSamplesIn(box, rays);
        Image front, back;
        sw.renderShell(box, nullptr, front, back);
        // raysMeeting (where the parts inside a progressive render read what this one lets
        // through) is the bounding window of those rays.
        const PixelWindow window = sw.raysMeeting(box);
        PixelWindow bound{sw.intermediateWidth(), sw.intermediateHeight(), 0, 0};
        for (int v = 0; v < sw.intermediateHeight(); ++v)
            for (int u = 0; u < sw.intermediateWidth(); ++u) {
                const bool set = rays.row(v)[u >> 6] >> (u & 63) & 1;
                EXPECT_EQ(set, front.at(u, v).a > 0) << yaw << ": " << u << "," << v;
                marked += set;
                if (set)
                    bound = {std::min(bound.x0, u), std::min(bound.y0, v),
                             std::max(bound.x1, u + 1), std::max(bound.y1, v + 1)};
            }
        EXPECT_EQ(window.x0, bound.x0) << yaw;
        EXPECT_EQ(window.y0, bound.y0) << yaw;
        EXPECT_EQ(window.x1, bound.x1) << yaw;
        EXPECT_EQ(window.y1, bound.y1) << yaw;
    }
    EXPECT_GT(marked, 500);
}

TEST(RayLattice, markReadsOfManyBoxesMarksWhatMarkingEachBoxDoes) {
    // A progressive update marks a part's rays for all its changed boxes in one pass, each ray
    // tested once against the earliest first slice of the boxes it can read; against marking
    // box by box, with overlapping boxes at many depths and rays stopped all along.
    Volume volume = fovea::testing::seededVolume({40, 36, 30}, VoxelType::U8, 3);
    const LayeredVolume held = LayeredVolume::fromVolume(volume, Layout(volume.info.dims, {}));
    std::mt19937 random(7);
    int64_t marked = 0, unmarked = 0;
    for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}, {120.0, -35.0}}) {
        const ShearWarp sw(held, testTf(), makeView(yaw, pitch, 64, 64), exact());
        const int w = sw.intermediateWidth(), h = sw.intermediateHeight();
        std::vector<int32_t> stops(static_cast<size_t>(w) * h);
        for (int32_t& s : stops) {
            const int r = static_cast<int>(random() % 40);
            s = r < 4 ? kStopsNever : r < 6 ? -1 : r - 6;
        }
        for (int trial = 0; trial < 20; ++trial) {
            std::vector<Box> boxes;
            const int n = 1 + static_cast<int>(random() % 12);
            for (int b = 0; b < n; ++b) {
                Box box;
                for (int a = 0; a < 3; ++a) {
                    box.origin[a] = static_cast<int64_t>(random() % 44) - 2;
                    box.size[a] = static_cast<int64_t>(random() % 16);
                }
                boxes.push_back(box);
            }
            for (const std::vector<int32_t>* s : {&stops, static_cast<decltype(&stops)>(nullptr)}) {
                RayMask each, all, shared;
                each.reset(w, h);
                all.reset(w, h);
                shared.reset(w, h);
                bool eachMarked = false;
                for (const Box& box : boxes) eachMarked |= sw.markReads(box, each, s);
                EXPECT_EQ(sw.markReads(boxes, all, s), eachMarked);
                EXPECT_EQ(all.any, each.any);
                EXPECT_TRUE(all.bits == each.bits) << yaw << " trial " << trial;
                // Two threads' shares of the rows mark the same rays together.
                bool sharedMarked = false;
                for (int t = 0; t < 2; ++t) sharedMarked |= sw.markReads(boxes, shared, s, {t, 2});
                EXPECT_EQ(sharedMarked, eachMarked);
                EXPECT_TRUE(shared.bits == each.bits) << yaw << " trial " << trial;
                for (const uint64_t word : each.bits) marked += __builtin_popcountll(word);
                unmarked += static_cast<int64_t>(each.bits.size()) * 64;
            }
        }
    }
    EXPECT_GT(marked, 10000);
    EXPECT_GT(unmarked, 2 * marked);
}
