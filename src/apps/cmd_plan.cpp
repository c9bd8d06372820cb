#include "cli_util.h"
#include "commands.h"
#include "error.h"
#include "foveal_priority.h"
#include "schedule.h"
#include "store.h"
#include "store_summary.h"

#include <fmt/core.h>
#include <nlohmann/json.hpp>

namespace fovea::apps {

namespace {

struct PlanArgs {
    std::string store;
    std::string fovea;
    int64_t size = 0;
    std::string scheme = "all";
    bool keepPadding = false;
    bool json = false;
};

int runPlan(const PlanArgs& args) {
    const Store store = Store::open(args.store);
    const Layout& layout = store.layout();
    FoveaRequest request{parseTriple(args.fovea, "--fovea"), args.size};
    validateFovea(layout, request);
    std::vector<Scheme> schemes;
    if (args.scheme == "all") {
        schemes.assign(std::begin(kSchemes), std::end(kSchemes));
    } else if (args.scheme == "both") { // the thesis's two
        schemes = {Scheme::RegionBased, Scheme::CoarseToFine};
    } else if (const auto s = schemeFromName(args.scheme)) {
        schemes = {*s};
    } else {
        fail("--scheme {}: expected {}, both (the thesis's two) or all", args.scheme,
             schemeChoices());
    }
    const ScheduleOptions options{!args.keepPadding};
    const std::vector<Roi> rois = roisPerLayer(layout, request);

    nlohmann::json out = {{"store", args.store},
                          {"fovea", request.centre},
                          {"fovea_size", request.size},
                          {"skip_padding", options.skipPadding}};
    nlohmann::json roiJson = nlohmann::json::array();
    for (int i = layout.maxLayer(); i >= 0; --i) {
        const Roi& roi = rois[static_cast<size_t>(i)];
        const BlockRange b = blocksCovering(layout, i, roi);
        roiJson.push_back({{"layer", i},
                           {"begin", roi.begin},
                           {"end", roi.end},
                           {"block_level", b.level},
                           {"blocks_begin", b.begin},
                           {"blocks_end", b.end}});
    }
    out["rois"] = roiJson;
    if (!args.json) {
        fmt::print("{}: fovea ({},{},{}) size {}, {} layers{}\n", args.store, request.centre[0],
                   request.centre[1], request.centre[2], request.size, layout.maxLayer(),
                   options.skipPadding ? "" : ", padding nodes kept");
        for (const auto& r : roiJson) {
            const auto& b = r["begin"];
            const auto& e = r["end"];
            const auto& bb = r["blocks_begin"];
            const auto& be = r["blocks_end"];
            fmt::print(
                "  ROI_{}  [{},{}] x [{},{}] x [{},{}]  -> {} blocks [{},{}] x [{},{}] x [{},{}]\n",
                r["layer"].get<int>(), b[0].get<int64_t>(), e[0].get<int64_t>(),
                b[1].get<int64_t>(), e[1].get<int64_t>(), b[2].get<int64_t>(), e[2].get<int64_t>(),
                r["block_level"].get<int>() == kAverageLevel
                    ? std::string("average")
                    : fmt::format("level {}", r["block_level"].get<int>()),
                bb[0].get<int64_t>(), be[0].get<int64_t>(), bb[1].get<int64_t>(),
                be[1].get<int64_t>(), bb[2].get<int64_t>(), be[2].get<int64_t>());
        }
    }
    nlohmann::json schemesJson = nlohmann::json::array();
    for (Scheme scheme : schemes) {
        const Schedule schedule = makeSchedule(store, request, scheme, options);
        const auto rows = summarizeSchedule(store, schedule);
        nlohmann::json iterations = nlohmann::json::array();
        for (size_t i = 0; i < rows.size(); ++i)
            iterations.push_back({{"iteration", i + 1},
                                  {"nodes", rows[i].nodes},
                                  {"blocks", rows[i].blocks},
                                  {"bytes", rows[i].bytes},
                                  {"cumulative_blocks", rows[i].cumulativeBlocks},
                                  {"cumulative_bytes", rows[i].cumulativeBytes}});
        schemesJson.push_back({{"scheme", schemeName(scheme)}, {"iterations", iterations}});
        if (args.json) continue;
        fmt::print("\n  {}\n  {:>9} {:>7} {:>7} {:>10} {:>12} {:>14}\n", schemeName(scheme),
                   "iteration", "nodes", "blocks", "bytes", "total blocks", "total bytes");
        for (size_t i = 0; i < rows.size(); ++i)
            fmt::print("  {:>9} {:>7} {:>7} {:>10} {:>12} {:>14}\n", i + 1, rows[i].nodes,
                       rows[i].blocks, rows[i].bytes, rows[i].cumulativeBlocks,
                       rows[i].cumulativeBytes);
    }
    out["schemes"] = schemesJson;
    if (args.json) fmt::print("{}\n", out.dump(2));
    return 0;
}

} // namespace

Command addPlanCommand(CLI::App& fovea) {
    auto args = std::make_shared<PlanArgs>();
    CLI::App* app =
        fovea.add_subcommand("plan", "Per-iteration nodes, blocks and bytes of a fovea request");
    app->add_option("store", args->store, "Store file")->required();
    app->add_option("--fovea", args->fovea, "Fovea centre X,Y,Z in voxels")
        ->required()
        ->check(CLI::Validator(
            [](std::string& text) {
                try {
                    parseTriple(text, "--fovea");
                } catch (const Error& e) {
                    return std::string(e.what());
                }
                return std::string();
            },
            "X,Y,Z"));
    app->add_option("--fovea-size", args->size, "Fovea size in voxels")->required();
    app->add_option("--scheme", args->scheme, schemeChoices() + ", both (the thesis's two) or all")
        ->capture_default_str();
    app->add_flag("--keep-padding", args->keepPadding,
                  "Keep nodes that cover only padding (the thesis's equations exactly)");
    app->add_flag("--json", args->json, "Print as JSON");
    return {app, [args] { return runPlan(*args); }};
}

} // namespace fovea::apps
