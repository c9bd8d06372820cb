#pragma once

#include "image.h"

#include <cstdint>
#include <string>
#include <vector>

namespace fovea {

// 8-bit RGB, row by row from the top left: width·height·3 bytes.
struct Rgb8Image {
    int width = 0, height = 0;
    std::vector<uint8_t> rgb;
};

// Writes toRgb8(image, background) as an 8-bit RGB PNG. The file appears whole or not at all
// (written to path + ".partial", then renamed); throws Error naming the path on failure.
void writePng(const std::string& path, const Image& image, Rgba background = {0, 0, 0, 1});
void writePngRgb8(const std::string& path, const Rgb8Image& image);

// Reads any 8- or 16-bit (or lower-depth grey or palette) PNG as 8-bit RGB, alpha composited
// over black. Throws Error naming the path and the problem on a missing, truncated, corrupt or
// non-PNG file, and on images beyond 2^26 pixels (a guard against decompression bombs).
Rgb8Image readPng(const std::string& path);

} // namespace fovea
