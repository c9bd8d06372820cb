#pragma once

#include "image.h"
#include "layered_volume.h"
#include "parallel.h"
#include "transfer_function.h"
#include "view.h"

#include <cstdint>
#include <limits>
#include <memory>
#include <utility>
#include <vector>

namespace fovea {

struct RenderOptions {
    // A ray stops once its transmittance falls below this (1/512 cannot move an 8-bit pixel);
    // 0 composites every sample.
    double terminationTransmittance = 1.0 / 512;
    bool skipEmpty = true; // skip cells whose value range classifies to zero opacity
    int threads = 1;
    // Progressive rendering only: each part casts rays at the resolution it is held at (one per
    // 2^s intermediate pixels along each axis where its finest layer is L - s) and fills the
    // pixels between bilinearly (ray_lattice.h); false: one ray per pixel everywhere, the image
    // of the held volume at full resolution.
    bool coarseRays = false;
};

// What a render did, to check that work follows the data that changed.
struct RenderStats {
    int64_t rays = 0;    // intermediate-image rays that met the region rendered
    int64_t steps = 0;   // compositing steps (a closed-form run counts once)
    int64_t samples = 0; // full-resolution slice samples those steps stand for
    void add(const RenderStats& o) {
        rays += o.rays;
        steps += o.steps;
        samples += o.samples;
    }
};

// A set of rays of the intermediate image, one bit per pixel: the rays a partial re-render
// redoes. Rows are padded with a word so that 64 bits from any position can be read.
struct RayMask {
    int width = 0, height = 0;
    int64_t words = 0; // per row
    std::vector<uint64_t> bits;
    bool any = false;
    // Empty, `width` x `height` (keeps the allocation).
    void reset(int w, int h);
    // Rays [u0, u1) x [v0, v1), clipped to the image, of the rows of `share`; whether it added
    // any. Sets `any` too unless the share is one of several (they would race on it: the
    // caller sets it from what they return).
    bool add(int64_t u0, int64_t u1, int64_t v0, int64_t v1, const RowShare& share = {});
    const uint64_t* row(int v) const { return bits.data() + static_cast<size_t>(v) * words; }
    // The bounding window of the rays set (empty where none is).
    PixelWindow window() const;
};

// What a progressive renderer gives a render of one part and keeps from it.
struct PartRender {
    // Only these rays are composited (and their pixels rewritten); null: all.
    const RayMask* rays = nullptr;
    // Per intermediate pixel, the transmittance of the parts composited in front of this one
    // (null: 1). With early termination a ray stops once what it and they let through is below
    // the threshold, and is not cast at all where they already are that opaque.
    const std::vector<float>* transmit = nullptr;
    // Set for the rays redone whose render `transmit` cut short, cleared for the other rays
    // redone: where the parts in front change, those must be redone.
    RayMask* cut = nullptr;
    // Per intermediate pixel, written for the rays redone: the traversal step (slices from the
    // front) of the last sample a ray composited before it stopped, kStopsNever where it never
    // stopped, -1 where it was not cast. A change to what it reads after that step cannot move
    // its pixels (markReads).
    std::vector<int32_t>* stops = nullptr;
    // With rays: they lie only in rows rowPhase + m·rowStep and the first and last rows (a
    // coarse part's lattice, ray_lattice.h), so only those rows are visited.
    int rowStep = 1, rowPhase = 0;
};
inline constexpr int32_t kStopsNever = std::numeric_limits<int32_t>::max();

// Shear-warp factorization (thesis §3.4.3, Lacroute & Levoy 1994) of one view of one layered
// volume: slices perpendicular to the principal axis (the one the ray moves along fastest, in
// voxels) are sheared into an intermediate image with one ray per intermediate pixel; ray
// (u, v) samples slice k at (u + offU + si·k, v + offV + sj·k), bilinear within the slice, and
// composites front to back; one 2D warp maps the intermediate image into the view's image.
// Every region is read at the layer it is held at: inside one coarse voxel the samples are equal
// and a run of n of them composites in one closed-form step. Samples are assigned to boxes by
// position, so a ray's samples can be split into disjoint parts (front / inner / back) whose
// images compose (over) exactly to the one-pass image. With TransferFunction::shading a sample
// is lit with its nearest voxel's normal (a run with its coarse voxel's; Tile::normals).
class ShearWarp {
public:
    ShearWarp(const LayeredVolume& volume, const TransferFunction& tf, const View& view,
              const RenderOptions& options = {});
    ~ShearWarp();

