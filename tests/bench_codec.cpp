// Measures the node codecs on the lifting coefficients of Debian mricron-data's ch2better.nii.gz
// (301x370x316 u8) in the store's default layout (k = 8, m = 16: L = 5, 8 roots of 256³), and
// sets them beside zstd -3 and -19 of the whole raw volume:
//   sizes            total bytes per codec over every node of the store, zstd of the raw volume,
//                    and the ratios context/rle and context/zstd-19;
//   encode/<codec>, decode/<codec>
//                    throughput in MB/s of coefficients (4 bytes each), over all nodes and over
//                    the nodes that are not all zero (/nonzero).
// Run: meson test -C build --benchmark codec -v   (or build/tests/bench_codec directly)
// Skips (exit 0) when ch2better.nii.gz is not installed (FOVEA_MRI_DIR overrides the folder).
//
// `bench_codec --print-context-init` instead prints codec_context_init.h, the context codec's
// initial states trained on ch2.nii.gz (never on ch2better, which the benchmark measures):
//   build/tests/bench_codec --print-context-init > src/core/codec_context_init.h
#include "codec.h"
#include "codec_impl.h"
#include "haar.h"
#include "layout.h"
#include "test_util.h"

#include <algorithm>
#include <benchmark/benchmark.h>
#include <cstdio>
#include <cstring>
#include <optional>
#include <string>
#include <vector>
#include <zstd.h>

namespace {

using namespace fovea;

// Every node of the store's layout, coefficients concatenated.
struct Nodes {
    std::vector<int32_t> coefficients;
    struct Node {
        NodeShape shape;
        size_t offset = 0;
        size_t count = 0;
        bool zero = false;
    };
    std::vector<Node> nodes;
    size_t coefficientsIn(bool nonzeroOnly) const {
        size_t n = 0;
        for (const Node& node : nodes)
            if (!nonzeroOnly || !node.zero) n += node.count;
        return n;
    }
};

Nodes gatherStore(const Volume& volume, Transform transform) {
    Nodes out;
    testing::forEachStoredNode(
        volume, transform, [&](const NodeShape& shape, std::span<const int32_t> values) {
            Nodes::Node node{shape, out.coefficients.size(), values.size(), true};
            out.coefficients.insert(out.coefficients.end(), values.begin(), values.end());
            for (const int32_t v : values) node.zero = node.zero && v == 0;
            out.nodes.push_back(node);
        });
    return out;
}

struct Codes {
    std::vector<uint8_t> bytes;
    std::vector<size_t> offsets; // node i's code is bytes[offsets[i], offsets[i + 1])
};

Codes encodeAll(CodecId codec, const Nodes& nodes) {
    Codes codes;
    codes.offsets.push_back(0);
    for (const Nodes::Node& node : nodes.nodes) {
        encodeNode(codec, node.shape,
                   std::span<const int32_t>(nodes.coefficients.data() + node.offset, node.count),
                   codes.bytes);
        codes.offsets.push_back(codes.bytes.size());
    }
    return codes;
}

// The u8 voxels as the file holds them.
std::vector<uint8_t> voxelBytes(const Volume& volume) {
    return {volume.voxels.begin(), volume.voxels.end()};
}

size_t zstdBytes(const std::vector<uint8_t>& raw, int level) {
    std::vector<uint8_t> out(ZSTD_compressBound(raw.size()));
    const size_t n = ZSTD_compress(out.data(), out.size(), raw.data(), raw.size(), level);
    return ZSTD_isError(n) ? 0 : n;
}

// Prepared once: the benchmarks measure the codecs, not the transform.
struct Fixture {
    Volume volume;
    Nodes nodes;
    Codes rle, context;
};
Fixture* g_fixture = nullptr;

constexpr double kMB = 1e6;

void setThroughput(benchmark::State& state, size_t coefficients) {
    // Shown as "coefMB=.../s": MB of coefficients (4 bytes each) per second.
    state.counters["coefMB"] = benchmark::Counter(static_cast<double>(coefficients) * 4 / kMB,
                                                  benchmark::Counter::kIsIterationInvariantRate);
    state.counters["coefficients"] = static_cast<double>(coefficients);
}

void encodeBench(benchmark::State& state, CodecId codec, bool nonzeroOnly) {
    const Nodes& nodes = g_fixture->nodes;
    std::vector<uint8_t> out;
    out.reserve(1 << 20);
    size_t bytes = 0;
    for (auto _ : state) {
        bytes = 0;
        for (const Nodes::Node& node : nodes.nodes) {
            if (nonzeroOnly && node.zero) continue;
            out.clear();
            encodeNode(
                codec, node.shape,
                std::span<const int32_t>(nodes.coefficients.data() + node.offset, node.count), out);
            bytes += out.size();
        }
        benchmark::DoNotOptimize(bytes);
    }
    setThroughput(state, nodes.coefficientsIn(nonzeroOnly));
    state.counters["bytes"] = static_cast<double>(bytes);
}

void decodeBench(benchmark::State& state, CodecId codec, bool nonzeroOnly) {
    const Nodes& nodes = g_fixture->nodes;
    const Codes& codes = codec == CodecId::Rle ? g_fixture->rle : g_fixture->context;
    std::vector<int32_t> out(7 * 64 * 64 * 64);
    for (auto _ : state) {
        for (size_t i = 0; i < nodes.nodes.size(); ++i) {
            const Nodes::Node& node = nodes.nodes[i];
            if (nonzeroOnly && node.zero) continue;
            const std::span<const uint8_t> code(codes.bytes.data() + codes.offsets[i],
                                                codes.offsets[i + 1] - codes.offsets[i]);
            decodeNode(codec, node.shape, code, std::span<int32_t>(out.data(), node.count));
            benchmark::DoNotOptimize(out.data());
        }
    }
    setThroughput(state, nodes.coefficientsIn(nonzeroOnly));
}

// The sizes side by side, with zstd of the whole raw volume as the baseline (one run: -19 takes
// a while).
void sizesBench(benchmark::State& state) {
    const Fixture& f = *g_fixture;
    size_t z3 = 0, z19 = 0;
    for (auto _ : state) {
        z3 = zstdBytes(voxelBytes(f.volume), 3);
        z19 = zstdBytes(voxelBytes(f.volume), 19);
    }
    const auto rle = static_cast<double>(f.rle.bytes.size());
    const auto context = static_cast<double>(f.context.bytes.size());
    state.counters["raw"] = static_cast<double>(f.volume.voxels.size());
    state.counters["rle"] = rle;
    state.counters["context"] = context;
    state.counters["zstd-3"] = static_cast<double>(z3);
    state.counters["zstd-19"] = static_cast<double>(z19);
    state.counters["context/rle"] = context / rle;
    state.counters["context/zstd-19"] = context / static_cast<double>(z19);
    state.counters["nodes"] = static_cast<double>(f.nodes.nodes.size());
    std::printf("ch2better, lifting, k = 8, %zu nodes (%zu not all zero): rle %.0f B, context "
                "%.0f B, zstd -3 %zu B, zstd -19 %zu B (raw %zu B); context/rle %.3f, "
                "context/zstd-19 %.3f\n",
                f.nodes.nodes.size(),
                static_cast<size_t>(std::count_if(f.nodes.nodes.begin(), f.nodes.nodes.end(),
                                                  [](const Nodes::Node& n) { return !n.zero; })),
                rle, context, z3, z19, f.volume.voxels.size(), context / rle,
                context / static_cast<double>(z19));
}

int printContextInit() {
    ContextTrainingCounts counts;
    // Trained on ch2 only: ch2better, the volume the benchmark measures, stays held out.
    for (const char* name : {"ch2.nii.gz"}) {
        const auto path = testing::mriPath(name);
        const auto volume = path ? testing::readMri(*path) : std::nullopt;
        if (!volume) {
            std::fprintf(stderr, "bench_codec: %s not found: cannot train\n", name);
            return 1;
        }
        const Nodes nodes = gatherStore(*volume, Transform::Lifting);
        for (const Nodes::Node& node : nodes.nodes)
            trainContext(
                node.shape,
                std::span<const int32_t>(nodes.coefficients.data() + node.offset, node.count),
                counts);
    }
    std::fputs(contextInitTable(counts).c_str(), stdout);
    return 0;
}

} // namespace

