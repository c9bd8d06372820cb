// The layered volume's bricks (empty-space skipping): every brick's bins after every kind of
// update equal the definition's, computed plainly from LayeredVolume::value(); and the shear-warp
// visibility masks a progressive update brings up to date equal ones built afresh.
#include "layered_volume.h"
#include "node_cache.h"
#include "phantoms.h"
#include "prep.h"
#include "progressive.h"
#include "readers.h"
#include "render_test_util.h"
#include "schedule.h"
#include "shear_warp.h"
#include "store.h"
#include "test_util.h"

#include <cmath>
#include <gtest/gtest.h>
#include <limits>
#include <memory>
#include <optional>
#include <random>

using namespace fovea;
using fovea::testing::TempDir;

namespace {

// The definition (layered_volume.h): per brick, the bins of the min and max of the held values
// (NaN: not held) of its voxels and the + border voxels, inside the original extent.
std::vector<uint32_t> referenceBins(const LayeredVolume& v) {
    const Dims& dims = v.dims();
    const Dims& bg = v.brickGrid();
    const ClassifyTable::Binning binning = ClassifyTable::binning(v.valueMin(), v.valueMax());
    constexpr int64_t side = int64_t{1} << LayeredVolume::kBrickShift;
    std::vector<uint32_t> out(static_cast<size_t>(voxelCount(bg)), LayeredVolume::kEmptyBrick);
    for (int64_t bz = 0; bz < bg[2]; ++bz)
        for (int64_t by = 0; by < bg[1]; ++by)
            for (int64_t bx = 0; bx < bg[0]; ++bx) {
                float lo = std::numeric_limits<float>::infinity(), hi = -lo;
                for (int64_t z = bz * side; z <= std::min(bz * side + side, dims[2] - 1); ++z)
                    for (int64_t y = by * side; y <= std::min(by * side + side, dims[1] - 1); ++y)
                        for (int64_t x = bx * side; x <= std::min(bx * side + side, dims[0] - 1);
                             ++x) {
                            const float w = v.value(x, y, z);
                            if (std::isnan(w)) continue;
                            lo = std::min(lo, w);
                            hi = std::max(hi, w);
                        }
                if (lo <= hi)
                    out[static_cast<size_t>((bz * bg[1] + by) * bg[0] + bx)] =
                        static_cast<uint32_t>(ClassifyTable::binOf(lo, binning)) |
                        static_cast<uint32_t>(ClassifyTable::binOf(hi, binning)) << 16;
            }
    return out;
}

// Every brick against the reference; the first few that differ are named.
void expectBricksMatch(const LayeredVolume& v, int threads, const std::string& what) {
    const std::vector<uint32_t> want = referenceBins(v);
    const std::vector<uint32_t>& got = v.brickBins(threads);
    ASSERT_EQ(got.size(), want.size()) << what;
    const Dims& bg = v.brickGrid();
    int wrong = 0;
    for (size_t i = 0; i < want.size(); ++i) {
        if (got[i] == want[i]) continue;
        if (++wrong <= 5)
            ADD_FAILURE() << what << ": brick (" << static_cast<int64_t>(i) % bg[0] << ", "
                          << static_cast<int64_t>(i) / bg[0] % bg[1] << ", "
                          << static_cast<int64_t>(i) / (bg[0] * bg[1]) << ") has bins "
                          << (got[i] & 0xffff) << ".." << (got[i] >> 16) << ", the definition "
                          << (want[i] & 0xffff) << ".." << (want[i] >> 16);
    }
    EXPECT_EQ(wrong, 0) << what << ": bricks that differ from the definition";
}

// A store prepared once per source and layout.
struct Prepared {
    TempDir dir;
    std::optional<Store> store;
};

std::unique_ptr<Prepared> prepare(VolumeSource& source, const LayoutParams& layout) {
    auto out = std::make_unique<Prepared>();
    const std::string path = out->dir.file("v.fvs");
    PrepOptions options;
    options.layout = layout;
    prepareStore(source, path, options);
    out->store = Store::open(path);
    return out;
}

const Store* mriStore() {
    static std::unique_ptr<Prepared> p = []() -> std::unique_ptr<Prepared> {
        const auto path = fovea::testing::mriPath("ch2.nii.gz");
        if (!path) return nullptr;
        auto source = openVolume(*path);
        return prepare(*source, LayoutParams{});
    }();
    return p ? &*p->store : nullptr;
}

// Streams `store` iteration by iteration of the scheme, checking every brick after each; then
// evicts down to a third of the cache (cells revert to coarser tiles) and checks again.
void streamAndCheck(const Store& store, const FoveaRequest& fovea, Scheme scheme, int threads,
                    const std::string& what) {
    const Schedule schedule = makeSchedule(store.layout(), fovea, scheme);
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    expectBricksMatch(volume, threads, what + ", empty");
    for (size_t i = 0; i < schedule.iterations.size(); ++i) {
        for (const NodeKey& k : schedule.iterations[i]) cache.insertFromStore(store, k, &volume);
        expectBricksMatch(volume, threads, what + ", iteration " + std::to_string(i + 1));
    }
    const std::vector<NodeKey> keep; // the fovea may go too: more cells revert
    const std::vector<NodeKey> gone = cache.evict(cache.bytes() / 3, keep, fovea.centre, &volume);
    if (store.layout().maxLayer() > 0) { // there are details to drop
        EXPECT_FALSE(gone.empty()) << what;
    }
    expectBricksMatch(volume, threads, what + ", after eviction");
}

} // namespace

