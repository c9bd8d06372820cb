#pragma once

// Image quality measures for comparing renderings: foveated against full quality, one renderer
// against another, and checksums for golden-image tests.

#include "image.h"

#include <cstdint>
#include <optional>

namespace fovea {

// Every measure compares R, G, B of both images composited over opaque black (toRgb8's default
// background), in float without 8-bit rounding. Each throws Error when the sizes differ or the
// window is empty after clipping.

// PSNR in dB with peak 1; +infinity when the images are identical within the window.
double psnr(const Image& a, const Image& b, std::optional<PixelWindow> window = {});

// SSIM (Wang et al. 2004) of luminance Y = 0.299 R + 0.587 G + 0.114 B: 11x11 Gaussian window of
// sigma 1.5, K1 = 0.01, K2 = 0.03, dynamic range 1. The mean over the pixels of the window, each
// pixel's Gaussian neighbourhood clipped at the image border and renormalised (pixels outside the
// window still count as neighbours). 1 for identical images.
double ssim(const Image& a, const Image& b, std::optional<PixelWindow> window = {});

// Acuity falls hyperbolically with eccentricity: a pixel whose centre lies d pixels from
// (cx, cy) weighs 1 / (1 + d / radius). radius must be positive.
struct FovealWeighting {
    double cx = 0, cy = 0, radius = 1;
};
// sqrt(sum w * err^2 / sum w / 3), err^2 summed over R, G, B.
double fovealWeightedError(const Image& a, const Image& b, const FovealWeighting& weighting);

// xxh3-64 of toRgb8(image): what golden-image tests pin. The size is not hashed, so pin it too.
uint64_t imageChecksum(const Image& image);

} // namespace fovea
