#include "error.h"
#include "test_util.h"
#include "transfer_function.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <random>

using namespace fovea;
using fovea::testing::errorOf;
using fovea::testing::TempDir;

namespace {

VolumeInfo mriInfo() {
    VolumeInfo info;
    info.storedType = VoxelType::U8;
    return info;
}

// CT as many scanners store it: unsigned value = HU + 1024.
VolumeInfo ctInfo() {
    VolumeInfo info;
    info.storedType = VoxelType::U16;
    info.offset = -1024;
    return info;
}

TransferFunction constant(float r, float g, float b, float a,
                          RenderMode mode = RenderMode::EmissionAbsorption) {
    TransferFunction tf;
    tf.name = "constant";
    tf.points = {{0, r, g, b, a}};
    tf.mode = mode;
    return tf;
}

ClassifyTable tableFor(const TransferFunction& tf) {
    return ClassifyTable(tf, mriInfo(), 0, 255, 1, 1);
}

// Stored value a bin stands for, the inverse of bin().
float valueOfBin(int b, double valueMin, double valueMax) {
    return static_cast<float>(valueMin + b * (valueMax - valueMin) / (ClassifyTable::kBins - 1));
}

struct Accum {
    double r = 0, g = 0, b = 0, a = 0;
};

Accum explicitSteps(const Rgba& s, int64_t n) {
    Accum acc;
    for (int64_t i = 0; i < n; ++i) {
        const double t = 1 - acc.a;
        acc = {acc.r + t * s.r, acc.g + t * s.g, acc.b + t * s.b, acc.a + t * s.a};
    }
    return acc;
}

void expectClosedFormMatchesExplicitSteps(float alpha) {
    const ClassifyTable table = tableFor(constant(0.9f, 0.5f, 0.2f, alpha));
    const Rgba s = table.sample(100);
    ASSERT_NEAR(s.a, alpha, 1e-7 + 1e-6 * alpha);
    for (int64_t n : {1, 2, 3, 16, 1024}) {
        const Accum want = explicitSteps(s, n);
        const Rgba got = table.run(100, n);
        EXPECT_NEAR(got.r, want.r, 1e-6) << "alpha " << alpha << " n " << n;
        EXPECT_NEAR(got.g, want.g, 1e-6) << "alpha " << alpha << " n " << n;
        EXPECT_NEAR(got.b, want.b, 1e-6) << "alpha " << alpha << " n " << n;
        EXPECT_NEAR(got.a, want.a, 1e-6) << "alpha " << alpha << " n " << n;
    }
}

nlohmann::json toJson(const TransferFunction& tf) {
    nlohmann::json points = nlohmann::json::array();
    for (const auto& p : tf.points) points.push_back({p.value, p.r, p.g, p.b, p.a});
    return {{"name", tf.name},
            {"units", tf.units == TransferFunction::Units::Normalized ? "normalized" : "physical"},
            {"mode", std::string(renderModeName(tf.mode))},
            {"points", points}};
}

// Opacity accumulated front to back along the y axis through (x, z), one sample per voxel.
double columnOpacity(const Volume& volume, const ClassifyTable& table, int64_t x, int64_t z,
                     int64_t yEnd = -1) {
    Rgba acc;
    for (int64_t y = 0; y < (yEnd < 0 ? volume.info.dims[1] : yEnd); ++y)
        acc = over(acc, table.sample(static_cast<float>(volume.at(x, y, z))));
    return acc.a;
}

} // namespace

TEST(TransferFunction, renderModesHaveTheirCommandLineNames) {
    EXPECT_EQ(renderModeName(RenderMode::EmissionAbsorption), "ea");
    EXPECT_EQ(renderModeName(RenderMode::Mip), "mip");
    EXPECT_EQ(renderModeName(RenderMode::Xray), "xray");
}

