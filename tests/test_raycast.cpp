#include "error.h"
#include "phantoms.h"
#include "raycast.h"
#include "test_util.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <gtest/gtest.h>
#include <random>
#include <xxhash.h>

using namespace fovea;

namespace {

Volume makeVolume(const Dims& dims, const Spacing& spacing,
                  const std::function<int32_t(int64_t, int64_t, int64_t)>& value) {
    Volume v;
    v.info.dims = dims;
    v.info.spacing = spacing;
    v.info.sourceType = v.info.storedType = VoxelType::I16;
    v.voxels.resize(static_cast<size_t>(voxelCount(dims)));
    for (int64_t z = 0; z < dims[2]; ++z)
        for (int64_t y = 0; y < dims[1]; ++y)
            for (int64_t x = 0; x < dims[0]; ++x) v.voxels[v.index(x, y, z)] = value(x, y, z);
    return v;
}

// All voxels `value` but the corner voxel 0, so that the value range is not empty; the corner is
// off every ray these tests look at.
Volume uniformVolume(const Dims& dims, const Spacing& spacing = {1, 1, 1}, int32_t value = 100) {
    return makeVolume(dims, spacing,
                      [&](int64_t x, int64_t y, int64_t z) { return x + y + z == 0 ? 0 : value; });
}

// A ball of radius r around c (voxel coordinates), value `peak` inside and a linear edge four
// voxels wide: with a sharper edge the voxelised sphere's silhouette differs by direction (two
// voxels: 0.027 at rim pixels, whatever the step), which is the data, not the renderer.
Volume ballVolume(const Dims& dims, const Vec3& c, double r, int32_t peak = 200) {
    return makeVolume(dims, {1, 1, 1}, [&](int64_t x, int64_t y, int64_t z) {
        const double d = std::hypot(x - c[0], y - c[1], z - c[2]);
        return static_cast<int32_t>(std::lround(peak * std::clamp((r - d) / 4 + 0.5, 0.0, 1.0)));
    });
}

TransferFunction constantTf(float r, float g, float b, float a,
                            RenderMode mode = RenderMode::EmissionAbsorption) {
    TransferFunction tf;
    tf.name = "constant";
    tf.points = {{0, r, g, b, a}};
    tf.mode = mode;
    return tf;
}

TransferFunction rampTf(float alpha, RenderMode mode = RenderMode::EmissionAbsorption) {
    TransferFunction tf;
    tf.name = "ramp";
    tf.points = {{0, 0, 0, 0, 0}, {1, 1.0f, 0.8f, 0.6f, alpha}};
    tf.mode = mode;
    return tf;
}

// Transparent below the middle of the range, so that bricks of low values can be skipped.
TransferFunction thresholdTf(RenderMode mode = RenderMode::EmissionAbsorption) {
    TransferFunction tf;
    tf.name = "threshold";
    tf.points = {{0, 0, 0, 0, 0},
                 {0.45, 0.9f, 0.2f, 0.1f, 0},
                 {0.55, 1.0f, 0.7f, 0.3f, 0.3f},
                 {1, 1, 1, 1, 0.6f}};
    tf.mode = mode;
    return tf;
}

View view(double yaw, double pitch, int width = 64, int height = 64, double zoom = 1) {
    View v;
    v.yawDegrees = yaw;
    v.pitchDegrees = pitch;
    v.width = width;
    v.height = height;
    v.zoom = zoom;
    return v;
}

RaycastOptions exact() {
    RaycastOptions o;
    o.terminationTransmittance = 0;
    return o;
}

Volume marschnerLobb(int n) {
    PhantomSpec spec;
    spec.dims = {n, n, n};
    return readAll(*makePhantom(spec));
}

bool identical(const Image& a, const Image& b) {
    return a.width() == b.width() && a.height() == b.height() &&
           std::ranges::equal(a.pixels(), b.pixels());
}

// Alpha-weighted centre of the image, in pixel indices.
std::array<double, 2> centroid(const Image& image) {
    double sx = 0, sy = 0, s = 0;
    for (int y = 0; y < image.height(); ++y)
        for (int x = 0; x < image.width(); ++x) {
            const double a = image.at(x, y).a;
            sx += a * x;
            sy += a * y;
            s += a;
        }
    return {sx / s, sy / s};
}

// Opacity of a path of `mm` through a medium of opacity `alpha` per reference length.
double opacity(double alpha, double mm, double referenceMm = 1) {
    return 1 - std::pow(1 - alpha, mm / referenceMm);
}

} // namespace

