#pragma once

#include "image.h"
#include "transfer_function.h"
#include "view.h"
#include "volume.h"

#include <array>
#include <optional>

namespace fovea {

struct RaycastOptions {
    double stepVoxels = 0.5; // sample step along the ray, in units of the smallest voxel spacing
    // A ray stops once its transmittance falls below this: 1/512 cannot move an 8-bit pixel.
    // 0 composites every sample (the exact reference).
    double terminationTransmittance = 1.0 / 512;
    bool skipEmpty = true; // skip bricks whose value range classifies to zero opacity
    int threads = 1;
    // The stored range the transfer function's normalized units span, instead of the volume's
    // own [min, max]: a lossy reconstruction is rendered over its original's range (as a viewer
    // renders a store, over its header's range), so that a moved extreme voxel rescales nothing.
    std::optional<std::array<double, 2>> valueRange;
};

// The ground truth: an orthographic ray caster over the full-resolution volume (its original
// extent), trilinear samples at a fine step, premultiplied front-to-back compositing, physical
// spacing respected. Every accuracy figure is measured against it. The transfer function's
// normalized units span the volume's own value range [min, max] unless options.valueRange says.
Image raycast(const Volume& volume, const TransferFunction& tf, const View& view,
              const RaycastOptions& options = {});

} // namespace fovea
