// The node cache's memory budget: what eviction drops, what it must keep, and that the held
// volume it leaves is exactly the one the remaining nodes make.
#include "layered_volume.h"
#include "node_cache.h"
#include "prep.h"
#include "render_test_util.h"
#include "schedule.h"
#include "shear_warp.h"
#include "store.h"
#include "test_util.h"

#include <algorithm>
#include <gtest/gtest.h>
#include <set>

using namespace fovea;
using fovea::testing::TempDir;

namespace {

struct Loaded {
    TempDir dir;
    std::string path = dir.file("v.fvs");
    Loaded() {
        MemorySource source(fovea::testing::seededVolume({40, 36, 30}, VoxelType::U8, 5));
        prepareStore(source, path, PrepOptions{});
    }
};

const Loaded& loaded() {
    static Loaded l;
    return l;
}

} // namespace

TEST(NodeCache, evictionKeepsTheFoveaAndAncestorsAndLeavesTheVolumeTheRestMake) {
    const Store store = Store::open(loaded().path);
    const Layout& layout = store.layout();
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    for (int64_t i = 0; i < layout.nodeCount(); ++i)
        cache.insertFromStore(store, layout.keyOf(i), &volume);
    const int64_t full = cache.bytes();
    ASSERT_GT(full, 0);
    EXPECT_EQ(cache.tileCount(), layout.nodeCount());

    const FoveaRequest fovea{{6, 6, 6}, 6};
    const std::vector<NodeKey> keep = foveatedNodeSet(layout, fovea);
    const std::vector<NodeKey> gone = cache.evict(full / 3, keep, fovea.centre, &volume);
    ASSERT_FALSE(gone.empty());
    EXPECT_LE(cache.bytes(), full / 3);
    const std::set<NodeKey> evicted(gone.begin(), gone.end());
    for (const NodeKey& k : keep) EXPECT_TRUE(cache.has(k)) << "a fovea node went";
    for (int64_t i = 0; i < layout.nodeCount(); ++i) {
        const NodeKey k = layout.keyOf(i);
        EXPECT_EQ(cache.has(k), !evicted.count(k));
        if (k.level == kAverageLevel) {
            EXPECT_TRUE(cache.has(k)) << "an average block went";
        }
        // Whatever is held can still be reconstructed: its ancestors are all there.
        if (cache.has(k)) {
            for (auto p = layout.parent(k); p; p = layout.parent(*p)) EXPECT_TRUE(cache.has(*p));
        }
    }
    // The farthest go first: of the finest level, what went is farther than what stayed.
    const auto far = [&](const NodeKey& k) {
        const Box b = layout.footprint(k);
        int64_t d = 0;
        for (int a = 0; a < 3; ++a)
            d = std::max(d, std::max(b.origin[a] - fovea.centre[a],
                                     fovea.centre[a] - (b.origin[a] + b.size[a] - 1)));
        return d;
    };
    int64_t nearestGone = INT64_MAX, farthestKept = 0;
    const int finest = layout.maxLayer() - 1;
    for (int64_t i = 0; i < layout.nodeCount(); ++i) {
        const NodeKey k = layout.keyOf(i);
        if (k.level != finest || std::binary_search(keep.begin(), keep.end(), k)) continue;
        if (evicted.count(k))
            nearestGone = std::min(nearestGone, far(k));
        else
            farthestKept = std::max(farthestKept, far(k));
    }
    EXPECT_LE(farthestKept, nearestGone);

    // The volume after eviction is the one the remaining tiles make, cell for cell and in the
    // image: every region falls back to the finest layer still held there.
    LayeredVolume fresh = makeLayeredVolume(store);
    cache.placeAll(fresh);
    const Dims& d = layout.dims();
    for (int64_t z = 0; z < d[2]; z += 3)
        for (int64_t y = 0; y < d[1]; y += 3)
            for (int64_t x = 0; x < d[0]; ++x) {
                ASSERT_EQ(volume.layerAt(x, y, z), fresh.layerAt(x, y, z));
                ASSERT_EQ(volume.value(x, y, z), fresh.value(x, y, z));
            }
    const View view = fovea::testing::makeView(30, 20, 48, 48);
    const TransferFunction tf = fovea::testing::testTf();
    EXPECT_EQ(maxChannelDifference(renderShearWarp(volume, tf, view, fovea::testing::exact()),
                                   renderShearWarp(fresh, tf, view, fovea::testing::exact())),
              0.0);

    // Within budget already, or with everything kept: nothing goes.
    EXPECT_TRUE(cache.evict(cache.bytes(), keep, fovea.centre, &volume).empty());
    std::vector<NodeKey> all;
    for (int64_t i = 0; i < layout.nodeCount(); ++i) all.push_back(layout.keyOf(i));
    std::sort(all.begin(), all.end());
    EXPECT_TRUE(cache.evict(0, all, fovea.centre, &volume).empty());
    // Evicted nodes come back when inserted again.
    for (const NodeKey& k : gone) cache.insertFromStore(store, k, &volume);
    EXPECT_EQ(cache.bytes(), full);
}
