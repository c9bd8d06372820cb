// Gradient shading (TransferFunction::shading): the flag, the light, the normals per tile, and
// the two renderers against each other.
#include "error.h"
#include "layered_volume.h"
#include "metrics.h"
#include "node_cache.h"
#include "phantoms.h"
#include "prep.h"
#include "raycast.h"
#include "render_test_util.h"
#include "shear_warp.h"
#include "store.h"
#include "test_util.h"
#include "transfer_function.h"

#include <cmath>
#include <cstdio>
#include <gtest/gtest.h>

using namespace fovea;
using fovea::testing::exact;
using fovea::testing::exactRay;
using fovea::testing::makeView;

namespace {

// Opaque from a threshold on, one colour: what is left to see is the lighting.
TransferFunction surfaceTf(bool shading) {
    TransferFunction tf;
    tf.name = "surface";
    tf.points = {{0.0, 0.8, 0.6, 0.4, 0}, {0.3, 0.8, 0.6, 0.4, 0}, {0.5, 0.8, 0.6, 0.4, 0.9}};
    tf.shading = shading;
    return tf;
}

// A u8 volume from a function of the voxel position.
template <typename F> Volume makeVolume(const Dims& dims, F value) {
    Volume v;
    v.info.dims = dims;
    v.voxels.resize(static_cast<size_t>(voxelCount(dims)));
    for (int64_t z = 0; z < dims[2]; ++z)
        for (int64_t y = 0; y < dims[1]; ++y)
            for (int64_t x = 0; x < dims[0]; ++x)
                v.voxels[static_cast<size_t>(v.index(x, y, z))] =
                    static_cast<int32_t>(std::lround(std::clamp(value(x, y, z), 0.0, 255.0)));
    return v;
}

// A solid ball with an edge one voxel wide, so that its gradient is well defined.
Volume ball(int64_t n) {
    const double c = (static_cast<double>(n) - 1) / 2, r = 0.35 * static_cast<double>(n);
    return makeVolume({n, n, n}, [&](int64_t x, int64_t y, int64_t z) {
        const double d = std::sqrt((x - c) * (x - c) + (y - c) * (y - c) + (z - c) * (z - c));
        return 255.0 * std::clamp(r - d + 0.5, 0.0, 1.0);
    });
}

// Straight red of a pixel: premultiplied colour over its opacity.
double red(const Image& im, int x, int y) {
    const Rgba& p = im.at(x, y);
    return p.a > 0 ? p.r / p.a : 0.0;
}

} // namespace

TEST(Shading, theFlagSwitchesAndOffRendersAsBefore) {
    const Volume v = readAll(*makePhantom(parsePhantomSpec("marschner-lobb:40")));
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    const View view = makeView(30, 20);
    // The preset with shading turned off is the function as it was before shading existed.
    TransferFunction lit = transferFunctionPreset("mri-skin");
    ASSERT_TRUE(lit.shading);
    TransferFunction off = lit;
    off.shading = false;
    TransferFunction plain;
    plain.name = lit.name;
    plain.units = lit.units;
    plain.points = lit.points;
    EXPECT_EQ(maxChannelDifference(renderShearWarp(lv, off, view, exact()),
                                   renderShearWarp(lv, plain, view, exact())),
              0.0);
    EXPECT_EQ(maxChannelDifference(raycast(v, off, view, exactRay()),
                                   raycast(v, plain, view, exactRay())),
              0.0);
    EXPECT_GT(maxChannelDifference(renderShearWarp(lv, lit, view, exact()),
                                   renderShearWarp(lv, off, view, exact())),
              0.05);
    EXPECT_GT(
        maxChannelDifference(raycast(v, lit, view, exactRay()), raycast(v, off, view, exactRay())),
        0.05);
    // Shading changes colour, never coverage.
    const Image a = renderShearWarp(lv, lit, view, exact()), b = renderShearWarp(lv, off, view);
    for (size_t i = 0; i < a.pixels().size(); ++i)
        EXPECT_NEAR(a.pixels()[i].a, b.pixels()[i].a, 1.0 / 512 + 1e-6);
}

TEST(Shading, aLitBallIsBrighterFacingTheViewerThanAtItsRim) {
    const Volume v = ball(48);
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    const View view = makeView(0, 0, 96, 96);
    const Image sw = renderShearWarp(lv, surfaceTf(true), view);
    const Image rc = raycast(v, surfaceTf(true), view);
    // The ball's radius is 0.35 of the image; 0.3 is near its rim.
    const int c = 48, rim = 48 + static_cast<int>(0.3 * 96);
    for (const Image* im : {&sw, &rc}) {
        ASSERT_GT(im->at(c, c).a, 0.99f);
        ASSERT_GT(im->at(rim, c).a, 0.9f);
        // Facing the light: ambient + diffuse + specular; near the rim the diffuse term fades.
        EXPECT_GT(red(*im, c, c), 0.8 * (0.2 + 0.7 * 0.95));
        EXPECT_LT(red(*im, rim, c), red(*im, c, c) - 0.2);
        EXPECT_LT(red(*im, c, rim), red(*im, c, c) - 0.2);
    }
    // Unlit, the two are one colour.
    const Image flat = renderShearWarp(lv, surfaceTf(false), view);
    EXPECT_NEAR(red(flat, c, c), red(flat, rim, c), 1e-3);
}

