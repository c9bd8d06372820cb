#pragma once

#include "layout.h"
#include "schedule.h"
#include "store.h"
#include "transfer_function.h"

#include <cstdint>
#include <optional>

namespace fovea {

// Model no more than a scene needs: which of a schedule's nodes a viewer cannot see.
//
// Transparency. A renderer classifies each sample after interpolating it (trilinear, or the
// shear-warp's bilinear in a slice), through a ClassifyTable over the volume's stored range.
// Every sample whose stencil lies inside a node's footprint is a convex combination of the
// footprint's voxels, so it lies in the node's [min, max]; so do the coarser values a viewer
// holds there when the node is left out (averages of the same voxels). When every bin of
// [min, max] has zero opacity the node adds nothing: left out, only samples whose stencil
// straddles the footprint's border may differ. This holds in every mode: a zero entry is
// (0, 0, 0, 0), nothing under over-compositing (ea, xray) and nothing under a maximum (mip).
class TransparencyTest {
public:
    // For a store's volume as a viewer classifies it (the header's value range, scale, offset);
    // throws Error on a transfer function ClassifyTable refuses.
    TransparencyTest(const TransferFunction& tf, const StoreHeader& header);
    // The same from the parts a viewer knows (VolumeMeta): value range, scale and offset, how
    // the store pads, and a bound on |stored - original| (a lossy store's error).
    TransparencyTest(const TransferFunction& tf, const VolumeInfo& info, int32_t valueMin,
                     int32_t valueMax, PadMode pad, int32_t errorBound);

    // Every stored value in [lo, hi] has zero opacity. Decided on opacity before the step
    // correction: α' = 1 - (1 - α)^(step / reference) is zero exactly when α is, for every step
    // a renderer takes (a correction that rounds a tiny α to zero only makes the test keep more).
    bool transparent(int32_t lo, int32_t hi) const;
    // The node's footprint range, widened to what its coarser stand-ins can hold: the lossy
    // store's error bound, and 0 where zero padding inside the footprint is averaged in.
    bool transparent(const Layout& layout, const NodeKey& key, const IndexEntry& entry) const;

private:
    ClassifyTable table_;
    PadMode pad_;
    int32_t error_;
};

// What shaping did to a schedule.
struct ScheduleShape {
    int64_t culled = 0, culledBytes = 0;     // nodes left out (and their codes' bytes)
    int64_t deferred = 0, deferredBytes = 0; // nodes moved to the last iteration
};

// Leaves out every detail node that is transparent or has a transparent ancestor (its range
// lies inside the ancestor's, so it is transparent too; the closure makes sure of it). Average
// blocks always stay: they are the coarse image and every region's last stand-in. Iterations
// keep their places, even when one is left empty.
ScheduleShape cullTransparent(Schedule& schedule, const Store& store, const TransparencyTest& test);

// The side in mm of the voxels a node makes (layer level + 1; an average block makes layer 0),
// along the volume's coarsest axis.
double nodeVoxelMm(const Layout& layout, const Spacing& spacing, const NodeKey& key);

// Moves every node whose voxels are finer than one pixel (nodeVoxelMm < pixelMm) to one new
// last iteration, keeping their order (parents before children). pixelMm <= 0: nothing moves.
// A viewer zoomed in states a smaller pixel and gets them in their place again.
ScheduleShape deferSubPixel(Schedule& schedule, const Layout& layout, const Spacing& spacing,
                            double pixelMm, const Store* store = nullptr);

// What a viewer asks the server to leave out or put off for one fovea.
struct ViewNeeds {
    std::optional<TransferFunction> cull; // none: send every node
    double pixelMm = 0;                   // 0: not given, nothing deferred
};

// The server's one call after makeSchedule: deferral, then culling. A viewer that mirrors the
// schedule to know each node's iteration calls deferSubPixel alike (culling needs the index).
ScheduleShape shapeSchedule(Schedule& schedule, const Store& store, const ViewNeeds& needs);

} // namespace fovea
