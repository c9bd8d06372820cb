#pragma once

#include "image.h"
#include "shear_warp.h"

#include <cstdint>
#include <vector>

namespace fovea {

// Rays at a region's own resolution (thesis §3.4.2: each shell "reconstructed at a resolution
// scale 2^(i-1)"): a part held no finer than shift s casts only the rays of its lattice, the
// columns u ≡ phaseU and rows v ≡ phaseV (mod 2^s) of the intermediate image (and its first and
// last column and row, so that every pixel lies between lattice rays), and fills the pixels
// between them bilinearly. The phases put the lattice rays through the middle of the coarse
// voxels (ShearWarp::latticePhases), so that the filled image is not shifted against them. A
// lattice ray is an ordinary ray: at lattice pixels the part's images are exact.
struct RayLattice {
    int shift = 0;
    int phaseU = 0, phaseV = 0;

    bool operator==(const RayLattice&) const = default;
    bool onColumn(int u, int width) const { return on(u, width, phaseU); }
    bool onRow(int v, int height) const { return on(v, height, phaseV); }
    // The lattice columns (rows) around u: a <= u <= b, a == b where u is on the lattice.
    void aroundColumn(int u, int width, int& a, int& b) const { around(u, width, phaseU, a, b); }
    void aroundRow(int v, int height, int& a, int& b) const { around(v, height, phaseV, a, b); }

private:
    bool on(int u, int size, int phase) const {
        return ((u - phase) & ((1 << shift) - 1)) == 0 || u == 0 || u == size - 1;
    }
    void around(int u, int size, int phase, int& a, int& b) const;
};

// Every lattice ray of a `width` x `height` image: `rays` is reset to that size first.
void setLattice(RayMask& rays, int width, int height, const RayLattice& lattice);
// Keeps only the lattice rays of `rays` (and updates `any`).
void keepLattice(RayMask& rays, const RayLattice& lattice);

// Adds the rays of `rays` to `pixels` (the same size).
void addRays(const RayMask& rays, RayMask& pixels);
// Adds to `pixels` (the same size) every pixel within `reach` along u and along v of a ray of
// `rays`: with reach 2^shift - 1, every pixel a fill takes from them (beyond a reach of 15, the
// rays' bounding window widened by it, a superset).
void addAroundRays(const RayMask& rays, int reach, RayMask& pixels);

// Per intermediate pixel, where the ray through it goes in one part: not through it at all,
// through it but not its inner box, or through the inner box too. A part's front image holds
// different things across that last border (all the part's samples, or those before the inner
// box), so the fill does not interpolate across it.
enum class RayPath : uint8_t { Misses = 0, Around = 1, Through = 2 };

// Rewrites every pixel of `window` (clipped to the image) that is not on the lattice by bilinear
// interpolation of the lattice pixels around it (premultiplied RGBA, so colour and opacity
// interpolate together). It reads lattice rows and columns outside the window where the
// window's pixels lie between them. With `changed` (the lattice rays rewritten since the last
// fill) only the pixels with one of those around them (and maybe a few more): the others would
// come out as they are. Every pixel it rewrites that refillAcrossPaths would must be refilled
// after it.
void fillBetweenLattice(Image& image, const RayLattice& lattice, const PixelWindow& window,
                        const RayMask* changed = nullptr);
// The pixels (v · width + u, in increasing order) off the lattice where a lattice pixel around
// them has a ray that goes another way (paths: per pixel, RayPath): along the silhouettes of a
// part's boxes.
std::vector<int32_t> pixelsAcrossPaths(const RayLattice& lattice, int width, int height,
                                       const std::vector<uint8_t>& paths);
// How each of `pixels` (pixelsAcrossPaths) is refilled: from the lattice pixels around it whose
// rays go its way (all four where none does), and transparent where its ray misses the part.
// Made once per lattice: the weights depend on the paths only.
struct AcrossPixel {
    int32_t at;      // v · width + u
    int32_t from[4]; // lattice pixels; from[0] < 0: its ray misses the part
    float weight[4];
};
std::vector<AcrossPixel> acrossWeights(const RayLattice& lattice, int width, int height,
                                       const std::vector<uint8_t>& paths,
                                       const std::vector<int32_t>& pixels);
// After fillBetweenLattice: each of `pixels` inside `window` again, by its weights.
void refillAcrossPaths(Image& image, const PixelWindow& window,
                       const std::vector<AcrossPixel>& pixels);

} // namespace fovea