TEST(Bricks, matchTheDefinitionAfterEveryIterationOfBothSchemesOnTheMriHead) {
    const Store* store = mriStore();
    if (!store) GTEST_SKIP() << "ch2.nii.gz not installed (Debian package mricron-data)";
    const FoveaRequest fovea{{100, 105, 75}, 50};
    streamAndCheck(*store, fovea, Scheme::RegionBased, 1, "region-based");
    streamAndCheck(*store, fovea, Scheme::CoarseToFine, 2, "coarse-to-fine, 2 threads");
}

TEST(Bricks, matchTheDefinitionWithTheFoveaAtACorner) {
    const Store* store = mriStore();
    if (!store) GTEST_SKIP() << "ch2.nii.gz not installed (Debian package mricron-data)";
    streamAndCheck(*store, {{0, 0, 0}, 40}, Scheme::RegionBased, 1, "corner (0, 0, 0)");
    const Dims& d = store->layout().dims();
    streamAndCheck(*store, {{d[0] - 1, d[1] - 1, d[2] - 1}, 30}, Scheme::CoarseToFine, 1,
                   "far corner");
}

TEST(Bricks, matchTheDefinitionOnOddSizedPhantomsOfEveryCellSize) {
    PhantomSpec spec;
    spec.kind = "shepp-logan";
    spec.dims = {37, 21, 50};
    // k = 8: 16-voxel cells (the four-brick path); k = 4 and 2: 8- and 4-voxel cells (the
    // general path); k = 2 with no detail level: cells smaller than a brick.
    for (const LayoutParams layout : {LayoutParams{8, 16, -1}, LayoutParams{4, 4, -1},
                                      LayoutParams{2, 2, -1}, LayoutParams{2, 64, 0}}) {
        auto source = makePhantom(spec);
        const auto prepared = prepare(*source, layout);
        const std::string what = "k = " + std::to_string(layout.k) + ", layers = " +
                                 std::to_string(prepared->store->layout().maxLayer());
        streamAndCheck(*prepared->store, {{30, 4, 20}, 9}, Scheme::RegionBased, 1, what);
        streamAndCheck(*prepared->store, {{5, 18, 44}, 12}, Scheme::CoarseToFine, 2,
                       what + ", coarse-to-fine");
    }
}

TEST(Bricks, matchTheDefinitionWithHolesAndRevertedTiles) {
    const Dims dims{45, 30, 19};
    const Volume volume = fovea::testing::seededVolume(dims, VoxelType::U16, 11);
    const Layout layout(dims, LayoutParams{});
    LayeredVolume full = LayeredVolume::fromVolume(volume, layout);
    const LayeredVolume tiles = full; // keeps the tiles reverted below alive
    expectBricksMatch(full, 1, "whole volume");
    // Cells not held: a checkerboard of them, then some of the rest, with coarser tiles where
    // others were (each a box of the full-resolution values at half and quarter resolution).
    std::mt19937 rng(3);
    const Dims& cg = full.cellGrid();
    for (int64_t cz = 0; cz < cg[2]; ++cz)
        for (int64_t cy = 0; cy < cg[1]; ++cy)
            for (int64_t cx = 0; cx < cg[0]; ++cx) {
                const Tile* t = full.cellTile(cx, cy, cz);
                if (t && (cx + cy + cz) % 2 == 0) full.revert(*t, nullptr);
            }
    expectBricksMatch(full, 2, "checkerboard of holes");
    for (int64_t cz = 0; cz < cg[2]; ++cz)
        for (int64_t cy = 0; cy < cg[1]; ++cy)
            for (int64_t cx = 0; cx < cg[0]; ++cx) {
                const Tile* t = full.cellTile(cx, cy, cz);
                if (!t || rng() % 3 != 0) continue;
                auto coarse = std::make_shared<Tile>();
                coarse->layer = std::max(0, t->layer - 1 - static_cast<int>(rng() % 2));
                coarse->shift = std::min(2, layout.maxLayer() - coarse->layer);
                coarse->origin = t->origin;
                coarse->side = t->side >> coarse->shift;
                coarse->values.resize(
                    static_cast<size_t>(coarse->side * coarse->side * coarse->side));
                for (float& v : coarse->values) v = static_cast<float>(rng() % 60000);
                full.revert(*t, coarse); // the cell goes to a tile coarser than its own
            }
    expectBricksMatch(full, 1, "holes and coarser tiles");
    LayeredVolume cleared = full;
    cleared.clear();
    expectBricksMatch(cleared, 1, "cleared");
    expectBricksMatch(full, 1, "a copy's original");
}

