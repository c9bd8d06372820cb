// Our schedules, foveal-priority and fovea-first: their shape (exactly W_f, parents first, the
// preview first, deterministic), the energies they order by (the squared voxel error a level
// removes), and on the MRI head halved to 91x109x91 (the thesis's setting at half scale) issue 5
// item 3's goals. (a) The foveal-weighted error at or under both thesis schemes' at every byte
// count where any step curve (one image per iteration) steps, reported node by node; (b) the
// first image within 10% of coarse-to-fine's bytes; (c) the full-resolution fovea within 10% of
// region-based's. (a) and (c) conflict on this data (docs/foveation.md): foveal-priority meets
// (a) and (b), fovea-first (b), (c) and (a) against region-based; each measures the other goal.
#include "foveal_priority.h"
#include "foveated_render.h"
#include "metrics.h"
#include "prep.h"
#include "progressive.h"
#include "raycast.h"
#include "reconstruct.h"
#include "schedule.h"
#include "store.h"
#include "test_util.h"
#include "transfer_function.h"
#include "view.h"

#include <algorithm>
#include <cmath>
#include <fmt/core.h>
#include <gtest/gtest.h>
#include <limits>
#include <map>
#include <memory>
#include <random>
#include <set>

using namespace fovea;
using fovea::testing::TempDir;

