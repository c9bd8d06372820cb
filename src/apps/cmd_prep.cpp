#include "cli_util.h"
#include "commands.h"
#include "error.h"
#include "phantoms.h"
#include "prep.h"
#include "progress_bar.h"
#include "readers.h"

#include <fmt/core.h>
#include <memory>
#include <nlohmann/json.hpp>

namespace fovea::apps {

namespace {

struct PrepArgs {
    std::string input;
    std::string output;
    std::string transform = "lifting";
    std::string codec = "context";
    std::string pad = "zero";
    int k = 8;
    int m = 16;
    int layers = -1;
    int maxError = 0;
    bool quiet = false;
    bool json = false;
};

std::unique_ptr<VolumeSource> openInput(const std::string& input) {
    if (isPhantomSpec(input)) return makePhantom(parsePhantomSpec(input));
    return openVolume(input);
}

int runPrep(const PrepArgs& args) {
    PrepOptions options;
    options.layout = LayoutParams{args.k, args.m, args.layers};
    const auto transform = transformFromName(args.transform);
    if (!transform) fail("--transform {}: expected lifting or thesis", args.transform);
    options.transform = *transform;
    const auto codec = codecFromName(args.codec);
    if (!codec) fail("--codec {}: expected context or rle", args.codec);
    options.codec = *codec;
    if (args.pad != "zero" && args.pad != "edge") fail("--pad {}: expected zero or edge", args.pad);
    options.pad = args.pad == "zero" ? PadMode::Zero : PadMode::Edge;
    options.maxError = args.maxError;

    auto source = openInput(args.input);
    const VolumeInfo& info = source->info();
    ProgressBar bar("prep", stderr);
    if (!args.quiet)
        options.progress = [&](const PrepProgress& p) {
            const double mb =
                static_cast<double>(p.voxelsDone) * voxelTypeBytes(info.sourceType) / 1e6;
            bar.update(p.rootsDone, p.rootCount,
                       fmt::format("root {}/{}  {:.1f} MB/s", p.rootsDone, p.rootCount,
                                   p.seconds > 0 ? mb / p.seconds : 0.0));
        };
    const PrepReport report = prepareStore(*source, args.output, options);
    bar.finish();

    const double sourceBytes =
        static_cast<double>(report.originalVoxels) * voxelTypeBytes(info.sourceType);
    const double throughput = sourceBytes / 1e6 / report.seconds;
    if (args.json) {
        nlohmann::json j = {
            {"input", args.input},
            {"output", args.output},
            {"dims", info.dims},
            {"padded", report.layout.padded()},
            {"layers", report.layout.maxLayer()},
            {"coefficient_bits", report.coefficientBits},
            {"store_bytes", report.storeBytes},
            {"source_bytes", sourceBytes},
            {"seconds", report.seconds},
            {"mb_per_s", throughput},
            {"peak_rss_bytes", peakRssBytes()},
            {"max_error", args.maxError},
            {"measured_error", report.measuredError},
            {"roots_refined", report.rootsRefined},
        };
        fmt::print("{}\n", j.dump(2));
    } else {
        fmt::print("{}: {}x{}x{} {} -> {} ({} layers, padded {}x{}x{}, {}-bit {} coefficients, {} "
                   "codec)\n",
                   args.output, info.dims[0], info.dims[1], info.dims[2],
                   voxelTypeName(info.sourceType), humanBytes(report.storeBytes),
                   report.layout.maxLayer(), report.layout.padded()[0], report.layout.padded()[1],
                   report.layout.padded()[2], report.coefficientBits, args.transform, args.codec);
        fmt::print("  {:.2f} s, {:.1f} MB/s of voxels, ratio {:.2f}:1, peak RSS {}\n",
                   report.seconds, throughput, sourceBytes / static_cast<double>(report.storeBytes),
                   humanBytes(peakRssBytes()));
        if (args.maxError > 0)
            fmt::print("  lossy: every voxel within {} of the original (largest error {}; {} of "
                       "{} roots needed finer steps)\n",
                       args.maxError, report.measuredError, report.rootsRefined,
                       report.layout.rootCount());
    }
    return 0;
}

} // namespace

Command addPrepCommand(CLI::App& fovea) {
    auto args = std::make_shared<PrepArgs>();
    CLI::App* app = fovea.add_subcommand(
        "prep", "Prepare a volume (file or phantom spec) into a wavelet store");
    app->add_option("input", args->input,
                    "Volume file (.nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, .json) or a phantom "
                    "spec such as marschner-lobb:64x64x64:u8")
        ->required();
    app->add_option("output", args->output, "Store file to write")->required();
    app->add_option("--transform", args->transform, "Integer Haar variant: lifting or thesis")
        ->capture_default_str();
    app->add_option("--codec", args->codec, "Node codec: context or rle")->capture_default_str();
    app->add_option("--pad", args->pad, "Padding to the root grid: zero or edge")
        ->capture_default_str();
    app->add_option("-k,--block", args->k, "Block side k (coefficients per axis)")
        ->capture_default_str();
    app->add_option("-m,--average-size", args->m, "Largest average-image side m")
        ->capture_default_str();
    app->add_option("--layers", args->layers, "Number of layers L (default: derived from m)");
    app->add_option("--max-error", args->maxError,
                    "Lossy mode: largest error per voxel, in voxel units (0 = lossless)")
        ->capture_default_str();
    app->add_flag("-q,--quiet", args->quiet, "No progress bar");
    app->add_flag("--json", args->json, "Print the report as JSON");
    return {app, [args] { return runPrep(*args); }};
}

} // namespace fovea::apps
