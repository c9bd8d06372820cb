#pragma once

#include "image.h"
#include "volume.h"

#include <array>

namespace fovea {

// What the viewer asks for: an orthographic view of the volume from a direction, into an image.
// Yaw turns the camera about the volume's y axis, then pitch about the camera's right axis; at
// yaw = pitch = 0 rays run along +z, image x along +x and image y (downwards) along +y.
struct View {
    double yawDegrees = 0;
    double pitchDegrees = 0;
    int width = 512;
    int height = 512;
    double zoom = 1; // 1 fits the volume's largest physical side into the smaller image side
};

// Throws Error when the image size is not in 1 .. 16384 or an angle or the zoom is not finite
// (zoom must be > 0).
void validateView(const View& view);

using Vec3 = std::array<double, 3>;

// An orthographic camera in the object space of one volume: voxel coordinates, voxel centres at
// integers, the sampled domain [0, dims - 1] per axis (the original extent; padding is never
// rendered). Pixel (px, py) has its centre at origin + (px + 0.5)·du + (py + 0.5)·dv on the plane
// through the volume's centre; its ray runs from there along `direction`.
struct Camera {
    Dims dims{0, 0, 0};
    Spacing spacing{1, 1, 1};
    int width = 0, height = 0;
    Vec3 origin{0, 0, 0};    // voxel coordinates of the image's top-left corner (pixel edge)
    Vec3 du{0, 0, 0};        // voxel coordinates per pixel, rightwards
    Vec3 dv{0, 0, 0};        // voxel coordinates per pixel, downwards
    Vec3 direction{0, 0, 1}; // voxel coordinates per mm along the ray (unit length in mm)
    double pixelMm = 1;      // pixel side in mm
    double referenceMm = 1;  // length the transfer function's opacity is given for: min spacing
};

Camera makeCamera(const View& view, const Dims& dims, const Spacing& spacing);

// Where a point (voxel coordinates) lands in the image, in pixels (pixel centres at + 0.5).
std::array<double, 2> projectToImage(const Camera& camera, const Vec3& voxel);

// The pixels a box of voxels covers in the image: the bounding rectangle of its projected
// corners, clipped to the image (empty when it falls outside).
PixelWindow projectBox(const Camera& camera, const Box& box);

} // namespace fovea
