#include "layout.h"

#include "error.h"

#include <algorithm>
#include <bit>

namespace fovea {

namespace {

int64_t roundUp(int64_t value, int64_t multiple) {
    return (value + multiple - 1) / multiple * multiple;
}

} // namespace

Layout::Layout(const Dims& dims, LayoutParams params) : dims_(dims), k_(params.k), m_(params.m) {
    validateDims(dims, 1, "layout");
    if (k_ < 2 || k_ > 64 || !std::has_single_bit(static_cast<unsigned>(k_)))
        fail("block size k = {}: must be a power of two from 2 to 64", k_);
    if (m_ < k_) fail("average image size m = {}: must be at least the block size k = {}", m_, k_);
    if (params.layers > kMaxLayers)
        fail("{} layers asked for: a store holds at most {}", params.layers, kMaxLayers);
    if (params.layers >= 0) {
        maxLayer_ = params.layers;
    } else {
        // Fewest layers whose average image is at most m per axis (DESIGN: L = log2(N / m)).
        const int64_t longest = std::max({dims[0], dims[1], dims[2]});
        maxLayer_ = 0;
        while (roundUp(longest, int64_t{k_} << maxLayer_) >> maxLayer_ > m_) ++maxLayer_;
        if (maxLayer_ > kMaxLayers)
            fail("dims {}x{}x{} need {} layers with m = {}: a store holds at most {}", dims[0],
                 dims[1], dims[2], maxLayer_, m_, kMaxLayers);
    }
    const int64_t side = rootSide();
    for (int a = 0; a < 3; ++a) {
        padded_[a] = roundUp(dims[a], side);
        rootGrid_[a] = padded_[a] / side;
    }
    int64_t start = 0;
    levelStart_[0] = 0;
    start += rootCount(); // average blocks
    for (int j = 0; j <= maxLayer_; ++j) {
        levelStart_[j + 1] = start;
        if (j < maxLayer_) start += rootCount() << (3 * j);
    }
    if (nodeCount() > (int64_t{1} << 31))
        fail("dims {}x{}x{} with k = {} give {} nodes: more than a store indexes", dims[0], dims[1],
             dims[2], k_, nodeCount());
}

Dims Layout::layerDims(int layer) const {
    const int shift = maxLayer_ - layer;
    return {padded_[0] >> shift, padded_[1] >> shift, padded_[2] >> shift};
}

Dims Layout::blockGrid(int level) const {
    const int shift = level == kAverageLevel ? 0 : level;
    return {rootGrid_[0] << shift, rootGrid_[1] << shift, rootGrid_[2] << shift};
}

int64_t Layout::nodesInLevel(int level) const {
    return level == kAverageLevel ? rootCount() : rootCount() << (3 * level);
}

bool Layout::contains(const NodeKey& key) const {
    if (key.level < kAverageLevel || key.level >= maxLayer_) return false;
    const Dims grid = blockGrid(key.level);
    return key.x >= 0 && key.y >= 0 && key.z >= 0 && key.x < grid[0] && key.y < grid[1] &&
           key.z < grid[2];
}

int64_t Layout::indexOf(const NodeKey& key) const {
    const Dims grid = blockGrid(key.level);
    return levelStart_[key.level + 1] + (key.z * grid[1] + key.y) * grid[0] + key.x;
}

NodeKey Layout::keyOf(int64_t index) const {
    int level = kAverageLevel;
    while (level + 1 < maxLayer_ && index >= levelStart_[level + 2]) ++level;
    const Dims grid = blockGrid(level);
    int64_t local = index - levelStart_[level + 1];
    NodeKey key;
    key.level = level;
    key.x = static_cast<int32_t>(local % grid[0]);
    local /= grid[0];
    key.y = static_cast<int32_t>(local % grid[1]);
    key.z = static_cast<int32_t>(local / grid[1]);
    return key;
}

std::optional<NodeKey> Layout::parent(const NodeKey& key) const {
    if (key.level == kAverageLevel) return std::nullopt;
    if (key.level == 0) return NodeKey{kAverageLevel, key.x, key.y, key.z};
    return NodeKey{key.level - 1, key.x / 2, key.y / 2, key.z / 2};
}

NodeKey Layout::root(const NodeKey& key) const {
    const int shift = std::max(0, key.level);
    return NodeKey{kAverageLevel, key.x >> shift, key.y >> shift, key.z >> shift};
}

int Layout::children(const NodeKey& key, std::array<NodeKey, 8>& out) const {
    if (key.level == kAverageLevel) {
        if (maxLayer_ == 0) return 0;
        out[0] = NodeKey{0, key.x, key.y, key.z};
        return 1;
    }
    if (key.level + 1 >= maxLayer_) return 0;
    for (int c = 0; c < 8; ++c)
        out[c] = NodeKey{key.level + 1, 2 * key.x + (c & 1), 2 * key.y + ((c >> 1) & 1),
                         2 * key.z + ((c >> 2) & 1)};
    return 8;
}

Box Layout::footprint(const NodeKey& key) const {
    // A level-j block covers k cells of layer j+1's 2x2x2 cells, i.e. 2k voxels of layer j+1.
    const int level = std::max(0, key.level);
    const int64_t side = int64_t{k_} << (maxLayer_ - level);
    return Box{{key.x * side, key.y * side, key.z * side}, {side, side, side}};
}

bool Layout::touchesVolume(const NodeKey& key) const {
    const Box box = footprint(key);
    for (int a = 0; a < 3; ++a)
        if (box.origin[a] >= dims_[a]) return false;
    return true;
}

} // namespace fovea