    int intermediateWidth() const { return width_; }
    int intermediateHeight() const { return height_; }
    int principalAxis() const { return axis_[2]; }
    RenderMode mode() const { return tableRef_->mode(); }
    // For tests: the brick masks (see visible_), and whether they were updated from the last
    // frame's for the bricks a progressive update changed rather than built over every brick.
    const std::vector<uint64_t>& visibleMasks() const { return visible_; }
    const std::vector<int64_t>& visibleRowsLo() const { return visibleLo_; }
    const std::vector<int64_t>& visibleRowsHi() const { return visibleHi_; }
    bool masksUpdated() const { return masksUpdated_; }
    // For tests: the warp's affine map, image pixel (x, y)'s centre at intermediate
    // (u0 + ux·x + uy·y, v0 + vx·x + vy·y) (each evaluated in that order).
    struct WarpMap {
        double u0, ux, uy, v0, vx, vy;
    };
    WarpMap warpMap() const { return {wu0_, wux_, wuy_, wv0_, wvx_, wvy_}; }

    // Sample boxes: the samples of a part are given by their integer slice coordinates (a
    // sample at (i, j) of slice k reads i, i + 1 and j, j + 1 of that slice). Of the samples of
    // full-resolution voxel box `voxels`: with `straddling` false those that read only its
    // voxels, with it true every one that reads any of them (along k, which samples never
    // straddle, the box's slices either way). An empty box takes no samples.
    Box samplesOf(const Box& voxels, bool straddling) const;
    // The voxels the samples of sample box `samples` read.
    Box voxelsRead(const Box& samples) const;
    // Voxels that no sample of `outer` outside `inner` reads (sample boxes, inner inside outer):
    // what a part between them cannot read of the inner box.
    Box voxelsUnread(const Box& inner, const Box& outer) const;
    // The phases of a lattice of rays 2^shift apart whose rays pass through the middle of the
    // coarse voxels of that shift (in the middle slice of sample box `samples`), so that
    // interpolating between them does not shift the image against the voxels.
    std::pair<int, int> latticePhases(int shift, const Box& samples) const;

    // Composites, for every ray, its samples inside `outer` and outside `inner` (sample boxes,
    // above; inner may be null): those before the ray meets `inner` into `front`, those
    // after it into `back` (all into `front` for rays that miss it). Images are resized (and
    // cleared) to the intermediate size if needed and rewritten where the outer box projects;
    // elsewhere they are left as they are, so a caller keeps one pair of images per box.
    // With part.rays, only those rays are composited; the others keep their pixels. Rays are
    // independent, so this equals the full render wherever the rays whose samples read changed
    // voxels (markReads) are among them.
    RenderStats renderShell(const Box& outer, const Box* inner, Image& front, Image& back,
                            const PartRender& part = {}) const;
    // Adds to `rays` every ray a sample of which may read a voxel of `box` (full-resolution
    // voxels): a sample at (i, j) in its slice reads i, i + 1 and j, j + 1. With `stops`
    // (PartRender::stops of the part's last render) only the rays that had not stopped before
    // the box's first slice: the others would stop where they did, with the same pixels.
    // Only rows of `share`; returns whether it marked a ray, and sets rays.any as RayMask::add.
    bool markReads(const Box& box, RayMask& rays, const std::vector<int32_t>* stops = nullptr,
                   const RowShare& share = {}) const;
    // markReads for each of `boxes`, the same rays, each tested once.
    bool markReads(const std::vector<Box>& boxes, RayMask& rays,
                   const std::vector<int32_t>* stops = nullptr, const RowShare& share = {}) const;
    // The bounding window of the rays with a sample in sample box `samples` (empty for none).
    PixelWindow raysMeeting(const Box& samples) const;
    // Adds to `rays` every ray with a sample in sample box `samples` (slice by slice, so the
    // box's sheared outline, not its bounding rectangle).
    void markSamplesIn(const Box& samples, RayMask& rays) const;
    // The whole volume into one intermediate image.
    RenderStats renderAll(Image& intermediate) const;
    // Bilinear 2D warp of an intermediate image into the view's image.
    // With `changed`, `out` holds this view's warp of the same intermediate image but for the
    // window `changed` (intermediate pixels), and only the pixels that read it are redone.
    void warp(const Image& intermediate, Image& out, const PixelWindow* changed = nullptr) const;

private:
    static constexpr int kBandRows = 8;
    // Bands firstBand, firstBand + bandStep, ... of kBandRows of the rows rowFirst + m·rowStep
    // before rowEnd.
    template <bool kShade, bool kPerRay>
    // `cleared`: the images were made (all zero) by this render, so rays need not clear them.
    void renderRows(int firstBand, int bandStep, int rowStep, int rowFirst, int rowEnd,
                    const Box& outer, const Box* inner, Image& front, Image& back,
                    const PartRender& part, bool cleared, RenderStats& stats) const;
    // Rows [y0, y1) of warp(); `columns`: per image column x, wu0 + wux·x, then per x,
    // wv0 + wvx·x (what every row shares).
    void warpRows(const Image& intermediate, Image& out, int y0, int y1, const PixelWindow* changed,
                  const double* columns) const;
    // The rays [u0, u1) x [v0, v1) (not clipped) that may read a voxel of `box`, and the box's
    // first slice in traversal order (markReads); false where the box misses the domain.
    struct ReadRect {
        int64_t u0 = 0, u1 = 0, v0 = 0, v1 = 0, first = 0;
    };
    bool readsOf(const Box& box, ReadRect& rect) const;