TEST(Shading, bothFacesOfASlabAreLitAlike) {
    // A slab across z: seen from the front the gradient points away from the viewer, from the
    // back towards it; two-sided lighting gives both the same colour.
    const Volume v = makeVolume({40, 40, 40}, [](int64_t, int64_t, int64_t z) {
        return 255.0 * std::clamp(std::min(z - 14.5, 25.5 - z), 0.0, 1.0);
    });
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    for (const double yaw : {0.0, 20.0}) {
        const Image swFront = renderShearWarp(lv, surfaceTf(true), makeView(yaw, 0));
        const Image swBack = renderShearWarp(lv, surfaceTf(true), makeView(yaw + 180, 0));
        const Image rcFront = raycast(v, surfaceTf(true), makeView(yaw, 0));
        const Image rcBack = raycast(v, surfaceTf(true), makeView(yaw + 180, 0));
        for (const auto* pair : {&swFront, &rcFront}) ASSERT_GT(pair->at(32, 32).a, 0.99f);
        EXPECT_NEAR(red(swFront, 32, 32), red(swBack, 32, 32), 0.02) << "yaw " << yaw;
        EXPECT_NEAR(red(rcFront, 32, 32), red(rcBack, 32, 32), 0.02) << "yaw " << yaw;
        // Lit, not merely ambient: the face is turned to the light.
        EXPECT_GT(red(swFront, 32, 32), 0.8 * (0.2 + 0.7 * 0.9)) << "yaw " << yaw;
        EXPECT_GT(red(rcFront, 32, 32), 0.8 * (0.2 + 0.7 * 0.9)) << "yaw " << yaw;
    }
}

TEST(Shading, everyNodeOfLosslessStoreRendersAsTheOriginalVolume) {
    // Tiles at full resolution are cut as fromVolume cuts them and take their normals from
    // their own values inside the extent, so a lossless store gives the same normals.
    fovea::testing::TempDir dir;
    const std::string path = dir.file("v.fvs");
    const Volume original = fovea::testing::seededVolume({45, 38, 33}, VoxelType::U16, 3);
    {
        MemorySource source{Volume(original)};
        prepareStore(source, path, PrepOptions{});
    }
    const Store store = Store::open(path);
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    for (int64_t i = 0; i < store.layout().nodeCount(); ++i)
        cache.insertFromStore(store, store.layout().keyOf(i), &volume);
    const LayeredVolume fromMemory =
        LayeredVolume::fromVolume(original, store.layout(), volume.valueMin(), volume.valueMax());
    TransferFunction tf = surfaceTf(true);
    tf.points = {{0.0, 0.9, 0.3, 0.1, 0.0}, {0.4, 0.2, 0.8, 0.4, 0.1}, {1.0, 1.0, 1.0, 0.9, 0.6}};
    for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}, {-110.0, 65.0}}) {
        const View view = makeView(yaw, pitch, 80, 64);
        EXPECT_EQ(maxChannelDifference(renderShearWarp(volume, tf, view, exact()),
                                       renderShearWarp(fromMemory, tf, view, exact())),
                  0.0)
            << "yaw " << yaw << " pitch " << pitch;
    }
}

TEST(Shading, shearWarpAgreesWithTheShadedRayCaster) {
    // The ray caster lights the trilinear field's gradient at every sample; shear-warp the
    // nearest voxel's central difference: close, not equal.
    const Volume v = readAll(*makePhantom(parsePhantomSpec("marschner-lobb:64")));
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {30.0, 20.0}}) {
        const View view = makeView(yaw, pitch, 64, 64);
        const double db = psnr(renderShearWarp(lv, surfaceTf(true), view, exact()),
                               raycast(v, surfaceTf(true), view, exactRay()));
        std::printf("shaded shear-warp vs shaded ray cast, yaw %.0f pitch %.0f: %.1f dB\n", yaw,
                    pitch, db);
        EXPECT_GT(db, 22.0) << "yaw " << yaw << " pitch " << pitch;
    }
}