TEST(TransferFunction, everyPresetLoadsWithOpaqueBinsAndTransparentBackground) {
    const auto names = transferFunctionPresetNames();
    ASSERT_EQ(names.size(), 5u);
    for (std::string_view name : names) {
        const TransferFunction tf = loadTransferFunction(std::string(name));
        EXPECT_EQ(tf.name, name);
        ASSERT_FALSE(tf.points.empty()) << name;
        const bool mri = name.starts_with("mri-");
        EXPECT_EQ(tf.units,
                  mri ? TransferFunction::Units::Normalized : TransferFunction::Units::Physical)
            << name;
        const VolumeInfo info = mri ? mriInfo() : ctInfo();
        const double hi = mri ? 255 : 4095;
        const ClassifyTable table(tf, info, 0, hi, 1, 1);
        EXPECT_FALSE(table.transparent(0, static_cast<float>(hi))) << name;
        // Air: stored 0 .. 5 in the MRI heads, -1024 .. -900 HU in CT.
        EXPECT_TRUE(table.transparent(0, mri ? 5.0f : 124.0f)) << name;
        float maxAlpha = 0;
        for (int b = 0; b < ClassifyTable::kBins; ++b)
            maxAlpha = std::max(maxAlpha, table.sample(valueOfBin(b, 0, hi)).a);
        EXPECT_GT(maxAlpha, 0.01f) << name;
    }
}

TEST(TransferFunction, unknownPresetErrorListsThePresets) {
    const std::string message = errorOf([] { transferFunctionPreset("mri-bone"); });
    EXPECT_NE(message.find("mri-bone"), std::string::npos) << message;
    EXPECT_NE(message.find("ct-soft-tissue"), std::string::npos) << message;
}

TEST(TransferFunction, ctBoneIsTransparentBelowTwoHundredAndOpaqueFromFourHundredHu) {
    const ClassifyTable table(transferFunctionPreset("ct-bone"), ctInfo(), 0, 4095, 1, 1);
    EXPECT_TRUE(table.transparent(0, 1024 + 199));
    EXPECT_GE(table.sample(1024 + 400).a, 0.75f);
    EXPECT_GE(table.sample(1024 + 1500).a, 0.85f);
}

TEST(TransferFunction, ctSoftTissueIsTranslucentOverTheOrganRange) {
    const ClassifyTable table(transferFunctionPreset("ct-soft-tissue"), ctInfo(), 0, 4095, 1, 1);
    EXPECT_TRUE(table.transparent(0, 1024 - 250));
    for (int hu = -100; hu <= 100; hu += 10) {
        const Rgba s = table.sample(static_cast<float>(1024 + hu));
        EXPECT_GT(s.a, 0.0f) << hu;
        EXPECT_LT(s.a, 0.1f) << hu;
        EXPECT_GT(s.r, s.b) << hu; // reddish
    }
    EXPECT_LT(table.sample(1024 + 1000).a, 0.05f); // bone faint
}

TEST(TransferFunction, mriPresetsSuitTheHead) {
    const auto path = fovea::testing::mriPath("ch2.nii.gz");
    const auto volume = path ? fovea::testing::readMri(*path) : std::nullopt;
    if (!volume) GTEST_SKIP() << "mricron-data not installed";
    const auto [lo, hi] = std::minmax_element(volume->voxels.begin(), volume->voxels.end());
    const int64_t cx = volume->info.dims[0] / 2, cz = volume->info.dims[2] / 2;
    struct Expect {
        std::string_view name;
        double minCentre, maxCentre;
    };
    // The surface preset stops a ray at the scalp; the translucent ones let a central ray through
    // the whole head keep part of what lies behind.
    for (const Expect& e : {Expect{"mri-grey", 0.3, 0.995}, Expect{"mri-skin", 0.99, 1.0},
                            Expect{"mri-brain", 0.3, 0.995}}) {
        const ClassifyTable table(transferFunctionPreset(e.name), volume->info, *lo, *hi, 1, 1);
        const double centre = columnOpacity(*volume, table, cx, cz);
        EXPECT_GE(centre, e.minCentre) << e.name;
        EXPECT_LE(centre, e.maxCentre) << e.name;
        EXPECT_EQ(columnOpacity(*volume, table, 2, cz), 0.0) << e.name << ": air beside the head";
    }
    // ...and within a few millimetres of the scalp.
    const ClassifyTable skin(transferFunctionPreset("mri-skin"), volume->info, *lo, *hi, 1, 1);
    int64_t scalp = 0;
    while (scalp < volume->info.dims[1] && volume->at(cx, scalp, cz) == 0) ++scalp;
    EXPECT_GT(columnOpacity(*volume, skin, cx, cz, scalp + 4), 0.9);
}

