#include "cli_util.h"
#include "commands.h"
#include "error.h"
#include "pacing.h"
#include "server.h"

#include <atomic>
#include <fmt/core.h>

namespace fovea::apps {

namespace {

struct ServeArgs {
    std::vector<std::string> stores;
    std::string bind;
    std::string control = "tcp://*:7420";
    std::string data = "tcp://*:7421";
    std::string rate = "0";
};

int runServe(const ServeArgs& args) {
    transport::ServerOptions options;
    options.stores = args.stores;
    options.control = args.control;
    options.data = args.data;
    if (!args.bind.empty()) { // control at the port, data at the next, as viewers assume
        options.control = args.bind;
        options.data = dataEndpointFor(args.bind);
    }
    const uint64_t rate = transport::parseRate(args.rate);
    options.bytesPerSecond = rate;
    options.precomputeGains = true; // a foveal-priority request never waits for them
    transport::Server server(std::move(options));
    fmt::print("control {}\ndata    {}\n", server.controlEndpoint(), server.dataEndpoint());
    fmt::print("rate    {}\n", rate == 0
                                   ? std::string("unlimited")
                                   : fmt::format("{} bytes/s ({}/s)", rate, humanBytes(rate)));
    for (size_t i = 0; i < server.volumes().size(); ++i) {
        const wire::VolumeMeta& v = server.volumes()[i];
        fmt::print("volume  {}  {}x{}x{}  {} layers, {} nodes  ({})\n", v.name, v.dims[0],
                   v.dims[1], v.dims[2], v.maxLayer, v.nodeCount, args.stores[i]);
    }
    std::fflush(stdout);
    const std::atomic<bool>& stopRequested = stopOnSignals();
    server.run(stopRequested);
    const transport::ServerStats s = server.stats();
    fmt::print("stopped: {} nodes published, {} resent, {} sent, {} bad messages\n",
               s.nodesPublished, s.nodesResent, humanBytes(s.bytesPublished), s.badMessages);
    return 0;
}

} // namespace

Command addServeCommand(CLI::App& fovea) {
    auto args = std::make_shared<ServeArgs>();
    CLI::App* app = fovea.add_subcommand(
        "serve", "Stream stores' nodes to viewers (ZeroMQ), until SIGINT or SIGTERM");
    app->add_option("store", args->stores, "Store files; each is a volume named by its stem")
        ->required();
    app->add_option("--bind", args->bind,
                    "tcp://HOST:PORT: control there, data at PORT + 1 (instead of the two below)");
    app->add_option("--control", args->control, "Control endpoint (ROUTER)")->capture_default_str();
    app->add_option("--data", args->data, "Data endpoint (PUB)")->capture_default_str();
    app->add_option("--rate", args->rate,
                    "Pace the data to a byte rate: 50KB/s, 1MB/s, 30Mbit/s (0: unlimited)")
        ->capture_default_str()
        ->check(CLI::Validator(
            [](std::string& text) {
                try {
                    transport::parseRate(text);
                } catch (const Error& e) {
                    return std::string(e.what());
                }
                return std::string();
            },
            "RATE"));
    return {app, [args] { return runServe(*args); }};
}

} // namespace fovea::apps