TEST(Raycast, opacityOfAUniformCubeFollowsItsPathLength) {
    const Volume cube = uniformVolume({32, 32, 32});
    const float a = 0.05f;
    const TransferFunction tf = constantTf(0.8f, 0.6f, 0.4f, a);
    for (const double step : {0.25, 0.5, 1.0})
        for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, {90.0, 0.0}, {0.0, 90.0}}) {
            RaycastOptions options = exact();
            options.stepVoxels = step;
            const Rgba p = raycast(cube, tf, view(yaw, pitch), options).at(32, 32);
            // The domain runs between voxel centres: 31 voxels; samples sit on a fixed lattice,
            // so the path they cover is 31 mm give or take one step.
            EXPECT_GE(p.a, opacity(a, 31 - step) - 1e-5) << step << " " << yaw << " " << pitch;
            EXPECT_LE(p.a, opacity(a, 31 + step) + 1e-5) << step << " " << yaw << " " << pitch;
            EXPECT_NEAR(p.r, 0.8 * p.a, 1e-5);
            EXPECT_NEAR(p.g, 0.6 * p.a, 1e-5);
            EXPECT_NEAR(p.b, 0.4 * p.a, 1e-5);
        }
}

TEST(Raycast, aSingleSliceSeenFaceOnIsOneSample) {
    const Volume slice = uniformVolume({32, 32, 1});
    const float a = 0.2f;
    const Rgba p = raycast(slice, constantTf(1, 1, 1, a), view(0, 0), exact()).at(20, 20);
    EXPECT_NEAR(p.a, opacity(a, 0.5), 1e-6); // one sample of the default half-voxel step
}

TEST(Raycast, anisotropicSpacingRendersLikeTheIsotropicVolumeOfTheSameShape) {
    // The same physical object, z sampled every 2 mm or every 1 mm: values vary in x and y and
    // linearly in z (mm), which trilinear interpolation reproduces exactly at either spacing.
    auto f = [](int64_t x, int64_t y) {
        return static_cast<int32_t>(std::lround(60 + 40 * std::sin(x * 0.3) * std::cos(y * 0.25)));
    };
    const Volume coarse = makeVolume(
        {32, 32, 16}, {1, 1, 2}, [&](int64_t x, int64_t y, int64_t z) { return f(x, y) + 8 * z; });
    const Volume fine = makeVolume(
        {32, 32, 31}, {1, 1, 1}, [&](int64_t x, int64_t y, int64_t z) { return f(x, y) + 4 * z; });
    const TransferFunction tf = rampTf(0.08f);
    for (const auto& [yaw, pitch] :
         {std::pair{0.0, 0.0}, {90.0, 0.0}, {0.0, 90.0}, {30.0, 20.0}, {-60.0, 45.0}}) {
        const Image a = raycast(coarse, tf, view(yaw, pitch), exact());
        const Image b = raycast(fine, tf, view(yaw, pitch), exact());
        EXPECT_GT(b.at(32, 32).a, 0.3f);
        EXPECT_LT(maxChannelDifference(a, b), 2e-3) << yaw << " " << pitch;
    }
    // Along z the coarse volume's 15 voxels are 30 mm: ignoring spacing would halve the opacity.
    const Volume coarseUniform = uniformVolume({32, 32, 16}, {1, 1, 2});
    const Rgba p =
        raycast(coarseUniform, constantTf(1, 1, 1, 0.05f), view(0, 0), exact()).at(32, 32);
    EXPECT_GE(p.a, opacity(0.05, 29.5) - 1e-5);
    EXPECT_LE(p.a, opacity(0.05, 30.5) + 1e-5);
}

TEST(Raycast, aCentredBallLooksTheSameFromEveryDirection) {
    const Volume ball = ballVolume({48, 48, 48}, {23.5, 23.5, 23.5}, 15);
    const TransferFunction tf = rampTf(0.1f);
    const Image front = raycast(ball, tf, view(0, 0), exact());
    EXPECT_GT(front.at(32, 32).a, 0.5f);
    EXPECT_EQ(front.at(0, 0).a, 0.0f);
    for (const auto& [yaw, pitch] : {std::pair{90.0, 0.0},
                                     {180.0, 0.0},
                                     {0.0, 90.0},
                                     {-90.0, 0.0},
                                     {45.0, 0.0},
                                     {30.0, 60.0}}) {
        const Image other = raycast(ball, tf, view(yaw, pitch), exact());
        EXPECT_LT(maxChannelDifference(front, other), 0.02) << yaw << " " << pitch;
    }
}