TEST(TransferFunction, jsonParseRoundTripsEveryPresetAndMode) {
    for (std::string_view name : transferFunctionPresetNames())
        for (RenderMode mode :
             {RenderMode::EmissionAbsorption, RenderMode::Mip, RenderMode::Xray}) {
            TransferFunction tf = transferFunctionPreset(name);
            tf.mode = mode;
            const TransferFunction back = parseTransferFunctionJson(toJson(tf).dump(), "rt.json");
            EXPECT_EQ(back.name, tf.name);
            EXPECT_EQ(back.units, tf.units);
            EXPECT_EQ(back.mode, tf.mode);
            ASSERT_EQ(back.points.size(), tf.points.size());
            for (size_t i = 0; i < tf.points.size(); ++i) {
                EXPECT_EQ(back.points[i].value, tf.points[i].value);
                EXPECT_EQ(back.points[i].r, tf.points[i].r);
                EXPECT_EQ(back.points[i].g, tf.points[i].g);
                EXPECT_EQ(back.points[i].b, tf.points[i].b);
                EXPECT_EQ(back.points[i].a, tf.points[i].a);
            }
        }
}

TEST(TransferFunction, jsonWithoutNameUnitsOrModeTakesTheDefaults) {
    const TransferFunction tf =
        parseTransferFunctionJson(R"({"points": [[0.5, 1, 0, 0, 0.25]]})", "mine.json");
    EXPECT_EQ(tf.name, "mine.json");
    EXPECT_EQ(tf.units, TransferFunction::Units::Normalized);
    EXPECT_EQ(tf.mode, RenderMode::EmissionAbsorption);
    ASSERT_EQ(tf.points.size(), 1u);
    EXPECT_EQ(tf.points[0].a, 0.25f);
}

TEST(TransferFunction, malformedJsonIsRefusedNamingTheFileAndTheProblem) {
    struct Case {
        const char* json;
        const char* problem;
    };
    const Case cases[] = {
        {"{\"points\": [[0, 1, 1, 1, 1]", "not JSON"},
        {"not json at all", "not JSON"},
        {"[[0, 1, 1, 1, 1]]", "object"},
        {R"({"units": "normalized"})", "no \"points\""},
        {R"({"points": []})", "at least one point"},
        {R"({"points": {"0": 1}})", "array"},
        {R"({"points": [[0, 1, 1, 1]]})", "[value, r, g, b, a]"},
        {R"({"points": [0.5]})", "[value, r, g, b, a]"},
        {R"({"points": [[0, 1, 1, "1", 1]]})", "not a number"},
        {R"({"points": [[0.5, 1, 1, 1, 1], [0.5, 1, 1, 1, 1]]})", "does not increase"},
        {R"({"points": [[0.6, 1, 1, 1, 1], [0.5, 1, 1, 1, 1]]})", "does not increase"},
        {R"({"points": [[0, 1.5, 1, 1, 1]]})", "[0, 1]"},
        {R"({"points": [[0, 1, 1, 1, -0.1]]})", "[0, 1]"},
        {R"({"points": [[1e400, 1, 1, 1, 1]]})", "1e400"},
        {R"({"points": [[0, 1, 1, 1, 1]], "units": "hounsfield"})", "unknown units"},
        {R"({"points": [[0, 1, 1, 1, 1]], "units": 2})", "unknown units"},
        {R"({"points": [[0, 1, 1, 1, 1]], "mode": "dvr"})", "unknown mode"},
        {R"({"points": [[0, 1, 1, 1, 1]], "name": 3})", "name"},
        {R"({"points": [[0, 1, 1, 1, 1]], "opacity": 1})", "unknown key"},
    };
    for (const Case& c : cases) {
        const std::string message =
            errorOf([&] { parseTransferFunctionJson(c.json, "bad-tf.json"); });
        EXPECT_NE(message.find("bad-tf.json"), std::string::npos) << c.json << ": " << message;
        EXPECT_NE(message.find(c.problem), std::string::npos) << c.json << ": " << message;
    }
}

