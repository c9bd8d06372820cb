#include "foveated_render.h"

#include "node_cache.h"

#include <chrono>

namespace fovea {

namespace {

double secondsSince(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

} // namespace

void renderSchedule(const Store& store, const Schedule& schedule, const FoveaRequest& fovea,
                    const TransferFunction& tf, const View& view, const RenderOptions& options,
                    int maxIterations,
                    const std::function<void(const IterationReport&, const Image&)>& onIteration) {
    const Layout& layout = store.layout();
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    ProgressiveRenderer renderer(tf, view, options);
    renderer.setFovea(layout, fovea);
    IterationReport report;
    const int n = static_cast<int>(schedule.iterations.size());
    const int last = maxIterations < 0 ? n : std::min(n, maxIterations);
    for (int it = 0; it < last; ++it) {
        const auto t0 = std::chrono::steady_clock::now();
        for (const NodeKey& key : schedule.iterations[static_cast<size_t>(it)]) {
            cache.insertFromStore(store, key, &volume);
            ++report.nodes;
            report.blocks += layout.blocksIn(key);
            report.bytes += store.entry(key).size;
        }
        const auto t1 = std::chrono::steady_clock::now();
        report.decodeSeconds += std::chrono::duration<double>(t1 - t0).count();
        const Image& image = renderer.update(volume);
        report.renderSeconds += secondsSince(t1);
        report.iteration = it + 1;
        report.update = renderer.lastUpdate();
        onIteration(report, image);
    }
}

Image renderWholeStore(const Store& store, const TransferFunction& tf, const View& view,
                       const RenderOptions& options) {
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    for (int64_t i = 0; i < store.layout().nodeCount(); ++i) {
        const NodeKey key = store.layout().keyOf(i);
        // Nodes wholly in padding hold nothing a view can show.
        if (store.layout().touchesVolume(key)) cache.insertFromStore(store, key, &volume);
    }
    return renderShearWarp(volume, tf, view, options);
}

} // namespace fovea
