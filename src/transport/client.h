#pragma once

#include "node_ingest.h"
#include "schedule.h"
#include "view_culling.h"
#include "wire.h"

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>
#include <zmq.hpp>

namespace fovea::transport {

struct ClientOptions {
    std::string control = "tcp://127.0.0.1:7420"; // the server's ROUTER
    std::string data = "tcp://127.0.0.1:7421";    // the server's PUB
    std::string name = "fovea-client";
    // A control request unanswered this long means the server is gone: start over (reconnect).
    std::chrono::milliseconds requestTimeout{1000};
    // With no data this long, ask the stream how far it has published, to find a lost tail.
    std::chrono::milliseconds probeInterval{250};
    // A sequence found missing is asked for once it has been missing this long (it may only be
    // late), and again each time this long passes while it still is.
    std::chrono::milliseconds resendAfter{500};
    // Bytes of decoded data the node cache may hold (NodeCache::bytes); 0: no limit. Past it
    // the least useful nodes go (far from the fovea, fine), never the current fovea's node set
    // or an ancestor a held node needs; a later fovea that needs them asks for them again.
    int64_t cacheBudget = 0;
    // Where the one line about the first refused message goes; stderr if empty.
    std::function<void(std::string_view)> log;
    // Test hook: a verified data message for which this answers true is dropped on arrival, as
    // a lossy link would, so the tests can see gaps repaired.
    std::function<bool(const wire::NodeEnvelope&)> dropForTest;
    // Called with every verified message of the joined stream's topic as it arrives (before it
    // is decoded: resends and duplicates too), with its raw envelope and payload: a recorder.
    std::function<void(const wire::NodeEnvelope&, std::span<const uint8_t> envelope,
                       std::span<const uint8_t> payload)>
        onMessage;
};

struct ClientStats {
    uint64_t nodes = 0;          // new nodes decoded into the cache
    uint64_t bytes = 0;          // their payload bytes
    uint64_t duplicates = 0;     // verified messages of nodes already held
    uint64_t badMessages = 0;    // data or control messages refused
    uint64_t otherTopics = 0;    // messages of streams whose topic ours is a prefix of
    uint64_t resendRequests = 0; // Resend messages sent
    uint64_t sequencesAsked = 0; // sequences they named
    uint64_t droppedForTest = 0; // by ClientOptions::dropForTest
    uint64_t reconnects = 0;     // Hello / Join / SetFovea sent again after a timeout
    uint64_t errorsReceived = 0; // Error replies
    uint64_t evicted = 0;        // nodes dropped from the cache for its budget
    uint64_t refetched = 0;      // evicted nodes asked for again by a later fovea
};

// How far the newest epoch seen has arrived, from what its envelopes say it holds
// (NodeEnvelope.epoch_first_sequence, epoch_nodes, iteration_last_sequence). When an iteration
// is done, the nodes of it a viewer never got were left out by the server (culled: transparent
// under the transfer function it was sent), not late.
struct EpochProgress {
    uint32_t epoch = 0;
    uint64_t firstSequence = 0, nodes = 0;
    double pixelMm = 0;                    // the epoch's deferral (SetFovea.pixel_mm)
    uint64_t through = 0;                  // every sequence first .. through - 1 has arrived
    std::map<int, uint64_t> iterationLast; // per iteration seen, its last sequence
    std::optional<uint64_t>
        foveaSequences; // NodeEnvelope.fovea_sequences, when the server gives it
    bool complete() const { return through >= firstSequence + nodes; }
    // Every sequence the full-resolution fovea needs has arrived (false when not given).
    bool foveaDone() const {
        return complete() || (foveaSequences && through >= firstSequence + *foveaSequences);
    }
    // The largest n such that iterations 1 .. n have all arrived (iterations are sent in order;
    // one with no envelope lies before a later one that is done). Every one when complete.
    int iterationsDone() const;
};

// A viewer's end of the stream (DEALER to the server's ROUTER, SUB to its PUB): joins a stream,
// sets the fovea, and turns the nodes that arrive into tiles of a NodeCache placed into a
// LayeredVolume, which the caller renders (ProgressiveRenderer::update) after each poll(). Every
// buffer is verified before use; gaps in sequence numbers are asked for again; the cache is kept
// across fovea changes and server restarts.
class Client {
public:
    explicit Client(ClientOptions options);
    ~Client();
    Client(const Client&) = delete;
    Client& operator=(const Client&) = delete;

