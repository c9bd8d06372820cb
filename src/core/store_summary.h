#pragma once

#include "schedule.h"
#include "store.h"

#include <cstdint>
#include <vector>

namespace fovea {

// What `fovea info` reports: nodes, blocks and code bytes per level.
struct LevelSummary {
    int level = kAverageLevel; // kAverageLevel for the average blocks (layer 0)
    int64_t nodes = 0;
    int64_t blocks = 0; // as the thesis counts: 1 per average block, 7 per detail node
    int64_t allZeroNodes = 0;
    int64_t outsideNodes = 0; // footprint wholly in padding
    uint64_t bytes = 0;
};

struct StoreSummary {
    std::vector<LevelSummary> levels; // average blocks, then detail levels 0 .. L-1
    uint64_t codeBytes = 0;
    uint64_t originalBytes = 0;    // original extent at the source voxel size
    double compressionRatio = 0.0; // originalBytes / store file size
};

StoreSummary summarizeStore(const Store& store);

// What `fovea plan` reports for one iteration of a schedule.
struct IterationSummary {
    int64_t nodes = 0;
    int64_t blocks = 0;
    uint64_t bytes = 0;
    int64_t cumulativeBlocks = 0;
    uint64_t cumulativeBytes = 0;
};

std::vector<IterationSummary> summarizeSchedule(const Store& store, const Schedule& schedule);

} // namespace fovea