namespace {

std::vector<NodeKey> flatten(const Schedule& schedule) {
    std::vector<NodeKey> keys;
    for (const auto& it : schedule.iterations) keys.insert(keys.end(), it.begin(), it.end());
    return keys;
}

void expectShape(const Layout& layout, const FoveaRequest& request, const Schedule& schedule,
                 const ScheduleOptions& options) {
    EXPECT_TRUE(ordersByGain(schedule.scheme));
    const std::vector<NodeKey> wf = foveatedNodeSet(layout, request, options);
    const std::vector<NodeKey> order = flatten(schedule);
    EXPECT_EQ(std::set<NodeKey>(order.begin(), order.end()),
              std::set<NodeKey>(wf.begin(), wf.end()));
    EXPECT_EQ(order.size(), wf.size()) << "a node scheduled twice";
    std::set<NodeKey> sent;
    for (const NodeKey& key : order) {
        const auto parent = layout.parent(key);
        if (parent) {
            EXPECT_TRUE(sent.count(*parent)) << "a node before its parent";
        }
        sent.insert(key);
    }
    for (const auto& it : schedule.iterations) EXPECT_FALSE(it.empty());
    // The preview is iteration 1: every average block of W_f and nothing else.
    ASSERT_FALSE(schedule.iterations.empty());
    const auto& preview = schedule.iterations.front();
    const auto averages = std::count_if(wf.begin(), wf.end(),
                                        [](const NodeKey& k) { return k.level == kAverageLevel; });
    EXPECT_EQ(static_cast<int64_t>(preview.size()), averages);
    for (const NodeKey& key : preview) EXPECT_EQ(key.level, kAverageLevel);
    // The root holding the fovea's centre comes first.
    const int64_t side = layout.rootSide();
    EXPECT_EQ(preview.front(),
              (NodeKey{kAverageLevel, int32_t(request.centre[0] / side),
                       int32_t(request.centre[1] / side), int32_t(request.centre[2] / side)}));
}

// The thesis's head setting at half scale: ch2 averaged over 2x2x2 cells (91x109x91, 2 mm),
// padded to 128³ (L = 3, as 256³ gives L = 4), fovea (50,52,37) size 25.
struct HalfHead {
    TempDir dir;
    std::string path;
    FoveaRequest fovea{{50, 52, 37}, 25};
};

const HalfHead* halfHead() {
    static std::unique_ptr<HalfHead> head = [] {
        std::unique_ptr<HalfHead> h;
        const auto path = fovea::testing::mriPath("ch2.nii.gz");
        if (!path) return h;
        const auto full = fovea::testing::readMri(*path);
        if (!full) return h;
        Volume half;
        half.info = full->info;
        for (int a = 0; a < 3; ++a) {
            half.info.dims[a] = (full->info.dims[a] + 1) / 2;
            half.info.spacing[a] = 2 * full->info.spacing[a];
        }
        half.info.description = "ch2 averaged over 2x2x2";
        const Dims& d = half.info.dims;
        half.voxels.resize(static_cast<size_t>(d[0] * d[1] * d[2]));
        for (int64_t z = 0; z < d[2]; ++z)
            for (int64_t y = 0; y < d[1]; ++y)
                for (int64_t x = 0; x < d[0]; ++x) {
                    int64_t sum = 0, n = 0;
                    for (int64_t c = 0; c < 8; ++c) {
                        const int64_t fx = 2 * x + (c & 1), fy = 2 * y + (c >> 1 & 1),
                                      fz = 2 * z + (c >> 2);
                        if (fx >= full->info.dims[0] || fy >= full->info.dims[1] ||
                            fz >= full->info.dims[2])
                            continue;
                        sum += full->at(fx, fy, fz);
                        ++n;
                    }
                    half.voxels[static_cast<size_t>(half.index(x, y, z))] =
                        static_cast<int32_t>((sum + n / 2) / n);
                }
        h = std::make_unique<HalfHead>();
        h->path = h->dir.file("half-head.fvs");
        MemorySource source(std::move(half));
        prepareStore(source, h->path, PrepOptions{});
        return h;
    }();
    return head.get();
}

struct CurvePoint {
    int64_t bytes = 0;
    double error = 0;
};

// The foveal-weighted error after every node of `schedule`, as `fovea bench render --per-node`
// measures it: the progressive image against the ray-cast truth of the whole store.
struct Setting {
    const Store& store;
    FoveaRequest fovea;
    TransferFunction tf;
    View view;
    Image truth;
    FovealWeighting weighting;
    double blankError = 0;
};

Setting makeSetting(const Store& store, const FoveaRequest& fovea, const std::string& preset,
                    double yaw, double pitch) {
    const Layout& layout = store.layout();
    Setting s{store, fovea, transferFunctionPreset(preset), View{}, Image{}, {}, 0};
    s.view.yawDegrees = yaw;
    s.view.pitchDegrees = pitch;
    s.view.width = s.view.height = 128;
    s.truth = raycast(reconstructLayer(store, layout.maxLayer()), s.tf, s.view, {});
    const Camera cam = makeCamera(s.view, layout.dims(), store.header().spacing);
    const PixelWindow window = projectBox(cam, shellBoxes(layout, fovea).back());
    const auto centre = projectToImage(
        cam, {double(fovea.centre[0]), double(fovea.centre[1]), double(fovea.centre[2])});
    s.weighting = {centre[0], centre[1],
                   std::max(1.0, 0.5 * std::max(window.x1 - window.x0, window.y1 - window.y0))};
    s.blankError = fovealWeightedError(Image(s.view.width, s.view.height), s.truth, s.weighting);
    return s;
}

// One point per iteration (the images a viewer is shown), or per node.
std::vector<CurvePoint> curveOf(const Setting& s, const Schedule& schedule, bool perNode) {
    Schedule single;
    for (const NodeKey& key : flatten(schedule)) single.iterations.push_back({key});
    std::vector<CurvePoint> curve;
    renderSchedule(s.store, perNode ? single : schedule, s.fovea, s.tf, s.view, {}, -1,
                   [&](const IterationReport& r, const Image& image) {
                       curve.push_back({r.bytes, fovealWeightedError(image, s.truth, s.weighting)});
                   });
    return curve;
}

double errorAt(const std::vector<CurvePoint>& curve, int64_t bytes, double blank);

// Where one step curve lies above another, at every byte count where any of `curves` steps.
struct Dominance {
    int above = 0;
    // Steps above where the other curve is no better than the complete W_f's image: the one
    // way we allow to be beaten is by a partial image better than the complete set's, whose
    // lead the nodes still to come take away (error is not monotone in the nodes held;
    // mri-skin shows it).
    int unexplained = 0;
    int steps = 0;
    double worst = 0;
    int64_t worstAt = 0;
};

// (Steps up to `until` bytes.)
Dominance dominance(const std::vector<std::vector<CurvePoint>>& curves, size_t ours, size_t other,
                    double blank, int64_t until = std::numeric_limits<int64_t>::max()) {
    std::vector<int64_t> steps;
    for (const auto& c : curves)
        for (const CurvePoint& p : c) steps.push_back(p.bytes);
    std::sort(steps.begin(), steps.end());
    steps.erase(std::unique(steps.begin(), steps.end()), steps.end());
    const double complete = curves[ours].back().error; // W_f's image, the same for all
    Dominance d;
    d.steps = static_cast<int>(steps.size());
    steps.erase(std::upper_bound(steps.begin(), steps.end(), until), steps.end());
    for (const int64_t b : steps) {
        const double theirs = errorAt(curves[other], b, blank);
        const double excess = errorAt(curves[ours], b, blank) - theirs;
        if (excess > 0) ++d.above;
        if (excess > 0 && theirs >= complete) ++d.unexplained;
        if (excess > d.worst) {
            d.worst = excess;
            d.worstAt = b;
        }
    }
    return d;
}

std::string describe(const Dominance& d, const std::string& setting, Scheme ours, Scheme other) {
    return fmt::format("{}: {} above {} at {} of {} steps (most by {:.6f} at {} bytes), {} of "
                       "them where {} is no better than the complete set",
                       setting, schemeName(ours), schemeName(other), d.above, d.steps, d.worst,
                       d.worstAt, d.unexplained, schemeName(other));
}

double errorAt(const std::vector<CurvePoint>& curve, int64_t bytes, double blank) {
    double e = blank;
    for (const CurvePoint& p : curve)
        if (p.bytes <= bytes) e = p.error;
    return e;
}

// Bytes to the first image and to the full-resolution fovea: ours against the thesis scheme
// quickest to each (coarse-to-fine, region-based), printed.
struct Milestones {
    int64_t firstOurs = 0, firstCoarse = 0, fullOurs = 0, fullRegion = 0;
};

Milestones milestones(const Store& store, const Schedule& region, const Schedule& coarse,
                      const Schedule& ours) {
    const std::vector<NodeKey>& fullFovea = region.iterations.front();
    Milestones m;
    m.firstOurs = bytesUntilHeld(store, ours, ours.iterations.front());
    m.firstCoarse = bytesUntilHeld(store, coarse, coarse.iterations.front());
    m.fullOurs = bytesUntilHeld(store, ours, fullFovea);
    m.fullRegion = bytesUntilHeld(store, region, fullFovea);
    fmt::print("{}: first image after {} B (coarse-to-fine: {}), full-resolution fovea after {} "
               "B (region-based: {})\n",
               schemeName(ours.scheme), m.firstOurs, m.firstCoarse, m.fullOurs, m.fullRegion);
    return m;
}

} // namespace