// 16-voxel cells (k = 8) go by parts, one per tile read, each at the tile's own resolution:
// tiles of every shift (0 .. 4 over one cell, 1 .. 5 over 2³ cells) side by side, with holes,
// on odd sizes that cut cells (and bricks) at every border, updated twice over.
TEST(Bricks, matchTheDefinitionWithTilesOfEveryShiftSideBySideAndCutByTheExtent) {
    for (const Dims dims : {Dims{61, 45, 38}, Dims{64, 50, 33}}) {
        const Volume volume = fovea::testing::seededVolume(dims, VoxelType::U16, 5);
        const Layout layout(dims, LayoutParams{});
        LayeredVolume held = LayeredVolume::fromVolume(volume, layout);
        ASSERT_EQ(held.cellSide(), 16);
        const LayeredVolume fine = held; // keeps the full-resolution tiles alive
        std::mt19937 rng(static_cast<uint32_t>(dims[0] * 7 + dims[2]));
        const Dims& cg = held.cellGrid();
        std::vector<std::shared_ptr<const Tile>> made;
        const auto coarse = [&](Dims origin, int shift, int64_t side) {
            auto t = std::make_shared<Tile>();
            t->layer = std::max(0, layout.maxLayer() - shift);
            t->shift = shift;
            t->origin = origin;
            t->side = side;
            t->values.resize(static_cast<size_t>(side * side * side));
            for (float& v : t->values) v = static_cast<float>(rng() % 60000);
            made.push_back(t);
            return t;
        };
        const std::string what =
            std::to_string(dims[0]) + "x" + std::to_string(dims[1]) + "x" + std::to_string(dims[2]);
        for (int round = 0; round < 2; ++round) {
            // Per block of 2³ cells: one tile over it (shift 1 .. 5), or per cell a tile of a
            // shift 0 .. 4, a hole, or the cell left as it is.
            for (int64_t bz = 0; bz < cg[2]; bz += 2)
                for (int64_t by = 0; by < cg[1]; by += 2)
                    for (int64_t bx = 0; bx < cg[0]; bx += 2) {
                        const unsigned pick = rng() % 10;
                        std::shared_ptr<const Tile> block;
                        if (pick < 5) // shift 1 .. 5 over the block: 32 voxels
                            block = coarse({bx * 16, by * 16, bz * 16}, static_cast<int>(pick) + 1,
                                           16 >> pick);
                        for (int64_t cz = bz; cz < std::min(cg[2], bz + 2); ++cz)
                            for (int64_t cy = by; cy < std::min(cg[1], by + 2); ++cy)
                                for (int64_t cx = bx; cx < std::min(cg[0], bx + 2); ++cx) {
                                    const Tile* now = held.cellTile(cx, cy, cz);
                                    const unsigned each = rng() % 8;
                                    std::shared_ptr<const Tile> to = block;
                                    if (!block && each < 5) {
                                        to = coarse({cx * 16, cy * 16, cz * 16},
                                                    static_cast<int>(each), 16 >> each);
                                    } else if (!block && each == 5) {
                                        to = nullptr;
                                    } else if (!block) {
                                        continue;
                                    }
                                    // Reverting a tile over 2³ cells reverts them all: not
                                    // to a tile over one.
                                    if (now && (now->side << now->shift) > 16 && to && !block)
                                        continue;
                                    if (now) {
                                        held.revert(*now, to);
                                    } else if (to) {
                                        held.place(to);
                                    }
                                }
                    }
            expectBricksMatch(held, round == 0 ? 1 : 2, what + ", round " + std::to_string(round));
        }
    }
}

