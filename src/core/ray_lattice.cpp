#include "ray_lattice.h"

#include <algorithm>
#include <cassert>

namespace fovea {

namespace {

// The lattice columns (or rows) around u: a <= u <= b, both on the lattice, a == b on it.
void latticeAround(int u, int size, int shift, int& a, int& b) {
    a = u >> shift << shift;
    b = a == u ? u : std::min(a + (1 << shift), size - 1);
}

Rgba lerp(const Rgba& x, const Rgba& y, float t) {
    return {x.r + t * (y.r - x.r), x.g + t * (y.g - x.g), x.b + t * (y.b - x.b),
            x.a + t * (y.a - x.a)};
}

} // namespace

void setLattice(RayMask& rays, int width, int height, int shift) {
    rays.reset(width, height);
    for (int v = 0; v < height; ++v) {
        if (!onLattice(v, height, shift)) continue;
        uint64_t* row = rays.bits.data() + static_cast<size_t>(v) * rays.words;
        for (int u = 0; u < width; u += 1 << shift) row[u >> 6] |= uint64_t{1} << (u & 63);
        row[(width - 1) >> 6] |= uint64_t{1} << ((width - 1) & 63);
        rays.any = true;
    }
}

void keepLattice(RayMask& rays, int shift) {
    if (shift == 0 || rays.width == 0) return;
    // One row's lattice columns, as words.
    std::vector<uint64_t> columns(static_cast<size_t>(rays.words), 0);
    for (int u = 0; u < rays.width; u += 1 << shift) columns[u >> 6] |= uint64_t{1} << (u & 63);
    columns[(rays.width - 1) >> 6] |= uint64_t{1} << ((rays.width - 1) & 63);
    bool any = false;
    for (int v = 0; v < rays.height; ++v) {
        uint64_t* row = rays.bits.data() + static_cast<size_t>(v) * rays.words;
        if (!onLattice(v, rays.height, shift)) {
            std::fill(row, row + rays.words, 0);
            continue;
        }
        for (int64_t q = 0; q < rays.words; ++q) {
            row[q] &= columns[static_cast<size_t>(q)];
            any |= row[q] != 0;
        }
    }
    rays.any = any;
}

void fillBetweenLattice(Image& image, int shift, const PixelWindow& window) {
    if (shift == 0) return;
    const int w = image.width(), h = image.height();
    const int x0 = std::max(window.x0, 0), x1 = std::min(window.x1, w);
    const int y0 = std::max(window.y0, 0), y1 = std::min(window.y1, h);
    if (x0 >= x1 || y0 >= y1) return;
    // Along the lattice rows first (those of the window and the two around it), then each row
    // between two lattice rows from them: together, bilinear interpolation.
    int rowA = 0, rowB = 0, last = 0;
    latticeAround(y0, h, shift, rowA, rowB);
    latticeAround(y1 - 1, h, shift, rowB, last);
    for (int v = rowA; v <= last; v = v == h - 1 ? h : std::min(v + (1 << shift), h - 1)) {
        for (int u = x0; u < x1; ++u) {
            if (onLattice(u, w, shift)) continue;
            int a = 0, b = 0;
            latticeAround(u, w, shift, a, b);
            image.at(u, v) = lerp(image.at(a, v), image.at(b, v),
                                  static_cast<float>(u - a) / static_cast<float>(b - a));
        }
    }
    for (int v = y0; v < y1; ++v) {
        if (onLattice(v, h, shift)) continue;
        int a = 0, b = 0;
        latticeAround(v, h, shift, a, b);
        const float t = static_cast<float>(v - a) / static_cast<float>(b - a);
        for (int u = x0; u < x1; ++u) image.at(u, v) = lerp(image.at(u, a), image.at(u, b), t);
    }
}

} // namespace fovea
