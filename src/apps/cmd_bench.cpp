#include "cli_util.h"
#include "commands.h"
#include "error.h"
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
};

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

    const Volume full = reconstructLayer(store, layout.maxLayer());
    const Image truth = raycast(full, tf, view, {});
    const Camera cam = makeCamera(view, layout.dims(), store.header().spacing);
    const PixelWindow window = projectBox(cam, shellBoxes(layout, request).back());
    if (window.empty()) fail("the fovea falls outside the image at this view");
    const auto centre = projectToImage(cam, {static_cast<double>(request.centre[0]),
                                             static_cast<double>(request.centre[1]),
                                             static_cast<double>(request.centre[2])});
    const FovealWeighting weighting{
        centre[0], centre[1],
        std::max(1.0, 0.5 * std::max(window.x1 - window.x0, window.y1 - window.y0))};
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
    for (Scheme scheme : {Scheme::RegionBased, Scheme::CoarseToFine}) {
        const Schedule schedule = makeSchedule(layout, request, scheme);
        // Render times are the fastest of a few runs (a shared machine); images are the same
        // every run.
        std::vector<double> best;
        std::vector<IterationReport> reports;
        std::vector<Image> images;
        for (int rep = 0; rep < args.repeats; ++rep) {
            size_t i = 0;
            renderSchedule(store, schedule, request, tf, view, {}, -1,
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
            fmt::print(out, "{},{},{},{},{},{:.3f},{:.3f},{:.3f},{:.5f},{:.5f},{:.6f},{}\n",
                       schemeName(scheme), rep.iteration, rep.nodes, rep.blocks, rep.bytes,
                       best[i] * 1e3, psnr(images[i], truth), psnr(images[i], truth, window),
                       ssim(images[i], truth), ssim(images[i], truth, window),
                       fovealWeightedError(images[i], truth, weighting), rep.update.partsRendered);
            if (!args.frames.empty())
                writePng(
                    fmt::format("{}/{}-{}.png", args.frames, schemeName(scheme), rep.iteration),
                    images[i]);
        }
    }
    if (file) std::fclose(file);
    return 0;
}

} // namespace

Command addBenchCommand(CLI::App& fovea) {
    CLI::App* app = fovea.add_subcommand("bench", "Experiments: accuracy against time and bytes");
    app->require_subcommand(1);
    auto args = std::make_shared<BenchRenderArgs>();
    CLI::App* render = app->add_subcommand(
        "render", "Per iteration of both schemes: bytes, render time, PSNR/SSIM against the truth");
    render->add_option("store", args->store, "Store file")->required();
    render->add_option("--fovea", args->fovea, "Fovea centre X,Y,Z");
    render->add_option("--fovea-size", args->foveaSize, "Fovea size");
    render->add_option("--view", args->view, "Yaw,pitch in degrees");
    render->add_option("--size", args->size, "Image side in pixels");
    render->add_option("--tf", args->tf, "Transfer function preset or JSON file");
    render->add_option("--csv", args->csv, "Write the table here (default: standard output)");
    render->add_option("--frames", args->frames, "Write each iteration's image here as PNG");
    render->add_option("--repeats", args->repeats, "Runs; render times are the fastest");
    auto thesis = std::make_shared<std::function<int()>>();
    addBenchThesisCommand(*app, *thesis);
    return {app, [args, render, thesis] {
                if (render->parsed()) return runBenchRender(*args);
                return (*thesis)();
            }};
}

} // namespace fovea::apps