TEST(TransferFunction, loadReadsAFileAndNamesAMissingOne) {
    TempDir dir;
    const std::string path = dir.file("tf.json");
    fovea::testing::writeFile(path, R"({"name": "bones", "units": "physical", "mode": "mip",
                                        "points": [[-1000, 0, 0, 0, 0], [300, 1, 1, 1, 1]]})");
    const TransferFunction tf = loadTransferFunction(path);
    EXPECT_EQ(tf.name, "bones");
    EXPECT_EQ(tf.units, TransferFunction::Units::Physical);
    EXPECT_EQ(tf.mode, RenderMode::Mip);
    ASSERT_EQ(tf.points.size(), 2u);

    const std::string missing = errorOf([&] { loadTransferFunction(dir.file("nope.json")); });
    EXPECT_NE(missing.find("nope.json"), std::string::npos) << missing;
    EXPECT_NE(missing.find("mri-grey"), std::string::npos) << missing;

    fovea::testing::writeFile(dir.file("broken.json"), "{");
    const std::string broken = errorOf([&] { loadTransferFunction(dir.file("broken.json")); });
    EXPECT_NE(broken.find("broken.json"), std::string::npos) << broken;
    EXPECT_NE(broken.find("not JSON"), std::string::npos) << broken;
}

TEST(TransferFunction, tableInterpolatesLinearlyAndIsConstantBeyondTheEnds) {
    TransferFunction tf;
    tf.points = {{0.25, 0, 0, 0, 0}, {0.75, 1, 0.5, 0, 0.5}};
    const ClassifyTable table(tf, mriInfo(), 100, 200, 1, 1);
    EXPECT_EQ(table.sample(100).a, 0.0f);
    EXPECT_EQ(table.sample(110).a, 0.0f);
    const Rgba mid = table.sample(150);
    EXPECT_NEAR(mid.a, 0.25, 1e-3);
    EXPECT_NEAR(mid.r, 0.5 * 0.25, 1e-3); // premultiplied
    EXPECT_NEAR(mid.g, 0.25 * 0.25, 1e-3);
    EXPECT_NEAR(table.sample(190).a, 0.5, 1e-6);
    EXPECT_NEAR(table.sample(1e6f).a, 0.5, 1e-6);
    EXPECT_EQ(table.sample(-1e6f).a, 0.0f);
}

TEST(TransferFunction, emptyValueRangeIsWidenedNotDividedByZero) {
    const ClassifyTable table(constant(1, 1, 1, 0.5f), mriInfo(), 7, 7, 1, 1);
    EXPECT_NEAR(table.sample(7).a, 0.5, 1e-6);
    EXPECT_FALSE(table.transparent(7, 7));
}

TEST(TransferFunction, opacityCorrectionForStepTwoSquaresTheTransmittance) {
    for (float a : {0.0f, 1e-6f, 0.1f, 0.5f, 0.9f, 1.0f}) {
        const ClassifyTable table(constant(1, 0.5f, 0.25f, a), mriInfo(), 0, 255, 2, 1);
        const double want = 1 - (1 - static_cast<double>(a)) * (1 - static_cast<double>(a));
        const Rgba s = table.sample(10);
        EXPECT_NEAR(s.a, want, 1e-7 + 1e-6 * want) << a;
        EXPECT_NEAR(s.g, 0.5 * want, 1e-7 + 1e-6 * want) << a;
        const ClassifyTable half(constant(1, 1, 1, a), mriInfo(), 0, 255, 0.5, 1);
        EXPECT_NEAR(half.run(10, 2).a, a, 1e-6) << "two half steps make one reference step";
    }
}

TEST(TransferFunction, closedFormEqualsExplicitStepsNearTransparent) {
    for (float a : {1e-7f, 1e-3f, 0.1f}) expectClosedFormMatchesExplicitSteps(a);
}

