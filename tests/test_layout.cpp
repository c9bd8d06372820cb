#include "error.h"
#include "layout.h"

#include <gtest/gtest.h>
#include <set>

using namespace fovea;

TEST(Layout, thesisSettingHasFourLayersAndSixteenCubedAverage) {
    const Layout layout({181, 217, 181}, {});
    EXPECT_EQ(layout.maxLayer(), 4);
    EXPECT_EQ(layout.padded(), (Dims{256, 256, 256}));
    EXPECT_EQ(layout.layerDims(0), (Dims{16, 16, 16}));
    EXPECT_EQ(layout.rootGrid(), (Dims{2, 2, 2}));
}

TEST(Layout, a256CubeHas32768BlocksOf8Cubed) {
    const Layout layout({256, 256, 256}, {});
    int64_t blocks = 0;
    for (int64_t i = 0; i < layout.nodeCount(); ++i) blocks += layout.blocksIn(layout.keyOf(i));
    // 256³ / 8³ coefficients blocks: the average image's 8 blocks plus 7 per detail node.
    EXPECT_EQ(blocks, 32768);
    EXPECT_EQ(layout.nodesInLevel(kAverageLevel), 8);
    EXPECT_EQ(layout.nodesInLevel(3), 8 * 512);
}

TEST(Layout, indexAndKeyAreInverse) {
    const Layout layout({17, 3, 250}, {});
    std::set<int64_t> seen;
    for (int64_t i = 0; i < layout.nodeCount(); ++i) {
        const NodeKey key = layout.keyOf(i);
        ASSERT_TRUE(layout.contains(key));
        ASSERT_EQ(layout.indexOf(key), i);
        seen.insert(i);
    }
    EXPECT_EQ(static_cast<int64_t>(seen.size()), layout.nodeCount());
}

TEST(Layout, parentOfEveryChildIsItself) {
    const Layout layout({100, 60, 40}, LayoutParams{8, 16, 3});
    for (int64_t i = 0; i < layout.nodeCount(); ++i) {
        const NodeKey key = layout.keyOf(i);
        std::array<NodeKey, 8> children;
        const int n = layout.children(key, children);
        EXPECT_EQ(n, key.level == kAverageLevel ? 1 : (key.level + 1 < 3 ? 8 : 0));
        for (int c = 0; c < n; ++c) {
            ASSERT_TRUE(layout.contains(children[c]));
            EXPECT_EQ(layout.parent(children[c]), key);
            EXPECT_EQ(layout.root(children[c]), layout.root(key));
        }
    }
}

TEST(Layout, footprintsOfALevelTileThePaddedVolume) {
    const Layout layout({64, 64, 64}, LayoutParams{8, 16, 2});
    for (int level = kAverageLevel; level < layout.maxLayer(); ++level) {
        int64_t covered = 0;
        const Dims grid = layout.blockGrid(level);
        for (int32_t z = 0; z < grid[2]; ++z)
            for (int32_t y = 0; y < grid[1]; ++y)
                for (int32_t x = 0; x < grid[0]; ++x) {
                    const Box box = layout.footprint({level, x, y, z});
                    covered += voxelCount(box.size);
                }
        EXPECT_EQ(covered, voxelCount(layout.padded())) << "level " << level;
    }
}

TEST(Layout, oneVoxelVolumeIsOneBlockWithNoDetails) {
    const Layout layout({1, 1, 1}, {});
    EXPECT_EQ(layout.maxLayer(), 0);
    EXPECT_EQ(layout.nodeCount(), 1);
    EXPECT_EQ(layout.padded(), (Dims{8, 8, 8}));
}

TEST(Layout, refusesUnusableParameters) {
    EXPECT_THROW(Layout({16, 16, 16}, LayoutParams{6, 16, -1}), Error);
    EXPECT_THROW(Layout({16, 16, 16}, LayoutParams{8, 4, -1}), Error);
    EXPECT_THROW(Layout({16, 16, 16}, LayoutParams{8, 16, kMaxLayers + 1}), Error);
    EXPECT_THROW(Layout({0, 16, 16}, {}), Error);
}