TEST(Shading, aWholeFrameCompositesFourRaysAtOnceAsItDoesOneAtATime) {
    // A whole frame (one threshold for every ray) composites a group of four going rays at once
    // (fastRow's compositeFour); a render with per-ray thresholds (here an empty inner box, which
    // takes no sample) takes them one at a time. Both must give the same bits, lit or not, with
    // rays stopping inside groups (early termination) and without.
    const Volume v = readAll(*makePhantom(parsePhantomSpec("marschner-lobb:64")));
    const LayeredVolume lv = LayeredVolume::fromVolume(v, Layout(v.info.dims, {}));
    const Box all{{0, 0, 0}, v.info.dims}, none{{0, 0, 0}, {0, 0, 0}};
    bool alongZ = false;
    for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {20.0, 10.0}, {200.0, -15.0}})
        for (bool shading : {true, false})
            for (double termination : {1.0 / 512, 0.0}) {
                RenderOptions o;
                o.terminationTransmittance = termination;
                const ShearWarp sw(lv, surfaceTf(shading), makeView(yaw, pitch, 64, 64), o);
                // Along z, a tile's rows are the rays' rows: the four-lane path.
                alongZ |= sw.principalAxis() == 2;
                Image whole, front, back;
                const RenderStats a = sw.renderAll(whole);
                const RenderStats b = sw.renderShell(all, &none, front, back);
                ASSERT_GT(a.steps, 0);
                EXPECT_EQ(maxChannelDifference(whole, front), 0.0)
                    << "yaw " << yaw << " shading " << shading << " termination " << termination;
                EXPECT_EQ(a.samples, b.samples);
                EXPECT_EQ(a.steps, b.steps);
                EXPECT_EQ(a.rays, b.rays);
                EXPECT_EQ(maxChannelDifference(back, Image(back.width(), back.height())), 0.0);
            }
    EXPECT_TRUE(alongZ);
}

TEST(Shading, normalsEncodeToWithinAFewDegrees) {
    for (const auto& n : {std::array<double, 3>{1, 0, 0},
                          {0, -1, 0},
                          {0, 0, 1},
                          {0.3, -0.5, -0.8},
                          {-0.7, 0.7, 0.1}}) {
        const std::array<double, 3> d = decodeNormal(encodeNormal(n[0], n[1], n[2]));
        const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        const double dot = (d[0] * n[0] + d[1] * n[1] + d[2] * n[2]) / len;
        EXPECT_GT(dot, std::cos(2.0 * 3.14159265 / 180)) << n[0] << " " << n[1] << " " << n[2];
    }
    EXPECT_EQ(encodeNormal(0, 0, 0), 0);
    EXPECT_EQ(decodeNormal(0)[0], 0.0);
}

TEST(Shading, everyDirectionEncodesToACodeOfTheShadingTable) {
    // The renderers index a table of kNormalCodes entries by the code: every direction must land
    // inside it, and (7 + 7 bits) within a couple of degrees of where it points.
    double worst = 1;
    for (int a = 0; a < 90; ++a)
        for (int b = 0; b <= 45; ++b) {
            const double phi = a * 4 * 3.14159265 / 180, theta = b * 4 * 3.14159265 / 180;
            const double n[3] = {std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi),
                                 std::cos(theta)};
            const uint16_t code = encodeNormal(n[0], n[1], n[2]);
            ASSERT_LT(code, kNormalCodes) << phi << " " << theta;
            ASSERT_NE(code, 0) << phi << " " << theta;
            const std::array<double, 3> d = decodeNormal(code);
            worst = std::min(worst, d[0] * n[0] + d[1] * n[1] + d[2] * n[2]);
        }
    std::printf("worst normal error over the sweep: %.2f degrees\n",
                std::acos(std::min(1.0, worst)) * 180 / 3.14159265);
    EXPECT_GT(worst, std::cos(2.0 * 3.14159265 / 180));
}

TEST(Shading, jsonKeyIsABooleanAndPresetsSayWhoShades) {
    EXPECT_TRUE(
        parseTransferFunctionJson(R"({"shading": true, "points": [[0, 1, 1, 1, 1]]})", "a.json")
            .shading);
    EXPECT_FALSE(parseTransferFunctionJson(R"({"points": [[0, 1, 1, 1, 1]]})", "b.json").shading);
    EXPECT_THROW(
        parseTransferFunctionJson(R"({"shading": 1, "points": [[0, 1, 1, 1, 1]]})", "c.json"),
        Error);
    EXPECT_THROW(
        parseTransferFunctionJson(R"({"shading": "yes", "points": [[0, 1, 1, 1, 1]]})", "d.json"),
        Error);
    for (const std::string_view name : transferFunctionPresetNames())
        EXPECT_EQ(transferFunctionPreset(name).shading, name == "mri-skin" || name == "ct-bone")
            << name;
}
