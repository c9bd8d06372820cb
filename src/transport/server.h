#pragma once

#include "foveal_priority.h"
#include "pacing.h"
#include "store.h"
#include "wire.h"

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <thread>
#include <vector>
#include <zmq.hpp>

namespace fovea::transport {

struct ServerOptions {
    std::vector<std::string> stores; // each served as the volume named by its file stem
    std::string control = "tcp://127.0.0.1:7420"; // ROUTER
    std::string data = "tcp://127.0.0.1:7421";    // PUB
    uint64_t bytesPerSecond = 0;                  // payload + envelope bytes; 0: unlimited
    std::string name = "fovea";
    // Messages queued per subscriber before PUB drops; large, since a drop costs a resend.
    int sendHighWaterMark = 1 << 20;
    // Compute every store's node energies (foveal-priority's order) at start rather than at the
    // first request for that scheme, which would otherwise wait for them (ch2: ~0.2 s once).
    bool precomputeGains = false;
    // Where the one line about the first bad message (and other notices) goes; stderr if empty.
    std::function<void(std::string_view)> log;
};

// The envelope fields a stored node fixes (key, codec, flags, sizes, checksum, value range); the
// publisher adds stream, sequence, epoch, iteration and fovea.
wire::NodeEnvelope storedNodeEnvelope(const Store& store, const NodeKey& key);

// The order a stream sends a fovea request's nodes in, before culling and deferral: the thesis
// schemes' from the layout, ours from `gains` (the store's node energies), fovea-first budgeting
// each node with its envelope and topic on the link.
Schedule streamSchedule(NodeGainCache& gains, const wire::SetFovea& fovea);

// What the server has done so far; safe to read from any thread.
struct ServerStats {
    uint64_t controlMessages = 0; // well-formed requests handled
    uint64_t badMessages = 0;     // frames or buffers refused
    uint64_t errorsSent = 0;      // Error replies of any kind
    uint64_t nodesPublished = 0;  // first publications
    uint64_t nodesResent = 0;     // republished by Resend or Snapshot
    uint64_t bytesPublished = 0;  // payload bytes of both
    uint64_t streams = 0;
    uint64_t nodesCulled = 0;   // left out of schedules as transparent (SetFovea's function)
    uint64_t nodesDeferred = 0; // put last as finer than a pixel (SetFovea.pixel_mm)
};

// The streaming server (DESIGN.md, Streaming): stores memory-mapped, a ROUTER for control and a
// PUB for data, one thread owning both sockets. Payloads go out straight from the mapping.
class Server {
public:
    // Opens the stores and binds both sockets; throws Error on an unreadable store or an
    // endpoint that cannot be bound.
    explicit Server(ServerOptions options);
    ~Server(); // stops the thread if started
    Server(const Server&) = delete;
    Server& operator=(const Server&) = delete;

    // The endpoints as bound (a wildcard port resolved), for peers to connect to.
    const std::string& controlEndpoint() const { return controlEndpoint_; }
    const std::string& dataEndpoint() const { return dataEndpoint_; }
    const std::vector<wire::VolumeMeta>& volumes() const { return volumes_; }

    // The loop in a thread of its own (tests, embedding) ...
    void start();
    void stop();
    // ... or in the caller's, until `stopFlag` is set (the CLI sets it from a signal handler).
    void run(const std::atomic<bool>& stopFlag);

    ServerStats stats() const;

private:
    struct Stream;

    void receiveControl();
    void handle(const zmq::message_t& peer, std::span<const uint8_t> body);
    void reply(const zmq::message_t& peer, uint32_t requestId, wire::Control body);
    void replyError(const zmq::message_t& peer, uint32_t requestId, wire::ErrorCode code,
                    std::string message);
    void refuse(const zmq::message_t* peer, const std::string& why);
    bool publishSome(); // false when nothing is left to send
    // Sends sequence `sequence` of `stream` on `topic` (the stream's, or a viewer's own).
    void publish(Stream& stream, uint64_t sequence, const std::string& topic);
    std::chrono::milliseconds pollTimeout();
    void note(std::string_view line);

    ServerOptions options_;
    // Before the context and sockets, so destroyed after them: payload frames point into the
    // mappings until the context has ended.
    std::vector<Store> stores_;
    std::vector<NodeGainCache> gains_; // per store: node energies for foveal-priority
    std::vector<wire::VolumeMeta> volumes_;
    std::vector<uint64_t> spareSequences_; // per volume: its nodes no schedule holds
    zmq::context_t context_;
    zmq::socket_t control_, data_;
    std::string controlEndpoint_, dataEndpoint_;
    TokenBucket bucket_;
    wire::EnvelopeWriter envelopes_;
    std::map<std::string, std::unique_ptr<Stream>> streams_;
    std::string nextStream_; // round-robin position among streams with something to send
    bool loggedBad_ = false;

    std::atomic<bool> stopFlag_{false};
    std::thread thread_;
    struct AtomicStats {
        std::atomic<uint64_t> controlMessages{0}, badMessages{0}, errorsSent{0}, nodesPublished{0},
            nodesResent{0}, bytesPublished{0}, streams{0}, nodesCulled{0}, nodesDeferred{0};
    } stats_;
};

} // namespace fovea::transport
