#include "error.h"
#include "phantoms.h"

#include <algorithm>
#include <cmath>
#include <gtest/gtest.h>
#include <numbers>

namespace fovea {
namespace {

constexpr double kPi = std::numbers::pi;

PhantomSpec spec(const std::string& kind, Dims dims, VoxelType type) {
    PhantomSpec s;
    s.kind = kind;
    s.dims = dims;
    s.type = type;
    return s;
}

TEST(MarschnerLobb, valuesOnTheAxisMatchTheAnalyticFormula) {
    // On x = y = 0, rho_r(0) = cos(2 pi f_M) = 1, so rho = (1 - sin(pi z / 2) + 2 alpha) / 2.5.
    const Volume v = readAll(*makePhantom(spec("marschner-lobb", {65, 65, 65}, VoxelType::U16)));
    for (int64_t k = 0; k < 65; ++k) {
        const double z = -1.0 + 2.0 * k / 64.0;
        const double rho = (1.0 - std::sin(kPi * z / 2.0) + 2 * 0.25) / (2 * 1.25);
        EXPECT_EQ(v.at(32, 32, k), std::llround(rho * 65535)) << "z index " << k;
    }
    EXPECT_EQ(v.at(32, 32, 0), 65535);                      // z = -1: rho = 1
    EXPECT_EQ(v.at(32, 32, 64), std::llround(0.2 * 65535)); // z = 1: rho = 0.2
}

TEST(MarschnerLobb, valueAtAnOffAxisPointMatchesTheFormulaWithOverriddenParameters) {
    PhantomSpec s = spec("marschner-lobb", {41, 41, 41}, VoxelType::U16);
    s.alpha = 0.5;
    s.frequency = 3.0;
    const Volume v = readAll(*makePhantom(s));
    const double x = -1.0 + 2.0 * 30 / 40, y = -1.0 + 2.0 * 7 / 40, z = -1.0 + 2.0 * 12 / 40;
    const double r = std::sqrt(x * x + y * y);
    const double rho =
        (1 - std::sin(kPi * z / 2) + 0.5 * (1 + std::cos(2 * kPi * 3.0 * std::cos(kPi * r / 2)))) /
        (2 * 1.5);
    EXPECT_EQ(v.at(30, 7, 12), std::llround(rho * 65535));
}

TEST(MarschnerLobb, isSymmetricInXAndYAndUnderTheirExchange) {
    const Volume v = readAll(*makePhantom(spec("marschner-lobb", {24, 24, 9}, VoxelType::U8)));
    for (int64_t z = 0; z < 9; ++z)
        for (int64_t y = 0; y < 24; ++y)
            for (int64_t x = 0; x < 24; ++x) {
                ASSERT_EQ(v.at(x, y, z), v.at(23 - x, y, z));
                ASSERT_EQ(v.at(x, y, z), v.at(x, 23 - y, z));
                ASSERT_EQ(v.at(x, y, z), v.at(y, x, z));
            }
}

TEST(MarschnerLobb, spansTheTypesRangeForEveryType) {
    for (const VoxelType type : {VoxelType::U8, VoxelType::I16, VoxelType::U16}) {
        SCOPED_TRACE(std::string(voxelTypeName(type)));
        const Volume v = readAll(*makePhantom(spec("marschner-lobb", {41, 41, 41}, type)));
        int32_t lo = v.voxels[0], hi = v.voxels[0];
        for (const int32_t x : v.voxels) lo = std::min(lo, x), hi = std::max(hi, x);
        const double range = static_cast<double>(voxelTypeMax(type) - voxelTypeMin(type));
        EXPECT_EQ(hi, voxelTypeMax(type)); // rho = 1 at (0, 0, -1), a grid point
        EXPECT_GE(lo, voxelTypeMin(type));
        EXPECT_LT(lo - voxelTypeMin(type), 0.02 * range); // rho near 0 close to z = 1
        EXPECT_EQ(v.info.storedType, type);
    }
}

TEST(SheppLogan, hasTheKnownValuesOfItsEllipsoids) {
    // 21 samples per axis put grid points at -1, -0.9, ..., 1.
    const Volume v = readAll(*makePhantom(spec("shepp-logan", {21, 21, 21}, VoxelType::U8)));
    EXPECT_EQ(v.at(10, 10, 10), std::llround(0.2 * 255)); // brain: 1 - 0.8
    EXPECT_EQ(v.at(10, 19, 10), 255);                     // skull at y = 0.9
    EXPECT_EQ(v.at(0, 0, 0), 0);                          // outside the head
    EXPECT_EQ(v.at(20, 20, 20), 0);
    const Volume original = readAll(*makePhantom([] {
        PhantomSpec s = spec("shepp-logan", {21, 21, 21}, VoxelType::U8);
        s.modifiedContrast = false;
        return s;
    }()));
    EXPECT_EQ(original.at(10, 10, 10), std::llround((2.0 - 0.98) / 2.0 * 255));
    EXPECT_EQ(original.at(10, 19, 10), 255);
}

TEST(SheppLogan, ventriclesAreDarkerThanTheBrainAroundThem) {
    // Ellipsoid 3 is centred at (-0.22, 0, -0.25) and cancels the brain's 0.2 to 0.
    const Volume v = readAll(*makePhantom(spec("shepp-logan", {101, 101, 101}, VoxelType::U16)));
    const auto at = [&](double x, double y, double z) {
        const auto index = [](double c) { return static_cast<int64_t>(std::lround((c + 1) * 50)); };
        return v.at(index(x), index(y), index(z));
    };
    EXPECT_EQ(at(-0.22, 0.0, -0.26), 0);
    EXPECT_EQ(at(0.22, 0.0, -0.26), 0);
    EXPECT_EQ(at(0.0, -0.3, 0.0), std::llround(0.2 * 65535));
}

// The plain reference: per voxel, sum the intensity of every ellipsoid containing it (Kak & Slaney
// table 3.2 geometry, Yu-Ye-Wang intensities), written independently of the row-interval code.
double sheppLoganReference(double x, double y, double z) {
    struct E {
        double cx, cy, cz, a, b, c, phi, value;
    };
    static const E table[] = {
        {0, 0, 0, 0.69, 0.92, 0.9, 0, 1.0},
        {0, 0, 0, 0.6624, 0.874, 0.88, 0, -0.8},
        {-0.22, 0, -0.25, 0.41, 0.16, 0.21, 108, -0.2},
        {0.22, 0, -0.25, 0.31, 0.11, 0.22, 72, -0.2},
        {0, 0.35, -0.25, 0.21, 0.25, 0.5, 0, 0.2},
        {0, 0.1, -0.25, 0.046, 0.046, 0.046, 0, 0.2},
        {-0.08, -0.65, -0.25, 0.046, 0.023, 0.02, 0, 0.1},
        {0.06, -0.65, -0.25, 0.046, 0.023, 0.02, 90, 0.1},
        {0.06, -0.105, 0.625, 0.056, 0.04, 0.1, 90, 0.2},
        {0, 0.1, 0.625, 0.056, 0.056, 0.1, 0, -0.2},
    };
    double sum = 0;
    for (const E& e : table) {
        const double t = e.phi * kPi / 180, dx = x - e.cx, dy = y - e.cy, dz = z - e.cz;
        const double u = std::cos(t) * dx + std::sin(t) * dy;
        const double v = -std::sin(t) * dx + std::cos(t) * dy;
        if ((u / e.a) * (u / e.a) + (v / e.b) * (v / e.b) + (dz / e.c) * (dz / e.c) <= 1)
            sum += e.value;
    }
    return sum;
}

TEST(SheppLogan, matchesAPerVoxelPointInEllipsoidReference) {
    const Dims d{45, 39, 51};
    const Volume v = readAll(*makePhantom(spec("shepp-logan", d, VoxelType::U16)));
    int64_t mismatches = 0;
    for (int64_t z = 0; z < d[2]; ++z)
        for (int64_t y = 0; y < d[1]; ++y)
            for (int64_t x = 0; x < d[0]; ++x) {
                const double ref =
                    sheppLoganReference(-1 + 2.0 * x / (d[0] - 1), -1 + 2.0 * y / (d[1] - 1),
                                        -1 + 2.0 * z / (d[2] - 1));
                const int64_t want = std::llround(std::clamp(ref, 0.0, 1.0) * 65535);
                mismatches += v.at(x, y, z) != want;
            }
    // Both decide "inside" in floating point; a voxel exactly on a surface may round either way.
    EXPECT_LE(mismatches, 2);
}

TEST(MarschnerLobb, matchesTheFormulaAtEveryVoxel) {
    const Dims d{23, 30, 17};
    const Volume v = readAll(*makePhantom(spec("marschner-lobb", d, VoxelType::U16)));
    for (int64_t z = 0; z < d[2]; ++z)
        for (int64_t y = 0; y < d[1]; ++y)
            for (int64_t x = 0; x < d[0]; ++x) {
                const double xc = -1 + 2.0 * x / (d[0] - 1), yc = -1 + 2.0 * y / (d[1] - 1),
                             zc = -1 + 2.0 * z / (d[2] - 1);
                const double r = std::sqrt(xc * xc + yc * yc);
                const double rho = (1 - std::sin(kPi * zc / 2) +
                                    0.25 * (1 + std::cos(2 * kPi * 6 * std::cos(kPi * r / 2)))) /
                                   2.5;
                ASSERT_NEAR(v.at(x, y, z), rho * 65535, 0.5 + 1e-6) << x << "," << y << "," << z;
            }
}

TEST(Phantoms, areDeterministic) {
    for (const char* kind : {"marschner-lobb", "shepp-logan"}) {
        const Volume a = readAll(*makePhantom(spec(kind, {19, 23, 17}, VoxelType::I16)));
        const Volume b = readAll(*makePhantom(spec(kind, {19, 23, 17}, VoxelType::I16)));
        EXPECT_EQ(a.voxels, b.voxels) << kind;
    }
}

TEST(Phantoms, aSubBoxEqualsTheSameRegionOfAWholeRead) {
    for (const char* kind : {"marschner-lobb", "shepp-logan"})
        for (const VoxelType type : {VoxelType::U8, VoxelType::I16, VoxelType::U16}) {
            SCOPED_TRACE(std::string(kind) + " " + std::string(voxelTypeName(type)));
            const auto source = makePhantom(spec(kind, {37, 29, 31}, type));
            const Volume whole = readAll(*source);
            for (const Box& box : {Box{{0, 0, 0}, {1, 1, 1}}, Box{{5, 7, 9}, {13, 11, 3}},
                                   Box{{36, 28, 30}, {1, 1, 1}}, Box{{20, 0, 10}, {17, 29, 21}}}) {
                std::vector<int32_t> part(
                    static_cast<size_t>(box.size[0] * box.size[1] * box.size[2]));
                source->readBox(box, part);
                size_t i = 0;
                for (int64_t z = 0; z < box.size[2]; ++z)
                    for (int64_t y = 0; y < box.size[1]; ++y)
                        for (int64_t x = 0; x < box.size[0]; ++x)
                            ASSERT_EQ(part[i++], whole.at(box.origin[0] + x, box.origin[1] + y,
                                                          box.origin[2] + z));
            }
        }
}

TEST(Phantoms, aVeryLargePhantomCostsNothingUntilRead) {
    // 1024^3 u16 is 2 GiB as a file; making it and reading one box must be instant and small.
    const auto source = makePhantom(parsePhantomSpec("shepp-logan:1024x1024x1024:u16"));
    EXPECT_EQ(source->info().dims, (Dims{1024, 1024, 1024}));
    std::vector<int32_t> box(8 * 8 * 8);
    source->readBox(Box{{508, 508, 508}, {8, 8, 8}}, box);
    EXPECT_EQ(box[0], std::llround(0.2 * 65535));
}

TEST(Phantoms, describeWhatTheyAre) {
    const auto ml = makePhantom(parsePhantomSpec("marschner-lobb:8x8x8:u8"));
    EXPECT_NE(ml->info().description.find("Marschner-Lobb"), std::string::npos);
    const auto sl = makePhantom(parsePhantomSpec("shepp-logan:8x8x8:u8"));
    EXPECT_NE(sl->info().description.find("Shepp-Logan"), std::string::npos);
}

TEST(PhantomSpec, parsesKindDimsTypeAndParameters) {
    const PhantomSpec a = parsePhantomSpec("marschner-lobb:64x32x16:u8");
    EXPECT_EQ(a.kind, "marschner-lobb");
    EXPECT_EQ(a.dims, (Dims{64, 32, 16}));
    EXPECT_EQ(a.type, VoxelType::U8);
    const PhantomSpec b = parsePhantomSpec("shepp-logan:256x256x256:u16");
    EXPECT_EQ(b.kind, "shepp-logan");
    EXPECT_EQ(b.type, VoxelType::U16);
    EXPECT_TRUE(b.modifiedContrast);
    const PhantomSpec c = parsePhantomSpec("ml:41:i16:alpha=0.5,fm=3");
    EXPECT_EQ(c.dims, (Dims{41, 41, 41}));
    EXPECT_EQ(c.alpha, 0.5);
    EXPECT_EQ(c.frequency, 3.0);
    const PhantomSpec d = parsePhantomSpec("shepp-logan:8x8x8::contrast=original,spacing=0.5x1x2");
    EXPECT_EQ(d.type, VoxelType::U8);
    EXPECT_FALSE(d.modifiedContrast);
    EXPECT_EQ(d.spacing, (Spacing{0.5, 1, 2}));
    EXPECT_EQ(makePhantom(d)->info().spacing, (Spacing{0.5, 1, 2}));
}

TEST(PhantomSpec, rejectsBadTextWithTheReason) {
    const std::pair<const char*, const char*> cases[] = {
        {"teapot:64x64x64:u8", "unknown kind"},
        {"marschner-lobb", "expected kind:dims"},
        {"marschner-lobb:64x64:u8", "dims must be XxYxZ"},
        {"marschner-lobb:64xAx64:u8", "dims must be integers"},
        {"marschner-lobb:64x0x64:u8", "a dimension is zero"},
        {"marschner-lobb:64x64x64:f32", "type must be"},
        {"marschner-lobb:64x64x64:u8:beta=2", "unknown parameter 'beta'"},
        {"shepp-logan:8x8x8:u8:contrast=loud", "contrast is modified or original"},
    };
    for (const auto& [text, reason] : cases) {
        try {
            parsePhantomSpec(text);
            ADD_FAILURE() << text << " was accepted";
        } catch (const Error& e) {
            EXPECT_NE(std::string(e.what()).find(reason), std::string::npos)
                << text << ": " << e.what();
        }
    }
}

TEST(PhantomSpec, tellsPhantomSpecsFromFileNames) {
    EXPECT_TRUE(isPhantomSpec("shepp-logan:64x64x64:u8"));
    EXPECT_TRUE(isPhantomSpec("marschner-lobb:8"));
    EXPECT_FALSE(isPhantomSpec("head.nii.gz"));
    EXPECT_FALSE(isPhantomSpec("C:/data/head.nii"));
}

TEST(Phantoms, refuseFloatTypes) {
    EXPECT_THROW(makePhantom(spec("shepp-logan", {4, 4, 4}, VoxelType::F32)), Error);
}

} // namespace
} // namespace fovea
