#pragma once

#include "layout.h"
#include "transfer_function.h"
#include "volume.h"

#include <array>
#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

namespace fovea {

// One region of the volume held at one layer: a detail node's footprint at the layer its
// coefficients make (layer j + 1 for level j), or a root's footprint at layer 0. Values are in
// voxel units; one value stands for 2^shift full-resolution voxels per axis.
struct Tile {
    int layer = 0;
    int shift = 0;             // L - layer
    Dims origin{0, 0, 0};      // padded full-resolution coordinates of the region's first voxel
    int64_t side = 0;          // values per axis
    std::vector<float> values; // side³, x fastest
    float min = 0, max = 0;    // over values
    // Per value, the direction of its gradient (computeTileNormals); empty: not computed.
    std::vector<uint16_t> normals;
};

// Normals are stored octahedral-encoded, kNormalAxisBits per coordinate (code = qx << bits |
// qy, each q in 1 .. kNormalAxisSteps); 0 marks a zero gradient (unshaded). The renderers' shading
// tables have one entry per code, so the bits set their size: 7 + 7 bits (VolPack uses 13) make
// the table a quarter of 8 + 8 bits', shaded frames a little faster and images no less close to
// the ray-cast truth (docs/rendering.md, Speed).
inline constexpr int kNormalAxisBits = 7;
inline constexpr int kNormalAxisSteps = (1 << kNormalAxisBits) - 1;
inline constexpr uint32_t kNormalCodes = 1u << (2 * kNormalAxisBits);
uint16_t encodeNormal(double x, double y, double z);
// The unit vector a code stands for; (0, 0, 0) for code 0.
std::array<double, 3> decodeNormal(uint16_t code);
// Central differences of the tile's values at its own resolution, in the tile's voxel units
// (the renderers scale by the spacing: the direction in mm is what they light), one-sided at the
// tile's border. Beyond the original extent values count as 0, not as the padding (which
// differs between a store and a volume in memory): a cut through the volume is a lit face.
void computeTileNormals(Tile& tile, const Dims& extent);

// The foveated volume as the renderers see it: every region at the finest layer held there,
// never expanded to full resolution. A grid of cells (the finest tile's footprint, 2k voxels per
// axis) points each cell at the finest tile covering it. A full-resolution voxel's value is its
// tile's value (the inverse transform of absent details, which are zero, repeats it), so the
// renderers read exactly the foveated volume held at full resolution. Cells with no tile are
// not held: samples touching them are skipped.
class LayeredVolume {
public:
    LayeredVolume() = default;
    LayeredVolume(const Layout& layout, const VolumeInfo& info, float valueMin, float valueMax);
    // Every cell at full resolution, from a volume in memory; transfer functions span its own
    // value range, or the one given (to compare renders of volumes derived from one store).
    static LayeredVolume fromVolume(const Volume& volume, const Layout& layout);
    static LayeredVolume fromVolume(const Volume& volume, const Layout& layout, float valueMin,
                                    float valueMax);

    const Layout& layout() const { return layout_; }
    const VolumeInfo& info() const { return info_; }
    const Dims& dims() const { return layout_.dims(); } // the original extent, rendered
    float valueMin() const { return valueMin_; }        // the range transfer functions span
    float valueMax() const { return valueMax_; }
    int64_t cellSide() const { return cellSide_; }
    int cellShift() const { return cellShift_; }
    const Dims& cellGrid() const { return cellGrid_; }

    // Bricks of 4³ voxels, finer than cells, for empty-space skipping: per brick the classify
    // bins (ClassifyTable::binning over valueMin .. valueMax) of the min and max of the held
    // values a bilinear sample whose floor lies in the brick can read (its voxels and the +
    // border voxels after them along every axis, inside the original extent), as first | last
    // << 16; first > last (kEmptyBrick) where it can read nothing held.
    static constexpr int kBrickShift = 2;
    static constexpr uint32_t kEmptyBrick = ClassifyTable::kBins - 1;
    const Dims& brickGrid() const { return brickGrid_; }
    // Brought up to date here, not at place(): a store's load places every layer over the
    // whole volume in turn, and only the last one's bricks are ever read. Safe to call from
    // renders in parallel (not while tiles are being placed). The bricks to redo (those of the
    // cells placed since, and the last ones before them, whose + border those hold) are shared
    // over `threads` threads by cell slice along z: each brick's bins are its cell's, one
    // thread's. Each cell's bricks come from its tile and the 7 tiles after it, each read at
    // its own resolution, not voxel by voxel.
    const std::vector<uint32_t>& brickBins(int threads = 1) const;
    // What the last update of brickBins() changed, for caches of things made from the bins
    // (ShearWarp's visibility masks) to update rather than redo: the bricks whose bins it changed,
    // as it took them from the content stamped `from` to the present content. Empty (from 0)
    // unless brickBins() is up to date and the last update is known (not after clear()).
    struct BrickUpdate {
        uint64_t from = 0;
        const std::vector<uint32_t>* changed = nullptr; // brick indices, x fastest
    };
    BrickUpdate lastBrickUpdate() const;

