#pragma once

// The thesis's experiment (§4, Tables 3 and 4) through the real parts: a Server paced to a link
// rate and a Client on loopback, then the client's received messages rendered progressively,
// iteration by iteration, by the client's own ingest path (NodeIngest) and ProgressiveRenderer.

#include "foveation.h"
#include "image.h"
#include "schedule.h"
#include "shear_warp.h"
#include "transfer_function.h"
#include "view.h"
#include "wire.h"

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

namespace fovea::apps {

// The stream the bench's client joins.
inline constexpr const char* kThesisStream = "thesis";

// One data message as the client received it.
struct ReceivedMessage {
    wire::NodeEnvelope envelope;
    std::vector<uint8_t> payload;
    size_t wireBytes = 0; // topic + envelope + payload frames
    double seconds = 0;   // arrival, from just before SetFovea was sent
};

// One fovea request streamed to a fresh client on a fresh stream.
struct StreamRun {
    wire::VolumeMeta meta;
    std::vector<ReceivedMessage> messages; // in arrival order, resends and duplicates included
    // Per iteration: when every node of iterations 1..i had arrived (-1: not within the cap).
    std::vector<double> heldSeconds;
    double firstImageSeconds = -1;     // iteration 1 wholly held: the first image can be shown
    double fullResolutionSeconds = -1; // ROI_L's finest nodes and their ancestors held
    uint64_t resendRequests = 0, duplicates = 0;
    bool complete = false; // the whole schedule arrived within the cap
};

// Serves `storePath` (as the volume named by its stem) paced to `bytesPerSecond` on 127.0.0.1
// with wildcard ports, and asks for `request` with `scheme` from a new Client on kThesisStream.
// `schedule` is the server's for that request (transport::streamSchedule); the run stops when it
// has all arrived or after `cap`. Throws Error when the server or the client fails.
StreamRun streamSchedule(const std::string& storePath, uint64_t bytesPerSecond,
                         const FoveaRequest& request, Scheme scheme, const Schedule& schedule,
                         std::chrono::seconds cap);

// One iteration's image as the client renders it, with the time it took.
struct IterationRender {
    double decodeSeconds = 0; // NodeIngest: verify, decode, place the iteration's nodes
    double renderSeconds = 0; // ProgressiveRenderer::update after them
    Image image;
};

// Feeds the run's messages to a fresh NodeIngest iteration by iteration (each iteration's
// messages in arrival order) and renders after each; times are the fastest of `repeats` runs,
// the images (the same every run) from the first.
std::vector<IterationRender> renderReceived(const StreamRun& run, const Schedule& schedule,
                                            const FoveaRequest& request, const TransferFunction& tf,
                                            const View& view, const RenderOptions& options,
                                            int repeats);

} // namespace fovea::apps
