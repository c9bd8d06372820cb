#include "schedule.h"

#include "foveal_priority.h"

#include <algorithm>
#include <vector>

namespace fovea {

std::string_view schemeName(Scheme scheme) {
    switch (scheme) {
    case Scheme::RegionBased:
        return "region-based";
    case Scheme::CoarseToFine:
        return "coarse-to-fine";
    case Scheme::FovealPriority:
        return "foveal-priority";
    case Scheme::FoveaFirst:
        return "fovea-first";
    }
    return "unknown";
}

std::optional<Scheme> schemeFromName(std::string_view name) {
    if (name == "region-based") return Scheme::RegionBased;
    if (name == "coarse-to-fine") return Scheme::CoarseToFine;
    if (name == "foveal-priority") return Scheme::FovealPriority;
    if (name == "fovea-first") return Scheme::FoveaFirst;
    return std::nullopt;
}

std::string schemeChoices() {
    std::string out;
    for (size_t i = 0; i < std::size(kSchemes); ++i) {
        if (i) out += i + 1 == std::size(kSchemes) ? " or " : ", ";
        out += schemeName(kSchemes[i]);
    }
    return out;
}

Scheme nextScheme(Scheme scheme) {
    const auto* it = std::find(std::begin(kSchemes), std::end(kSchemes), scheme);
    return it == std::end(kSchemes) || it + 1 == std::end(kSchemes) ? kSchemes[0] : *(it + 1);
}

namespace {

// Schedules nodes once each, parents before children, in index order within an iteration.
class Scheduler {
public:
    Scheduler(const Layout& layout, const ScheduleOptions& options)
        : layout_(layout), options_(options),
          scheduled_(static_cast<size_t>(layout.nodeCount()), false) {}

    void add(const NodeKey& key) {
        if (options_.skipPadding && !layout_.touchesVolume(key)) return;
        // Ancestors first; stop at the first one already scheduled (its own are too).
        NodeKey node = key;
        while (!scheduled_[static_cast<size_t>(layout_.indexOf(node))]) {
            scheduled_[static_cast<size_t>(layout_.indexOf(node))] = true;
            current_.push_back(layout_.indexOf(node));
            const auto parent = layout_.parent(node);
            if (!parent) break;
            node = *parent;
        }
    }

    void addRange(const BlockRange& range) {
        for (int64_t z = range.begin[2]; z <= range.end[2]; ++z)
            for (int64_t y = range.begin[1]; y <= range.end[1]; ++y)
                for (int64_t x = range.begin[0]; x <= range.end[0]; ++x)
                    add(NodeKey{range.level, static_cast<int32_t>(x), static_cast<int32_t>(y),
                                static_cast<int32_t>(z)});
    }

    void addAllAverageBlocks() {
        const Dims& grid = layout_.rootGrid();
        addRange(BlockRange{kAverageLevel, {0, 0, 0}, {grid[0] - 1, grid[1] - 1, grid[2] - 1}});
    }

    // Index order is level order, so sorting puts every parent before its children.
    std::vector<NodeKey> takeIteration() {
        std::sort(current_.begin(), current_.end());
        std::vector<NodeKey> keys;
        keys.reserve(current_.size());
        for (int64_t i : current_) keys.push_back(layout_.keyOf(i));
        current_.clear();
        return keys;
    }

private:
    const Layout& layout_;
    const ScheduleOptions& options_;
    std::vector<bool> scheduled_;
    std::vector<int64_t> current_;
};

} // namespace

Schedule makeSchedule(const Layout& layout, const FoveaRequest& request, Scheme scheme,
                      const ScheduleOptions& options) {
    if (ordersByGain(scheme)) {
        const std::vector<NodeKey> wf = foveatedNodeSet(layout, request, options);
        return fovealPrioritySchedule(layout, request, Spacing{1, 1, 1}, wf,
                                      priorNodeGains(layout, wf), scheme, options);
    }
    const std::vector<Roi> rois = roisPerLayer(layout, request);
    const int levels = layout.maxLayer();
    Scheduler scheduler(layout, options);
    Schedule schedule;
    schedule.scheme = scheme;
    if (levels == 0) {
        scheduler.addAllAverageBlocks();
        schedule.iterations.push_back(scheduler.takeIteration());
        return schedule;
    }
    for (int i = 1; i <= levels; ++i) {
        // Region-based iteration i serves ROI_{L-i+1}; coarse-to-fine iteration i serves ROI_i.
        const int layer = scheme == Scheme::RegionBased ? levels - i + 1 : i;
        if (scheme == Scheme::CoarseToFine && i == 1) scheduler.addAllAverageBlocks();
        scheduler.addRange(blocksCovering(layout, layer, rois[static_cast<size_t>(layer)]));
        if (scheme == Scheme::RegionBased && i == levels) {
            // ROI_0's average blocks, then whatever average blocks are left.
            scheduler.addRange(blocksCovering(layout, 0, rois[0]));
            scheduler.addAllAverageBlocks();
        }
        schedule.iterations.push_back(scheduler.takeIteration());
    }
    return schedule;
}

std::vector<NodeKey> foveatedNodeSet(const Layout& layout, const FoveaRequest& request,
                                     const ScheduleOptions& options) {
    // Built straight from the definition, not from a schedule, so that tests can hold the
    // schedules against it.
    const std::vector<Roi> rois = roisPerLayer(layout, request);
    std::vector<bool> member(static_cast<size_t>(layout.nodeCount()), false);
    auto include = [&](NodeKey key) {
        if (options.skipPadding && !layout.touchesVolume(key)) return;
        for (;;) {
            member[static_cast<size_t>(layout.indexOf(key))] = true;
            const auto parent = layout.parent(key);
            if (!parent) return;
            key = *parent;
        }
    };
    for (int layer = 0; layer <= layout.maxLayer(); ++layer) {
        const BlockRange r = blocksCovering(layout, layer, rois[static_cast<size_t>(layer)]);
        for (int64_t z = r.begin[2]; z <= r.end[2]; ++z)
            for (int64_t y = r.begin[1]; y <= r.end[1]; ++y)
                for (int64_t x = r.begin[0]; x <= r.end[0]; ++x)
                    include(NodeKey{r.level, static_cast<int32_t>(x), static_cast<int32_t>(y),
                                    static_cast<int32_t>(z)});
    }
    for (int64_t i = 0; i < layout.nodesInLevel(kAverageLevel); ++i) include(layout.keyOf(i));
    std::vector<NodeKey> nodes;
    for (int64_t i = 0; i < layout.nodeCount(); ++i)
        if (member[static_cast<size_t>(i)]) nodes.push_back(layout.keyOf(i));
    return nodes;
}

} // namespace fovea
