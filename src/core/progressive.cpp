#include "progressive.h"

#include <algorithm>
#include <cassert>

namespace fovea {

std::vector<Box> shellBoxes(const Layout& layout, const FoveaRequest& request) {
    const int L = layout.maxLayer();
    const std::vector<Roi> rois = roisPerLayer(layout, request);
    const Dims& dims = layout.dims();
    std::vector<Box> boxes(static_cast<size_t>(L + 1));
    boxes[0] = Box{{0, 0, 0}, dims};
    for (int i = 1; i <= L; ++i) {
        const BlockRange r = blocksCovering(layout, i, rois[static_cast<size_t>(i)]);
        const int64_t fp = layout.footprint({r.level, 0, 0, 0}).size[0];
        const Box& outer = boxes[static_cast<size_t>(i - 1)];
        Box b;
        for (int a = 0; a < 3; ++a) {
            // Inside the extent and inside the next box outward, so the regions nest.
            const int64_t lo = std::max(r.begin[a] * fp, outer.origin[a]);
            const int64_t hi = std::min((r.end[a] + 1) * fp, outer.origin[a] + outer.size[a]);
            b.origin[a] = lo;
            b.size[a] = std::max<int64_t>(0, hi - lo);
        }
        boxes[static_cast<size_t>(i)] = b;
    }
    return boxes;
}

ProgressiveRenderer::ProgressiveRenderer(const TransferFunction& tf, const View& view,
                                         const RenderOptions& options)
    : tf_(tf), view_(view), options_(options) {}

void ProgressiveRenderer::setFovea(const Layout& layout, const FoveaRequest& request) {
    shells_ = shellBoxes(layout, request);
    all_ = true;
}

void ProgressiveRenderer::setView(const View& view) {
    view_ = view;
    all_ = true;
}

void ProgressiveRenderer::setTransferFunction(const TransferFunction& tf) {
    tf_ = tf;
    all_ = true;
}

namespace {

bool intersects(const Box& a, const Box& b) {
    for (int i = 0; i < 3; ++i)
        if (a.origin[i] >= b.origin[i] + b.size[i] || b.origin[i] >= a.origin[i] + a.size[i])
            return false;
    return true;
}

Box intersection(const Box& a, const Box& b) {
    Box r;
    for (int i = 0; i < 3; ++i) {
        r.origin[i] = std::max(a.origin[i], b.origin[i]);
        const int64_t end = std::min(a.origin[i] + a.size[i], b.origin[i] + b.size[i]);
        r.size[i] = std::max<int64_t>(0, end - r.origin[i]);
    }
    return r;
}

// The inner box less its outermost voxel on every side that lies inside the outer box, across
// the slices (samples never read another slice): what the part between them cannot read.
Box unread(const Box& inner, const Box& outer, int principalAxis) {
    Box r = inner;
    for (int i = 0; i < 3; ++i) {
        if (i == principalAxis) continue;
        const int64_t lo = inner.origin[i] > outer.origin[i] ? 1 : 0;
        const int64_t hi =
            inner.origin[i] + inner.size[i] < outer.origin[i] + outer.size[i] ? 1 : 0;
        r.origin[i] += lo;
        r.size[i] = std::max<int64_t>(0, inner.size[i] - lo - hi);
    }
    return r;
}

bool sameBox(const Box& a, const Box& b) {
    return a.origin == b.origin && a.size == b.size;
}

bool inside(const Box& a, const Box& b) {
    if (a.size[0] <= 0 || a.size[1] <= 0 || a.size[2] <= 0) return true;
    for (int i = 0; i < 3; ++i)
        if (a.origin[i] < b.origin[i] || a.origin[i] + a.size[i] > b.origin[i] + b.size[i])
            return false;
    return true;
}

} // namespace

const Image& ProgressiveRenderer::update(const LayeredVolume& volume) {
    assert(!shells_.empty());
    const int L = static_cast<int>(shells_.size()) - 1;
    const size_t parts = static_cast<size_t>(L + 1);
    if (volume_ != &volume || front_.size() != parts) all_ = true;
    volume_ = &volume;

    // Which parts read changed data. A part reads its own samples' voxels (inside its outer
    // box) and, at the border with the next box inward, that box's outermost voxels; so a
    // change touches part i unless it lies outside S_i or deep inside S_{i+1}.
    std::vector<uint8_t> dirty(parts, all_ ? 1 : 0);
    const Dims& g = volume.cellGrid();
    const size_t cells = static_cast<size_t>(voxelCount(g));
    if (seen_.size() != cells) {
        seen_.assign(cells, 0);
        std::fill(dirty.begin(), dirty.end(), 1);
    }
    const ShearWarp sw(volume, tf_, view_, options_);
    const int axis = sw.principalAxis();
    const int64_t cs = volume.cellSide();
    for (int64_t cz = 0; cz < g[2]; ++cz)
        for (int64_t cy = 0; cy < g[1]; ++cy)
            for (int64_t cx = 0; cx < g[0]; ++cx) {
                const size_t c = volume.cellIndex(cx, cy, cz);
                const uint64_t gen = volume.cellGeneration(cx, cy, cz);
                if (gen == seen_[c]) continue;
                seen_[c] = gen;
                const Box changed{{cx * cs, cy * cs, cz * cs}, {cs, cs, cs}};
                for (int i = 0; i <= L; ++i) {
                    const Box& s = shells_[static_cast<size_t>(i)];
                    if (!intersects(changed, s)) continue;
                    if (i < L && inside(intersection(changed, s),
                                        unread(shells_[static_cast<size_t>(i + 1)], s, axis)))
                        continue;
                    dirty[static_cast<size_t>(i)] = 1;
                }
            }

    if (all_) {
        // Keep the images' memory (first touches of fresh pages are slow): clear them instead.
        front_.resize(parts);
        back_.resize(parts);
        for (size_t p = 0; p < parts; ++p)
            for (Image* im : {&front_[p], &back_[p]}) {
                if (im->width() == sw.intermediateWidth() && im->height() == sw.intermediateHeight())
                    im->clear();
                else
                    *im = Image();
            }
    }
    stats_ = {};
    stats_.partsTotal = 2 * L + 1;
    stats_.shellRedone = dirty;
    for (int i = 0; i <= L; ++i) {
        const size_t p = static_cast<size_t>(i);
        if (!dirty[p]) continue;
        const Box* inner = i < L ? &shells_[p + 1] : nullptr;
        if (inner && sameBox(*inner, shells_[p])) {
            // An empty shell (the ROI reached the layer's border): no samples, nothing to cast.
            for (Image* im : {&front_[p], &back_[p]}) {
                if (im->width() != sw.intermediateWidth() || im->height() != sw.intermediateHeight())
                    *im = Image(sw.intermediateWidth(), sw.intermediateHeight());
                else
                    im->clear();
            }
            continue;
        }
        stats_.render.add(sw.renderShell(shells_[p], inner, front_[p], back_[p]));
        stats_.partsRendered += inner ? 2 : 1;
    }
    all_ = false;

    // F_0 over ... over F_{L-1} over I over B_{L-1} ... over B_0, inside out.
    composed_ = front_[static_cast<size_t>(L)];
    const bool mip = sw.mode() == RenderMode::Mip;
    for (int i = L - 1; i >= 0; --i) {
        const size_t p = static_cast<size_t>(i);
        if (mip) {
            composeMax(composed_, front_[p]);
            composeMax(composed_, back_[p]);
        } else {
            composeUnder(composed_, front_[p]);
            composeOver(composed_, back_[p]);
        }
    }
    sw.warp(composed_, image_);
    return image_;
}

} // namespace fovea