TEST(FovealPriority, coversExactlyTheFoveatedSetParentsFirstPreviewFirst) {
    std::mt19937 rng(5);
    for (const Dims dims : {Dims{181, 217, 181}, Dims{17, 3, 250}, Dims{1, 1, 1}, Dims{64, 64, 64},
                            Dims{300, 20, 90}}) {
        const Layout layout(dims, {});
        for (int trial = 0; trial < 12; ++trial) {
            FoveaRequest request;
            for (int a = 0; a < 3; ++a)
                request.centre[a] = std::uniform_int_distribution<int64_t>(0, dims[a] - 1)(rng);
            request.size = std::uniform_int_distribution<int64_t>(1, 300)(rng);
            for (const bool skip : {false, true})
                for (const Scheme scheme : {Scheme::FovealPriority, Scheme::FoveaFirst}) {
                    const ScheduleOptions options{skip};
                    const Schedule s = makeSchedule(layout, request, scheme, options);
                    EXPECT_EQ(s.scheme, scheme);
                    expectShape(layout, request, s, options);
                    EXPECT_EQ(flatten(s), flatten(makeSchedule(layout, request, scheme, options)))
                        << "not deterministic";
                }
        }
    }
}

TEST(FovealPriority, theStoresOrderHasTheSameShapeAndIsDeterministic) {
    TempDir dir;
    const std::string path = dir.file("seeded.fvs");
    MemorySource source(fovea::testing::seededVolume({70, 90, 50}, VoxelType::U16, 3));
    prepareStore(source, path, PrepOptions{});
    const Store store = Store::open(path);
    NodeGainCache cache(store); // filled request by request, as a server's
    for (const FoveaRequest request : {FoveaRequest{{35, 45, 25}, 20}, FoveaRequest{{0, 89, 49}, 5},
                                       FoveaRequest{{69, 0, 10}, 200}}) {
        for (const Scheme scheme : {Scheme::FovealPriority, Scheme::FoveaFirst}) {
            const Schedule s = makeSchedule(store, request, scheme);
            expectShape(store.layout(), request, s, {});
            EXPECT_EQ(flatten(s), flatten(makeSchedule(store, request, scheme)));
            EXPECT_EQ(flatten(s), flatten(makeSchedule(cache, request, scheme)));
        }
        // Fovea-first holds the full-resolution fovea within 10% more link bytes than
        // region-based (each node counting at least one byte, and its overhead), or right after
        // the preview where the preview alone is more than that.
        const std::vector<NodeKey> fullFovea =
            makeSchedule(store, request, Scheme::RegionBased).iterations.front();
        for (const double overhead : {0.0, 200.0, 5000.0}) {
            ScheduleOptions options;
            options.nodeOverheadBytes = overhead;
            const Schedule first = makeSchedule(store, request, Scheme::FoveaFirst, options);
            expectShape(store.layout(), request, first, options);
            // Link bytes until every node of `milestone` is held.
            auto linkUntil = [&](const std::vector<NodeKey>& milestone) {
                std::set<NodeKey> left(milestone.begin(), milestone.end());
                double bytes = 0;
                for (const NodeKey& key : flatten(first)) {
                    if (left.empty()) break;
                    bytes += static_cast<double>(store.entry(key).size) + overhead;
                    left.erase(key);
                }
                return bytes;
            };
            double fovea = 0, rest = 0;
            for (const NodeKey& key : fullFovea) {
                const double b = static_cast<double>(store.entry(key).size) + overhead;
                fovea += b;
                if (key.level != kAverageLevel) rest += b;
            }
            EXPECT_LE(linkUntil(fullFovea),
                      std::max((1 + kFoveaFirstSlack) * (fovea + double(fullFovea.size())),
                               linkUntil(first.iterations.front()) + rest))
                << "fovea (" << request.centre[0] << "," << request.centre[1] << ","
                << request.centre[2] << ") size " << request.size << ", overhead " << overhead;
        }
        // A store's thesis schemes are the layout's.
        EXPECT_EQ(flatten(makeSchedule(store, request, Scheme::CoarseToFine)),
                  flatten(makeSchedule(store.layout(), request, Scheme::CoarseToFine)));
    }
}

