#include "cli_util.h"
#include "commands.h"
#include "error.h"
#include "png_io.h"
#include "sdl_window.h"
#include "view_script.h"
#include "view_session.h"

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fmt/core.h>
#include <thread>

namespace fovea::apps {

namespace {

struct ViewArgs {
    std::string endpoint = "tcp://127.0.0.1:7420";
    std::string data;
    std::string stream = "default";
    std::string volume;
    std::string fovea;
    int64_t foveaSize = 50;
    std::string scheme = "region-based";
    std::string view = "0,0";
    std::string image = "512x512";
    double zoom = 1;
    std::string tf = "mri-grey";
    // A viewer renders on every core (images are the same on any number of threads).
    int threads = static_cast<int>(std::clamp(std::thread::hardware_concurrency(), 1u, 64u));
    std::string rays = "layer";
    int foveaIntervalMs = 100;
    double cacheMiB = 0;
    bool headless = false;
    bool follow = false;
    bool stillMouse = false;
    std::string frames;
    std::string script;
    double seconds = 0;
    bool json = false;
    bool noCull = false;
    bool deferSubPixel = false;
};

std::vector<std::string> overlayLines(const ViewStatus& s) {
    std::vector<std::string> lines;
    lines.push_back(fmt::format("fovea {},{},{}  size {}  {}  epoch {}", s.fovea.centre[0],
                                s.fovea.centre[1], s.fovea.centre[2], s.fovea.size,
                                schemeName(s.scheme), s.epoch));
    lines.push_back(
        s.foveaCulled > 0
            ? fmt::format("fovea at full resolution {:.0f}% ({:.0f}% culled: transparent)",
                          100 * s.foveaFullResolution, 100 * s.foveaCulled)
            : fmt::format("fovea at full resolution {:.0f}%", 100 * s.foveaFullResolution));
    std::string layers = "layers held:";
    for (size_t i = s.shellLayers.size(); i-- > 0;) {
        const auto [coarsest, finest] = s.shellLayers[i];
        if (s.shellCells[i] == 0) continue; // S_i = S_i+1 (a ROI covering its whole layer)
        const std::string name =
            i + 1 == s.shellLayers.size() ? std::string("fovea") : fmt::format("S{}", i);
        if (coarsest < 0)
            layers += fmt::format("  {} none", name);
        else if (coarsest == finest)
            layers += fmt::format("  {} {}", name, finest);
        else
            layers += fmt::format("  {} {}-{}", name, coarsest, finest);
    }
    lines.push_back(layers + fmt::format("  (of 0-{})", s.maxLayer));
    lines.push_back(fmt::format("received {} in {} nodes   frame {:.1f} ms", humanBytes(s.bytes),
                                s.nodes, s.frameMs));
    return lines;
}

int runView(const ViewArgs& args) {
    ViewSessionOptions o;
    o.client.control = args.endpoint;
    o.client.data = args.data.empty() ? dataEndpointFor(args.endpoint) : args.data;
    o.client.name = "fovea view";
    if (!(args.cacheMiB >= 0 && args.cacheMiB < 1 << 24))
        fail("--cache-mib {}: expected 0 (no limit) to 2^24", args.cacheMiB);
    o.client.cacheBudget = static_cast<int64_t>(args.cacheMiB * 1024 * 1024);
    o.stream = args.stream;
    o.volume = args.volume;
    o.follow = args.follow;
    if (args.follow && !args.fovea.empty()) fail("--follow watches the stream's fovea: no --fovea");
    // A watcher cannot know when the stream is done: someone else decides where it goes.
    if (args.follow && args.headless && args.seconds <= 0)
        fail("--follow --headless runs until --seconds: give it");
    if (!args.fovea.empty())
        o.fovea = FoveaRequest{parseTriple(args.fovea, "--fovea"), args.foveaSize};
    const auto scheme = schemeFromName(args.scheme);
    if (!scheme) fail("--scheme {}: expected {}", args.scheme, schemeChoices());
    o.scheme = *scheme;
    o.view = parseViewOptions(args.view, args.image, args.zoom);
    o.tf = loadTransferFunction(args.tf);
    o.cull = !args.noCull;
    o.deferSubPixel = args.deferSubPixel;
    if (args.threads < 1 || args.threads > 64) fail("--threads {}: expected 1 to 64", args.threads);
    o.render.threads = args.threads;
    o.render.coarseRays = parseRays(args.rays);
    if (args.foveaIntervalMs < 0) fail("--fovea-interval {}: must be >= 0", args.foveaIntervalMs);
    o.foveaInterval = std::chrono::milliseconds(args.foveaIntervalMs);
    if (args.seconds < 0) fail("--seconds {}: must be >= 0", args.seconds);
    const std::vector<ScriptStep> script =
        args.script.empty() ? std::vector<ScriptStep>{} : loadScript(args.script);
    if (!args.frames.empty()) std::filesystem::create_directories(args.frames);

    // The script's steps at time 0 are where the session starts: no request for anything else
    // goes out first.
    size_t nextStep = 0;
    for (; nextStep < script.size() && script[nextStep].at.count() == 0; ++nextStep) {
        const ScriptStep& s = script[nextStep];
        if (s.centre) o.fovea = FoveaRequest{*s.centre, o.fovea ? o.fovea->size : args.foveaSize};
        if (s.size) o.fovea = FoveaRequest{o.fovea ? o.fovea->centre : Dims{-1, -1, -1}, *s.size};
        if (s.scheme) o.scheme = *s.scheme;
        if (s.view) std::tie(o.view.yawDegrees, o.view.pitchDegrees) = *s.view;
        if (s.tf) o.tf = loadTransferFunction(*s.tf);
    }
    if (o.fovea && o.fovea->centre[0] < 0)
        fail("{}: a size at time 0 needs a fovea centre too", args.script);

    SdlWindow window("Fovea: " + args.endpoint, o.view.width, o.view.height,
                     args.headless ? "dummy" : "");
    ViewSession session(std::move(o));
    session.start();

    const std::atomic<bool>& stopRequested = stopOnSignals();

    using Clock = std::chrono::steady_clock;
    const Clock::time_point t0 = Clock::now();
    bool followMouse = !args.stillMouse, overlay = true;
    const std::vector<std::string_view> presets = transferFunctionPresetNames();
    size_t preset = 0;
    while (!stopRequested) {
        const auto elapsed =
            std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - t0);
        for (; nextStep < script.size() && script[nextStep].at <= elapsed; ++nextStep) {
            const ScriptStep& s = script[nextStep];
            if (s.centre) session.moveFovea(*s.centre);
            if (s.size) session.resizeFovea(*s.size);
            if (s.scheme) session.setScheme(*s.scheme);
            if (s.view) {
                View v = session.view();
                std::tie(v.yawDegrees, v.pitchDegrees) = *s.view;
                session.setView(v);
            }
            if (s.tf) session.setTransferFunction(loadTransferFunction(*s.tf));
        }
        if (args.seconds > 0 && elapsed.count() >= args.seconds * 1e3) break;
        if (args.headless && !args.follow && nextStep == script.size() && session.complete()) break;

        std::chrono::milliseconds timeout{16};
        if (nextStep < script.size())
            timeout =
                std::clamp(script[nextStep].at - elapsed, std::chrono::milliseconds(0), timeout);
        const bool frame = session.step(timeout);
        if (frame && !args.frames.empty())
            writePng(fmt::format("{}/frame-{:06d}.png", args.frames, session.frames()),
                     session.image());
        if (frame)
            window.present(session.image(),
                           overlay ? overlayLines(session.status()) : std::vector<std::string>{});
        if (args.headless) continue;
        const WindowInput in = window.poll();
        if (in.quit) break;
        if (in.mouseMoved && followMouse)
            session.moveFovea(session.voxelAtPixel(in.mouseX, in.mouseY));
        if (in.wheel != 0)
            session.resizeFovea(std::max<int64_t>(1, session.fovea().size + 4 * in.wheel));
        if (in.toggleScheme) session.setScheme(nextScheme(session.scheme()));
        if (in.nextTransferFunction) {
            preset = (preset + 1) % presets.size();
            session.setTransferFunction(transferFunctionPreset(presets[preset]));
        }
        if (in.toggleFollowMouse) followMouse = !followMouse;
        if (in.toggleOverlay) overlay = !overlay;
        if ((in.toggleOverlay || in.exposed) && session.frames() > 0)
            window.present(session.image(),
                           overlay ? overlayLines(session.status()) : std::vector<std::string>{});
        if (in.yawStep != 0 || in.pitchStep != 0) {
            View v = session.view();
            v.yawDegrees += in.yawStep;
            v.pitchDegrees = std::clamp(v.pitchDegrees + in.pitchStep, -89.0, 89.0);
            session.setView(v);
        }
    }
    nlohmann::json summary = session.summary();
    summary["video_driver"] = window.driver();
    if (!args.frames.empty()) summary["frames_dir"] = args.frames;
    if (args.headless || args.json) {
        fmt::print("{}\n", summary.dump(2));
    } else {
        fmt::print("{} frames, {} nodes, {}; last frame {}\n", summary["frames"].get<uint64_t>(),
                   summary["nodes"].get<uint64_t>(), humanBytes(summary["bytes"].get<uint64_t>()),
                   summary["last_frame_hash"].get<std::string>());
    }
    return 0;
}

} // namespace