    const LayeredVolume& volume_;
    std::shared_ptr<const ClassifyTable> tableRef_; // shared between frames alike
    View view_;
    RenderOptions options_;
    int axis_[3] = {0, 1, 2}; // object axes of i, j, k; k is the principal axis
    int64_t n_[3] = {0, 0, 0};
    double si_ = 0, sj_ = 0;
    bool forward_ = true; // front to back is increasing k
    double offU_ = 0, offV_ = 0;
    int width_ = 0, height_ = 0;
    // Warp: intermediate coordinates of the centre of image pixel (px, py).
    double wu0_ = 0, wux_ = 0, wuy_ = 0, wv0_ = 0, wvx_ = 0, wvy_ = 0;
    // Per cell, its tile as the renderer reads it, in (i, j, k).
    struct CellRef {
        const float* vals = nullptr; // null: the cell holds nothing
        const uint16_t* normals = nullptr;
        int64_t off = 0, si = 0, sj = 0, sk = 0;
        int s = 0;
        // A full-resolution tile of the cell's side: its strides are every such tile's, so the
        // fast path needs only vals + off.
        bool full = false;
        int64_t index(int64_t i, int64_t j, int64_t k) const {
            return (i >> s) * si + (j >> s) * sj + (k >> s) * sk + off;
        }
        float at(int64_t i, int64_t j, int64_t k) const { return vals[index(i, j, k)]; }
    };
    std::vector<CellRef> cells_; // the extent's cells, i fastest
    int64_t cellsI_ = 0, cellsJ_ = 0;
    // Per brick row (brick k, brick j), one bit per i (offset by kMaskPad): set where the brick
    // holds something visible (see LayeredVolume::brickBins), so a row of rays finds the samples
    // worth taking in a slice with a few word operations.
    static constexpr int64_t kMaskPad = 64;
    std::vector<uint64_t> visible_;
    int64_t maskWords_ = 0, brickRowsJ_ = 0;
    std::vector<int64_t> visibleLo_, visibleHi_;
    uint64_t contentStamp_ = 0; // the volume's when the masks were made (they go to a cache)
    bool masksUpdated_ = false;
    // Gradient shading: per normal code, the factor on the colour and the specular term.
    bool shade_ = false;
    std::shared_ptr<const std::vector<float>> shadeTableRef_; // shared between frames of a view
    const float* shadeTable_ = nullptr; // per code: colour factor, specular term
    // Per slice k: integer part and fraction of where ray (0, 0) crosses it, along i and j.
    std::vector<int64_t> floorI_, floorJ_;
    std::vector<float> fracI_, fracJ_;
};

// One-shot render of everything the layered volume holds.
Image renderShearWarp(const LayeredVolume& volume, const TransferFunction& tf, const View& view,
                      const RenderOptions& options = {});

} // namespace fovea