    // Holds `tile` where it is finer than what each cell of its footprint holds now.
    void place(std::shared_ptr<const Tile> tile);
    // The cells `tile` holds go back to `coarser` (the tile it was placed over: its parent's),
    // when a cache evicts it; cells held by anything else are left alone.
    void revert(const Tile& tile, std::shared_ptr<const Tile> coarser);
    // Drops every tile (a fovea change keeps them: see NodeCache; this is for tests).
    void clear();

    // Changes whenever what is held changes, and is never the same for two different contents
    // (unique across volumes; a copy shares it until either changes): for caches of things
    // computed from the held values.
    uint64_t contentStamp() const { return contentStamp_; }

    const Tile* cellTile(size_t cell) const { return cells_[cell].get(); }
    const Tile* cellTile(int64_t cx, int64_t cy, int64_t cz) const {
        return cells_[static_cast<size_t>((cz * cellGrid_[1] + cy) * cellGrid_[0] + cx)].get();
    }
    // Bumped whenever the cell's tile changes, so a progressive renderer can tell what changed.
    uint64_t cellGeneration(int64_t cx, int64_t cy, int64_t cz) const {
        return generations_[static_cast<size_t>((cz * cellGrid_[1] + cy) * cellGrid_[0] + cx)];
    }
    size_t cellIndex(int64_t cx, int64_t cy, int64_t cz) const {
        return static_cast<size_t>((cz * cellGrid_[1] + cy) * cellGrid_[0] + cx);
    }
    // The held value of a full-resolution voxel (padded coordinates); NaN where nothing is held.
    float value(int64_t x, int64_t y, int64_t z) const;
    // The finest layer held at the voxel, -1 where nothing is held.
    int layerAt(int64_t x, int64_t y, int64_t z) const;

    // The same held values with every held cell at full resolution (each coarse value repeated):
    // the foveated volume held at full resolution, for reference renders.
    LayeredVolume expandedToFullResolution() const;
    // The held volume expanded to full resolution over the original extent (for tests and the
    // reference renders); throws Error if some cell of the extent holds nothing.
    Volume holdAtFullResolution() const;

private:
    // Walks the cells of `footprint`'s region; where replace(cell) changed the cell's tile it
    // bumps the cell's generation and marks its bricks for recomputation.
    template <typename Replace> void replaceCells(const Tile& footprint, const Replace& replace);
    // Recomputes the bricks whose reads fall in the cells placed since the last time, those of
    // the cells (each brick lies in one) of the cell slices z = share, share + shares, ...
    void updateBricks(int share, int shares) const;
    // The bricks of cell `cell` that `needed` asks for, by the axes (bits x, y, z) along which a
    // brick is the cell's last (a cell before a changed one needs only the bricks reading it:
    // the last along the axes towards it); their bins from the cell's tile and those of the 7
    // cells after it, each read at its own resolution. The bricks whose bins change go to
    // `changed`.
    void updateCellBricks(int64_t cell, const bool needed[8], std::vector<float>& scratch,
                          std::vector<uint32_t>& changed) const;
    // updateCellBricks for 16-voxel cells (k = 8): the bricks b0 .. b1 (local, inclusive) of the
    // cell at c, from the tiles of it and the 7 cells after it, by parts (one per tile read).
    void updateCellBricksByParts(const int64_t c[3], const int64_t b0[3], const int64_t b1[3],
                                 const Tile* const tiles[8], const bool needed[8],
                                 std::vector<uint32_t>& changed) const;
    // The same for cells smaller than a brick (k = 2 without detail levels), voxel by voxel.
    void updateBricksByVoxel(int share, int shares, std::vector<uint32_t>& changed) const;

    Layout layout_;
    VolumeInfo info_;
    float valueMin_ = 0, valueMax_ = 0;
    int64_t cellSide_ = 1;
    int cellShift_ = 0;
    Dims cellGrid_{0, 0, 0};
    std::vector<std::shared_ptr<const Tile>> cells_;
    std::vector<uint64_t> generations_;
    Dims brickGrid_{0, 0, 0};
    mutable std::vector<uint32_t> brickBins_;
    // The cells placed since the bricks were last brought up to date (each once), not their
    // bounding box: a shell's worth of changes around a fovea is not the volume.
    mutable std::vector<uint8_t> cellDirty_;
    mutable std::vector<int64_t> dirtyCells_;
    // During an update, per cell: bit e (1 .. 7) set where the cell + e (e's bits x, y, z) is
    // dirty; the cells not dirty themselves with some bit set, whose last bricks read them.
    mutable std::vector<uint8_t> cellAfterDirty_;
    mutable std::vector<int64_t> beforeDirty_;
    mutable uint64_t bricksStamp_ = 0;            // the content the bins are for
    mutable uint64_t bricksFrom_ = 0;             // ... and were for before the last update
    mutable std::vector<uint32_t> bricksChanged_; // by the last update
    mutable std::vector<std::vector<uint32_t>> changedBy_; // per share, during an update
    mutable std::vector<std::vector<float>> scratch_;      // per share
    struct Lock { // a mutex that copies and moves as a fresh one
        std::mutex mutex;
        Lock() = default;
        Lock(const Lock&) {}
        Lock& operator=(const Lock&) { return *this; }
    };
    mutable Lock bricksLock_;
    uint64_t nextGeneration_ = 1;
    uint64_t contentStamp_ = 0;
};

} // namespace fovea