TEST(Raycast, anOffCentreBlobAppearsWhereTheCameraConventionPutsIt) {
    // 40 voxels into 40 pixels: pixel (px, py) at yaw 0 looks down voxel column (px, py).
    const double c = 19.5;
    const Volume blob = ballVolume({40, 40, 40}, {c + 10, c + 6, c - 8}, 3);
    const TransferFunction tf = rampTf(0.3f);
    struct Case {
        double yaw, pitch, x, y;
    };
    // At yaw 0 image x = +x and image y (down) = +y; yaw 90 turns image x to -z, yaw 180 to -x;
    // pitch 90 looks along +y with image y (down) = -z.
    for (const Case& k :
         {Case{0, 0, c + 10, c + 6}, Case{90, 0, c + 8, c + 6}, Case{-90, 0, c - 8, c + 6},
          Case{180, 0, c - 10, c + 6}, Case{0, 90, c + 10, c + 8}}) {
        const auto [x, y] = centroid(raycast(blob, tf, view(k.yaw, k.pitch, 40, 40), exact()));
        EXPECT_NEAR(x, k.x, 0.5) << "yaw " << k.yaw << " pitch " << k.pitch;
        EXPECT_NEAR(y, k.y, 0.5) << "yaw " << k.yaw << " pitch " << k.pitch;
    }
}

TEST(Raycast, maximumIntensityShowsTheColourOfTheBrightestValueOnTheRay) {
    // A dim cube in front of a bright one on the same column: the maximum is the bright one's
    // colour whichever side the ray comes from, and the top point's opacity 1 needs no step
    // correction.
    const Volume volume = makeVolume({33, 33, 33}, {1, 1, 1}, [](int64_t x, int64_t y, int64_t z) {
        const bool column = x >= 20 && x <= 22 && y >= 10 && y <= 12;
        if (column && z >= 5 && z <= 7) return 100;
        if (column && z >= 20 && z <= 22) return 200;
        return 0;
    });
    TransferFunction tf;
    tf.points = {{0, 0, 0, 0, 0}, {1, 0.9f, 0.5f, 0.2f, 1}};
    tf.mode = RenderMode::Mip;
    const Image front = raycast(volume, tf, view(0, 0, 33, 33), exact());
    const Image back = raycast(volume, tf, view(180, 0, 33, 33), exact());
    for (const Rgba& p : {front.at(21, 11), back.at(33 - 1 - 21, 11)}) {
        EXPECT_FLOAT_EQ(p.r, 0.9f);
        EXPECT_FLOAT_EQ(p.g, 0.5f);
        EXPECT_FLOAT_EQ(p.b, 0.2f);
        EXPECT_FLOAT_EQ(p.a, 1.0f);
    }
    EXPECT_EQ(front.at(5, 25), Rgba{});
}

TEST(Raycast, xrayOfAUniformSlabIsGreyOneMinusExpOfItsDensityTimesThickness) {
    const float a = 0.04f;
    const double sigma = -std::log1p(-a); // per mm: the reference length is 1 mm
    const Volume slab = uniformVolume({32, 32, 12});
    const TransferFunction tf = constantTf(0.3f, 0.7f, 0.1f, a, RenderMode::Xray);
    for (const auto& [yaw, thickness] : {std::pair{0.0, 11.0}, {90.0, 31.0}}) {
        const Rgba p = raycast(slab, tf, view(yaw, 0), exact()).at(32, 32);
        EXPECT_GE(p.a, 1 - std::exp(-sigma * (thickness - 0.5)) - 1e-5) << yaw;
        EXPECT_LE(p.a, 1 - std::exp(-sigma * (thickness + 0.5)) + 1e-5) << yaw;
        EXPECT_FLOAT_EQ(p.r, p.a);
        EXPECT_FLOAT_EQ(p.g, p.a);
        EXPECT_FLOAT_EQ(p.b, p.a);
    }
}

