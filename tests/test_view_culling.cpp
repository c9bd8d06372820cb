// Culling by transfer function and sub-pixel deferral (src/core/view_culling.*): the decision
// matches what the renderers' classify tables show at every step, a culled node's descendants go
// too, and the final image of a culled schedule stays within 50 dB of the whole one.
#include "error.h"
#include "foveated_render.h"
#include "metrics.h"
#include "phantoms.h"
#include "prep.h"
#include "render_test_util.h"
#include "schedule.h"
#include "store.h"
#include "test_util.h"
#include "view_culling.h"

#include <gtest/gtest.h>
#include <random>
#include <set>

using namespace fovea;
using fovea::testing::TempDir;

namespace {

// Stored range 0 .. 4095: in normalized units bin b stands for b / 4095 exactly.
VolumeInfo info4095() {
    VolumeInfo info;
    info.dims = {16, 16, 16};
    return info;
}

TransparencyTest testFor(const TransferFunction& tf, PadMode pad = PadMode::Edge,
                         int32_t error = 0) {
    return TransparencyTest(tf, info4095(), 0, 4095, pad, error);
}

TransferFunction zeroEverywhere() {
    TransferFunction tf;
    tf.points = {{0, 1, 1, 1, 0}, {1, 1, 1, 1, 0}};
    return tf;
}

// Opaque at 0 (like an air-coloured fog), transparent on [0.2, 0.8], opaque above.
TransferFunction notch() {
    TransferFunction tf;
    tf.points = {{0, 1, 1, 1, 0.5f}, {0.1, 1, 1, 1, 0}, {0.9, 1, 1, 1, 0}, {1, 1, 1, 1, 0.5f}};
    return tf;
}

struct SmallStore {
    TempDir dir;
    std::string path;
    explicit SmallStore(PadMode pad = PadMode::Zero) {
        path = dir.file("v.fvs");
        // Air around a skull and softer tissue inside: large regions of one value, as in a head.
        PhantomSpec spec;
        spec.kind = "shepp-logan";
        spec.dims = {60, 64, 56};
        PrepOptions options;
        options.pad = pad;
        prepareStore(*makePhantom(spec), path, options);
    }
};

std::vector<NodeKey> keysOf(const Schedule& schedule) {
    std::vector<NodeKey> keys;
    for (const auto& it : schedule.iterations) keys.insert(keys.end(), it.begin(), it.end());
    return keys;
}

} // namespace

TEST(TransparencyTest, aRangeEndingOnTheBreakpointIsTransparentOneBinMoreIsNot) {
    // mri-grey: α is 0 up to 0.06 and rises after it; 0.06 · 4095 = 245.7, so bin 245 (0.0598)
    // is the last with α = 0 and bin 246 (0.0601) the first above.
    const TransparencyTest test = testFor(transferFunctionPreset("mri-grey"));
    EXPECT_TRUE(test.transparent(0, 245));
    EXPECT_FALSE(test.transparent(0, 246));
    EXPECT_TRUE(test.transparent(245, 245)); // a single value
    EXPECT_FALSE(test.transparent(246, 246));
    EXPECT_FALSE(test.transparent(4095, 4095));
    // Values beyond the stored range clamp to its end bins, as a renderer's lookups do.
    EXPECT_TRUE(test.transparent(-100, 0));
}

TEST(TransparencyTest, aFunctionZeroEverywhereCullsEveryRangeAndAnOpaqueOneNone) {
    EXPECT_TRUE(testFor(zeroEverywhere()).transparent(0, 4095));
    TransferFunction opaque;
    opaque.points = {{0, 1, 1, 1, 0.001f}};
    EXPECT_FALSE(testFor(opaque).transparent(7, 7));
}

