// Shear-warp, the layered volume and progressive rendering: the invariants that tie the
// multi-resolution renders to renders of the held volume at full resolution.
#include "layered_volume.h"
#include "metrics.h"
#include "node_cache.h"
#include "phantoms.h"
#include "prep.h"
#include "progressive.h"
#include "raycast.h"
#include "render_test_util.h"
#include "schedule.h"
#include "shear_warp.h"
#include "store.h"
#include "test_util.h"

#include <cmath>
#include <cstring>
#include <functional>
#include <gtest/gtest.h>
#include <memory>
#include <string>
#include <vector>

using namespace fovea;
using fovea::testing::exact;
using fovea::testing::makeView;
using fovea::testing::TempDir;
using fovea::testing::testTf;

namespace {

struct Prepared {
    TempDir dir;
    std::string path;
    Volume volume;
};

std::unique_ptr<Prepared> prepare(Volume volume, Transform transform = Transform::Lifting,
                                  LayoutParams layout = {}) {
    auto p = std::make_unique<Prepared>();
    p->path = p->dir.file("v.fvs");
    p->volume = volume;
    MemorySource source(std::move(volume));
    PrepOptions options;
    options.transform = transform;
    options.layout = layout;
    prepareStore(source, p->path, options);
    return p;
}

// The node cache fed a schedule iteration by iteration, the progressive renderer updated after
// each (then `check` called); returns the last image and leaves the held volume in `volume`.
Image renderProgressively(
    const Store& store, const Schedule& schedule, const FoveaRequest& fovea, const View& view,
    LayeredVolume& volume,
    const std::function<void(const ProgressiveRenderer&)>& check = [](const auto&) {},
    const TransferFunction& tf = testTf()) {
    NodeCache cache(store);
    ProgressiveRenderer renderer(tf, view, exact());
    renderer.setFovea(store.layout(), fovea);
    for (const auto& iteration : schedule.iterations) {
        for (const NodeKey& key : iteration) cache.insertFromStore(store, key, &volume);
        renderer.update(volume);
        check(renderer);
    }
    return renderer.image();
}

Image renderHeld(const LayeredVolume& volume, const View& view,
                 const TransferFunction& tf = testTf()) {
    return renderShearWarp(volume.expandedToFullResolution(), tf, view, exact());
}

struct Case {
    Scheme scheme;
    double yaw, pitch;
};

class ProgressiveInvariant : public ::testing::TestWithParam<Case> {};

} // namespace

TEST_P(ProgressiveInvariant, lastImageEqualsOneShotRenderOfHeldVolume) {
    const Case c = GetParam();
    auto p = prepare(fovea::testing::seededVolume({70, 60, 50}, VoxelType::U8, 7));
    const Store store = Store::open(p->path);
    ASSERT_EQ(store.layout().maxLayer(), 3);
    const FoveaRequest fovea{{30, 25, 20}, 12};
    const Schedule schedule = makeSchedule(store.layout(), fovea, c.scheme);
    LayeredVolume volume = makeLayeredVolume(store);
    const View view = makeView(c.yaw, c.pitch, 96, 96);
    int iteration = 0;
    const Image last = renderProgressively(
        store, schedule, fovea, view, volume, [&](const ProgressiveRenderer& r) {
            // Every iteration, not only the last: what an update skips must not have changed.
            ++iteration;
            EXPECT_LE(maxChannelDifference(r.image(), renderHeld(volume, view)), 1e-5)
                << "iteration " << iteration;
        });
    EXPECT_EQ(iteration, static_cast<int>(schedule.iterations.size()));
    // Not trivially equal: the foveated volume differs from the original away from the fovea
    // and the image is not empty.
    const Volume held = volume.holdAtFullResolution();
    EXPECT_NE(held.voxels, p->volume.voxels);
    EXPECT_EQ(held.at(30, 25, 20), p->volume.at(30, 25, 20));
    double alpha = 0;
    for (const Rgba& px : last.pixels()) alpha += px.a;
    EXPECT_GT(alpha, 100.0);
}

