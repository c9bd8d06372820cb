#include "cli_util.h"
#include "commands.h"
#include "store.h"
#include "store_summary.h"

#include <fmt/core.h>
#include <nlohmann/json.hpp>

namespace fovea::apps {

namespace {

std::string levelName(int level) {
    return level == kAverageLevel ? "average" : fmt::format("detail {}", level);
}

int runInfo(const std::string& path, bool json) {
    const Store store = Store::open(path);
    const StoreHeader& h = store.header();
    const Layout& layout = store.layout();
    const StoreSummary summary = summarizeStore(store);
    if (json) {
        nlohmann::json levels = nlohmann::json::array();
        for (const auto& l : summary.levels)
            levels.push_back({{"level", l.level},
                              {"layer", l.level + 1},
                              {"nodes", l.nodes},
                              {"blocks", l.blocks},
                              {"all_zero_nodes", l.allZeroNodes},
                              {"outside_nodes", l.outsideNodes},
                              {"bytes", l.bytes}});
        nlohmann::json j = {
            {"path", path},
            {"format_version", fmt::format("{}.{}", h.versionMajor, h.versionMinor)},
            {"description", h.description},
            {"dims", h.dims},
            {"padded", h.padded},
            {"spacing", h.spacing},
            {"pad", h.pad == PadMode::Zero ? "zero" : "edge"},
            {"source_type", voxelTypeName(h.sourceType)},
            {"stored_type", voxelTypeName(h.storedType)},
            {"scale", h.scale},
            {"offset", h.offset},
            {"transform", transformName(h.transform)},
            {"coefficient_bits", h.coefficientBits},
            {"codec", codecName(h.codec)},
            {"k", h.k},
            {"m", h.m},
            {"layers", h.maxLayer},
            {"max_error", h.maxError},
            {"measured_error", h.measuredError},
            {"value_range", {h.valueMin, h.valueMax}},
            {"nodes", h.nodeCount},
            {"file_bytes", store.fileSize()},
            {"code_bytes", summary.codeBytes},
            {"original_bytes", summary.originalBytes},
            {"compression_ratio", summary.compressionRatio},
            {"levels", levels},
        };
        fmt::print("{}\n", j.dump(2));
        return 0;
    }
    fmt::print("{}  (store format {}.{})\n", path, h.versionMajor, h.versionMinor);
    if (!h.description.empty()) fmt::print("  source      {}\n", h.description);
    fmt::print("  dims        {}x{}x{} {} (padded {}x{}x{} with {}), spacing {}x{}x{} mm\n",
               h.dims[0], h.dims[1], h.dims[2], voxelTypeName(h.sourceType), h.padded[0],
               h.padded[1], h.padded[2], h.pad == PadMode::Zero ? "zeros" : "edge copies",
               h.spacing[0], h.spacing[1], h.spacing[2]);
    fmt::print("  values      {}..{} stored as {}, physical = v * {} + {}\n", h.valueMin,
               h.valueMax, voxelTypeName(h.storedType), h.scale, h.offset);
    fmt::print("  transform   {} ({}-bit coefficients){}\n", transformName(h.transform),
               h.coefficientBits,
               h.maxError > 0 ? fmt::format(", lossy: error at most {} (measured {})", h.maxError,
                                            h.measuredError)
                              : ", lossless");
    fmt::print("  octree      k = {}, m = {}, L = {} layers, {} roots, {} nodes\n", h.k, h.m,
               h.maxLayer, layout.rootCount(), h.nodeCount);
    fmt::print("  codec       {}\n\n", codecName(h.codec));
    fmt::print("  {:<10} {:>6} {:>9} {:>9} {:>9} {:>12} {:>8}\n", "level", "layer", "nodes",
               "blocks", "all-zero", "bytes", "share");
    for (const auto& l : summary.levels)
        fmt::print("  {:<10} {:>6} {:>9} {:>9} {:>9} {:>12} {:>7.1f}%\n", levelName(l.level),
                   l.level + 1, l.nodes, l.blocks, l.allZeroNodes, l.bytes,
                   100.0 * static_cast<double>(l.bytes) /
                       static_cast<double>(std::max<uint64_t>(1, summary.codeBytes)));
    fmt::print("\n  file {} ({} bytes), original {} ({} bytes): compression ratio {:.2f}:1\n",
               humanBytes(store.fileSize()), store.fileSize(), humanBytes(summary.originalBytes),
               summary.originalBytes, summary.compressionRatio);
    return 0;
}

} // namespace

Command addInfoCommand(CLI::App& fovea) {
    auto path = std::make_shared<std::string>();
    auto json = std::make_shared<bool>(false);
    CLI::App* app =
        fovea.add_subcommand("info", "Describe a store: dims, layers, nodes and bytes per layer");
    app->add_option("store", *path, "Store file")->required();
    app->add_flag("--json", *json, "Print as JSON");
    return {app, [path, json] { return runInfo(*path, *json); }};
}

} // namespace fovea::apps
