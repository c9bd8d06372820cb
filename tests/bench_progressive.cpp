// Progressive rendering speed on the MRI head (ch2.nii.gz padded to 256^3, the thesis's fovea
// (100,105,75) size 50): the time of each iteration's update (render of the parts that changed,
// composition, warp) for both schemes, one core (and two), against rendering every node at full
// resolution in the same run. Targets (the rendering issue): the first region-based image (the
// fovea at full resolution) within 5 ms, each later region-based iteration within 2 ms.
#include "foveated_render.h"
#include "node_cache.h"
#include "prep.h"
#include "readers.h"
#include "shear_warp.h"
#include "test_util.h"

#include <benchmark/benchmark.h>
#include <cstdio>
#include <map>
#include <memory>
#include <optional>

using namespace fovea;

namespace {

struct Setup {
    fovea::testing::TempDir dir;
    std::optional<Store> store;
};

Setup* setup() {
    static std::unique_ptr<Setup> s = [] {
        auto out = std::make_unique<Setup>();
        const auto path = fovea::testing::mriPath("ch2.nii.gz");
        if (!path) return out;
        auto source = openVolume(*path);
        const std::string storePath = out->dir.file("ch2.fvs");
        prepareStore(*source, storePath, {});
        out->store = Store::open(storePath);
        return out;
    }();
    return s.get();
}

View benchView() {
    View v;
    v.yawDegrees = 30;
    v.pitchDegrees = 20;
    v.width = v.height = 256;
    return v;
}

const FoveaRequest kFovea{{100, 105, 75}, 50};

// Fastest time of each iteration over the benchmark's runs, for the summary.
std::map<std::string, std::vector<double>> g_best;

void progressive(benchmark::State& state, Scheme scheme, const char* preset, int threads = 1,
                 bool coarseRays = false) {
    Setup* s = setup();
    if (!s->store) {
        state.SkipWithError("ch2.nii.gz not installed (Debian package mricron-data)");
        return;
    }
    const Store& store = *s->store;
    const Schedule schedule = makeSchedule(store.layout(), kFovea, scheme);
    const TransferFunction tf = transferFunctionPreset(preset);
    const std::string key = std::string(schemeName(scheme)) + " " + preset +
                            (threads > 1 ? " threads:" + std::to_string(threads) : "") +
                            (coarseRays ? " coarse rays" : "");
    auto& best = g_best[key];
    best.assign(schedule.iterations.size(), 1e9);
    // One renderer for the whole run, as a viewer keeps one: its images are reused.
    RenderOptions options;
    options.threads = threads;
    options.coarseRays = coarseRays;
    ProgressiveRenderer renderer(tf, benchView(), options);
    for (auto _ : state) {
        // The nodes are decoded outside the timed part: this measures the renderer.
        state.PauseTiming();
        NodeCache cache(store);
        LayeredVolume volume = makeLayeredVolume(store);
        renderer.setFovea(store.layout(), kFovea);
        state.ResumeTiming();
        for (size_t i = 0; i < schedule.iterations.size(); ++i) {
            state.PauseTiming();
            for (const NodeKey& k : schedule.iterations[i])
                cache.insertFromStore(store, k, &volume);
            state.ResumeTiming();
            const auto t0 = std::chrono::steady_clock::now();
            benchmark::DoNotOptimize(renderer.update(volume).pixels().data());
            const double ms =
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() * 1e3;
            best[i] = std::min(best[i], ms);
        }
    }
    for (size_t i = 0; i < best.size(); ++i)
        state.counters["it" + std::to_string(i + 1) + "_ms"] = best[i];
}

void wholeStore(benchmark::State& state, const char* preset) {
    Setup* s = setup();
    if (!s->store) {
        state.SkipWithError("ch2.nii.gz not installed (Debian package mricron-data)");
        return;
    }
    NodeCache cache(*s->store);
    LayeredVolume volume = makeLayeredVolume(*s->store);
    for (int64_t i = 0; i < s->store->layout().nodeCount(); ++i) {
        const NodeKey k = s->store->layout().keyOf(i);
        if (s->store->layout().touchesVolume(k)) cache.insertFromStore(*s->store, k, &volume);
    }
    const TransferFunction tf = transferFunctionPreset(preset);
    const ShearWarp sw(volume, tf, benchView());
    Image intermediate, out;
    double bestMs = 1e9;
    for (auto _ : state) {
        const auto t0 = std::chrono::steady_clock::now();
        const ShearWarp frame(volume, tf, benchView());
        frame.renderAll(intermediate);
        frame.warp(intermediate, out);
        bestMs = std::min(
            bestMs,
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() * 1e3);
    }
    g_best[std::string("full resolution ") + preset] = {bestMs};
    state.counters["ms"] = bestMs;
}

BENCHMARK_CAPTURE(progressive, regionBasedSkin, Scheme::RegionBased, "mri-skin")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(5);
BENCHMARK_CAPTURE(progressive, coarseToFineSkin, Scheme::CoarseToFine, "mri-skin")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(5);
// The same on two threads (rays in interleaved bands of rows, as a full frame).
BENCHMARK_CAPTURE(progressive, regionBasedSkinThreads2, Scheme::RegionBased, "mri-skin", 2)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(5);
BENCHMARK_CAPTURE(progressive, coarseToFineSkinThreads2, Scheme::CoarseToFine, "mri-skin", 2)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(5);
// Rays at each part's own resolution (RenderOptions::coarseRays; the viewer's default).
BENCHMARK_CAPTURE(progressive, regionBasedSkinCoarseRays, Scheme::RegionBased, "mri-skin", 1, true)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(5);
BENCHMARK_CAPTURE(progressive, coarseToFineSkinCoarseRays, Scheme::CoarseToFine, "mri-skin", 1,
                  true)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(5);
BENCHMARK_CAPTURE(progressive, regionBasedSkinCoarseRaysThreads2, Scheme::RegionBased, "mri-skin",
                  2, true)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(5);
BENCHMARK_CAPTURE(wholeStore, skin, "mri-skin")->Unit(benchmark::kMillisecond)->Iterations(5);
BENCHMARK_CAPTURE(progressive, regionBasedGrey, Scheme::RegionBased, "mri-grey")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(3);
BENCHMARK_CAPTURE(progressive, coarseToFineGrey, Scheme::CoarseToFine, "mri-grey")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(3);
BENCHMARK_CAPTURE(wholeStore, grey, "mri-grey")->Unit(benchmark::kMillisecond)->Iterations(3);

} // namespace

int main(int argc, char** argv) {
    benchmark::Initialize(&argc, argv);
    benchmark::RunSpecifiedBenchmarks();
    benchmark::Shutdown();
    std::printf("\nch2 256^3, fovea (100,105,75) size 50, 256x256, yaw 30 pitch 20, one core "
                "unless threads:2; "
                "fastest update per iteration (ms):\n");
    for (const auto& [name, ms] : g_best) {
        std::printf("  %-34s", name.c_str());
        for (double m : ms) std::printf(" %8.2f", m);
        std::printf("\n");
    }
    return 0;
}
