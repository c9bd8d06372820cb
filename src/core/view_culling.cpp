#include "view_culling.h"

#include <algorithm>
#include <cmath>

namespace fovea {

TransparencyTest::TransparencyTest(const TransferFunction& tf, const StoreHeader& header)
    : TransparencyTest(tf, volumeInfoOf(header), header.valueMin, header.valueMax, header.pad,
                       std::max(header.maxError, header.measuredError)) {}

TransparencyTest::TransparencyTest(const TransferFunction& tf, const VolumeInfo& info,
                                   int32_t valueMin, int32_t valueMax, PadMode pad,
                                   int32_t errorBound)
    // Step = reference: the table holds α itself (uncorrected), the same for every mode.
    : table_(tf, info, valueMin, valueMax, 1.0, 1.0), pad_(pad),
      error_(std::max<int32_t>(errorBound, 0)) {}

bool TransparencyTest::transparent(int32_t lo, int32_t hi) const {
    return table_.transparent(static_cast<float>(lo), static_cast<float>(hi));
}

bool TransparencyTest::transparent(const Layout& layout, const NodeKey& key,
                                   const IndexEntry& entry) const {
    int64_t lo = int64_t{entry.valueMin} - error_, hi = int64_t{entry.valueMax} + error_;
    if (pad_ == PadMode::Zero) {
        // Coarse values near the extent's edge average in the padding's zeros.
        const Box f = layout.footprint(key);
        const Dims& dims = layout.dims();
        for (int a = 0; a < 3; ++a)
            if (f.origin[a] + f.size[a] > dims[a]) {
                lo = std::min<int64_t>(lo, 0);
                hi = std::max<int64_t>(hi, 0);
            }
    }
    const auto clamp = [](int64_t v) {
        return static_cast<int32_t>(std::clamp<int64_t>(v, INT32_MIN, INT32_MAX));
    };
    return transparent(clamp(lo), clamp(hi));
}

ScheduleShape cullTransparent(Schedule& schedule, const Store& store,
                              const TransparencyTest& test) {
    const Layout& layout = store.layout();
    ScheduleShape shape;
    const auto hidden = [&](const NodeKey& key) {
        for (std::optional<NodeKey> n = key; n && n->level != kAverageLevel; n = layout.parent(*n))
            if (test.transparent(layout, *n, store.entry(*n))) return true;
        return false;
    };
    for (std::vector<NodeKey>& iteration : schedule.iterations)
        std::erase_if(iteration, [&](const NodeKey& key) {
            if (!hidden(key)) return false;
            ++shape.culled;
            shape.culledBytes += store.entry(key).size;
            return true;
        });
    return shape;
}

double nodeVoxelMm(const Layout& layout, const Spacing& spacing, const NodeKey& key) {
    const int layer = key.level + 1; // kAverageLevel makes layer 0
    const double coarsest = std::max({spacing[0], spacing[1], spacing[2]});
    return std::ldexp(coarsest, layout.maxLayer() - layer);
}

ScheduleShape deferSubPixel(Schedule& schedule, const Layout& layout, const Spacing& spacing,
                            double pixelMm, const Store* store) {
    ScheduleShape shape;
    if (!(pixelMm > 0)) return shape;
    std::vector<NodeKey> last;
    for (std::vector<NodeKey>& iteration : schedule.iterations)
        std::erase_if(iteration, [&](const NodeKey& key) {
            if (key.level == kAverageLevel || !(nodeVoxelMm(layout, spacing, key) < pixelMm))
                return false;
            last.push_back(key);
            return true;
        });
    shape.deferred = static_cast<int64_t>(last.size());
    if (store)
        for (const NodeKey& key : last) shape.deferredBytes += store->entry(key).size;
    if (!last.empty()) schedule.iterations.push_back(std::move(last));
    return shape;
}

ScheduleShape shapeSchedule(Schedule& schedule, const Store& store, const ViewNeeds& needs) {
    ScheduleShape shape =
        deferSubPixel(schedule, store.layout(), store.header().spacing, needs.pixelMm, &store);
    if (needs.cull) {
        const ScheduleShape culled =
            cullTransparent(schedule, store, TransparencyTest(*needs.cull, store.header()));
        shape.culled = culled.culled;
        shape.culledBytes = culled.culledBytes;
        // What is culled is not deferred either: count only what still goes out last.
        if (!schedule.iterations.empty() && shape.deferred > 0) {
            const std::vector<NodeKey>& last = schedule.iterations.back();
            shape.deferred = static_cast<int64_t>(last.size());
            shape.deferredBytes = 0;
            for (const NodeKey& key : last) shape.deferredBytes += store.entry(key).size;
        }
    }
    return shape;
}

} // namespace fovea