TEST(Raycast, skippingEmptySpaceChangesNoPixel) {
    const Volume ml = marschnerLobb(41);
    const Volume ball = ballVolume({70, 50, 37}, {40.3, 20.7, 18.2}, 9);
    // Lone voxels, many on the faces bricks share, under a function that shows the faintest trace
    // of them: a brick that forgot the neighbour its trilinear samples read, or a jump one sample
    // too far, loses some.
    std::mt19937 random(7);
    const Volume speckle = makeVolume({45, 38, 29}, {1, 1, 1}, [&](int64_t, int64_t, int64_t) {
        return random() % 300 == 0 ? static_cast<int32_t>(100 + random() % 156) : 0;
    });
    RaycastOptions skip = exact(), full = exact();
    skip.skipEmpty = true;
    full.skipEmpty = false;
    for (RenderMode mode : {RenderMode::EmissionAbsorption, RenderMode::Mip, RenderMode::Xray}) {
        TransferFunction faint = thresholdTf(mode);
        faint.points[1].value = 0.001;
        faint.points[2].value = 0.01;
        for (const auto& [volume, tf] :
             {std::pair{&ml, thresholdTf(mode)}, {&ball, thresholdTf(mode)}, {&speckle, faint}})
            for (const auto& [yaw, pitch] :
                 {std::pair{0.0, 0.0}, {90.0, 0.0}, {33.0, 17.0}, {-130.0, -71.0}, {45.0, 45.0}}) {
                const View v = view(yaw, pitch, 48, 40, 1.3);
                EXPECT_TRUE(identical(raycast(*volume, tf, v, skip), raycast(*volume, tf, v, full)))
                    << volume->info.dims[0] << " " << renderModeName(mode) << " " << yaw << " "
                    << pitch;
            }
    }
}

TEST(Raycast, skippingEmptySpaceChangesNoPixelOfAnMriHead) {
    const auto path = fovea::testing::mriPath("ch2.nii.gz");
    if (!path) GTEST_SKIP() << "ch2.nii.gz (mricron-data) not installed";
    const auto head = fovea::testing::readMri(*path);
    ASSERT_TRUE(head.has_value());
    RaycastOptions skip = exact(), full = exact();
    skip.skipEmpty = true;
    full.skipEmpty = false;
    for (const char* preset : {"mri-skin", "mri-brain"}) {
        const TransferFunction tf = transferFunctionPreset(preset);
        const View v = view(30, 15, 96, 96);
        const Image skipped = raycast(*head, tf, v, skip);
        EXPECT_TRUE(identical(skipped, raycast(*head, tf, v, full))) << preset;
        EXPECT_GT(skipped.at(48, 48).a, 0.1f) << preset;
    }
}

TEST(Raycast, threadsChangeNoPixel) {
    const Volume ml = marschnerLobb(41);
    for (const bool skipEmpty : {false, true}) {
        RaycastOptions options;
        options.skipEmpty = skipEmpty;
        const View v = view(25, -40, 37, 29);
        const Image one = raycast(ml, thresholdTf(), v, options);
        for (const int threads : {2, 3, 64}) {
            options.threads = threads;
            EXPECT_TRUE(identical(one, raycast(ml, thresholdTf(), v, options))) << threads;
        }
    }
}

TEST(Raycast, terminationAtTransmittanceTChangesNoChannelByMoreThanT) {
    const Volume ml = marschnerLobb(41);
    TransferFunction tf = thresholdTf();
    tf.points.back().a = 1; // opaque enough that rays do end early
    const View v = view(20, 10, 48, 48);
    const Image reference = raycast(ml, tf, v, exact());
    double largest = 0;
    for (const double t : {1.0 / 512, 0.05, 0.2}) {
        RaycastOptions options;
        options.terminationTransmittance = t;
        const double diff = maxChannelDifference(raycast(ml, tf, v, options), reference);
        EXPECT_LE(diff, t + 1e-6) << t;
        largest = std::max(largest, diff);
    }
    EXPECT_GT(largest, 0.0); // termination did happen
}

