#pragma once

#include "store.h"
#include "volume.h"

namespace fovea {

// Layer `layer` (0 .. L) of a store in voxel units over the original extent at that layer's
// resolution (ceil(dims / 2^(L - layer)) voxels per axis, spacing scaled to match). Decodes only
// the nodes of the coarser levels it needs, root by root. Throws Error on a corrupt node.
Volume reconstructLayer(const Store& store, int layer);

} // namespace fovea
