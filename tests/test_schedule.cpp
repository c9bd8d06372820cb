#include "schedule.h"

#include <gtest/gtest.h>
#include <numeric>
#include <random>
#include <set>

using namespace fovea;

namespace {

// Blocks as the thesis counts them: a detail node is 7 blocks, an average block 1.
int64_t blocks(const Layout& layout, const std::vector<NodeKey>& nodes) {
    int64_t total = 0;
    for (const auto& key : nodes) total += layout.blocksIn(key);
    return total;
}

std::vector<int64_t> blocksPerIteration(const Layout& layout, const Schedule& schedule) {
    std::vector<int64_t> out;
    for (const auto& it : schedule.iterations) out.push_back(blocks(layout, it));
    return out;
}

std::set<NodeKey> asSet(const Schedule& schedule) {
    std::set<NodeKey> nodes;
    for (const auto& it : schedule.iterations)
        for (const auto& key : it) EXPECT_TRUE(nodes.insert(key).second) << "scheduled twice";
    return nodes;
}

void expectInvariants(const Layout& layout, const FoveaRequest& request,
                      const ScheduleOptions& options) {
    const Schedule region = makeSchedule(layout, request, Scheme::RegionBased, options);
    const Schedule coarse = makeSchedule(layout, request, Scheme::CoarseToFine, options);
    const std::vector<NodeKey> wf = foveatedNodeSet(layout, request, options);
    const std::set<NodeKey> expected(wf.begin(), wf.end());
    EXPECT_EQ(asSet(region), expected);
    EXPECT_EQ(asSet(coarse), expected);
    EXPECT_EQ(region.iterations.size(), static_cast<size_t>(std::max(1, layout.maxLayer())));
    EXPECT_EQ(coarse.iterations.size(), region.iterations.size());
    for (const Schedule* s : {&region, &coarse}) {
        std::set<NodeKey> sent;
        for (const auto& it : s->iterations)
            for (const auto& key : it) {
                const auto parent = layout.parent(key);
                if (parent) {
                    EXPECT_TRUE(sent.count(*parent)) << "a node before its parent";
                }
                sent.insert(key);
            }
    }
    // Region-based iteration 1 holds every node covering ROI_L.
    if (layout.maxLayer() > 0) {
        const auto rois = roisPerLayer(layout, request);
        const BlockRange r = blocksCovering(layout, layout.maxLayer(), rois.back());
        const std::set<NodeKey> first(region.iterations[0].begin(), region.iterations[0].end());
        for (int64_t z = r.begin[2]; z <= r.end[2]; ++z)
            for (int64_t y = r.begin[1]; y <= r.end[1]; ++y)
                for (int64_t x = r.begin[0]; x <= r.end[0]; ++x) {
                    const NodeKey key{r.level, int32_t(x), int32_t(y), int32_t(z)};
                    if (!options.skipPadding || layout.touchesVolume(key)) {
                        EXPECT_TRUE(first.count(key));
                    }
                }
    }
}

} // namespace

TEST(Schedule, thesisHeadSettingFollowsTheStatedEquations) {
    // ch2 padded to 256³, fovea (100,105,75), size 50. The thesis's Table 3 reads 618 / 436 /
    // 95 / 0 and 64 / 189 / 448 / 448 (1149); the equations give ROI_2 one more block row on x
    // and y (see README): iterations 1, 2 and 4 agree with the table, iteration 3 and the
    // coarse-to-fine iteration 2 carry the extra nodes.
    const Layout layout({181, 217, 181}, {});
    const FoveaRequest request{{100, 105, 75}, 50};
    const ScheduleOptions exact{false};
    const auto region =
        blocksPerIteration(layout, makeSchedule(layout, request, Scheme::RegionBased, exact));
    const auto coarse =
        blocksPerIteration(layout, makeSchedule(layout, request, Scheme::CoarseToFine, exact));
    EXPECT_EQ(region, (std::vector<int64_t>{618, 436, 242, 0}));
    EXPECT_EQ(coarse, (std::vector<int64_t>{64, 336, 448, 448}));
    EXPECT_EQ(std::accumulate(region.begin(), region.end(), int64_t{0}), 1296);
}

TEST(Schedule, skippingPaddingDropsOnlyNodesOutsideTheVolume) {
    const Layout layout({181, 217, 181}, {});
    const FoveaRequest request{{100, 105, 75}, 50};
    const auto all = foveatedNodeSet(layout, request, {false});
    const auto inside = foveatedNodeSet(layout, request, {true});
    EXPECT_LT(inside.size(), all.size());
    for (const auto& key : all)
        if (layout.touchesVolume(key)) {
            EXPECT_TRUE(std::find(inside.begin(), inside.end(), key) != inside.end());
        }
    // Iteration 1 of coarse-to-fine is 8 average blocks and the 8 level-0 nodes either way.
    const auto coarse =
        blocksPerIteration(layout, makeSchedule(layout, request, Scheme::CoarseToFine, {true}));
    EXPECT_EQ(coarse[0], 64);
}

TEST(Schedule, bothSchemesCoverTheSameSetParentsFirst) {
    std::mt19937 rng(11);
    for (const Dims dims : {Dims{181, 217, 181}, Dims{17, 3, 250}, Dims{1, 1, 1}, Dims{64, 64, 64},
                            Dims{300, 20, 90}}) {
        const Layout layout(dims, {});
        for (int trial = 0; trial < 20; ++trial) {
            FoveaRequest request;
            for (int a = 0; a < 3; ++a)
                request.centre[a] = std::uniform_int_distribution<int64_t>(0, dims[a] - 1)(rng);
            request.size = std::uniform_int_distribution<int64_t>(1, 400)(rng);
            for (bool skip : {false, true}) expectInvariants(layout, request, {skip});
        }
    }
}

TEST(Schedule, foveaLargerThanTheVolumeSchedulesEveryNodeThatTouchesIt) {
    const Layout layout({100, 80, 60}, {});
    const auto wf = foveatedNodeSet(layout, FoveaRequest{{50, 40, 30}, 100000}, {false});
    EXPECT_EQ(static_cast<int64_t>(wf.size()), layout.nodeCount());
}

TEST(Schedule, namesRoundTrip) {
    for (Scheme s : kSchemes) EXPECT_EQ(schemeFromName(schemeName(s)), s);
    EXPECT_EQ(schemeName(Scheme::FovealPriority), "foveal-priority");
    EXPECT_EQ(schemeName(Scheme::FoveaFirst), "fovea-first");
    EXPECT_EQ(schemeChoices(), "region-based, coarse-to-fine, foveal-priority or fovea-first");
    EXPECT_FALSE(schemeFromName("fastest"));
}

TEST(Schedule, nextSchemeCyclesThroughAllOfThem) {
    std::set<Scheme> seen;
    Scheme s = Scheme::RegionBased;
    for (size_t i = 0; i < std::size(kSchemes); ++i) {
        seen.insert(s);
        s = nextScheme(s);
    }
    EXPECT_EQ(s, Scheme::RegionBased);
    EXPECT_EQ(seen.size(), std::size(kSchemes));
}
