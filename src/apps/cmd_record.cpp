#include "cli_util.h"
#include "client.h"
#include "commands.h"
#include "error.h"
#include "recording.h"

#include <atomic>
#include <fmt/core.h>
#include <nlohmann/json.hpp>

namespace fovea::apps {

namespace {

struct RecordArgs {
    std::string endpoint = "tcp://127.0.0.1:7420";
    std::string data;
    std::string stream = "default";
    std::string volume;
    std::string out;
    double seconds = 0;
    double idle = 0;
};

int runRecord(const RecordArgs& args) {
    if (args.seconds < 0 || args.idle < 0) fail("--seconds and --idle must be >= 0");
    using Clock = std::chrono::steady_clock;
    transport::ClientOptions o;
    o.control = args.endpoint;
    o.data = args.data.empty() ? dataEndpointFor(args.endpoint) : args.data;
    o.name = "fovea record";
    std::unique_ptr<transport::RecordingWriter> writer;
    // Messages that come while join() waits for its answers, before the header can be written.
    struct Early {
        uint64_t ns;
        std::vector<uint8_t> envelope, payload;
    };
    std::vector<Early> early;
    Clock::time_point t0 = Clock::now(), last = t0;
    o.onMessage = [&](const wire::NodeEnvelope&, std::span<const uint8_t> envelope,
                      std::span<const uint8_t> payload) {
        last = Clock::now();
        const auto ns = static_cast<uint64_t>(
            std::chrono::duration_cast<std::chrono::nanoseconds>(last - t0).count());
        if (writer)
            writer->write(ns, envelope, payload);
        else
            early.push_back(
                {ns, {envelope.begin(), envelope.end()}, {payload.begin(), payload.end()}});
    };
    transport::Client client(std::move(o));
    const wire::Welcome& welcome = client.connect();
    if (welcome.volumes.empty()) fail("{}: the server serves no volume", args.endpoint);
    const std::string volume = args.volume.empty() ? welcome.volumes.front().name : args.volume;
    // Joining creates the stream if it is not there yet; a late joiner is caught up by a
    // snapshot, so the recording holds everything the stream has published.
    t0 = last = Clock::now();
    const wire::Joined joined = client.join(args.stream, volume, true);
    writer = std::make_unique<transport::RecordingWriter>(args.out, client.volumeMeta(), joined);
    for (const Early& m : early) writer->write(m.ns, m.envelope, m.payload);
    early.clear();

    const std::atomic<bool>& stopRequested = stopOnSignals();
    Clock::time_point flushed = t0;
    while (!stopRequested) {
        client.poll(std::chrono::milliseconds(50));
        const Clock::time_point now = Clock::now();
        if (now - flushed > std::chrono::milliseconds(500)) {
            writer->flush(); // what a killed recorder leaves is what replays
            flushed = now;
        }
        if (args.seconds > 0 && now - t0 >= std::chrono::duration<double>(args.seconds)) break;
        if (args.idle > 0 && writer->messages() > 0 &&
            now - last >= std::chrono::duration<double>(args.idle))
            break;
    }
    writer->flush();
    const nlohmann::json summary = {
        {"out", args.out},
        {"stream", args.stream},
        {"volume", volume},
        {"messages", writer->messages()},
        {"payload_bytes", writer->bytes()},
        {"nodes", client.stats().nodes},
        {"seconds", std::chrono::duration<double>(Clock::now() - t0).count()},
    };
    fmt::print("{}\n", summary.dump(2));
    return 0;
}

} // namespace

Command addRecordCommand(CLI::App& fovea) {
    auto args = std::make_shared<RecordArgs>();
    CLI::App* app = fovea.add_subcommand(
        "record", "Record every message of a stream, with its arrival time, for `fovea replay`");
    app->add_option("endpoint", args->endpoint, "The server's control endpoint")
        ->capture_default_str();
    app->add_option("--data", args->data, "The server's data endpoint (default: control port + 1)");
    app->add_option("--stream", args->stream, "Stream to record")->capture_default_str();
    app->add_option("--volume", args->volume, "Volume, if the stream is new (default: the first)");
    app->add_option("--out", args->out, "Recording to write")->required();
    app->add_option("--seconds", args->seconds, "Stop after this many seconds");
    app->add_option("--idle", args->idle,
                    "Stop once nothing has come for this many seconds (after the first message)");
    return {app, [args] { return runRecord(*args); }};
}

} // namespace fovea::apps