TEST(TransparencyTest, agreesWithTheClassifyTableAtEveryStepAndInEveryMode) {
    // Each random range the test calls transparent classifies to zero opacity in every bin at
    // every step the renderers take, in ea, mip and xray; each it keeps has a bin above zero.
    std::mt19937 random(5);
    for (const std::string_view preset : transferFunctionPresetNames()) {
        for (RenderMode mode :
             {RenderMode::EmissionAbsorption, RenderMode::Mip, RenderMode::Xray}) {
            TransferFunction tf = transferFunctionPreset(preset);
            tf.mode = mode;
            VolumeInfo info = info4095();
            info.offset = -1024; // CT presets: stored 0 .. 4095 is -1024 .. 3071 HU
            const TransparencyTest test(tf, info, 0, 4095, PadMode::Edge, 0);
            std::vector<ClassifyTable> tables;
            for (double step : {0.25, 1.0, 2.0, 16.0})
                tables.emplace_back(tf, info, 0, 4095, step, 1.0);
            for (int n = 0; n < 400; ++n) {
                int lo = static_cast<int>(random() % 4096), hi = static_cast<int>(random() % 4096);
                if (n % 4 == 0) hi = std::min(4095, lo + static_cast<int>(random() % 8));
                if (lo > hi) std::swap(lo, hi);
                const bool transparent = test.transparent(lo, hi);
                for (const ClassifyTable& table : tables) {
                    bool anyOpaque = false;
                    for (int b = lo; b <= hi; ++b) anyOpaque = anyOpaque || table.entry(b).a > 0;
                    if (transparent) {
                        ASSERT_FALSE(anyOpaque) << preset << " " << lo << ".." << hi;
                    } else if (&table == &tables[1]) {
                        ASSERT_TRUE(anyOpaque) << preset << " " << lo << ".." << hi;
                    }
                }
            }
        }
    }
}

TEST(TransparencyTest, zeroPaddingAveragedIntoANodeAtTheEdgeKeepsIt) {
    // A footprint crossing the original extent: its coarser stand-ins average in padding, zeros
    // when zero padded, which `notch` shows; edge padding repeats values of the footprint.
    const Layout layout({40, 36, 30}, LayoutParams{});
    const NodeKey edge{1, 1, 1, 1}; // footprint 32 .. 63 on each axis: past 40, 36, 30
    const NodeKey inside{1, 0, 0, 0};
    IndexEntry entry;
    entry.valueMin = 1000; // 0.244 .. 0.488: inside the notch
    entry.valueMax = 2000;
    EXPECT_TRUE(testFor(notch(), PadMode::Edge).transparent(layout, edge, entry));
    EXPECT_FALSE(testFor(notch(), PadMode::Zero).transparent(layout, edge, entry));
    EXPECT_TRUE(testFor(notch(), PadMode::Zero).transparent(layout, inside, entry));
    // A lossy store's stand-ins may stray by its error bound: a range near the notch's edge.
    entry.valueMin = 420; // 0.1026: the notch starts at 0.1 (bin 409.5)
    EXPECT_TRUE(testFor(notch(), PadMode::Edge, 0).transparent(layout, inside, entry));
    EXPECT_FALSE(testFor(notch(), PadMode::Edge, 20).transparent(layout, inside, entry));
}

TEST(TransparencyTest, aFunctionTheClassifyTableRefusesIsRefused) {
    TransferFunction repeated;
    repeated.points = {{0.5, 1, 1, 1, 0}, {0.5, 1, 1, 1, 1}};
    EXPECT_THROW(testFor(repeated), Error);
}

TEST(CullTransparent, leavesOutTransparentNodesAndAllTheirDescendantsNeverAnAverageBlock) {
    const SmallStore prepared;
    const Store store = Store::open(prepared.path);
    const Layout& layout = store.layout();
    const FoveaRequest fovea{{30, 32, 28}, 1 << 12}; // every node: the air around the head too
    const Schedule whole = makeSchedule(layout, fovea, Scheme::RegionBased);
    // A function transparent over the lower two thirds of the value range: part of the volume.
    TransferFunction tf;
    tf.points = {{0, 1, 1, 1, 0}, {0.6, 1, 1, 1, 0}, {0.7, 1, 1, 1, 0.5f}};
    const TransparencyTest test(tf, store.header());
    Schedule culled = whole;
    const ScheduleShape shape = cullTransparent(culled, store, test);
    ASSERT_EQ(culled.iterations.size(), whole.iterations.size());
    const std::vector<NodeKey> all = keysOf(whole), kept = keysOf(culled);
    EXPECT_GT(shape.culled, 0);
    EXPECT_LT(shape.culled, static_cast<int64_t>(all.size()));
    EXPECT_EQ(static_cast<int64_t>(kept.size()) + shape.culled, static_cast<int64_t>(all.size()));
    const std::set<NodeKey> keptSet(kept.begin(), kept.end());
    int64_t bytes = 0;
    for (const NodeKey& key : all) {
        const bool isKept = keptSet.count(key) != 0;
        if (key.level == kAverageLevel) {
            EXPECT_TRUE(isKept);
        }
        if (!isKept) bytes += store.entry(key).size;
        // Kept: neither it nor any ancestor is transparent. Left out: it or one is.
        bool hidden = false;
        for (std::optional<NodeKey> n = key; n && n->level != kAverageLevel; n = layout.parent(*n))
            hidden = hidden || test.transparent(layout, *n, store.entry(*n));
        EXPECT_EQ(isKept, !hidden);
        if (const auto parent = layout.parent(key); isKept && parent) {
            EXPECT_TRUE(keptSet.count(*parent));
        }
    }
    EXPECT_EQ(bytes, shape.culledBytes);
}

