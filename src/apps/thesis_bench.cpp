#include "thesis_bench.h"

#include "client.h"
#include "error.h"
#include "node_ingest.h"
#include "progressive.h"
#include "server.h"

#include <algorithm>
#include <map>
#include <thread>

namespace fovea::apps {

namespace {

using Clock = std::chrono::steady_clock;

double secondsBetween(Clock::time_point t0, Clock::time_point t1) {
    return std::chrono::duration<double>(t1 - t0).count();
}

// Iteration (0-based) of every node of the schedule.
std::map<NodeKey, size_t> iterationOf(const Schedule& schedule) {
    std::map<NodeKey, size_t> out;
    for (size_t i = 0; i < schedule.iterations.size(); ++i)
        for (const NodeKey& key : schedule.iterations[i]) out.emplace(key, i);
    return out;
}

} // namespace

StreamRun streamSchedule(const std::string& storePath, uint64_t bytesPerSecond,
                         const FoveaRequest& request, Scheme scheme, const Schedule& schedule,
                         std::chrono::seconds cap) {
    transport::ServerOptions serverOptions;
    serverOptions.stores = {storePath};
    serverOptions.control = "tcp://127.0.0.1:*";
    serverOptions.data = "tcp://127.0.0.1:*";
    serverOptions.bytesPerSecond = bytesPerSecond;
    serverOptions.name = "fovea-bench-thesis";
    // As `fovea serve` does: a server's first foveal-priority request would otherwise wait for
    // the node energies (~25 ms for the thesis fovea), which is not the schedule's cost.
    serverOptions.precomputeGains = true;
    serverOptions.log = [](std::string_view) {};
    transport::Server server(serverOptions);
    server.start();

    const std::map<NodeKey, size_t> iterations = iterationOf(schedule);
    StreamRun run;
    std::map<NodeKey, double> arrival; // first arrival of each scheduled node
    Clock::time_point t0 = Clock::now();
    transport::ClientOptions clientOptions;
    clientOptions.control = server.controlEndpoint();
    clientOptions.data = server.dataEndpoint();
    clientOptions.name = "fovea-bench-thesis";
    clientOptions.requestTimeout = std::chrono::milliseconds(5000); // two shared cores
    clientOptions.log = [](std::string_view) {};
    clientOptions.onMessage = [&](const wire::NodeEnvelope& envelope,
                                  std::span<const uint8_t> envelopeBytes,
                                  std::span<const uint8_t> payload) {
        const double seconds = secondsBetween(t0, Clock::now());
        run.messages.push_back({envelope,
                                {payload.begin(), payload.end()},
                                envelope.stream.size() + envelopeBytes.size() + payload.size(),
                                seconds});
        if (iterations.count(envelope.key)) arrival.emplace(envelope.key, seconds);
    };
    transport::Client client(clientOptions);
    client.connect();
    const std::string volume = server.volumes().front().name;
    client.join(kThesisStream, volume, true);
    run.meta = client.volumeMeta();
    // The slow joiner: the SUB's subscription reaches the PUB a moment after join() returns; a
    // lost head would cost a resend (counted, so a run where this was not enough shows).
    std::this_thread::sleep_for(std::chrono::milliseconds(30));

    t0 = Clock::now();
    client.setFovea(request, scheme);
    const Clock::time_point deadline = t0 + cap;
    while (arrival.size() < iterations.size() && Clock::now() < deadline)
        client.poll(std::chrono::milliseconds(5));
    run.complete = arrival.size() == iterations.size();
    run.resendRequests = client.stats().resendRequests;
    run.duplicates = client.stats().duplicates;
    server.stop();

    // An iteration is wholly held when its last node, and every earlier iteration's, is in.
    double held = 0;
    for (const auto& keys : schedule.iterations) {
        for (const NodeKey& key : keys) {
            const auto it = arrival.find(key);
            held = it == arrival.end() || held < 0 ? -1 : std::max(held, it->second);
        }
        run.heldSeconds.push_back(held);
    }
    if (!run.heldSeconds.empty()) run.firstImageSeconds = run.heldSeconds.front();
    // Region-based's first iteration is exactly the fovea at full resolution with its
    // ancestors (as ViewSession counts it), whatever scheme sent them.
    const Schedule regions = makeSchedule(client.layout(), request, Scheme::RegionBased);
    if (!regions.iterations.empty()) {
        double full = 0;
        for (const NodeKey& key : regions.iterations.front()) {
            const auto it = arrival.find(key);
            full = it == arrival.end() || full < 0 ? -1 : std::max(full, it->second);
        }
        run.fullResolutionSeconds = full;
    }
    return run;
}

std::vector<IterationRender> renderReceived(const StreamRun& run, const Schedule& schedule,
                                            const FoveaRequest& request, const TransferFunction& tf,
                                            const View& view, const RenderOptions& options,
                                            int repeats) {
    const std::map<NodeKey, size_t> iterations = iterationOf(schedule);
    // Each iteration's messages, in arrival order.
    std::vector<std::vector<const ReceivedMessage*>> byIteration(schedule.iterations.size());
    for (const ReceivedMessage& m : run.messages) {
        const auto it = iterations.find(m.envelope.key);
        if (it != iterations.end()) byIteration[it->second].push_back(&m);
    }
    std::vector<IterationRender> out(schedule.iterations.size());
    for (int rep = 0; rep < repeats; ++rep) {
        transport::NodeIngest ingest(run.meta);
        ProgressiveRenderer renderer(tf, view, options);
        renderer.setFovea(ingest.layout(), request);
        for (size_t i = 0; i < byIteration.size(); ++i) {
            const Clock::time_point t0 = Clock::now();
            for (const ReceivedMessage* m : byIteration[i])
                if (ingest.accept(m->envelope, m->payload) ==
                    transport::NodeIngest::Result::Refused)
                    fail("bench thesis: a received node was refused on replay");
            const Clock::time_point t1 = Clock::now();
            const Image& image = renderer.update(ingest.volume());
            const double decode = secondsBetween(t0, t1);
            const double render = secondsBetween(t1, Clock::now());
            IterationRender& r = out[i];
            if (rep == 0) {
                r.decodeSeconds = decode;
                r.renderSeconds = render;
                r.image = image;
            } else {
                r.decodeSeconds = std::min(r.decodeSeconds, decode);
                r.renderSeconds = std::min(r.renderSeconds, render);
            }
        }
    }
    return out;
}

} // namespace fovea::apps