INSTANTIATE_TEST_SUITE_P(
    SchemesAndViews, ProgressiveInvariant,
    // Views along z, and along x (yaw 120 / pitch -35) and y (0 / 80), whose slices, shears
    // and masks are laid out otherwise. (This volume is too small for an update to go through
    // the kept brick masks: Bricks.progressiveImagesAlongEachPrincipalAxis... checks those.)
    ::testing::Values(Case{Scheme::RegionBased, 0, 0}, Case{Scheme::RegionBased, 30, 20},
                      Case{Scheme::RegionBased, 120, -35}, Case{Scheme::RegionBased, 0, 80},
                      Case{Scheme::CoarseToFine, 0, 0}, Case{Scheme::CoarseToFine, 30, 20},
                      Case{Scheme::CoarseToFine, 120, -35}, Case{Scheme::CoarseToFine, 0, 80}));

namespace {

// Checkered 4³ cubes of 0 and 255, 120x110x100, in a store with small blocks (k = 4): coarse
// shells (averages of the cubes) are denser than the refined ones that replace them, so rays
// hidden early are uncovered, and rays do stop early.
auto prepareCheckeredCubes() {
    Volume cubes = fovea::testing::seededVolume({120, 110, 100}, VoxelType::U8, 7);
    size_t at = 0;
    for (int64_t z = 0; z < 100; ++z)
        for (int64_t y = 0; y < 110; ++y)
            for (int64_t x = 0; x < 120; ++x)
                cubes.voxels[at++] = ((x >> 2) + (y >> 2) + (z >> 2)) % 2 * 255;
    return prepare(cubes, Transform::Lifting, LayoutParams{4, 8, -1});
}

} // namespace

TEST(Progressive, earlyTerminationAndOcclusionMoveAPixelByAtMostTheThreshold) {
    // With early termination a part's rays stop on what the parts in front of it let through
    // (and are not cast where that is below the threshold) and are redone when those parts let
    // more through. Along a ray everything after the first stop weighs at most the threshold,
    // so the image stays within it of the exact one-pass render, after every iteration.
    // Checkered 4³ cubes of 0 and 255 and small blocks: coarse shells (averages of the cubes)
    // are denser than the refined ones that replace them, so rays hidden early are uncovered.
    auto p = prepareCheckeredCubes();
    const Store store = Store::open(p->path);
    const FoveaRequest fovea{{60, 55, 2}, 6};
    const View view = makeView(30, 20, 96, 96);
    for (Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine})
        for (double threshold : {1.0 / 512, 0.05}) {
            RenderOptions options;
            options.terminationTransmittance = threshold;
            LayeredVolume volume = makeLayeredVolume(store);
            NodeCache cache(store);
            ProgressiveRenderer renderer(testTf(), view, options);
            ProgressiveRenderer exactRenderer(testTf(), view, exact());
            renderer.setFovea(store.layout(), fovea);
            exactRenderer.setFovea(store.layout(), fovea);
            int64_t samples = 0, exactSamples = 0;
            int iteration = 0;
            for (const auto& keys : makeSchedule(store.layout(), fovea, scheme).iterations) {
                ++iteration;
                for (const NodeKey& key : keys) cache.insertFromStore(store, key, &volume);
                const Image& image = renderer.update(volume);
                exactRenderer.update(volume);
                samples += renderer.lastUpdate().render.samples;
                exactSamples += exactRenderer.lastUpdate().render.samples;
                EXPECT_LE(maxChannelDifference(image, renderHeld(volume, view)), threshold + 1e-5)
                    << schemeName(scheme) << ", threshold " << threshold << ", iteration "
                    << iteration;
            }
            // Not vacuous: rays did stop early.
            EXPECT_LT(samples, exactSamples) << schemeName(scheme) << ", threshold " << threshold;
        }
}

namespace {

// Bit for bit, not within a tolerance.
bool sameBits(const Image& a, const Image& b) {
    return a.width() == b.width() && a.height() == b.height() &&
           std::memcmp(a.pixels().data(), b.pixels().data(), a.pixels().size_bytes()) == 0;
}

} // namespace

