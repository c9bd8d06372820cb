#pragma once

#include "haar.h"
#include "layered_volume.h"
#include "layout.h"
#include "store.h"

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <span>
#include <vector>

namespace fovea {

// Decoded nodes turned into tiles, kept across fovea changes (a tile does not depend on the
// fovea). A detail node's tile is its parent's layer values and its 7 subbands put through one
// level of the inverse transform; a root's is its average block. Tiles go into a LayeredVolume
// as soon as their parent's tile exists, so a renderer only ever sees complete regions.
class NodeCache {
public:
    NodeCache(const Layout& layout, Transform transform, VoxelType storedType);
    explicit NodeCache(const Store& store);

    const Layout& layout() const { return layout_; }
    bool has(const NodeKey& key) const { return tiles_.count(key) != 0; }
    const Tile* tile(const NodeKey& key) const;
    int64_t tileCount() const { return static_cast<int64_t>(tiles_.size()); }

    // One node's decoded coefficients (layout.coefficientsIn(key) values). Makes its tile when
    // its parent's exists (or later, when the parent comes) and every waiting descendant's,
    // placing each into `volume`; returns the tiles made. A repeated node changes nothing.
    int insert(const NodeKey& key, std::span<const int64_t> coefficients, LayeredVolume* volume);
    // Decodes the node from the store (checksum checked) and inserts it.
    int insertFromStore(const Store& store, const NodeKey& key, LayeredVolume* volume);
    // Places every tile made so far into `volume` (a new volume after a fovea or view change).
    void placeAll(LayeredVolume& volume) const;

    // Bytes the cache holds: tile values and normals, the layer values kept for finer levels,
    // and nodes waiting for their parent.
    int64_t bytes() const { return bytes_; }
    // Drops detail nodes until bytes() <= budget (or nothing more may go) and returns them. Only
    // nodes no cached node depends on go (no child held: an ancestor still needed stays), never
    // one of `keep` (the current fovea's node set) nor an average block (the coarse image).
    // The least useful go first: farthest from `centre` (full-resolution voxels) relative to
    // their footprint's size, the finest first among equals. Their cells in `volume` fall back
    // to the parent's coarser tile, so the volume still holds every region it held.
    std::vector<NodeKey> evict(int64_t budget, std::span<const NodeKey> keep,
                               const std::array<int64_t, 3>& centre, LayeredVolume* volume);

private:
    struct Entry {
        std::shared_ptr<Tile> tile;
        std::vector<int64_t> layerValues; // coefficient units, kept while finer levels may come
    };
    void make(const NodeKey& key, std::span<const int64_t> coefficients, LayeredVolume* volume,
              int& made);

    Layout layout_;
    Transform transform_;
    int64_t lo_, hi_; // the stored type's range, to clamp garbage from a hostile node
    std::map<NodeKey, Entry> tiles_;
    std::map<NodeKey, std::vector<int64_t>> waiting_; // parent's tile not made yet
    int64_t bytes_ = 0;
};

// An empty layered volume with the store's geometry and value range.
LayeredVolume makeLayeredVolume(const Store& store);

} // namespace fovea