int main(int argc, char** argv) {
    for (int i = 1; i < argc; ++i)
        if (std::strcmp(argv[i], "--print-context-init") == 0) return printContextInit();
    const auto path = testing::mriPath("ch2better.nii.gz");
    auto volume = path ? testing::readMri(*path) : std::nullopt;
    if (!volume) {
        std::printf("bench_codec: ch2better.nii.gz (Debian mricron-data) not found: skipped\n");
        return 0;
    }
    Fixture fixture;
    fixture.volume = std::move(*volume);
    fixture.nodes = gatherStore(fixture.volume, Transform::Lifting);
    fixture.rle = encodeAll(CodecId::Rle, fixture.nodes);
    fixture.context = encodeAll(CodecId::Context, fixture.nodes);
    g_fixture = &fixture;

    benchmark::RegisterBenchmark("sizes", sizesBench)->Iterations(1)->Unit(benchmark::kSecond);
    for (const CodecId codec : {CodecId::Rle, CodecId::Context})
        for (const bool nonzero : {false, true}) {
            const std::string name =
                std::string(codecName(codec)) + (nonzero ? "/nonzero" : "/all");
            benchmark::RegisterBenchmark(("encode/" + name).c_str(), encodeBench, codec, nonzero)
                ->Unit(benchmark::kMillisecond)
                ->MinTime(1.0);
            benchmark::RegisterBenchmark(("decode/" + name).c_str(), decodeBench, codec, nonzero)
                ->Unit(benchmark::kMillisecond)
                ->MinTime(1.0);
        }
    benchmark::Initialize(&argc, argv);
    benchmark::RunSpecifiedBenchmarks();
    benchmark::Shutdown();
    return 0;
}