TEST(Bricks, visibilityMasksUpdatedByAProgressiveUpdateEqualOnesBuiltAfresh) {
    const Store* store = mriStore();
    if (!store) GTEST_SKIP() << "ch2.nii.gz not installed (Debian package mricron-data)";
    // Views along each principal axis: z (x is i, a run of bricks along x one mask row), x
    // and y (x is k or j: each brick of a run in a mask row of its own).
    for (const auto& [yaw, pitch] : {std::pair{30.0, 20.0}, {120.0, -35.0}, {0.0, 80.0}})
        for (const bool skipEmpty : {true, false})
            for (const Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine}) {
                const FoveaRequest fovea{{100, 105, 75}, 50};
                const Schedule schedule = makeSchedule(store->layout(), fovea, scheme);
                NodeCache cache(*store);
                LayeredVolume volume = makeLayeredVolume(*store);
                RenderOptions options;
                options.skipEmpty = skipEmpty;
                options.threads = scheme == Scheme::RegionBased ? 1 : 2;
                const View view = fovea::testing::makeView(yaw, pitch, 64, 64);
                int updated = 0;
                const TransferFunction skin = transferFunctionPreset("mri-skin");
                for (size_t i = 0; i < schedule.iterations.size(); ++i) {
                    const uint64_t before = volume.contentStamp();
                    for (const NodeKey& k : schedule.iterations[i])
                        cache.insertFromStore(*store, k, &volume);
                    const std::string what =
                        std::string(schemeName(scheme)) + " iteration " + std::to_string(i + 1) +
                        (skipEmpty ? "" : ", without skipping") + ", yaw " + std::to_string(yaw);
                    // The kept masks are the last iteration's (same table, axes and options): they
                    // are updated where the content changed, in under half the bricks of the extent
                    // (unchanged, they are simply this content's).
                    volume.brickBins();
                    const LayeredVolume::BrickUpdate update = volume.lastBrickUpdate();
                    ASSERT_TRUE(update.changed) << what;
                    int64_t bricks = 1;
                    for (int a = 0; a < 3; ++a) bricks *= (volume.dims()[a] + 3) / 4;
                    const bool few = i > 0 && volume.contentStamp() != before &&
                                     static_cast<int64_t>(update.changed->size()) * 2 < bricks;
                    std::vector<uint64_t> bits;
                    std::vector<int64_t> lo, hi;
                    {
                        const ShearWarp sw(volume, skin, view, options);
                        EXPECT_EQ(sw.masksUpdated(), few) << what;
                        updated += sw.masksUpdated() ? 1 : 0;
                        bits = sw.visibleMasks();
                        lo = sw.visibleRowsLo();
                        hi = sw.visibleRowsHi();
                    }
                    // Another transfer function's render takes the kept masks' place, so the next
                    // is built over every brick.
                    {
                        const ShearWarp other(volume, transferFunctionPreset("mri-grey"), view,
                                              options);
                    }
                    const ShearWarp built(volume, skin, view, options);
                    EXPECT_FALSE(built.masksUpdated()) << what;
                    EXPECT_EQ(bits, built.visibleMasks()) << what;
                    EXPECT_EQ(lo, built.visibleRowsLo()) << what;
                    EXPECT_EQ(hi, built.visibleRowsHi()) << what;
                }
                EXPECT_GT(updated, 0) << "no update went through the kept masks";
            }
}

TEST(Bricks, progressiveImagesAlongEachPrincipalAxisEqualFreshRendersOfTheHeldVolume) {
    // The image a stale mask would spoil: an update whose kept masks missed visible bricks skips
    // their rays (at yaw 120 / pitch -35 and 0 / 80 that once moved pixels by up to 1.0). Every
    // iteration of both schemes equals a fresh render of the same held volume, which builds its
    // masks over every brick. Without termination, so the two are the same rays bit for bit.
    const Store* store = mriStore();
    if (!store) GTEST_SKIP() << "ch2.nii.gz not installed (Debian package mricron-data)";
    const TransferFunction skin = transferFunctionPreset("mri-skin");
    RenderOptions options;
    options.terminationTransmittance = 0;
    for (const auto& [yaw, pitch] : {std::pair{120.0, -35.0}, {0.0, 80.0}, {30.0, 20.0}})
        for (const Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine}) {
            const FoveaRequest fovea{{100, 105, 75}, 50};
            const View view = fovea::testing::makeView(yaw, pitch, 64, 64);
            NodeCache cache(*store);
            LayeredVolume volume = makeLayeredVolume(*store);
            ProgressiveRenderer renderer(skin, view, options);
            renderer.setFovea(store->layout(), fovea);
            int iteration = 0;
            for (const auto& keys : makeSchedule(store->layout(), fovea, scheme).iterations) {
                ++iteration;
                for (const NodeKey& k : keys) cache.insertFromStore(*store, k, &volume);
                const Image& image = renderer.update(volume);
                // Another transfer function's render takes the kept masks' place, so the fresh
                // render builds its own.
                {
                    const ShearWarp other(volume, transferFunctionPreset("mri-grey"), view,
                                          options);
                }
                ProgressiveRenderer fresh(skin, view, options);
                fresh.setFovea(store->layout(), fovea);
                EXPECT_LE(maxChannelDifference(image, fresh.update(volume)), 1e-5)
                    << schemeName(scheme) << " iteration " << iteration << ", yaw " << yaw;
            }
        }
}
