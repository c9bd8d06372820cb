#include "cli_util.h"
#include "commands.h"
#include "error.h"
#include "metrics.h"
#include "pacing.h"
#include "png_io.h"
#include "progressive.h"
#include "replay.h"

#include <filesystem>
#include <fmt/core.h>
#include <nlohmann/json.hpp>
#include <optional>

namespace fovea::apps {

namespace {

struct ReplayArgs {
    std::string recording;
    std::string frames;
    std::string view = "0,0";
    std::string image = "512x512";
    double zoom = 1;
    std::string tf = "mri-grey";
    int threads = 1;
    std::string rays = "layer";
    int frameMs = 33;
    std::string pace = "fast";
    std::string rate;
};

int runReplay(const ReplayArgs& args) {
    const View view = parseViewOptions(args.view, args.image, args.zoom);
    const TransferFunction tf = loadTransferFunction(args.tf);
    if (args.threads < 1 || args.threads > 64) fail("--threads {}: expected 1 to 64", args.threads);
    if (args.frameMs < 1) fail("--frame-ms {}: must be at least 1", args.frameMs);
    transport::ReplayOptions options;
    options.frameInterval = std::chrono::milliseconds(args.frameMs);
    if (args.pace == "fast")
        options.pace = transport::ReplayOptions::Pace::Fast;
    else if (args.pace == "recorded")
        options.pace = transport::ReplayOptions::Pace::AsRecorded;
    else
        fail("--pace {}: expected fast or recorded", args.pace);
    if (!args.rate.empty()) options.bytesPerSecond = transport::parseRate(args.rate);
    RenderOptions render;
    render.threads = args.threads;
    render.coarseRays = parseRays(args.rays);
    if (!args.frames.empty()) std::filesystem::create_directories(args.frames);

    transport::RecordingReader reader(args.recording);
    transport::NodeIngest ingest(reader.volume());
    ProgressiveRenderer renderer(tf, view, render);
    std::optional<uint32_t> epoch; // of the fovea the shells are for; none yet
    nlohmann::json frames = nlohmann::json::array();
    uint64_t lastHash = 0;
    const transport::ReplayStats stats = transport::replay(
        reader, ingest, options, [&](const transport::NodeIngest& in, uint64_t ns) {
            // The shells follow the stream's fovea, as a viewer of the stream did; a stream
            // that never named one is split around its centre (the image is the same).
            const auto& fovea = in.streamFovea();
            const uint32_t e = fovea ? fovea->epoch : 0;
            if (epoch != e) {
                epoch = e;
                const Dims& d = in.layout().dims();
                renderer.setFovea(in.layout(),
                                  fovea ? fovea->request
                                        : FoveaRequest{{d[0] / 2, d[1] / 2, d[2] / 2}, 1});
            }
            const Image& image = renderer.update(in.volume());
            lastHash = imageChecksum(image);
            frames.push_back({{"ms", static_cast<double>(ns) / 1e6},
                              {"nodes", in.nodes()},
                              {"hash", fmt::format("{:016x}", lastHash)}});
            if (!args.frames.empty())
                writePng(fmt::format("{}/frame-{:06d}.png", args.frames, frames.size()), image);
        });
    const nlohmann::json summary = {
        {"recording", args.recording},
        {"stream", reader.stream().stream},
        {"volume", reader.volume().name},
        {"messages", stats.messages},
        {"nodes", stats.added},
        {"bytes", ingest.bytes()},
        {"duplicates", stats.duplicates},
        {"refused", stats.refused},
        {"truncated", stats.truncated},
        {"recorded_ms", static_cast<double>(stats.durationNs) / 1e6},
        {"frames", stats.frames},
        {"last_frame_hash", stats.frames ? fmt::format("{:016x}", lastHash) : std::string()},
        {"frame_list", frames},
    };
    fmt::print("{}\n", summary.dump(2));
    if (stats.truncated)
        fmt::print(stderr,
                   "fovea replay: {}: the recording ends in a torn message (the recorder "
                   "stopped mid-write); the {} complete messages before it were played\n",
                   args.recording, stats.messages);
    return 0;
}

} // namespace

Command addReplayCommand(CLI::App& fovea) {
    auto args = std::make_shared<ReplayArgs>();
    CLI::App* app = fovea.add_subcommand(
        "replay",
        "Play a recording into a viewer's cache and renderer: the same frames every time");
    app->add_option("recording", args->recording, "A file written by `fovea record`")->required();
    app->add_option("--frames", args->frames, "Write every frame as DIR/frame-NNNNNN.png");
    app->add_option("--view", args->view, "Yaw,pitch in degrees")->capture_default_str();
    app->add_option("--image", args->image, "Image size WIDTHxHEIGHT")->capture_default_str();
    app->add_option("--zoom", args->zoom, "1 fits the volume's largest side");
    app->add_option("--tf", args->tf, "Transfer function preset or JSON file")
        ->capture_default_str();
    app->add_option("--threads", args->threads, "Render threads");
    app->add_option("--rays", args->rays, kRaysHelp);
    app->add_option("--frame-ms", args->frameMs,
                    "A frame per this many ms of the recording's clock")
        ->capture_default_str();
    app->add_option("--pace", args->pace, "fast, or recorded (wait as the messages came)")
        ->capture_default_str();
    app->add_option("--rate", args->rate,
                    "Re-time the messages to a link of this rate (50KB/s, 1MB/s, 30Mbit/s)");
    return {app, [args] { return runReplay(*args); }};
}

} // namespace fovea::apps
