#pragma once

#include "codec.h"
#include "haar.h"
#include "layout.h"
#include "store_format.h"
#include "volume.h"

#include <array>
#include <cstdint>
#include <functional>
#include <string>

namespace fovea {

struct PrepProgress {
    int64_t rootsDone = 0;
    int64_t rootCount = 0;
    int64_t voxelsDone = 0; // original voxels read so far
    int64_t voxelTotal = 0;
    double seconds = 0.0;
};

struct PrepOptions {
    LayoutParams layout;
    Transform transform = Transform::Lifting;
    CodecId codec = CodecId::Context;
    PadMode pad = PadMode::Zero;
    // Lossy mode: detail coefficients are quantized per level (quantizer.h), with steps chosen
    // per root so that every reconstructed voxel is within maxError of the original (0: lossless).
    int32_t maxError = 0;
    std::function<void(const PrepProgress&)> progress; // called after each root
};

struct PrepReport {
    Layout layout;
    int coefficientBits = 32;
    uint64_t storeBytes = 0;
    int32_t measuredError = 0; // lossy mode: the largest error any voxel has
    int64_t rootsRefined = 0;  // lossy mode: roots whose first steps had to be halved
    int64_t originalVoxels = 0;
    double seconds = 0.0;
};

// Volume -> store, root by root: one root cube (k·2^L voxels per axis) and a slab of source
// voxels are the only buffers proportional to the data, so a volume larger than memory prepares
// with memory bounded by its root size. Throws Error on bad options or unreadable input.
PrepReport prepareStore(VolumeSource& source, const std::string& outPath,
                        const PrepOptions& options);

} // namespace fovea