TEST(Raycast, oddImageSizesAndZoomFrameTheVolume) {
    const Volume cube = uniformVolume({32, 32, 32});
    const TransferFunction tf = constantTf(1, 1, 1, 0.05f);

    const Image one = raycast(cube, tf, view(10, 20, 1, 1));
    ASSERT_EQ(one.width(), 1);
    ASSERT_EQ(one.height(), 1);
    EXPECT_GT(one.at(0, 0).a, 0.5f);

    // 3 rows fit the cube's 32 mm: pixels are 32/3 mm, so the outer columns of 7 miss it.
    const Image wide = raycast(cube, tf, view(0, 0, 7, 3));
    ASSERT_EQ(wide.width(), 7);
    ASSERT_EQ(wide.height(), 3);
    EXPECT_GT(wide.at(3, 1).a, 0.5f);
    EXPECT_EQ(wide.at(0, 1).a, 0.0f);
    EXPECT_EQ(wide.at(6, 1).a, 0.0f);

    const Image in = raycast(cube, tf, view(0, 0, 16, 16, 2));
    for (const Rgba& p : in.pixels()) EXPECT_GT(p.a, 0.5f);

    const Image out = raycast(cube, tf, view(0, 0, 16, 16, 0.5));
    EXPECT_EQ(out.at(1, 1).a, 0.0f);
    EXPECT_EQ(out.at(14, 14).a, 0.0f);
    EXPECT_GT(out.at(8, 8).a, 0.5f);
}

TEST(Raycast, aGivenValueRangeIsWhatTheTransferFunctionSpans) {
    const Volume ml = marschnerLobb(41);
    const auto [lo, hi] = std::ranges::minmax(ml.voxels);
    const View v = view(30, 20);
    const Image own = raycast(ml, thresholdTf(), v);
    RaycastOptions same, wider;
    same.valueRange = std::array<double, 2>{double(lo), double(hi)};
    wider.valueRange = std::array<double, 2>{double(lo), 2.0 * hi};
    EXPECT_TRUE(identical(raycast(ml, thresholdTf(), v, same), own));
    // Over twice the range every value sits at half its normalized place: the threshold hides more.
    const Image dimmer = raycast(ml, thresholdTf(), v, wider);
    double alphaOwn = 0, alphaDimmer = 0;
    for (int y = 0; y < own.height(); ++y)
        for (int x = 0; x < own.width(); ++x) {
            alphaOwn += own.at(x, y).a;
            alphaDimmer += dimmer.at(x, y).a;
        }
    EXPECT_LT(alphaDimmer, 0.5 * alphaOwn);
    RaycastOptions reversed;
    reversed.valueRange = std::array<double, 2>{double(hi), double(lo)};
    EXPECT_THROW(raycast(ml, thresholdTf(), v, reversed), Error);
}

TEST(Raycast, refusesAnImpossibleViewOrVolume) {
    const Volume cube = uniformVolume({8, 8, 8});
    const TransferFunction tf = constantTf(1, 1, 1, 0.1f);
    EXPECT_THROW(raycast(cube, tf, view(0, 0, 0, 16)), Error);
    EXPECT_THROW(raycast(cube, tf, view(0, 0, 16, 16, 0)), Error);
    EXPECT_THROW(raycast(cube, tf, view(NAN, 0, 16, 16)), Error);
    EXPECT_THROW(raycast(Volume{}, tf, view(0, 0)), Error);
    Volume truncated = cube;
    truncated.voxels.pop_back();
    EXPECT_THROW(raycast(truncated, tf, view(0, 0)), Error);
    RaycastOptions zeroStep;
    zeroStep.stepVoxels = 0;
    EXPECT_THROW(raycast(cube, tf, view(0, 0), zeroStep), Error);
}

TEST(Raycast, marschnerLobbRenderMatchesItsPinnedChecksum) {
    // Pinned from this renderer on x86-64: the Marschner-Lobb phantom 41^3 u8, thresholdTf(),
    // yaw 30 pitch 20, 64x64, default options, XXH3-64 of toRgb8 over black. gcc 12 at -O0, -O2
    // and -O3 -march=native and clang 14 with -ffp-contract=fast all gave this value. A change here
    // means every accuracy figure moved: look at the image before re-pinning.
    const Image image = raycast(marschnerLobb(41), thresholdTf(), view(30, 20));
    const std::vector<uint8_t> rgb = toRgb8(image);
    EXPECT_EQ(XXH3_64bits(rgb.data(), rgb.size()), 0x959db15cd5dedf56ull);
}