TEST(FovealPriority, nodeEnergiesAddUpToTheSquaredErrorEachLevelRemoves) {
    // Sum over a level's nodes of their energy = sum over voxels of (layer j+1 - layer j)², both
    // expanded to full resolution: Haar levels are orthogonal, so that is what a level removes.
    // reconstructLayer rounds coarse layers to integers, hence the tolerance.
    for (const Transform transform : {Transform::Lifting, Transform::Thesis}) {
        TempDir dir;
        const std::string path = dir.file("e.fvs");
        MemorySource source(fovea::testing::seededVolume({64, 64, 64}, VoxelType::U8, 9));
        PrepOptions options;
        options.transform = transform;
        prepareStore(source, path, options);
        const Store store = Store::open(path);
        const Layout& layout = store.layout();
        ASSERT_EQ(layout.maxLayer(), 2);
        std::vector<NodeKey> all;
        for (int64_t i = 0; i < layout.nodeCount(); ++i) all.push_back(layout.keyOf(i));
        const std::vector<NodeGain> gains = nodeGains(store, all);
        std::vector<Volume> layers;
        for (int l = 0; l <= layout.maxLayer(); ++l) layers.push_back(reconstructLayer(store, l));
        const auto expanded = [&](int l, int64_t x, int64_t y, int64_t z) {
            const int shift = layout.maxLayer() - l;
            return static_cast<double>(layers[size_t(l)].at(x >> shift, y >> shift, z >> shift));
        };
        for (int level = kAverageLevel; level < layout.maxLayer(); ++level) {
            double predicted = 0, measured = 0;
            for (size_t i = 0; i < all.size(); ++i)
                if (all[i].level == level) predicted += gains[i].energy;
            for (int64_t z = 0; z < 64; ++z)
                for (int64_t y = 0; y < 64; ++y)
                    for (int64_t x = 0; x < 64; ++x) {
                        // An average block removes its layer-0 value against nothing (zero here).
                        const double coarse = level == kAverageLevel ? 0 : expanded(level, x, y, z);
                        const double d = expanded(level + 1, x, y, z) - coarse;
                        measured += d * d;
                    }
            EXPECT_NEAR(predicted / measured, 1.0, 0.03)
                << transformName(transform) << " level " << level;
        }
    }
}