TEST(TransferFunction, closedFormEqualsExplicitStepsNearOpaque) {
    for (float a : {0.5f, 0.999f, 1.0f - 1e-7f, 1.0f}) expectClosedFormMatchesExplicitSteps(a);
}

TEST(TransferFunction, longRunsStayFiniteAndBounded) {
    for (float a : {0.0f, 1e-8f, 1e-3f, 0.5f, 1.0f - 1e-7f, 1.0f})
        for (RenderMode mode : {RenderMode::EmissionAbsorption, RenderMode::Xray}) {
            const Rgba s = tableFor(constant(1, 0.7f, 0.3f, a, mode)).run(50, int64_t{1} << 20);
            for (float c : {s.r, s.g, s.b, s.a}) {
                EXPECT_TRUE(std::isfinite(c)) << a;
                EXPECT_GE(c, 0.0f) << a;
                EXPECT_LE(c, 1.0f) << a;
            }
            EXPECT_LE(s.r, s.a) << "premultiplied colour cannot exceed its opacity";
            if (a >= 1e-3f) {
                EXPECT_NEAR(s.a, 1.0f, 1e-6) << a;
            }
        }
}

TEST(TransferFunction, tinyAlphaIsNotLostInALongRun) {
    // In float 1 - 1e-8 rounds to 1, so a naive 1 - (1 - α)^n would give 0.
    const ClassifyTable table = tableFor(constant(1, 0.5f, 0.25f, 1e-8f));
    const Rgba s = table.run(50, 1024);
    const double want = -std::expm1(1024 * std::log1p(-static_cast<double>(1e-8f)));
    EXPECT_NEAR(want, 1.024e-5, 1e-9);
    EXPECT_NEAR(s.a, want, 1e-3 * want);
    EXPECT_NEAR(s.g, 0.5 * want, 1e-3 * want);
    EXPECT_NEAR(s.b, 0.25 * want, 1e-3 * want);
}

TEST(TransferFunction, zeroOrNegativeRunsAreNothing) {
    const ClassifyTable table = tableFor(constant(1, 1, 1, 0.5f));
    EXPECT_EQ(table.run(10, 0), Rgba{});
    EXPECT_EQ(table.run(10, -3), Rgba{});
    EXPECT_EQ(tableFor(constant(1, 1, 1, 0)).run(10, 100), Rgba{});
}

TEST(TransferFunction, mipRunIsTheSingleSample) {
    const ClassifyTable table = tableFor(constant(1, 0.5f, 0.25f, 0.3f, RenderMode::Mip));
    EXPECT_EQ(table.mode(), RenderMode::Mip);
    EXPECT_EQ(table.run(10, 1000), table.sample(10));
    const ClassifyTable ea = tableFor(constant(1, 0.5f, 0.25f, 0.3f));
    EXPECT_EQ(table.sample(10), ea.sample(10)) << "MIP entries are the EA entries";
}

TEST(TransferFunction, xrayEntriesAreGreyOpacity) {
    TransferFunction tf = transferFunctionPreset("ct-soft-tissue");
    tf.mode = RenderMode::Xray;
    const ClassifyTable table(tf, ctInfo(), 0, 4095, 1, 1);
    EXPECT_EQ(table.mode(), RenderMode::Xray);
    bool someOpaque = false;
    for (int b = 0; b < ClassifyTable::kBins; ++b) {
        const Rgba s = table.sample(valueOfBin(b, 0, 4095));
        EXPECT_EQ(s.r, s.a);
        EXPECT_EQ(s.g, s.a);
        EXPECT_EQ(s.b, s.a);
        someOpaque = someOpaque || s.a > 0;
    }
    EXPECT_TRUE(someOpaque);
    // Over compositing of grey entries is absorption: 1 - exp(-Σ σ·Δ) = 1 - (1 - α)^n.
    const Rgba run = table.run(1024 + 40, 7);
    const double a = table.sample(1024 + 40).a;
    EXPECT_NEAR(run.a, 1 - std::pow(1 - a, 7), 1e-6);
    EXPECT_EQ(run.r, run.a);
}

