#include "store_summary.h"

namespace fovea {

StoreSummary summarizeStore(const Store& store) {
    const Layout& layout = store.layout();
    StoreSummary summary;
    for (int level = kAverageLevel; level < layout.maxLayer(); ++level)
        summary.levels.push_back(LevelSummary{level});
    for (int64_t i = 0; i < layout.nodeCount(); ++i) {
        const NodeKey key = layout.keyOf(i);
        const IndexEntry& e = store.entry(i);
        LevelSummary& s = summary.levels[static_cast<size_t>(key.level + 1)];
        ++s.nodes;
        s.blocks += layout.blocksIn(key);
        s.allZeroNodes += e.has(NodeFlag::AllZero);
        s.outsideNodes += e.has(NodeFlag::Outside);
        s.bytes += e.size;
        summary.codeBytes += e.size;
    }
    summary.originalBytes = static_cast<uint64_t>(voxelCount(layout.dims())) *
                            static_cast<uint64_t>(voxelTypeBytes(store.header().sourceType));
    summary.compressionRatio =
        static_cast<double>(summary.originalBytes) / static_cast<double>(store.fileSize());
    return summary;
}

std::vector<IterationSummary> summarizeSchedule(const Store& store, const Schedule& schedule) {
    const Layout& layout = store.layout();
    std::vector<IterationSummary> out;
    IterationSummary running;
    for (const auto& iteration : schedule.iterations) {
        IterationSummary s;
        for (const NodeKey& key : iteration) {
            ++s.nodes;
            s.blocks += layout.blocksIn(key);
            s.bytes += store.entry(key).size;
        }
        running.cumulativeBlocks += s.blocks;
        running.cumulativeBytes += s.bytes;
        s.cumulativeBlocks = running.cumulativeBlocks;
        s.cumulativeBytes = running.cumulativeBytes;
        out.push_back(s);
    }
    return out;
}

} // namespace fovea
