#include "node_cache.h"

#include "error.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <queue>
#include <set>

namespace fovea {

namespace {

int64_t entryBytes(const Tile& t, const std::vector<int64_t>& layerValues) {
    return static_cast<int64_t>(t.values.size() * sizeof(float) +
                                t.normals.size() * sizeof(uint16_t) +
                                layerValues.size() * sizeof(int64_t));
}

int64_t floorDiv(int64_t a, int64_t b) {
    const int64_t q = a / b;
    return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}

} // namespace

NodeCache::NodeCache(const Layout& layout, Transform transform, VoxelType storedType)
    : layout_(layout), transform_(transform), lo_(voxelTypeMin(storedType)),
      hi_(voxelTypeMax(storedType)) {}

NodeCache::NodeCache(const Store& store)
    : NodeCache(store.layout(), store.header().transform, store.header().storedType) {}

const Tile* NodeCache::tile(const NodeKey& key) const {
    auto it = tiles_.find(key);
    return it == tiles_.end() ? nullptr : it->second.tile.get();
}

int NodeCache::insert(const NodeKey& key, std::span<const int64_t> coefficients,
                      LayeredVolume* volume) {
    assert(layout_.contains(key));
    assert(static_cast<int64_t>(coefficients.size()) == layout_.coefficientsIn(key));
    if (has(key) || waiting_.count(key)) return 0;
    const auto parent = layout_.parent(key);
    if (parent && !has(*parent)) {
        waiting_.emplace(key, std::vector<int64_t>(coefficients.begin(), coefficients.end()));
        bytes_ += static_cast<int64_t>(coefficients.size() * sizeof(int64_t));
        return 0;
    }
    int made = 0;
    make(key, coefficients, volume, made);
    return made;
}

int NodeCache::insertFromStore(const Store& store, const NodeKey& key, LayeredVolume* volume) {
    if (has(key)) return 0;
    const size_t n = static_cast<size_t>(layout_.coefficientsIn(key));
    std::vector<int64_t> c(n);
    if (store.header().coefficientBits == 32) {
        std::vector<int32_t> c32(n);
        store.decode(layout_.indexOf(key), c32);
        std::copy(c32.begin(), c32.end(), c.begin());
    } else {
        store.decode(layout_.indexOf(key), c);
    }
    return insert(key, c, volume);
}

void NodeCache::make(const NodeKey& key, std::span<const int64_t> coefficients,
                     LayeredVolume* volume, int& made) {
    const int k = layout_.k();
    const int L = layout_.maxLayer();
    const bool average = key.level == kAverageLevel;
    const int layer = average ? 0 : key.level + 1;
    const int64_t side = average ? k : 2 * int64_t{k};

    Entry entry;
    std::vector<int64_t> values; // coefficient units, side³
    if (average) {
        values.assign(coefficients.begin(), coefficients.end());
    } else {
        // The parent's layer values under this node: its whole tile below a root, else the
        // octant this node's block sits in.
        const NodeKey parentKey = *layout_.parent(key);
        const Entry& p = tiles_.at(parentKey);
        const int64_t ps = p.tile->side;
        const int64_t ox = ps == k ? 0 : (key.x & 1) * k, oy = ps == k ? 0 : (key.y & 1) * k,
                      oz = ps == k ? 0 : (key.z & 1) * k;
        std::vector<int64_t> ll(static_cast<size_t>(k) * k * k);
        for (int64_t z = 0; z < k; ++z)
            for (int64_t y = 0; y < k; ++y)
                for (int64_t x = 0; x < k; ++x)
                    ll[static_cast<size_t>((z * k + y) * k + x)] =
                        p.layerValues[static_cast<size_t>(((oz + z) * ps + oy + y) * ps + ox + x)];
        // One level of the inverse transform over a cube of side 2k laid out as the forward
        // transform leaves it: the layer-j values at even coordinates, subbands at odd offsets.
        values.assign(static_cast<size_t>(side * side * side), 0);
        scatterNode<int64_t>(values, side, 1, k, {kAverageLevel, 0, 0, 0}, ll);
        scatterNode<int64_t>(values, side, 1, k, {0, 0, 0, 0}, coefficients);
        inverseCube<int64_t>(transform_, values, side, 1, 1);
    }

    auto t = std::make_shared<Tile>();
    t->layer = layer;
    t->shift = L - layer;
    const Box fp = layout_.footprint(key);
    t->origin = fp.origin;
    t->side = side;
    t->values.resize(values.size());
    // Thesis layers hold sums of 8^shift voxels; lifting layers are already floor means.
    int64_t divisor = 1;
    if (transform_ == Transform::Thesis)
        for (int i = 0; i < t->shift; ++i) divisor *= 8;
    float lo = 0, hi = 0;
    for (size_t i = 0; i < values.size(); ++i) {
        const float v = static_cast<float>(std::clamp(floorDiv(values[i], divisor), lo_, hi_));
        t->values[i] = v;
        lo = i == 0 ? v : std::min(lo, v);
        hi = i == 0 ? v : std::max(hi, v);
    }
    t->min = lo;
    t->max = hi;
    computeTileNormals(*t, layout_.dims());
    entry.tile = t;
    if (layer < L) entry.layerValues = std::move(values);
    bytes_ += entryBytes(*t, entry.layerValues);
    tiles_.emplace(key, std::move(entry));
    if (volume) volume->place(t);
    ++made;

    // Children that came before this node.
    std::array<NodeKey, 8> children;
    const int n = layout_.children(key, children);
    for (int i = 0; i < n; ++i) {
        auto w = waiting_.find(children[i]);
        if (w == waiting_.end()) continue;
        std::vector<int64_t> c = std::move(w->second);
        waiting_.erase(w);
        bytes_ -= static_cast<int64_t>(c.size() * sizeof(int64_t));
        make(children[i], c, volume, made);
    }
}

void NodeCache::placeAll(LayeredVolume& volume) const {
    // Coarse first, so finer tiles win where they overlap.
    std::vector<const Entry*> order;
    for (const auto& [key, e] : tiles_) order.push_back(&e);
    std::stable_sort(order.begin(), order.end(), [](const Entry* a, const Entry* b) {
        return a->tile->layer < b->tile->layer;
    });
    for (const Entry* e : order) volume.place(e->tile);
}

std::vector<NodeKey> NodeCache::evict(int64_t budget, std::span<const NodeKey> keep,
                                      const std::array<int64_t, 3>& centre, LayeredVolume* volume) {
    std::vector<NodeKey> evicted;
    if (bytes_ <= budget) return evicted;
    const std::set<NodeKey> kept(keep.begin(), keep.end());
    // Children held per node, so a node is a candidate once its last child has gone.
    std::map<NodeKey, int> heldChildren;
    for (const auto& [key, e] : tiles_)
        if (const auto p = layout_.parent(key)) ++heldChildren[*p];
    const auto distance = [&](const NodeKey& key) {
        const Box fp = layout_.footprint(key);
        double d2 = 0;
        for (int a = 0; a < 3; ++a) {
            const double lo = static_cast<double>(fp.origin[a]);
            const double hi = static_cast<double>(fp.origin[a] + fp.size[a] - 1);
            const double c = static_cast<double>(centre[a]);
            const double d = c < lo ? lo - c : (c > hi ? c - hi : 0);
            d2 += d * d;
        }
        return std::sqrt(d2) / static_cast<double>(fp.size[0]);
    };
    struct Candidate {
        double score;
        int level;
        NodeKey key;
        bool operator<(const Candidate& o) const { // a max-heap: least useful on top
            return score != o.score ? score < o.score : level < o.level;
        }
    };
    std::priority_queue<Candidate> heap;
    const auto consider = [&](const NodeKey& key) {
        if (key.level == kAverageLevel || kept.count(key) || heldChildren[key] > 0) return;
        heap.push({distance(key), key.level, key});
    };
    for (const auto& [key, e] : tiles_) consider(key);
    while (bytes_ > budget && !heap.empty()) {
        const NodeKey key = heap.top().key;
        heap.pop();
        auto it = tiles_.find(key);
        const NodeKey parent = *layout_.parent(key);
        const Entry& p = tiles_.at(parent);
        if (volume) volume->revert(*it->second.tile, p.tile);
        bytes_ -= entryBytes(*it->second.tile, it->second.layerValues);
        tiles_.erase(it);
        evicted.push_back(key);
        if (--heldChildren[parent] == 0) consider(parent);
    }
    return evicted;
}

LayeredVolume makeLayeredVolume(const Store& store) {
    const StoreHeader& h = store.header();
    const VolumeInfo info = volumeInfoOf(h);
    return LayeredVolume(store.layout(), info, static_cast<float>(h.valueMin),
                         static_cast<float>(h.valueMax));
}

} // namespace fovea