TEST(CullTransparent, theFinalImageStaysWithin50dBInEveryMode) {
    const SmallStore prepared;
    const Store store = Store::open(prepared.path);
    const FoveaRequest fovea{{30, 32, 28}, 1 << 12}; // every node: the air around the head too
    TransferFunction tf;
    tf.points = {{0, 0.2f, 0.4f, 0.9f, 0}, {0.55, 0.2f, 0.4f, 0.9f, 0}, {0.8, 1, 0.9f, 0.7f, 0.3f}};
    View view;
    view.width = view.height = 64;
    view.yawDegrees = 30;
    view.pitchDegrees = -20;
    for (RenderMode mode : {RenderMode::EmissionAbsorption, RenderMode::Mip, RenderMode::Xray}) {
        tf.mode = mode;
        const Schedule whole = makeSchedule(store.layout(), fovea, Scheme::RegionBased);
        Schedule culled = whole;
        const ScheduleShape shape =
            cullTransparent(culled, store, TransparencyTest(tf, store.header()));
        ASSERT_GT(shape.culled, 0);
        Image a, b;
        renderSchedule(store, whole, fovea, tf, view, fovea::testing::exact(), -1,
                       [&](const IterationReport&, const Image& image) { a = image; });
        renderSchedule(store, culled, fovea, tf, view, fovea::testing::exact(), -1,
                       [&](const IterationReport&, const Image& image) { b = image; });
        EXPECT_GE(psnr(a, b), 50.0) << renderModeName(mode);
    }
}

TEST(DeferSubPixel, movesExactlyTheNodesFinerThanAPixelToALastIteration) {
    const Layout layout({181, 217, 181}, LayoutParams{}); // L = 4
    const Spacing spacing{1, 1, 1.5};
    const FoveaRequest fovea{{100, 105, 75}, 50};
    const Schedule whole = makeSchedule(layout, fovea, Scheme::RegionBased);
    // Voxels of the layer level j makes are 1.5 · 2^(L - j - 1) mm: level 3 makes 1.5 mm.
    EXPECT_EQ(nodeVoxelMm(layout, spacing, NodeKey{3, 0, 0, 0}), 1.5);
    EXPECT_EQ(nodeVoxelMm(layout, spacing, NodeKey{kAverageLevel, 0, 0, 0}), 24.0);
    for (double pixel : {0.0, -1.0, 1.5}) { // not given, or not finer: nothing moves
        Schedule s = whole;
        EXPECT_EQ(deferSubPixel(s, layout, spacing, pixel).deferred, 0);
        EXPECT_EQ(s.iterations, whole.iterations);
    }
    Schedule s = whole;
    const ScheduleShape shape = deferSubPixel(s, layout, spacing, 3.5); // levels 2 and 3 go last
    ASSERT_EQ(s.iterations.size(), whole.iterations.size() + 1);
    int64_t finer = 0;
    for (const NodeKey& k : keysOf(whole)) finer += k.level >= 2;
    EXPECT_EQ(shape.deferred, finer);
    EXPECT_EQ(static_cast<int64_t>(s.iterations.back().size()), finer);
    for (size_t i = 0; i + 1 < s.iterations.size(); ++i)
        for (const NodeKey& k : s.iterations[i]) EXPECT_LT(k.level, 2);
    for (const NodeKey& k : s.iterations.back()) EXPECT_GE(k.level, 2);
    // The same node set, every parent still before its children.
    std::vector<NodeKey> a = keysOf(whole), b = keysOf(s);
    std::sort(a.begin(), a.end());
    std::vector<NodeKey> sortedB = b;
    std::sort(sortedB.begin(), sortedB.end());
    EXPECT_EQ(a, sortedB);
    std::set<NodeKey> before;
    for (const NodeKey& k : b) {
        if (const auto p = layout.parent(k)) {
            EXPECT_TRUE(before.count(*p));
        }
        before.insert(k);
    }
}
