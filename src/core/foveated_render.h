#pragma once

#include "foveation.h"
#include "image.h"
#include "progressive.h"
#include "schedule.h"
#include "store.h"
#include "transfer_function.h"
#include "view.h"

#include <functional>

namespace fovea {

// What one iteration of a progressive render cost, cumulative from the first.
struct IterationReport {
    int iteration = 0;  // 1-based
    int64_t nodes = 0;  // nodes received so far
    int64_t blocks = 0; // as the thesis counts them (7 per detail node, 1 per average)
    int64_t bytes = 0;  // their codes' bytes
    double decodeSeconds = 0;
    double renderSeconds = 0;                // progressive updates (render, compose, warp)
    ProgressiveRenderer::UpdateStats update; // of this iteration alone
};

// Feeds a store's schedule to a node cache and a progressive renderer, iteration by iteration
// (at most maxIterations, all when < 0), and hands each iteration's image to `onIteration`.
// The nodes are decoded from the store (checksums checked), as a client decodes what arrives.
void renderSchedule(const Store& store, const Schedule& schedule, const FoveaRequest& fovea,
                    const TransferFunction& tf, const View& view, const RenderOptions& options,
                    int maxIterations,
                    const std::function<void(const IterationReport&, const Image&)>& onIteration);

// Every node of the store, rendered by shear-warp: its full-resolution image.
Image renderWholeStore(const Store& store, const TransferFunction& tf, const View& view,
                       const RenderOptions& options);

} // namespace fovea