TEST(Progressive, threadsChangeNoBitOfAnyIterationNorOfAFullFrame) {
    // Work shared over threads is split by rows, brick slices or mask rows, never by which
    // thread runs it, so 2 or 3 threads give one thread's bits, with early termination and
    // occlusion on. Checkered cubes (rays do stop), shaded and not, both schemes, views along
    // each principal axis. Each renderer has a held volume of its own, so that each makes its
    // own bricks and brick masks (the last ones are kept for a frame of the same volume).
    auto p = prepareCheckeredCubes();
    const Store store = Store::open(p->path);
    const FoveaRequest fovea{{60, 55, 40}, 10};
    constexpr int kRuns = 3; // threads 1, 2, 3
    int partial = 0;         // updates that redid only some rays
    for (Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine})
        for (bool shading : {false, true})
            for (const auto& [yaw, pitch] : {std::pair{30.0, 20.0}, {110.0, 15.0}, {20.0, 75.0}}) {
                TransferFunction tf = testTf();
                tf.shading = shading;
                const View view = makeView(yaw, pitch, 96, 80);
                std::vector<LayeredVolume> volumes;
                std::vector<std::unique_ptr<NodeCache>> caches;
                std::vector<std::unique_ptr<ProgressiveRenderer>> renderers;
                for (int r = 0; r < kRuns; ++r) {
                    RenderOptions options;
                    options.threads = r + 1;
                    volumes.push_back(makeLayeredVolume(store));
                    caches.push_back(std::make_unique<NodeCache>(store));
                    renderers.push_back(std::make_unique<ProgressiveRenderer>(tf, view, options));
                    renderers.back()->setFovea(store.layout(), fovea);
                }
                const std::string what = std::string(schemeName(scheme)) +
                                         (shading ? ", shaded" : "") + ", yaw " +
                                         std::to_string(yaw) + " pitch " + std::to_string(pitch);
                int iteration = 0;
                for (const auto& keys : makeSchedule(store.layout(), fovea, scheme).iterations) {
                    ++iteration;
                    for (int r = 0; r < kRuns; ++r) {
                        for (const NodeKey& key : keys)
                            caches[static_cast<size_t>(r)]->insertFromStore(
                                store, key, &volumes[static_cast<size_t>(r)]);
                        renderers[static_cast<size_t>(r)]->update(volumes[static_cast<size_t>(r)]);
                    }
                    const ProgressiveRenderer& one = *renderers[0];
                    if (one.lastUpdate().partsRendered > 0 &&
                        one.lastUpdate().render.rays <
                            static_cast<int64_t>(one.image().pixels().size()))
                        ++partial;
                    for (int r = 1; r < kRuns; ++r) {
                        const ProgressiveRenderer& many = *renderers[static_cast<size_t>(r)];
                        EXPECT_TRUE(sameBits(one.image(), many.image()))
                            << what << ", iteration " << iteration << ", threads " << r + 1;
                        // The same work, too: the same rays, steps and samples.
                        EXPECT_EQ(one.lastUpdate().render.rays, many.lastUpdate().render.rays);
                        EXPECT_EQ(one.lastUpdate().render.samples,
                                  many.lastUpdate().render.samples);
                        EXPECT_EQ(one.lastUpdate().render.steps, many.lastUpdate().render.steps);
                        EXPECT_EQ(one.lastUpdate().shellRedone, many.lastUpdate().shellRedone);
                    }
                }
                // A full frame of the held volume, each from its own volume.
                std::vector<Image> frames;
                for (int r = 0; r < kRuns; ++r) {
                    RenderOptions options;
                    options.threads = r + 1;
                    frames.push_back(
                        renderShearWarp(volumes[static_cast<size_t>(r)], tf, view, options));
                }
                double alpha = 0;
                for (const Rgba& px : frames[0].pixels()) alpha += px.a;
                EXPECT_GT(alpha, 100.0) << what;
                for (int r = 1; r < kRuns; ++r)
                    EXPECT_TRUE(sameBits(frames[0], frames[static_cast<size_t>(r)]))
                        << what << ", full frame, threads " << r + 1;
            }
    // Not only whole renders: partial updates (rays of a mask) were compared too.
    EXPECT_GT(partial, 4);
}

