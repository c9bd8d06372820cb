#include "error.h"
#include "foveation.h"

#include <gtest/gtest.h>

using namespace fovea;

namespace {

void expectRoi(const Roi& roi, Dims begin, Dims end) {
    EXPECT_EQ(roi.begin, begin);
    EXPECT_EQ(roi.end, end);
}

} // namespace

TEST(Foveation, thesisWorkedExampleIn2dGivesItsRanges) {
    // §3.3: a 128² image, m = 16, k = 8, ROI = (86, 86), 45. As a 128x128x16 volume the x and y
    // axes follow the example (L = 3), whatever z does.
    const Layout layout({128, 128, 128}, LayoutParams{8, 16, -1});
    ASSERT_EQ(layout.maxLayer(), 3);
    const auto rois = roisPerLayer(layout, FoveaRequest{{86, 86, 86}, 45});
    EXPECT_EQ(rois[3].begin[0], 64);
    EXPECT_EQ(rois[3].end[0], 107);
    EXPECT_EQ(rois[2].begin[0], 20);
    EXPECT_EQ(rois[2].end[0], 63);
    EXPECT_EQ(rois[1].begin[0], 0);
    EXPECT_EQ(rois[1].end[0], 31);
    EXPECT_EQ(rois[0].begin[0], 0);
    EXPECT_EQ(rois[0].end[0], 15);
    // Blocks: level 3 details [4,6] (the example's "level 3" is our detail level 2), [1,3],
    // [0,1], average blocks [0,1].
    EXPECT_EQ(blocksCovering(layout, 3, rois[3]).begin[0], 4);
    EXPECT_EQ(blocksCovering(layout, 3, rois[3]).end[0], 6);
    EXPECT_EQ(blocksCovering(layout, 2, rois[2]).begin[0], 1);
    EXPECT_EQ(blocksCovering(layout, 2, rois[2]).end[0], 3);
    EXPECT_EQ(blocksCovering(layout, 1, rois[1]).end[0], 1);
    EXPECT_EQ(blocksCovering(layout, 0, rois[0]).level, kAverageLevel);
    EXPECT_EQ(blocksCovering(layout, 0, rois[0]).end[0], 1);
}

TEST(Foveation, thesisHeadSettingGivesTheStatedBlockRanges) {
    const Layout layout({181, 217, 181}, {});
    const auto rois = roisPerLayer(layout, FoveaRequest{{100, 105, 75}, 50});
    expectRoi(rois[4], {74, 80, 50}, {123, 129, 99});
    const BlockRange b3 = blocksCovering(layout, 4, rois[4]);
    EXPECT_EQ(b3.level, 3);
    EXPECT_EQ(b3.begin, (Dims{4, 5, 3})); // the thesis's BI_3 = [4,7] x [5,8] x [3,6]
    EXPECT_EQ(b3.end, (Dims{7, 8, 6}));
    const BlockRange b2 = blocksCovering(layout, 3, rois[3]);
    EXPECT_EQ(b2.begin, (Dims{1, 1, 0})); // BI_2 = [1,4] x [1,4] x [0,3]
    EXPECT_EQ(b2.end, (Dims{4, 4, 3}));
    // ROI_2 = [0,49] x [0,49] x [0,41]: detail coefficients [0,24] x [0,24] x [0,20], which
    // reach block 3 on x and y where the thesis lists BI_1 = [0,2]³ (its DC_1 ends at 23).
    expectRoi(rois[2], {0, 0, 0}, {49, 49, 41});
    const BlockRange b1 = blocksCovering(layout, 2, rois[2]);
    EXPECT_EQ(b1.end, (Dims{3, 3, 2}));
    const BlockRange b0 = blocksCovering(layout, 1, rois[1]);
    EXPECT_EQ(b0.begin, (Dims{0, 0, 0}));
    EXPECT_EQ(b0.end, (Dims{1, 1, 1}));
}

TEST(Foveation, roiIsClampedAtEveryBorderAndCorner) {
    const Layout layout({64, 48, 40}, LayoutParams{8, 16, 2});
    for (const auto& centre : {std::array<int64_t, 3>{0, 0, 0}, std::array<int64_t, 3>{63, 47, 39},
                               std::array<int64_t, 3>{0, 47, 20}}) {
        const auto rois = roisPerLayer(layout, FoveaRequest{centre, 30});
        for (int i = 0; i <= layout.maxLayer(); ++i) {
            const Dims extent = layout.layerDims(i);
            for (int a = 0; a < 3; ++a) {
                EXPECT_GE(rois[i].begin[a], 0);
                EXPECT_LE(rois[i].end[a], extent[a] - 1);
                EXPECT_LE(rois[i].begin[a], rois[i].end[a]);
            }
        }
    }
}

TEST(Foveation, sizeOneHoldsTheCentreCell) {
    const Layout layout({64, 64, 64}, LayoutParams{8, 16, 2});
    for (int64_t c : {0, 1, 30, 31, 63}) {
        const auto rois = roisPerLayer(layout, FoveaRequest{{c, c, c}, 1});
        EXPECT_EQ(rois[2].begin[0], c & ~1);
        EXPECT_EQ(rois[2].end[0], c | 1);
    }
    // s = 2 at an even centre: the equations give [c-2, c-1]; widened to hold c.
    const auto rois = roisPerLayer(layout, FoveaRequest{{30, 30, 30}, 2});
    EXPECT_LE(rois[2].begin[0], 30);
    EXPECT_GE(rois[2].end[0], 30);
}

TEST(Foveation, sizeLargerThanTheVolumeCoversEveryLayer) {
    const Layout layout({100, 80, 60}, LayoutParams{8, 16, -1});
    const auto rois = roisPerLayer(layout, FoveaRequest{{50, 40, 30}, int64_t{1} << 50});
    for (int i = 0; i <= layout.maxLayer(); ++i) {
        const Dims extent = layout.layerDims(i);
        expectRoi(rois[i], {0, 0, 0}, {extent[0] - 1, extent[1] - 1, extent[2] - 1});
    }
}

TEST(Foveation, centreOutsideTheVolumeOrSizeZeroIsRefused) {
    const Layout layout({100, 80, 60}, {});
    EXPECT_THROW(roisPerLayer(layout, FoveaRequest{{100, 0, 0}, 10}), Error);
    EXPECT_THROW(roisPerLayer(layout, FoveaRequest{{-1, 0, 0}, 10}), Error);
    EXPECT_THROW(roisPerLayer(layout, FoveaRequest{{0, 0, 60}, 10}), Error);
    EXPECT_THROW(roisPerLayer(layout, FoveaRequest{{10, 10, 10}, 0}), Error);
}
