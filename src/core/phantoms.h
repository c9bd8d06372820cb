#pragma once

// Procedural test volumes, computed on the fly in readBox(): memory is bounded by the box, never
// by the volume, so a 1024^3 phantom costs nothing until it is read. readBox() keeps no shared
// state, so several threads may read boxes at once.

#include "volume.h"

#include <memory>
#include <string>
#include <string_view>

namespace fovea {

struct PhantomSpec {
    std::string kind = "marschner-lobb"; // "marschner-lobb" or "shepp-logan"
    Dims dims{64, 64, 64};
    VoxelType type = VoxelType::U8; // an integer type: u8, i16, u16 (or i32)
    Spacing spacing{1.0, 1.0, 1.0};
    // Marschner-Lobb (1994): rho = (1 - sin(pi z / 2) + alpha (1 + rho_r(r))) / (2 (1 + alpha)),
    // rho_r(r) = cos(2 pi f_M cos(pi r / 2)), r = sqrt(x^2 + y^2), on [-1,1]^3.
    double alpha = 0.25;
    double frequency = 6.0; // f_M
    // Shepp-Logan 3D: the 10 ellipsoids of Kak & Slaney (1988, table 3.2). "Modified" takes the
    // higher-contrast intensities of Yu, Ye & Wang (2004) (1, -0.8, -0.2, -0.2, 0.2, 0.2, 0.1,
    // 0.1, 0.2, -0.2); otherwise the original densities (2, -0.98, -0.02, ...).
    bool modifiedContrast = true;
};

// Voxel i of n samples coordinate -1 + 2 i / (n - 1) (both ends included; 0 when n == 1), and
// the value in [0, 1] maps linearly onto the type's full range.
std::unique_ptr<VolumeSource> makePhantom(const PhantomSpec& spec);

// "kind:XxYxZ[:type][:key=value,...]", e.g. "marschner-lobb:64x64x64:u8",
// "shepp-logan:256x256x256:u16", "marschner-lobb:41x41x41:u16:alpha=0.25,fm=6",
// "shepp-logan:128x128x128:u8:contrast=original,spacing=0.5x0.5x1". A single "N" means NxNxN;
// the type defaults to u8. Throws Error naming what is wrong with the text.
PhantomSpec parsePhantomSpec(std::string_view text);

// Whether `text` names a phantom (starts with a known kind and ':'), to tell it from a file name.
bool isPhantomSpec(std::string_view text);

} // namespace fovea