TEST(ShearWarp, everyNodeOfLosslessStoreRendersAsTheOriginalVolume) {
    auto p = prepare(fovea::testing::seededVolume({45, 38, 33}, VoxelType::U16, 3));
    const Store store = Store::open(p->path);
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    for (int64_t i = 0; i < store.layout().nodeCount(); ++i)
        cache.insertFromStore(store, store.layout().keyOf(i), &volume);
    const LayeredVolume original =
        LayeredVolume::fromVolume(p->volume, store.layout(), volume.valueMin(), volume.valueMax());
    for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}, {-110.0, 65.0}}) {
        const View view = makeView(yaw, pitch, 80, 64);
        EXPECT_EQ(maxChannelDifference(renderShearWarp(volume, testTf(), view, exact()),
                                       renderShearWarp(original, testTf(), view, exact())),
                  0.0)
            << "yaw " << yaw << " pitch " << pitch;
    }
}

TEST(ShearWarp, skippingEmptySpaceAndThreadsChangeNoPixel) {
    const Volume v = readAll(*makePhantom(parsePhantomSpec("marschner-lobb:48")));
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    const View view = makeView(25, -35, 70, 90);
    RenderOptions plain = exact();
    plain.skipEmpty = false;
    RenderOptions fast = exact();
    fast.threads = 2;
    EXPECT_EQ(maxChannelDifference(renderShearWarp(lv, testTf(), view, plain),
                                   renderShearWarp(lv, testTf(), view, fast)),
              0.0);
}

TEST(ShearWarp, earlyTerminationChangesAPixelByAtMostTheThreshold) {
    const Volume v = readAll(*makePhantom(parsePhantomSpec("marschner-lobb:48")));
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    const View view = makeView(10, 5, 96, 96);
    RenderOptions stop;
    stop.terminationTransmittance = 0.01;
    EXPECT_LE(maxChannelDifference(renderShearWarp(lv, testTf(), view, exact()),
                                   renderShearWarp(lv, testTf(), view, stop)),
              0.01 + 1e-6);
}

TEST(ShearWarp, agreesWithTheRayCastTruthOnAPhantom) {
    const Volume v = readAll(*makePhantom(parsePhantomSpec("marschner-lobb:64")));
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}, {90.0, 0.0}}) {
        const View view = makeView(yaw, pitch, 64, 64);
        const Image sw = renderShearWarp(lv, testTf(), view, exact());
        RaycastOptions ro;
        ro.terminationTransmittance = 0;
        const Image truth = raycast(v, testTf(), view, ro);
        const double db = psnr(sw, truth);
        std::printf("shear-warp vs ray cast, yaw %.0f pitch %.0f: %.1f dB\n", yaw, pitch, db);
        // A mirrored, shifted or mis-scaled image lands far below this.
        EXPECT_GT(db, 25.0) << "yaw " << yaw << " pitch " << pitch;
    }
}

TEST(Progressive, anIterationLeavesFinishedShellsAlone) {
    // Small blocks, so that the shells are proper shells.
    auto p = prepare(fovea::testing::seededVolume({120, 110, 100}, VoxelType::U8, 11),
                     Transform::Lifting, LayoutParams{4, 8, -1});
    const Store store = Store::open(p->path);
    const int L = store.layout().maxLayer();
    ASSERT_EQ(L, 4);
    const FoveaRequest fovea{{60, 55, 50}, 6};
    for (Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine}) {
        LayeredVolume volume = makeLayeredVolume(store);
        std::vector<ProgressiveRenderer::UpdateStats> stats;
        renderProgressively(store, makeSchedule(store.layout(), fovea, scheme), fovea,
                            makeView(0, 0, 96, 96), volume,
                            [&](const ProgressiveRenderer& r) { stats.push_back(r.lastUpdate()); });
        ASSERT_EQ(stats.size(), static_cast<size_t>(L));
        EXPECT_EQ(stats[0].partsRendered, stats[0].partsTotal);
        for (size_t i = 1; i < stats.size(); ++i) {
            if (scheme == Scheme::RegionBased) {
                // The fovea is final after the first iteration: never rendered again.
                EXPECT_EQ(stats[i].shellRedone[static_cast<size_t>(L)], 0) << "iteration " << i + 1;
            } else {
                // Refining S_t touches only shells from t - 1 inward (and, through shared
                // faces, the ones around them); shell 1 is final after iteration 2.
                if (i >= 2) {
                    EXPECT_EQ(stats[i].shellRedone[1], 0) << "iteration " << i + 1;
                }
            }
        }
    }
}

