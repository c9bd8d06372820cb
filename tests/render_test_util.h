#pragma once

// What the rendering, shading and transport tests share: a transfer function that shows errors,
// options that composite every sample, and views.
#include "raycast.h"
#include "shear_warp.h"
#include "transfer_function.h"
#include "view.h"

namespace fovea::testing {

// Translucent, with colour varying along the range, so errors in value, opacity or order show.
inline TransferFunction testTf() {
    TransferFunction tf;
    tf.name = "test";
    tf.points = {{0.0, 0, 0, 0, 0},
                 {0.15, 0.9f, 0.3f, 0.1f, 0.0f},
                 {0.5, 0.2f, 0.8f, 0.4f, 0.12f},
                 {1.0, 1.0f, 1.0f, 0.9f, 0.5f}};
    return tf;
}

// No early termination: renders that must agree exactly composite every sample.
inline RenderOptions exact() {
    RenderOptions o;
    o.terminationTransmittance = 0;
    return o;
}

inline RaycastOptions exactRay() {
    RaycastOptions o;
    o.terminationTransmittance = 0;
    return o;
}

inline View makeView(double yaw, double pitch, int w = 64, int h = 64) {
    View v;
    v.yawDegrees = yaw;
    v.pitchDegrees = pitch;
    v.width = w;
    v.height = h;
    return v;
}

} // namespace fovea::testing
