// Measurement probes for the renderer, on the MRI head in the thesis setting (ch2 store, fovea
// (100,105,75) size 50, 256x256). Built and run by tools/probe against a build's core library:
//   hashes          XXH64 of every progressive iteration's float image (both schemes, both ray
//                   options, three presets, seven views) and of full frames: two builds print
//                   the same lines exactly when their images are bit-identical
//   fresh           per preset and view, the largest channel difference between each scheme's
//                   progressive images and a fresh renderer given the same held volume
//   faults          wall time and page faults of each region-based update, run after run with
//                   one renderer kept (as bench_progressive runs them)
//   instr full|N    the work callgrind counts: a full shaded frame, or region-based iteration N
//                   (layer rays), with instrumentation on only around it
#include "foveated_render.h"
#include "image.h"
#include "node_cache.h"
#include "progressive.h"
#include "shear_warp.h"
#include "store.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <sys/resource.h>
#include <valgrind/callgrind.h>
#include <xxhash.h>

using namespace fovea;

namespace {

const FoveaRequest kFovea{{100, 105, 75}, 50};
const char* const kPresets[] = {"mri-skin", "mri-grey", "mri-brain"};
const double kViews[][2] = {{30, 20}, {120, -35}, {0, 80}, {0, 0}, {90, 0}, {45, 45}, {200, 10}};

View makeView(double yaw, double pitch) {
    View v;
    v.yawDegrees = yaw;
    v.pitchDegrees = pitch;
    v.width = v.height = 256;
    return v;
}

unsigned long long hashOf(const Image& image) {
    return XXH64(image.pixels().data(), image.pixels().size_bytes(), 0);
}

void holdEverything(const Store& store, NodeCache& cache, LayeredVolume& volume) {
    for (int64_t i = 0; i < store.layout().nodeCount(); ++i) {
        const NodeKey k = store.layout().keyOf(i);
        if (store.layout().touchesVolume(k)) cache.insertFromStore(store, k, &volume);
    }
}

void hashes(const Store& store) {
    for (const char* preset : kPresets)
        for (const auto& [yaw, pitch] : kViews)
            for (const Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine})
                for (const bool coarse : {false, true}) {
                    RenderOptions options;
                    options.coarseRays = coarse;
                    ProgressiveRenderer r(transferFunctionPreset(preset), makeView(yaw, pitch),
                                          options);
                    NodeCache cache(store);
                    LayeredVolume volume = makeLayeredVolume(store);
                    r.setFovea(store.layout(), kFovea);
                    std::printf("%s %g/%g %s%s:", preset, yaw, pitch,
                                std::string(schemeName(scheme)).c_str(), coarse ? " coarse" : "");
                    for (const auto& keys :
                         makeSchedule(store.layout(), kFovea, scheme).iterations) {
                        for (const NodeKey& k : keys) cache.insertFromStore(store, k, &volume);
                        std::printf(" %016llx", hashOf(r.update(volume)));
                    }
                    std::printf("\n");
                }
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    holdEverything(store, cache, volume);
    for (const char* preset : kPresets)
        for (const auto& [yaw, pitch] : kViews) {
            const ShearWarp frame(volume, transferFunctionPreset(preset), makeView(yaw, pitch));
            Image intermediate, out;
            frame.renderAll(intermediate);
            frame.warp(intermediate, out);
            std::printf("full %s %g/%g: %016llx\n", preset, yaw, pitch, hashOf(out));
        }
}

