#pragma once

#include "foveation.h"
#include "image.h"
#include "layered_volume.h"
#include "ray_lattice.h"
#include "shear_warp.h"
#include "transfer_function.h"
#include "view.h"

#include <memory>
#include <vector>

namespace fovea {

// The nested regions of a fovea request, S_0 ⊇ S_1 ⊇ ... ⊇ S_L, in full-resolution voxels of
// the original extent: S_i is the footprint of the nodes that hold ROI_i (S_0 the whole extent).
// Shell i is S_i minus S_{i+1}; S_L is the fovea at full resolution.
std::vector<Box> shellBoxes(const Layout& layout, const FoveaRequest& request);

// Progressive rendering (thesis §3.4.2) for any arrival order of nodes: each shell keeps a front
// and a back image (its samples before and after the ray meets the next box inward), S_L keeps
// one inner image, and the view is F_0 over ... over F_{L-1} over I over B_{L-1} over ... B_0.
// An update re-renders only the parts whose held data (within a cell of their border) changed
// since the last one, and in them only the rays that can read a changed voxel, so its cost
// follows the nodes that arrived, not the volume. Because samples are split by position, the
// composed image equals a one-pass render of the same held volume. With early termination the
// parts are rendered from the outside in and a ray stops on what the parts in front of it let
// through (docs/rendering.md, "Occlusion"); the image then moves by at most the threshold.
class ProgressiveRenderer {
public:
    ProgressiveRenderer(const TransferFunction& tf, const View& view,
                        const RenderOptions& options = {});

    // New shells; every part is re-rendered at the next update.
    void setFovea(const Layout& layout, const FoveaRequest& request);
    void setView(const View& view);
    void setTransferFunction(const TransferFunction& tf);

    struct UpdateStats {
        int partsRendered = 0; // front / back / inner images redone
        int partsTotal = 0;
        std::vector<uint8_t> shellRedone; // per shell 0 .. L (L: the inner region S_L)
        RenderStats render;
    };
    // Re-renders what changed in `volume` (the same volume object every time) and returns the
    // composed image.
    const Image& update(const LayeredVolume& volume);
    const UpdateStats& lastUpdate() const { return stats_; }
    const Image& image() const { return image_; }
    const std::vector<Box>& shells() const { return shells_; }

private:
    TransferFunction tf_;
    View view_;
    RenderOptions options_;
    std::vector<Box> shells_;
    std::vector<Box> samples_; // per part i, the sample box M_i (see update)
    // Per shell i < L: front and back; for L: inner in front_[L].
    std::vector<Image> front_, back_;
    std::vector<uint64_t> seen_; // cell generations at the last update
    std::vector<Box> changed_;   // boxes of cells whose generation changed, this update
    std::vector<RayMask> masks_; // per part, the rays this update redoes
    // Per part, the lattice of its rays (RenderOptions::coarseRays), and what its fill needs.
    std::vector<RayLattice> lattices_;
    struct Fill {
        bool made = false;          // the paths below are this view's and shells'
        std::vector<uint8_t> paths; // per intermediate pixel, where its ray goes (RayPath)
        PixelWindow reach;          // the pixels its rays can meet
        RayLattice acrossFor{-1, 0, 0};
        std::vector<AcrossPixel> across; // pixelsAcrossPaths' pixels and weights for it
    };
    std::vector<Fill> fills_;
    RayMask pathOuter_, pathInner_;
    RayMask changedPixels_; // the intermediate pixels a partial update recomposes
    // A coarse part's pixels at its rays before a partial render, and which rays changed.
    std::vector<Rgba> kept_;
    RayMask frontRaysChanged_, backRaysChanged_;
    // Makes fills_[p]'s paths and reach (when a coarse part first fills).
    void markPaths(const ShearWarp& sw, size_t p);
    // Occlusion (with early termination): per pixel, what the front images of the parts outside
    // the one being rendered let through; per part, the rays that cut short and (where they
    // are) what was let through when each ray was last cast.
    std::vector<float> transmit_;
    std::vector<RayMask> cut_;
    std::vector<std::vector<float>> used_;
    std::vector<std::vector<int32_t>> stops_; // per part, PartRender::stops of its rays
    const LayeredVolume* volume_ = nullptr;
    bool all_ = true; // everything must be redone
    Image composed_, image_;
    UpdateStats stats_;
};

} // namespace fovea