// Stability where methods fail (docs/failure-modes.md).

namespace {

struct FoveaCase {
    const char* name;
    FoveaRequest fovea;
};

class FoveaPlacement : public ::testing::TestWithParam<FoveaCase> {};

} // namespace

TEST_P(FoveaPlacement, progressiveRenderStaysExactWhereverTheFoveaIs) {
    auto p = prepare(fovea::testing::seededVolume({70, 60, 50}, VoxelType::U8, 5));
    const Store store = Store::open(p->path);
    const FoveaRequest fovea = GetParam().fovea;
    for (Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine}) {
        LayeredVolume volume = makeLayeredVolume(store);
        const View view = makeView(-40, 25, 64, 64);
        const Image last = renderProgressively(store, makeSchedule(store.layout(), fovea, scheme),
                                               fovea, view, volume);
        EXPECT_LE(maxChannelDifference(last, renderHeld(volume, view)), 1e-5)
            << GetParam().name << ", " << schemeName(scheme);
        // The fovea itself is held at full resolution.
        const auto& c = fovea.centre;
        EXPECT_EQ(volume.layerAt(c[0], c[1], c[2]), store.layout().maxLayer()) << GetParam().name;
    }
}

INSTANTIATE_TEST_SUITE_P(
    CornersFacesAndSizes, FoveaPlacement,
    ::testing::Values(FoveaCase{"corner", {{0, 0, 0}, 12}},
                      FoveaCase{"far corner", {{69, 59, 49}, 12}},
                      FoveaCase{"face", {{35, 30, 0}, 16}}, FoveaCase{"size 1", {{33, 21, 17}, 1}},
                      FoveaCase{"larger than the volume", {{35, 30, 25}, 1000}}),
    [](const auto& param) {
        std::string n = param.param.name;
        for (char& ch : n)
            if (ch == ' ') ch = '_';
        return n;
    });

TEST(ShearWarp, extremeOpacitiesStayExactAndFinite) {
    auto p = prepare(fovea::testing::seededVolume({60, 52, 44}, VoxelType::U8, 9));
    const Store store = Store::open(p->path);
    const FoveaRequest fovea{{20, 20, 20}, 8};
    for (float alpha : {1e-7f, 1e-3f, 0.999f, 1.0f - 1e-6f}) {
        TransferFunction tf;
        tf.name = "flat";
        tf.points = {{0.0, 0.3f, 0.6f, 0.9f, alpha}, {1.0, 0.9f, 0.6f, 0.3f, alpha}};
        LayeredVolume volume = makeLayeredVolume(store);
        const View view = makeView(20, 10, 48, 48);
        const Image last = renderProgressively(
            store, makeSchedule(store.layout(), fovea, Scheme::CoarseToFine), fovea, view, volume,
            [](const auto&) {}, tf);
        for (const Rgba& px : last.pixels()) {
            ASSERT_TRUE(std::isfinite(px.r) && std::isfinite(px.a)) << "alpha " << alpha;
            ASSERT_LE(px.a, 1.0f + 1e-6f);
        }
        EXPECT_LE(maxChannelDifference(last, renderHeld(volume, view, tf)), 1e-5)
            << "alpha " << alpha;
        // Nearly transparent material still shows: ~60 samples of 1e-7 each is not zero.
        float centre = last.at(24, 24).a;
        EXPECT_GT(centre, alpha < 1e-5f ? 1e-6f : 0.0f) << "alpha " << alpha;
    }
}