void fresh(const Store& store) {
    for (const char* preset : kPresets)
        for (const auto& [yaw, pitch] : kViews) {
            const TransferFunction tf = transferFunctionPreset(preset);
            std::printf("%s %g/%g:", preset, yaw, pitch);
            for (const Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine}) {
                ProgressiveRenderer r(tf, makeView(yaw, pitch), RenderOptions{});
                NodeCache cache(store);
                LayeredVolume volume = makeLayeredVolume(store);
                r.setFovea(store.layout(), kFovea);
                double worst = 0;
                for (const auto& keys : makeSchedule(store.layout(), kFovea, scheme).iterations) {
                    for (const NodeKey& k : keys) cache.insertFromStore(store, k, &volume);
                    const Image got = r.update(volume);
                    // Another function's render takes the kept brick masks' place, so the fresh
                    // renderer builds its own.
                    const char* otherPreset =
                        std::string(preset) == "mri-grey" ? "mri-skin" : "mri-grey";
                    {
                        const ShearWarp other(volume, transferFunctionPreset(otherPreset),
                                              makeView(yaw, pitch));
                    }
                    ProgressiveRenderer again(tf, makeView(yaw, pitch), RenderOptions{});
                    again.setFovea(store.layout(), kFovea);
                    worst = std::max(worst, maxChannelDifference(got, again.update(volume)));
                }
                std::printf(" %s %.2e", std::string(schemeName(scheme)).c_str(), worst);
            }
            std::printf("\n");
        }
}

long pageFaults() {
    rusage u;
    getrusage(RUSAGE_SELF, &u);
    return u.ru_minflt + u.ru_majflt;
}

void faults(const Store& store) {
    const Schedule schedule = makeSchedule(store.layout(), kFovea, Scheme::RegionBased);
    RenderOptions options;
    options.coarseRays = true;
    ProgressiveRenderer r(transferFunctionPreset("mri-skin"), makeView(30, 20), options);
    for (int run = 0; run < 8; ++run) {
        NodeCache cache(store);
        LayeredVolume volume = makeLayeredVolume(store);
        r.setFovea(store.layout(), kFovea);
        std::printf("run %d:", run);
        for (size_t i = 0; i < schedule.iterations.size(); ++i) {
            for (const NodeKey& k : schedule.iterations[i])
                cache.insertFromStore(store, k, &volume);
            const long before = pageFaults();
            const auto t0 = std::chrono::steady_clock::now();
            r.update(volume);
            const double ms =
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() * 1e3;
            std::printf("  it%zu %.2f ms %ld faults", i + 1, ms, pageFaults() - before);
        }
        std::printf("\n");
    }
}

void instructions(const Store& store, const std::string& what) {
    const TransferFunction tf = transferFunctionPreset("mri-skin");
    const View view = makeView(30, 20);
    NodeCache cache(store);
    LayeredVolume volume = makeLayeredVolume(store);
    if (what == "full") {
        holdEverything(store, cache, volume);
        Image intermediate, out;
        for (int frame = 0; frame < 2; ++frame) { // the second, as a viewer's frames after one
            if (frame == 1) CALLGRIND_START_INSTRUMENTATION;
            const ShearWarp sw(volume, tf, view);
            sw.renderAll(intermediate);
            sw.warp(intermediate, out);
        }
        CALLGRIND_STOP_INSTRUMENTATION;
        return;
    }
    const size_t n = std::strtoul(what.c_str(), nullptr, 10);
    const Schedule schedule = makeSchedule(store.layout(), kFovea, Scheme::RegionBased);
    RenderOptions options;
    options.coarseRays = true; // the viewer's default
    ProgressiveRenderer r(tf, view, options);
    r.setFovea(store.layout(), kFovea);
    for (size_t i = 0; i < schedule.iterations.size() && i < n; ++i) {
        for (const NodeKey& k : schedule.iterations[i]) cache.insertFromStore(store, k, &volume);
        if (i + 1 == n) CALLGRIND_START_INSTRUMENTATION;
        r.update(volume);
        if (i + 1 == n) CALLGRIND_STOP_INSTRUMENTATION;
    }
}

} // namespace

int main(int argc, char** argv) {
    if (argc < 3) {
        std::fprintf(stderr, "usage: probe STORE (hashes | fresh | faults | instr full|N)\n");
        return 2;
    }
    const Store store = Store::open(argv[1]);
    const std::string command = argv[2];
    if (command == "hashes")
        hashes(store);
    else if (command == "fresh")
        fresh(store);
    else if (command == "faults")
        faults(store);
    else if (command == "instr" && argc > 3)
        instructions(store, argv[3]);
    else {
        std::fprintf(stderr, "unknown probe '%s'\n", command.c_str());
        return 2;
    }
}