    // Hello -> Welcome. Throws Error on a timeout, an Error reply or another protocol version.
    const wire::Welcome& connect();
    // Joins `stream` (creating it for `volume` when asked), subscribes to its topic and lays out
    // the volume. A stream that has published already is caught up by a snapshot. Throws Error
    // on a timeout or an Error reply.
    wire::Joined join(const std::string& stream, const std::string& volume, bool create = true);
    // Throws Error on a timeout or an Error reply (a fovea outside the volume: BadFovea).
    // `needs` sends the transfer function (the server leaves out nodes it shows as wholly
    // transparent) and the pixel size (nodes finer than a pixel go last).
    wire::FoveaAccepted setFovea(const FoveaRequest& request, Scheme scheme,
                                 const ViewNeeds& needs = {});
    // Asks for everything the stream has published again (join() does this for late joiners).
    wire::SnapshotDone snapshot();
    void leave();
    // Also subscribe to another publisher (tests publish junk this way).
    void connectData(const std::string& endpoint);

    // Receives for up to `timeout`, returning once a batch has arrived: verifies and decodes the
    // nodes into the cache and the volume, asks for resends, probes and reconnects. Returns the
    // nodes added to the cache.
    int poll(std::chrono::milliseconds timeout);

    const wire::Welcome& welcome() const { return welcome_; }
    const wire::VolumeMeta& volumeMeta() const { return meta_; }
    const Layout& layout() const { return ingest_->layout(); }
    const NodeCache& cache() const { return ingest_->cache(); }
    // The held volume: one object for the client's life, for ProgressiveRenderer::update.
    const LayeredVolume& volume() const { return ingest_->volume(); }
    // The fovea the stream's newest nodes were scheduled for, whichever viewer set it.
    const std::optional<NodeIngest::StreamFovea>& streamFovea() const {
        return ingest_->streamFovea();
    }
    const std::string& stream() const { return stream_; }
    bool holds(const NodeKey& key) const;
    bool holdsAll(std::span<const NodeKey> keys) const;
    uint32_t epoch() const { return epoch_; }
    // The newest epoch whose envelopes say what it holds; none before one arrives.
    const std::optional<EpochProgress>& epochProgress() const { return progress_; }
    const ClientStats& stats() const { return stats_; }

private:
    std::optional<wire::ControlMessage> request(wire::Control body);
    template <typename T> T expect(wire::Control body, const char* what);
    void send(uint32_t id, wire::Control body);
    // One poll of both sockets; handles what arrived. Returns the nodes added.
    int pump(std::chrono::milliseconds timeout);
    void receiveControl();
    int receiveData();
    int accept(const wire::NodeEnvelope& envelope, std::span<const uint8_t> payload);
    // Counts a refused message; the first one is logged, with why.
    void refuse(const char* socket, const std::string& why);
    void markSeen(uint64_t sequence);
    void noteProgress(const wire::NodeEnvelope& envelope);
    void maintain();
    void askMissing();
    void resetSequences(uint64_t next);
    void reconnect();
    // The fovea whose node set the cache keeps: the stream's newest. Asks again for nodes of a
    // new one that were evicted, and evicts down to the budget.
    void keepFovea();

    ClientOptions options_;
    zmq::context_t context_;
    zmq::socket_t control_, data_;
    uint32_t nextId_ = 1;
    uint32_t waitingFor_ = 0; // the synchronous request's id
    std::optional<wire::ControlMessage> reply_;
    uint32_t probeId_ = 0; // an asynchronous JoinStream asking the stream's next sequence
    std::chrono::steady_clock::time_point probeSent_, lastData_, lastAttempt_;
    bool lost_ = false; // the server stopped answering: reconnect on the next poll
    bool loggedBad_ = false;

    wire::Welcome welcome_;
    wire::VolumeMeta meta_;
    std::string stream_, topic_;
    std::string ownTopic_; // Snapshot.topic: what only this viewer asked for comes here
    std::optional<wire::SetFovea> fovea_;  // the last one set, to set again after a restart
    std::optional<TransparencyTest> cull_; // of the transfer function sent with it
    uint32_t epoch_ = 0;
    std::unique_ptr<NodeIngest> ingest_; // made at the first join

    // Sequences of the current sequence space (a restarted server starts a new one).
    uint64_t base_ = 0;   // the first this client wants
    uint64_t known_ = 0;  // one past the last known to be published
    uint64_t prefix_ = 0; // every sequence in [base_, prefix_) has arrived
    std::vector<uint8_t> seen_;
    std::vector<std::chrono::steady_clock::time_point> asked_; // last asked for, by sequence

    std::optional<FoveaRequest> keptFor_;
    std::vector<NodeKey> keep_; // foveatedNodeSet of keptFor_, sorted
    std::optional<EpochProgress> progress_;

    ClientStats stats_;
};

} // namespace fovea::transport
