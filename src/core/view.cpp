#include "view.h"

#include "error.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace fovea {

void validateView(const View& view) {
    if (view.width < 1 || view.width > 16384 || view.height < 1 || view.height > 16384)
        fail("image {}x{}: each side must be 1 to 16384 pixels", view.width, view.height);
    if (!std::isfinite(view.yawDegrees) || !std::isfinite(view.pitchDegrees))
        fail("view angles must be finite numbers");
    if (!std::isfinite(view.zoom) || view.zoom <= 0 || view.zoom > 1e6)
        fail("zoom {} must be a number above 0 (and at most 1e6)", view.zoom);
}

Camera makeCamera(const View& view, const Dims& dims, const Spacing& spacing) {
    validateView(view);
    const double yaw = view.yawDegrees * std::numbers::pi / 180;
    const double pitch = view.pitchDegrees * std::numbers::pi / 180;
    // Camera basis in physical space (mm): right, down, forward; see View.
    const Vec3 right{std::cos(yaw), 0, -std::sin(yaw)};
    const Vec3 forward0{std::sin(yaw), 0, std::cos(yaw)};
    const Vec3 down0{0, 1, 0};
    Vec3 forward, down;
    for (int a = 0; a < 3; ++a) {
        forward[a] = std::cos(pitch) * forward0[a] + std::sin(pitch) * down0[a];
        down[a] = -std::sin(pitch) * forward0[a] + std::cos(pitch) * down0[a];
    }

    Camera cam;
    cam.dims = dims;
    cam.spacing = spacing;
    cam.width = view.width;
    cam.height = view.height;
    double largest = 0;
    for (int a = 0; a < 3; ++a)
        largest = std::max(largest, static_cast<double>(dims[a]) * spacing[a]);
    cam.pixelMm = largest / (view.zoom * std::min(view.width, view.height));
    cam.referenceMm = std::min({spacing[0], spacing[1], spacing[2]});
    for (int a = 0; a < 3; ++a) {
        const double centre = (static_cast<double>(dims[a]) - 1) / 2;
        cam.du[a] = right[a] * cam.pixelMm / spacing[a];
        cam.dv[a] = down[a] * cam.pixelMm / spacing[a];
        cam.direction[a] = forward[a] / spacing[a];
        cam.origin[a] = centre - cam.du[a] * view.width / 2 - cam.dv[a] * view.height / 2;
    }
    return cam;
}

std::array<double, 2> projectToImage(const Camera& camera, const Vec3& voxel) {
    // In mm the pixel axes are orthonormal (scaled by pixelMm), whatever the voxel spacing.
    double x = 0, y = 0;
    const double s2 = camera.pixelMm * camera.pixelMm;
    for (int a = 0; a < 3; ++a) {
        const double d = (voxel[a] - camera.origin[a]) * camera.spacing[a] * camera.spacing[a];
        x += d * camera.du[a] / s2;
        y += d * camera.dv[a] / s2;
    }
    return {x, y};
}

PixelWindow projectBox(const Camera& camera, const Box& box) {
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    for (int c = 0; c < 8; ++c) {
        Vec3 p;
        for (int a = 0; a < 3; ++a)
            p[a] =
                static_cast<double>((c >> a) & 1 ? box.origin[a] + box.size[a] - 1 : box.origin[a]);
        const auto [x, y] = projectToImage(camera, p);
        x0 = std::min(x0, x);
        y0 = std::min(y0, y);
        x1 = std::max(x1, x);
        y1 = std::max(y1, y);
    }
    PixelWindow r;
    r.x0 = static_cast<int>(std::clamp(std::floor(x0), 0.0, double(camera.width)));
    r.y0 = static_cast<int>(std::clamp(std::floor(y0), 0.0, double(camera.height)));
    r.x1 = static_cast<int>(std::clamp(std::ceil(x1), 0.0, double(camera.width)));
    r.y1 = static_cast<int>(std::clamp(std::ceil(y1), 0.0, double(camera.height)));
    return r;
}

} // namespace fovea
