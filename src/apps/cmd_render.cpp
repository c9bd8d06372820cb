#include "cli_util.h"
#include "commands.h"
#include "error.h"
#include "foveal_priority.h"
#include "foveated_render.h"
#include "metrics.h"
#include "phantoms.h"
#include "png_io.h"
#include "raycast.h"
#include "readers.h"
#include "reconstruct.h"
#include "store.h"

#include <chrono>
#include <cmath>
#include <cstring>
#include <fmt/core.h>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>

namespace fovea::apps {

namespace {

struct RenderArgs {
    std::string input;
    std::string view = "0,0";
    std::string image = "512x512";
    double zoom = 1;
    std::string tf = "mri-grey";
    std::string mode;
    std::string fovea;
    int64_t foveaSize = 50;
    std::string scheme = "region-based";
    int iterations = -1;
    std::string method = "shear-warp";
    std::string out;
    std::string truth;
    double termination = 1.0 / 512;
    std::string rays = "layer";
    int threads = 1;
    bool json = false;
};

bool isStoreFile(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    char magic[sizeof kStoreMagic] = {};
    return in.read(magic, sizeof magic) && std::memcmp(magic, kStoreMagic, sizeof magic) == 0;
}

double secondsSince(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

int runRender(const RenderArgs& args) {
    const View view = parseViewOptions(args.view, args.image, args.zoom);
    TransferFunction tf = loadTransferFunction(args.tf);
    if (!args.mode.empty()) {
        if (args.mode == "ea")
            tf.mode = RenderMode::EmissionAbsorption;
        else if (args.mode == "mip")
            tf.mode = RenderMode::Mip;
        else if (args.mode == "xray")
            tf.mode = RenderMode::Xray;
        else
            fail("--mode {}: expected ea, mip or xray", args.mode);
    }
    if (args.method != "shear-warp" && args.method != "raycast")
        fail("--method {}: expected shear-warp or raycast", args.method);
    if (args.threads < 1 || args.threads > 64) fail("--threads {}: expected 1 to 64", args.threads);
    if (!(args.termination >= 0 && args.termination < 1))
        fail("--termination {}: expected a transmittance in [0, 1)", args.termination);
    RenderOptions options;
    options.terminationTransmittance = args.termination;
    options.threads = args.threads;
    options.coarseRays = parseRays(args.rays);
    RaycastOptions rayOptions;
    rayOptions.terminationTransmittance = args.termination;
    rayOptions.threads = args.threads;

    nlohmann::json out = {{"input", args.input},
                          {"image", {view.width, view.height}},
                          {"view", {view.yawDegrees, view.pitchDegrees}},
                          {"tf", tf.name},
                          {"mode", renderModeName(tf.mode)},
                          {"method", args.method}};
    const bool store = isStoreFile(args.input);
    std::optional<Store> opened;
    Image image;
    std::optional<Volume> volume; // full resolution, for the ray caster and the truth
    std::optional<PixelWindow> foveaWindow;
    auto fullVolume = [&]() -> const Volume& {
        if (!volume) {
            if (opened) {
                volume = reconstructLayer(*opened, opened->layout().maxLayer());
            } else {
                auto source = isPhantomSpec(args.input) ? makePhantom(parsePhantomSpec(args.input))
                                                        : openVolume(args.input);
                volume = readAll(*source);
            }
        }
        return *volume;
    };
    const auto t0 = std::chrono::steady_clock::now();
    if (store) opened = Store::open(args.input);
    if (!args.fovea.empty()) {
        if (!opened) fail("--fovea needs a store: prepare {} with `fovea prep` first", args.input);
        if (args.method != "shear-warp")
            fail("--fovea renders progressively, which --method {} does not", args.method);
        const Layout& layout = opened->layout();
        const FoveaRequest request{parseTriple(args.fovea, "--fovea"), args.foveaSize};
        validateFovea(layout, request);
        const auto scheme = schemeFromName(args.scheme);
        if (!scheme) fail("--scheme {}: expected {}", args.scheme, schemeChoices());
        const Schedule schedule = makeSchedule(*opened, request, *scheme);
        if (args.iterations == 0 || args.iterations < -1)
            fail("--iterations {}: expected 1 to {}", args.iterations, schedule.iterations.size());
        nlohmann::json steps = nlohmann::json::array();
        renderSchedule(*opened, schedule, request, tf, view, options, args.iterations,
                       [&](const IterationReport& r, const Image& frame) {
                           steps.push_back({{"iteration", r.iteration},
                                            {"nodes", r.nodes},
                                            {"blocks", r.blocks},
                                            {"bytes", r.bytes},
                                            {"decode_ms", r.decodeSeconds * 1e3},
                                            {"render_ms", r.renderSeconds * 1e3},
                                            {"parts_rendered", r.update.partsRendered}});
                           image = frame;
                       });
        const Camera cam = makeCamera(view, layout.dims(), opened->header().spacing);
        const PixelWindow w = projectBox(cam, shellBoxes(layout, request).back());
        if (!w.empty()) foveaWindow = w;
        out["fovea"] = request.centre;
        out["fovea_size"] = request.size;
        out["scheme"] = schemeName(*scheme);
        out["rays"] = args.rays;
        out["iterations"] = steps;
        out["of_iterations"] = schedule.iterations.size();
    } else if (args.method == "raycast") {
        image = raycast(fullVolume(), tf, view, rayOptions);
    } else if (opened) {
        image = renderWholeStore(*opened, tf, view, options);
    } else {
        const Volume& v = fullVolume();
        image = renderShearWarp(LayeredVolume::fromVolume(v, Layout(v.info.dims, {})), tf, view,
                                options);
    }
    out["seconds"] = secondsSince(t0);
    writePng(args.out, image);
    out["out"] = args.out;

    if (!args.truth.empty()) {
        const Image truth = raycast(fullVolume(), tf, view, rayOptions);
        writePng(args.truth, truth);
        out["truth"] = args.truth;
        out["psnr"] = psnr(image, truth);
        out["ssim"] = ssim(image, truth);
        if (foveaWindow) {
            out["psnr_fovea"] = psnr(image, truth, foveaWindow);
            out["ssim_fovea"] = ssim(image, truth, foveaWindow);
        }
    }

    if (args.json) {
        fmt::print("{}\n", out.dump(2));
        return 0;
    }
    fmt::print("{}: {}x{} {} of {} ({}, {}), yaw {} pitch {}, {:.1f} ms\n", args.out, view.width,
               view.height, args.method, args.input, tf.name, renderModeName(tf.mode),
               view.yawDegrees, view.pitchDegrees, out["seconds"].get<double>() * 1e3);
    if (out.contains("iterations"))
        for (const auto& s : out["iterations"])
            fmt::print("  iteration {}: {} nodes, {} blocks, {} bytes, render {:.2f} ms\n",
                       s["iteration"].get<int>(), s["nodes"].get<int64_t>(),
                       s["blocks"].get<int64_t>(), s["bytes"].get<int64_t>(),
                       s["render_ms"].get<double>());
    if (out.contains("psnr")) {
        fmt::print("  against the ray-cast truth ({}): PSNR {:.2f} dB, SSIM {:.4f}", args.truth,
                   out["psnr"].get<double>(), out["ssim"].get<double>());
        if (out.contains("psnr_fovea"))
            fmt::print("; in the fovea PSNR {:.2f} dB, SSIM {:.4f}",
                       out["psnr_fovea"].get<double>(), out["ssim_fovea"].get<double>());
        fmt::print("\n");
    }
    return 0;
}

} // namespace

Command addRenderCommand(CLI::App& fovea) {
    auto args = std::make_shared<RenderArgs>();
    CLI::App* app = fovea.add_subcommand(
        "render", "Render a store (progressively, with a fovea) or a volume to a PNG image");
    app->add_option("input", args->input, "Store (.fvs), volume file or phantom spec")->required();
    app->add_option("--out", args->out, "PNG image to write")->required();
    app->add_option("--view", args->view, "Yaw,pitch in degrees (0,0 looks along +z)");
    app->add_option("--image", args->image, "Image size WIDTHxHEIGHT");
    app->add_option("--zoom", args->zoom, "1 fits the volume's largest side into the image");
    app->add_option("--tf", args->tf,
                    "Transfer function: mri-grey, mri-skin, mri-brain, ct-bone, ct-soft-tissue or "
                    "a JSON file");
    app->add_option("--mode", args->mode, "ea (default of the preset), mip or xray");
    app->add_option("--fovea", args->fovea, "Fovea centre X,Y,Z: render progressively (a store)");
    app->add_option("--fovea-size", args->foveaSize, "Fovea size (ROI side in every layer)");
    app->add_option("--scheme", args->scheme, schemeChoices());
    app->add_option("--iterations", args->iterations, "Stop after this many iterations");
    app->add_option("--method", args->method, "shear-warp (default) or raycast (the truth)");
    app->add_option("--truth", args->truth,
                    "Also write the ray-cast truth here and print PSNR/SSIM against it");
    app->add_option("--termination", args->termination,
                    "Stop a ray below this transmittance (0: composite every sample)");
    app->add_option("--threads", args->threads, "Render threads");
    app->add_option("--rays", args->rays, kRaysHelp);
    app->add_flag("--json", args->json, "Print a JSON report");
    return {app, [args] { return runRender(*args); }};
}

} // namespace fovea::apps