TEST(ShearWarp, switchingPrincipalAxisAt45DegreesJumpsLittle) {
    const Volume v = readAll(*makePhantom(parsePhantomSpec("marschner-lobb:64")));
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    RaycastOptions ro;
    ro.terminationTransmittance = 0;
    const View before = makeView(44.9, 0, 64, 64), after = makeView(45.1, 0, 64, 64);
    const Image swBefore = renderShearWarp(lv, testTf(), before, exact());
    const Image swAfter = renderShearWarp(lv, testTf(), after, exact());
    const Image rcBefore = raycast(v, testTf(), before, ro);
    const Image rcAfter = raycast(v, testTf(), after, ro);
    // The slices change from z to x across 45 degrees: the images jump (popping) where the ray
    // caster's barely move, but both stay close to the truth.
    const double jump = psnr(swBefore, swAfter), truthJump = psnr(rcBefore, rcAfter);
    const double errBefore = psnr(swBefore, rcBefore), errAfter = psnr(swAfter, rcAfter);
    std::printf("45 degrees: shear-warp 44.9 vs 45.1 %.1f dB (ray cast %.1f dB); against the "
                "truth %.1f / %.1f dB\n",
                jump, truthJump, errBefore, errAfter);
    EXPECT_GT(jump, 25.0);
    EXPECT_GT(errBefore, 25.0);
    EXPECT_GT(errAfter, 25.0);
}

TEST(ShearWarp, magnificationStaysNearTheRayCaster) {
    // The intermediate image has one pixel per voxel; a magnified view interpolates composited
    // colours rather than samples (docs/failure-modes.md). Marschner-Lobb at 32^3 has rings a
    // few voxels apart, detail a magnified view can show.
    const Volume v = readAll(*makePhantom(parsePhantomSpec("marschner-lobb:32")));
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    RaycastOptions ro;
    ro.terminationTransmittance = 0;
    for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}})
        for (int side : {32, 128}) {
            const View view = makeView(yaw, pitch, side, side);
            const double db =
                psnr(renderShearWarp(lv, testTf(), view, exact()), raycast(v, testTf(), view, ro));
            std::printf(
                "yaw %.0f pitch %.0f, %d pixels per voxel: shear-warp vs ray cast %.1f dB\n", yaw,
                pitch, side / 32, db);
            EXPECT_GT(db, 28.0) << "yaw " << yaw << ", " << side / 32 << " pixels per voxel";
        }
}

TEST(ShearWarp, anisotropicNonCubicVolumesRenderInPhysicalSpace) {
    Volume v = fovea::testing::seededVolume({50, 36, 22}, VoxelType::U16, 21);
    v.info.spacing = {0.8, 1.2, 2.5};
    auto p = prepare(v);
    const Store store = Store::open(p->path);
    const FoveaRequest fovea{{25, 18, 11}, 10};
    for (Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine})
        for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {60.0, -30.0}, {100.0, 80.0}}) {
            LayeredVolume volume = makeLayeredVolume(store);
            const View view = makeView(yaw, pitch, 72, 56);
            const Image last = renderProgressively(
                store, makeSchedule(store.layout(), fovea, scheme), fovea, view, volume);
            EXPECT_LE(maxChannelDifference(last, renderHeld(volume, view)), 1e-5)
                << "yaw " << yaw << " pitch " << pitch;
        }
    // On a smooth phantom of that shape and spacing, shear-warp and the ray caster agree about
    // where things are (a slab drawn with the wrong spacing lands far off).
    PhantomSpec spec;
    spec.kind = "shepp-logan";
    spec.dims = {50, 36, 22};
    spec.type = VoxelType::U16;
    spec.spacing = {0.8, 1.2, 2.5};
    const Volume phantom = readAll(*makePhantom(spec));
    const LayeredVolume lv = LayeredVolume::fromVolume(phantom, Layout(phantom.info.dims, {}));
    RaycastOptions ro;
    ro.terminationTransmittance = 0;
    const View view = makeView(60, -30, 72, 56);
    const double db =
        psnr(renderShearWarp(lv, testTf(), view, exact()), raycast(phantom, testTf(), view, ro));
    std::printf("anisotropic 0.8x1.2x2.5 mm, yaw 60 pitch -30: shear-warp vs ray cast %.1f dB\n",
                db);
    EXPECT_GT(db, 20.0);
}

