#pragma once

#include "image.h"
#include "shear_warp.h"

namespace fovea {

// Rays at a region's own resolution (thesis §3.4.2: each shell "reconstructed at a resolution
// scale 2^(i-1)"): a part held no finer than shift s casts only the rays of its lattice, every
// 2^s-th column and row of the intermediate image (and its last column and row, so that every
// pixel lies between two lattice rays), and fills the pixels between them bilinearly. A lattice
// ray is an ordinary ray, so at lattice pixels the image is exact; a coarse voxel is 2^s pixels
// wide, so every one is met by rays along each row and column.

// Whether column (or row) u of an image `size` pixels wide is on the lattice of shift s.
inline bool onLattice(int u, int size, int shift) {
    return (u & ((1 << shift) - 1)) == 0 || u == size - 1;
}

// Every lattice ray of the mask's image: `rays` is reset to its size first.
void setLattice(RayMask& rays, int width, int height, int shift);
// Keeps only the lattice rays of `rays` (and updates `any`).
void keepLattice(RayMask& rays, int shift);
// Rewrites every pixel of `window` (clipped to the image) that is not on the lattice by
// bilinear interpolation of the lattice pixels around it (premultiplied RGBA, so colour and
// opacity interpolate together). It reads lattice rows and columns outside the window where the
// window's pixels lie between them.
void fillBetweenLattice(Image& image, int shift, const PixelWindow& window);

} // namespace fovea
