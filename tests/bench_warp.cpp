// The shear-warp's 2D warp (ShearWarp::warp) beside the plain reference it must equal bit for bit
// (warp_reference.h, the warp before its rows were split into runs), alternately in one run, on
// the MRI head's shaded intermediate image (ch2.nii.gz, mri-skin, yaw 30 pitch 20, one core):
// the whole image, and a changed window over most of it as a progressive update redoes.
#include "layered_volume.h"
#include "shear_warp.h"
#include "test_util.h"
#include "transfer_function.h"
#include "warp_reference.h"

#include <benchmark/benchmark.h>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <optional>
#include <string>

using namespace fovea;

namespace {

std::optional<LayeredVolume>& head() {
    static std::optional<LayeredVolume> volume = []() -> std::optional<LayeredVolume> {
        const auto path = fovea::testing::mriPath("ch2.nii.gz");
        if (!path) return std::nullopt;
        const auto v = fovea::testing::readMri(*path);
        if (!v) return std::nullopt;
        return LayeredVolume::fromVolume(*v, Layout(v->info.dims, {}));
    }();
    return volume;
}

struct Best {
    double ours = 1e9, reference = 1e9; // microseconds
};
std::map<std::string, Best> g_best;

double microseconds(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() * 1e6;
}

// windowPercent: 0 warps the whole image; else the changed window is the middle windowPercent %
// of the intermediate image along each axis.
void warp(benchmark::State& state, int size, int windowPercent) {
    const std::optional<LayeredVolume>& volume = head();
    if (!volume) {
        state.SkipWithError("ch2.nii.gz not installed (Debian package mricron-data)");
        return;
    }
    View view;
    view.yawDegrees = 30;
    view.pitchDegrees = 20;
    view.width = view.height = size;
    const ShearWarp sw(*volume, transferFunctionPreset("mri-skin"), view);
    Image intermediate;
    sw.renderAll(intermediate);
    const int w = intermediate.width(), h = intermediate.height();
    const int mx = w * (100 - windowPercent) / 200, my = h * (100 - windowPercent) / 200;
    const PixelWindow window{mx, my, w - mx, h - my};
    const PixelWindow* changed = windowPercent > 0 ? &window : nullptr;
    // Each output image made once, so that the timed warps reuse their memory.
    Image ours, reference;
    sw.warp(intermediate, ours);
    fovea::testing::referenceWarp(sw, view, intermediate, reference);
    Best& best = g_best[std::to_string(size) + "x" + std::to_string(size) +
                        (changed ? ", window " + std::to_string(windowPercent) + "%" : "")];
    for (auto _ : state) {
        auto t0 = std::chrono::steady_clock::now();
        sw.warp(intermediate, ours, changed);
        best.ours = std::min(best.ours, microseconds(t0));
        t0 = std::chrono::steady_clock::now();
        fovea::testing::referenceWarp(sw, view, intermediate, reference, changed);
        best.reference = std::min(best.reference, microseconds(t0));
        benchmark::DoNotOptimize(ours.pixels().data());
        benchmark::DoNotOptimize(reference.pixels().data());
    }
    if (std::memcmp(ours.pixels().data(), reference.pixels().data(), ours.pixels().size_bytes()) !=
        0)
        state.SkipWithError("the warp differs from the reference");
    state.counters["ours_us"] = best.ours;
    state.counters["reference_us"] = best.reference;
}

BENCHMARK_CAPTURE(warp, whole256, 256, 0)->Unit(benchmark::kMicrosecond)->MinTime(1.0);
BENCHMARK_CAPTURE(warp, window256, 256, 80)->Unit(benchmark::kMicrosecond)->MinTime(1.0);
BENCHMARK_CAPTURE(warp, whole512, 512, 0)->Unit(benchmark::kMicrosecond)->MinTime(1.0);

} // namespace

int main(int argc, char** argv) {
    benchmark::Initialize(&argc, argv);
    benchmark::RunSpecifiedBenchmarks();
    benchmark::Shutdown();
    std::printf("\nch2, mri-skin, yaw 30 pitch 20, one core; fastest warp (us), ours and the "
                "reference alternately:\n");
    for (const auto& [name, b] : g_best)
        std::printf("  %-20s ours %8.1f  reference %8.1f  ours / reference %.2f\n", name.c_str(),
                    b.ours, b.reference, b.ours / b.reference);
    return 0;
}
