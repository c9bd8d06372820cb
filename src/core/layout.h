#pragma once

#include "volume.h"

#include <array>
#include <compare>
#include <cstdint>
#include <optional>

namespace fovea {

// The blockwise octree (thesis §3.2.1): layer 0 is the average image, cut into k³ average blocks,
// each the root of an octree; detail level j (0 <= j < L) turns layer j into layer j+1, and its
// node (j, bx, by, bz) holds 7 subband blocks of k³ coefficients. Layer i has padded >> (L - i)
// voxels per axis; one root covers k·2^L full-resolution voxels per axis.
struct LayoutParams {
    int k = 8;       // block side, coefficients per axis
    int m = 16;      // largest layer-0 side wanted; L is the fewest layers that reach it
    int layers = -1; // L, or -1 to derive it from m
};

inline constexpr int kAverageLevel = -1; // level of the layer-0 average blocks (octree roots)
inline constexpr int kMaxLayers = 15;    // deepest L a store may have
inline constexpr int kSubbands = 7;      // detail subbands per node

// Subband s in 1..7 is high-pass along x if s & 4, along y if s & 2, along z if s & 1:
// 1 = LLH, 2 = LHL, 3 = LHH, 4 = HLL, 5 = HLH, 6 = HHL, 7 = HHH (letters in x, y, z order).
// Blocks of a node are stored in that order, each x fastest.

struct NodeKey {
    int level = kAverageLevel;   // detail level j, or kAverageLevel for an average block
    int32_t x = 0, y = 0, z = 0; // block coordinates in the level's block grid
    auto operator<=>(const NodeKey&) const = default;
};

class Layout {
public:
    Layout() = default;
    // Throws Error when k or m are not usable, or the layers asked for exceed kMaxLayers.
    Layout(const Dims& dims, LayoutParams params);

    int k() const { return k_; }
    int m() const { return m_; }
    int maxLayer() const { return maxLayer_; }
    const Dims& dims() const { return dims_; }     // original extent
    const Dims& padded() const { return padded_; } // multiple of the root footprint per axis
    int64_t rootSide() const { return int64_t{k_} << maxLayer_; }
    Dims layerDims(int layer) const;
    // Blocks per axis of a level's grid (the average blocks share detail level 0's grid).
    Dims blockGrid(int level) const;
    const Dims& rootGrid() const { return rootGrid_; }
    int64_t rootCount() const { return rootGrid_[0] * rootGrid_[1] * rootGrid_[2]; }

    // Nodes in index order: all average blocks, then level 0, 1, ... L-1, each z-major.
    int64_t nodeCount() const { return levelStart_[maxLayer_ + 1]; }
    int64_t nodesInLevel(int level) const;
    int64_t indexOf(const NodeKey& key) const;
    NodeKey keyOf(int64_t index) const;
    bool contains(const NodeKey& key) const;

    std::optional<NodeKey> parent(const NodeKey& key) const;
    NodeKey root(const NodeKey& key) const;
    // The 8 children at level + 1 (the average block's one child is detail node 0 at its place:
    // returned alone); none for the finest level.
    int children(const NodeKey& key, std::array<NodeKey, 8>& out) const;

    int blocksIn(const NodeKey& key) const { return key.level == kAverageLevel ? 1 : kSubbands; }
    int64_t coefficientsIn(const NodeKey& key) const {
        return int64_t{blocksIn(key)} * k_ * k_ * k_;
    }
    // The full-resolution voxels a node's coefficients influence, in padded coordinates.
    Box footprint(const NodeKey& key) const;
    // True when the footprint holds at least one voxel of the original extent.
    bool touchesVolume(const NodeKey& key) const;

private:
    Dims dims_{0, 0, 0};
    Dims padded_{0, 0, 0};
    Dims rootGrid_{0, 0, 0};
    int k_ = 8;
    int m_ = 16;
    int maxLayer_ = 0;
    std::array<int64_t, kMaxLayers + 2> levelStart_{}; // first index of each level, then the end
};

} // namespace fovea