TEST(ShearWarp, thesisTransformAtItsDeepestLevelReconstructsExactly) {
    // k = 2 and m = 2 give the most layers this volume allows: the thesis transform's sums grow
    // 8x per level and need 64-bit coefficients here.
    auto p = prepare(fovea::testing::seededVolume({96, 80, 72}, VoxelType::U16, 13),
                     Transform::Thesis, LayoutParams{2, 2, -1});
    const Store store = Store::open(p->path);
    EXPECT_GE(store.layout().maxLayer(), 6);
    EXPECT_EQ(store.header().coefficientBits, 64);
    NodeCache cache(store);
    LayeredVolume all = makeLayeredVolume(store);
    for (int64_t i = 0; i < store.layout().nodeCount(); ++i)
        cache.insertFromStore(store, store.layout().keyOf(i), &all);
    EXPECT_EQ(all.holdAtFullResolution().voxels, p->volume.voxels);
    const FoveaRequest fovea{{40, 40, 36}, 6};
    LayeredVolume volume = makeLayeredVolume(store);
    const View view = makeView(30, 20, 64, 64);
    const Image last = renderProgressively(
        store, makeSchedule(store.layout(), fovea, Scheme::CoarseToFine), fovea, view, volume);
    EXPECT_LE(maxChannelDifference(last, renderHeld(volume, view)), 1e-5);
}

TEST(ShearWarp, maximumIntensityAndXrayAgreeWithTheRayCaster) {
    const Volume v = readAll(*makePhantom(parsePhantomSpec("shepp-logan:48")));
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    RaycastOptions ro;
    ro.terminationTransmittance = 0;
    for (RenderMode mode : {RenderMode::Mip, RenderMode::Xray}) {
        TransferFunction tf = testTf();
        tf.mode = mode;
        for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}}) {
            const View view = makeView(yaw, pitch, 48, 48);
            const double db =
                psnr(renderShearWarp(lv, tf, view, exact()), raycast(v, tf, view, ro));
            std::printf("%s, yaw %.0f pitch %.0f: shear-warp vs ray cast %.1f dB\n",
                        std::string(renderModeName(mode)).c_str(), yaw, pitch, db);
            EXPECT_GT(db, 20.0) << renderModeName(mode) << " yaw " << yaw;
        }
    }
}

TEST(ShearWarp, phantomRendersMatchTheirPinnedChecksums) {
    // Pinned from this renderer (gcc 12, -O2 and -O0 agree); a change in sampling, compositing
    // or classification shows here first. Re-pin only for a change meant to alter images.
    struct Golden {
        const char* phantom;
        const char* preset; // empty: the test's translucent function
        double yaw, pitch;
        uint64_t checksum;
    };
    const Golden goldens[] = {
        {"marschner-lobb:41", "", 30, 20, 0x32e8ba1b6d7cf651},
        {"shepp-logan:48", "", -60, 35, 0xdba74236d7d3b3c1},
        {"shepp-logan:48", "mri-skin", 30, 20, 0xccf2a93eacecff79}, // 7 + 7-bit normals
    };
    for (const Golden& g : goldens) {
        const Volume v = readAll(*makePhantom(parsePhantomSpec(g.phantom)));
        const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
        const TransferFunction tf = *g.preset ? transferFunctionPreset(g.preset) : testTf();
        const Image image = renderShearWarp(lv, tf, makeView(g.yaw, g.pitch, 64, 64));
        std::printf("%s %s: %016llx\n", g.phantom, g.preset,
                    static_cast<unsigned long long>(imageChecksum(image)));
        EXPECT_EQ(imageChecksum(image), g.checksum) << g.phantom << " " << g.preset;
    }
}
