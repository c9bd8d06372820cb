#include "cli_util.h"
#include "commands.h"
#include "error.h"
#include "foveal_priority.h"
#include "foveated_render.h"
#include "metrics.h"
#include "png_io.h"
#include "raycast.h"
#include "reconstruct.h"
#include "store.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fmt/core.h>
#include <fmt/os.h>
#include <tuple>

namespace fovea::apps {

namespace {

struct BenchRenderArgs {
    std::string store;
    std::string fovea = "100,105,75";
    int64_t foveaSize = 50;
    std::string view = "0,0";
    int size = 256;
    std::string tf = "mri-grey";
    std::string csv;
    std::string frames;
    int repeats = 3;
    bool perNode = false;
    std::string rays = "full";
};

// One row of the table: an image after some nodes, against the truth.
struct CurvePoint {
    int64_t bytes = 0;
    double fovealRmse = 0;
};

// The error a step curve shows at `bytes`: that of its last point at or below them (the
// blank image's before its first).
double errorAt(const std::vector<CurvePoint>& curve, int64_t bytes, double blank) {
    double e = blank;
    for (const CurvePoint& p : curve)
        if (p.bytes <= bytes) e = p.fovealRmse;
    return e;
}

// One node per iteration, each remembering the iteration it came from, so that every node's
// image is measured.
Schedule splitIntoNodes(const Schedule& schedule, std::vector<int>& from) {
    Schedule out;
    out.scheme = schedule.scheme;
    from.clear();
    for (size_t i = 0; i < schedule.iterations.size(); ++i)
        for (const NodeKey& key : schedule.iterations[i]) {
            out.iterations.push_back({key});
            from.push_back(static_cast<int>(i + 1));
        }
    return out;
}

// Accuracy against speed and bytes: each scheme's iterations, each image against the ray-cast
// truth of the whole volume, over the whole image and over the fovea's projected window.
int runBenchRender(const BenchRenderArgs& args) {
    const Store store = Store::open(args.store);
    const Layout& layout = store.layout();
    const FoveaRequest request{parseTriple(args.fovea, "--fovea"), args.foveaSize};
    validateFovea(layout, request);
    View view;
    std::tie(view.yawDegrees, view.pitchDegrees) = parseAngles(args.view, "--view");
    view.width = view.height = args.size;
    validateView(view);
    if (args.repeats < 1 || args.repeats > 100)
        fail("--repeats {}: expected 1 to 100", args.repeats);
    const TransferFunction tf = loadTransferFunction(args.tf);
    RenderOptions options;
    options.coarseRays = parseRays(args.rays);

    const Volume full = reconstructLayer(store, layout.maxLayer());
    const Image truth = raycast(full, tf, view, {});
    const Camera cam = makeCamera(view, layout.dims(), store.header().spacing);
    const PixelWindow window = projectBox(cam, shellBoxes(layout, request).back());
    if (window.empty()) fail("the fovea falls outside the image at this view");
    const FovealWeighting weighting = fovealWeightingFor(cam, request, window);
    if (!args.frames.empty()) {
        std::filesystem::create_directories(args.frames);
        writePng(args.frames + "/truth.png", truth);
    }

    std::FILE* out = stdout;
    std::FILE* file = nullptr;
    if (!args.csv.empty()) {
        file = std::fopen(args.csv.c_str(), "w");
        if (!file) fail("{}: cannot write", args.csv);
        out = file;
    }
    fmt::print(out,
               "scheme,iteration,nodes,blocks,bytes,render_ms,psnr_image,psnr_fovea,ssim_image,"
               "ssim_fovea,foveal_rmse,parts_rendered\n");
    fmt::print(stderr,
               "{}: fovea ({},{},{}) size {}, {}x{} yaw {} pitch {}, {}; fovea window "
               "[{},{})x[{},{})\n",
               args.store, request.centre[0], request.centre[1], request.centre[2], request.size,
               view.width, view.height, view.yawDegrees, view.pitchDegrees, tf.name, window.x0,
               window.x1, window.y0, window.y1);
    const Image blank(view.width, view.height);
    const double blankError = fovealWeightedError(blank, truth, weighting);
    const std::vector<NodeKey> fullFovea =
        makeSchedule(layout, request, Scheme::RegionBased).iterations.front();
    std::vector<std::vector<CurvePoint>> curves;
    for (Scheme scheme : kSchemes) {
        const Schedule planned = makeSchedule(store, request, scheme);
        std::vector<int> from;
        const Schedule schedule = args.perNode ? splitIntoNodes(planned, from) : planned;
        fmt::print(stderr, "{}: first image after {} bytes, full-resolution fovea after {}\n",
                   schemeName(scheme), bytesUntilHeld(store, planned, planned.iterations.front()),
                   bytesUntilHeld(store, planned, fullFovea));
        curves.emplace_back();
        // Render times are the fastest of a few runs (a shared machine); images are the same
        // every run.
        std::vector<double> best;
        std::vector<IterationReport> reports;
        std::vector<Image> images;
        for (int rep = 0; rep < args.repeats; ++rep) {
            size_t i = 0;
            renderSchedule(store, schedule, request, tf, view, options, -1,
                           [&](const IterationReport& rep1, const Image& image) {
                               if (best.size() <= i) {
                                   best.push_back(rep1.renderSeconds);
                                   reports.push_back(rep1);
                                   images.push_back(image);
                               } else {
                                   best[i] = std::min(best[i], rep1.renderSeconds);
                               }
                               ++i;
                           });
        }
        for (size_t i = 0; i < reports.size(); ++i) {
            const IterationReport& rep = reports[i];
            const int iteration = args.perNode ? from[i] : rep.iteration;
            const double foveal = fovealWeightedError(images[i], truth, weighting);
            curves.back().push_back({rep.bytes, foveal});
            fmt::print(out, "{},{},{},{},{},{:.3f},{:.3f},{:.3f},{:.5f},{:.5f},{:.6f},{}\n",
                       schemeName(scheme), iteration, rep.nodes, rep.blocks, rep.bytes,
                       best[i] * 1e3, psnr(images[i], truth), psnr(images[i], truth, window),
                       ssim(images[i], truth), ssim(images[i], truth, window), foveal,
                       rep.update.partsRendered);
            const bool lastOfIteration =
                !args.perNode || i + 1 == reports.size() || from[i + 1] != iteration;
            if (!args.frames.empty() && lastOfIteration)
                writePng(fmt::format("{}/{}-{}.png", args.frames, schemeName(scheme), iteration),
                         images[i]);
        }
    }
    if (file) std::fclose(file);
    // Is each of our step curves at or under each thesis scheme's at every byte count where
    // any curve steps?
    std::vector<int64_t> steps;
    for (const auto& curve : curves)
        for (const CurvePoint& p : curve) steps.push_back(p.bytes);
    std::sort(steps.begin(), steps.end());
    steps.erase(std::unique(steps.begin(), steps.end()), steps.end());
    for (size_t ours = 0; ours < curves.size(); ++ours) {
        if (!ordersByGain(kSchemes[ours])) continue;
        for (size_t other = 0; other < curves.size(); ++other) {
            if (ordersByGain(kSchemes[other])) continue;
            int64_t above = 0, worstAt = 0;
            double worst = 0;
            for (const int64_t b : steps) {
                const double excess =
                    errorAt(curves[ours], b, blankError) - errorAt(curves[other], b, blankError);
                if (excess > 0) ++above;
                if (excess > worst) {
                    worst = excess;
                    worstAt = b;
                }
            }
            fmt::print(stderr, "{} against {}: above it at {} of {} step points{}\n",
                       schemeName(kSchemes[ours]), schemeName(kSchemes[other]), above, steps.size(),
                       above ? fmt::format(" (most by {:.6f} at {} bytes)", worst, worstAt) : "");
        }
    }
    return 0;
}

} // namespace

Command addBenchCommand(CLI::App& fovea) {
    CLI::App* app = fovea.add_subcommand("bench", "Experiments: accuracy against time and bytes");
    app->require_subcommand(1);
    auto args = std::make_shared<BenchRenderArgs>();
    CLI::App* render = app->add_subcommand(
        "render", "Per iteration of every scheme: bytes, render time, PSNR/SSIM against the truth");
    render->add_option("store", args->store, "Store file")->required();
    render->add_option("--fovea", args->fovea, "Fovea centre X,Y,Z");
    render->add_option("--fovea-size", args->foveaSize, "Fovea size");
    render->add_option("--view", args->view, "Yaw,pitch in degrees");
    render->add_option("--size", args->size, "Image side in pixels");
    render->add_option("--tf", args->tf, "Transfer function preset or JSON file");
    render->add_option("--csv", args->csv, "Write the table here (default: standard output)");
    render->add_option("--frames", args->frames, "Write each iteration's image here as PNG");
    render->add_option("--repeats", args->repeats, "Runs; render times are the fastest");
    render->add_option("--rays", args->rays, kBenchRaysHelp);
    render->add_flag("--per-node", args->perNode,
                     "A row after every node, not every iteration (the finest step curve)");
    auto thesis = std::make_shared<std::function<int()>>();
    addBenchThesisCommand(*app, *thesis);
    return {app, [args, render, thesis] {
                if (render->parsed()) return runBenchRender(*args);
                return (*thesis)();
            }};
}

} // namespace fovea::apps