Command addViewCommand(CLI::App& fovea) {
    auto args = std::make_shared<ViewArgs>();
    CLI::App* app = fovea.add_subcommand(
        "view", "Watch a stream: an SDL window (or --headless PNG frames) of the progressive "
                "image, the fovea following the mouse");
    app->add_option("endpoint", args->endpoint, "The server's control endpoint")
        ->capture_default_str();
    app->add_option("--data", args->data, "The server's data endpoint (default: control port + 1)");
    app->add_option("--stream", args->stream, "Stream to join (created if new)")
        ->capture_default_str();
    app->add_option("--volume", args->volume, "Volume of a new stream (default: the first)");
    app->add_option("--fovea", args->fovea,
                    "Start at this centre X,Y,Z (default: the stream's, or the volume's centre)");
    app->add_option("--fovea-size", args->foveaSize, "Fovea size")->capture_default_str();
    app->add_option("--scheme", args->scheme, schemeChoices())->capture_default_str();
    app->add_option("--view", args->view, "Yaw,pitch in degrees")->capture_default_str();
    app->add_option("--image", args->image, "Image size WIDTHxHEIGHT")->capture_default_str();
    app->add_option("--zoom", args->zoom, "1 fits the volume's largest side");
    app->add_option("--tf", args->tf, "Transfer function preset or JSON file")
        ->capture_default_str();
    app->add_flag("--no-cull", args->noCull,
                  "Do not send the transfer function: every node comes, transparent ones too");
    app->add_flag("--defer-subpixel", args->deferSubPixel,
                  "Send the pixel size: nodes finer than a pixel come last");
    app->add_option("--rays", args->rays, kRaysHelp);
    app->add_option("--threads", args->threads, "Render threads (default: the cores)")
        ->capture_default_str();
    app->add_option("--fovea-interval", args->foveaIntervalMs,
                    "At most one fovea request per this many ms")
        ->capture_default_str();
    app->add_option("--cache-mib", args->cacheMiB,
                    "Decoded nodes kept, in MiB (0: no limit); far, fine nodes go first");
    app->add_flag("--follow", args->follow,
                  "Watch the fovea other viewers of the stream set; never set one unasked");
    app->add_flag("--still-mouse", args->stillMouse,
                  "The fovea does not follow the mouse until the f key (for demos, screenshots)");
    app->add_flag("--headless", args->headless,
                  "No window (SDL's dummy driver): end when the schedule is complete");
    app->add_option("--frames", args->frames, "Write every frame as DIR/frame-NNNNNN.png");
    app->add_option("--script", args->script, "Timed fovea moves and view changes (see docs)");
    app->add_option("--seconds", args->seconds, "End after this many seconds");
    app->add_flag("--json", args->json, "Print the JSON summary (headless runs always do)");
    return {app, [args] { return runView(*args); }};
}

} // namespace fovea::apps