TEST(TransferFunction, transparentAgreesWithABruteForceScan) {
    TransferFunction tf;
    tf.points = {{0.0, 1, 1, 1, 0},     {0.2, 1, 1, 1, 0},    {0.2001, 1, 1, 1, 0.3},
                 {0.3, 1, 1, 1, 0.3},   {0.3001, 1, 1, 1, 0}, {0.6, 1, 1, 1, 0},
                 {0.62, 1, 1, 1, 1e-6}, {0.7, 1, 1, 1, 0}};
    const double vmin = -50, vmax = 1000;
    const ClassifyTable table(tf, mriInfo(), vmin, vmax, 1, 1);
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> value(-100, 1100);
    int transparentCount = 0;
    for (int i = 0; i < 3000; ++i) {
        float lo = value(rng), hi = i % 10 == 0 ? lo : value(rng);
        const bool got = table.transparent(lo, hi);
        if (lo > hi) std::swap(lo, hi);
        bool want = true;
        for (int b = table.bin(lo); b <= table.bin(hi); ++b)
            want = want && table.sample(valueOfBin(b, vmin, vmax)).a == 0;
        ASSERT_EQ(got, want) << lo << " .. " << hi;
        transparentCount += got;
    }
    EXPECT_GT(transparentCount, 100);
    EXPECT_LT(transparentCount, 2900);
    EXPECT_FALSE(table.transparent(std::nanf(""), 10));
    EXPECT_FALSE(table.transparent(10, std::nanf("")));
    EXPECT_TRUE(ClassifyTable().transparent(0, 1));
}

TEST(TransferFunction, physicalUnitsHonourScaleAndOffset) {
    TransferFunction tf;
    tf.units = TransferFunction::Units::Physical;
    tf.points = {{299, 1, 1, 1, 0}, {301, 1, 1, 1, 1}};
    // stored = HU + 1024
    const ClassifyTable ct(tf, ctInfo(), 0, 4095, 1, 1);
    EXPECT_EQ(ct.sample(1024 + 299).a, 0.0f);
    EXPECT_NEAR(ct.sample(1024 + 300).a, 0.5, 1e-6);
    EXPECT_EQ(ct.sample(1024 + 301).a, 1.0f);
    EXPECT_TRUE(ct.transparent(0, 1024 + 299));
    // stored = (HU + 1000) / 2
    VolumeInfo scaled;
    scaled.scale = 2;
    scaled.offset = -1000;
    const ClassifyTable half(tf, scaled, 0, 4095, 1, 1);
    EXPECT_EQ(half.sample(649).a, 0.0f);        // 298 HU
    EXPECT_NEAR(half.sample(650).a, 0.5, 1e-6); // 300 HU
    EXPECT_EQ(half.sample(651).a, 1.0f);        // 302 HU
}

TEST(TransferFunction, normalizedUnitsSpanTheStoredRange) {
    TransferFunction tf;
    tf.points = {{0, 1, 1, 1, 0}, {1, 1, 1, 1, 1}};
    const ClassifyTable table(tf, ctInfo(), -200, 800, 1, 1);
    EXPECT_EQ(table.sample(-200).a, 0.0f);
    EXPECT_NEAR(table.sample(300).a, 0.5, 1e-3);
    EXPECT_EQ(table.sample(800).a, 1.0f);
}

TEST(TransferFunction, tableRefusesAnUnsortedFunctionOrAnUnusableStep) {
    TransferFunction tf;
    tf.name = "handmade";
    tf.points = {{1, 1, 1, 1, 1}, {0, 1, 1, 1, 1}};
    const std::string unsorted = errorOf([&] { ClassifyTable(tf, mriInfo(), 0, 255, 1, 1); });
    EXPECT_NE(unsorted.find("handmade"), std::string::npos) << unsorted;
    EXPECT_NE(unsorted.find("does not increase"), std::string::npos) << unsorted;
    const std::string step =
        errorOf([&] { ClassifyTable(constant(1, 1, 1, 1), mriInfo(), 0, 255, 1, 0); });
    EXPECT_NE(step.find("step"), std::string::npos) << step;
}