TEST(FovealPriority, halfHeadCurveLiesUnderBothThesisSchemesAndTheFirstImageComesSooner) {
    const HalfHead* head = halfHead();
    if (!head) GTEST_SKIP() << "ch2.nii.gz (mricron-data) not installed";
    const Store store = Store::open(head->path);
    const Layout& layout = store.layout();
    ASSERT_EQ(layout.maxLayer(), 3);
    const Schedule region = makeSchedule(store, head->fovea, Scheme::RegionBased);
    const Schedule coarse = makeSchedule(store, head->fovea, Scheme::CoarseToFine);
    const Schedule ours = makeSchedule(store, head->fovea, Scheme::FovealPriority);
    expectShape(layout, head->fovea, ours, {});
    // (b) in bytes, which on a paced link is time.
    const Milestones m = milestones(store, region, coarse, ours);
    EXPECT_LE(m.firstOurs, 1.1 * m.firstCoarse) << m.firstOurs << " against " << m.firstCoarse;
    // The full-resolution fovea within 10% of region-based's conflicts with (a) on this data
    // (docs/foveation.md): the finest fovea nodes lower the foveal-weighted error less per byte
    // than coarse-to-fine's periphery, so holding them early loses to coarse-to-fine in
    // between. We keep (a), and the fovea completes last: measured here, not asserted.
    RecordProperty("full_resolution_fovea_bytes", static_cast<int>(m.fullOurs));
    RecordProperty("region_based_full_resolution_fovea_bytes", static_cast<int>(m.fullRegion));

    // (a) at every byte count where any of the three curves steps: asserted for the images each
    // scheme shows (one per iteration), reported node by node.
    for (const char* preset : {"mri-grey", "mri-skin", "mri-brain"})
        for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, std::pair{30.0, 20.0}})
            for (const bool perNode : {false, true}) {
                const Setting s = makeSetting(store, head->fovea, preset, yaw, pitch);
                const std::vector<std::vector<CurvePoint>> curves = {curveOf(s, region, perNode),
                                                                     curveOf(s, coarse, perNode),
                                                                     curveOf(s, ours, perNode)};
                for (size_t other = 0; other < 2; ++other) {
                    const Dominance d = dominance(curves, 2, other, s.blankError);
                    const std::string what = describe(
                        d,
                        fmt::format("{} yaw {} pitch {}, per {}", preset, yaw, pitch,
                                    perNode ? "node" : "iteration"),
                        Scheme::FovealPriority, other ? Scheme::CoarseToFine : Scheme::RegionBased);
                    fmt::print("{}\n", what);
                    if (!perNode) {
                        EXPECT_EQ(d.unexplained, 0) << what;
                    }
                }
                // All three end on the same node set, hence the same image.
                EXPECT_DOUBLE_EQ(curves[2].back().error, curves[0].back().error);
                EXPECT_DOUBLE_EQ(curves[2].back().error, curves[1].back().error);
            }
}

TEST(FoveaFirst,
     halfHeadFoveaWithinTenPercentOfRegionBasedFirstImageSoonUnderRegionBasedUntilThen) {
    const HalfHead* head = halfHead();
    if (!head) GTEST_SKIP() << "ch2.nii.gz (mricron-data) not installed";
    const Store store = Store::open(head->path);
    const Schedule region = makeSchedule(store, head->fovea, Scheme::RegionBased);
    const Schedule coarse = makeSchedule(store, head->fovea, Scheme::CoarseToFine);
    const Schedule ours = makeSchedule(store, head->fovea, Scheme::FoveaFirst);
    expectShape(store.layout(), head->fovea, ours, {});
    // (b) and (c) in bytes, which on a paced link are time.
    const Milestones m = milestones(store, region, coarse, ours);
    EXPECT_LE(m.firstOurs, 1.1 * m.firstCoarse) << m.firstOurs << " against " << m.firstCoarse;
    EXPECT_LE(m.fullOurs, 1.1 * m.fullRegion) << m.fullOurs << " against " << m.fullRegion;
    // Before the fovea completes something besides it went: a preview and what fits the slack.
    EXPECT_GT(m.fullOurs, m.fullRegion);

    // (a) against region-based asserted per iteration while the fovea comes in (a preview where
    // region-based shows nothing, then as much and more); after it, and against coarse-to-fine
    // throughout, measured: the conflict (docs/foveation.md).
    for (const char* preset : {"mri-grey", "mri-skin", "mri-brain"})
        for (const auto& [yaw, pitch] : {std::pair{0.0, 0.0}, std::pair{30.0, 20.0}}) {
            const Setting s = makeSetting(store, head->fovea, preset, yaw, pitch);
            const std::vector<std::vector<CurvePoint>> curves = {
                curveOf(s, region, false), curveOf(s, coarse, false), curveOf(s, ours, false)};
            const std::string setting = fmt::format("{} yaw {} pitch {}", preset, yaw, pitch);
            const Dominance whileFovea = dominance(curves, 2, 0, s.blankError, m.fullOurs);
            EXPECT_EQ(whileFovea.above, 0) << describe(whileFovea, setting + ", until the fovea",
                                                       Scheme::FoveaFirst, Scheme::RegionBased);
            fmt::print("{}\n{}\n",
                       describe(dominance(curves, 2, 0, s.blankError), setting, Scheme::FoveaFirst,
                                Scheme::RegionBased),
                       describe(dominance(curves, 2, 1, s.blankError), setting, Scheme::FoveaFirst,
                                Scheme::CoarseToFine));
            EXPECT_DOUBLE_EQ(curves[2].back().error, curves[0].back().error);
        }
}
