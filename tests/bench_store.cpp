// The store's speed and size on the larger MRI head (ch2better.nii.gz, 301x370x316 u8), side by
// side in one run: prep throughput (MB/s of voxels), node decode throughput (MB/s of 4-byte
// coefficients), store bytes per codec, and the raw volume compressed whole by zstd -3 and -19.
// Run: meson test -C build --benchmark store -v   (or build/tests/bench_store directly)
#include "prep.h"
#include "readers.h"
#include "store.h"
#include "test_util.h"

#include <benchmark/benchmark.h>
#include <fmt/core.h>
#include <map>
#include <memory>
#include <zstd.h>

using namespace fovea;

namespace {

std::unique_ptr<MemorySource> g_source; // read once: the benchmark measures prep, not gunzip
std::unique_ptr<fovea::testing::TempDir> g_dir;
std::map<std::string, double> g_results;

std::string storePath(CodecId codec, Transform transform) {
    return g_dir->file(fmt::format("{}-{}.fvs", codecName(codec), transformName(transform)));
}

void prep(benchmark::State& state, CodecId codec, Transform transform) {
    PrepOptions options;
    options.codec = codec;
    options.transform = transform;
    PrepReport report;
    for (auto _ : state) report = prepareStore(*g_source, storePath(codec, transform), options);
    const double voxelBytes = static_cast<double>(voxelCount(g_source->info().dims));
    state.SetBytesProcessed(static_cast<int64_t>(voxelBytes) * state.iterations());
    state.counters["store_MB"] = static_cast<double>(report.storeBytes) / 1e6;
    state.counters["layers"] = report.layout.maxLayer();
    const std::string key = fmt::format("{}/{}", codecName(codec), transformName(transform));
    g_results["bytes " + key] = static_cast<double>(report.storeBytes);
    // The fastest of the repetitions: the first pays the first touch of the root cube.
    double& best = g_results["prep MB/s " + key];
    best = std::max(best, voxelBytes / 1e6 / report.seconds);
}

void decodeAll(benchmark::State& state, CodecId codec, Transform transform) {
    const Store store = Store::open(storePath(codec, transform));
    std::vector<int32_t> out(static_cast<size_t>(7 * 512));
    int64_t coefficients = 0;
    for (auto _ : state) {
        for (int64_t i = 0; i < store.header().nodeCount; ++i) {
            const auto n =
                static_cast<size_t>(store.layout().coefficientsIn(store.layout().keyOf(i)));
            store.decode(i, std::span<int32_t>(out.data(), n));
            coefficients += static_cast<int64_t>(n);
        }
        benchmark::DoNotOptimize(out.data());
    }
    state.SetBytesProcessed(coefficients * 4);
}

void zstdWhole(benchmark::State& state) {
    const int level = static_cast<int>(state.range(0));
    const auto& voxels = g_source->volume().voxels;
    std::vector<uint8_t> raw(voxels.begin(), voxels.end()); // the file's u8 voxels
    std::vector<uint8_t> out(ZSTD_compressBound(raw.size()));
    size_t size = 0;
    for (auto _ : state)
        size = ZSTD_compress(out.data(), out.size(), raw.data(), raw.size(), level);
    state.counters["MB"] = static_cast<double>(size) / 1e6;
    g_results[fmt::format("bytes zstd -{}", level)] = static_cast<double>(size);
}

} // namespace

int main(int argc, char** argv) {
    const auto path = fovea::testing::mriPath("ch2better.nii.gz");
    if (!path) {
        fmt::print(
            "bench_store: ch2better.nii.gz (mricron-data) not installed: nothing to measure\n");
        return 0;
    }
    auto source = openVolume(*path);
    g_source = std::make_unique<MemorySource>(readAll(*source));
    g_dir = std::make_unique<fovea::testing::TempDir>();
    for (CodecId codec : {CodecId::Context, CodecId::Rle})
        for (Transform transform : {Transform::Lifting, Transform::Thesis}) {
            const std::string name =
                fmt::format("{}/{}", codecName(codec), transformName(transform));
            benchmark::RegisterBenchmark(("prep/" + name).c_str(), prep, codec, transform)
                ->Unit(benchmark::kMillisecond)
                ->Iterations(1)
                ->Repetitions(3);
            benchmark::RegisterBenchmark(("decode/" + name).c_str(), decodeAll, codec, transform)
                ->Unit(benchmark::kMillisecond)
                ->MinTime(0.5);
        }
    benchmark::RegisterBenchmark("zstd_whole_volume", zstdWhole)
        ->Arg(3)
        ->Arg(19)
        ->Unit(benchmark::kMillisecond)
        ->Iterations(1);
    benchmark::Initialize(&argc, argv);
    benchmark::RunSpecifiedBenchmarks();
    benchmark::Shutdown();

    const double raw = static_cast<double>(voxelCount(g_source->info().dims));
    fmt::print("\nch2better.nii.gz: {:.1f} MB of voxels\n", raw / 1e6);
    for (const auto& [key, value] : g_results)
        fmt::print("  {:<28} {:>12.2f}{}\n", key, key.rfind("bytes", 0) == 0 ? value / 1e6 : value,
                   key.rfind("bytes", 0) == 0 ? " MB" : "");
    const double context = g_results["bytes context/lifting"], rle = g_results["bytes rle/lifting"];
    const double z19 = g_results["bytes zstd -19"];
    fmt::print("  context / rle      {:.3f}  (target <= 0.5)\n", context / rle);
    fmt::print("  context / zstd-19  {:.3f}  (target <= 1.0)\n", context / z19);
    return 0;
}
