#include "client.h"

#include "error.h"

#include <algorithm>
#include <fmt/core.h>
#include <limits>
#include <random>
#include <utility>

namespace fovea::transport {

namespace {

using Clock = std::chrono::steady_clock;
constexpr int kBatch = 512; // messages per pump, so a caller renders between batches

std::chrono::milliseconds until(Clock::time_point deadline) {
    return std::max(std::chrono::milliseconds(0),
                    std::chrono::ceil<std::chrono::milliseconds>(deadline - Clock::now()));
}

std::span<const uint8_t> bytesOf(const zmq::message_t& m) {
    return {static_cast<const uint8_t*>(m.data()), m.size()};
}

// Reads every frame of one message, keeping the first `keep`; returns the frame count, or 0
// when nothing is waiting.
size_t receiveFrames(zmq::socket_t& socket, zmq::message_t* frames, size_t keep) {
    zmq::message_t first;
    if (!socket.recv(first, zmq::recv_flags::dontwait)) return 0;
    size_t count = 1;
    bool more = first.more();
    if (keep > 0) frames[0] = std::move(first);
    while (more) {
        zmq::message_t frame;
        (void)socket.recv(frame, zmq::recv_flags::none);
        more = frame.more();
        if (count < keep) frames[count] = std::move(frame);
        ++count;
    }
    return count;
}

} // namespace

Client::Client(ClientOptions options)
    : options_(std::move(options)), context_(1), control_(context_, zmq::socket_type::dealer),
      data_(context_, zmq::socket_type::sub) {
    control_.set(zmq::sockopt::linger, 0);
    control_.set(zmq::sockopt::maxmsgsize, static_cast<int64_t>(2 * wire::kMaxControlBytes));
    data_.set(zmq::sockopt::linger, 0);
    // The server keeps sending while we decode; a drop here would only cost a resend.
    data_.set(zmq::sockopt::rcvhwm, 1 << 20);
    data_.set(zmq::sockopt::maxmsgsize, int64_t{wire::kMaxPayloadBytes} + 4096);
    try {
        control_.connect(options_.control);
        data_.connect(options_.data);
    } catch (const zmq::error_t& e) {
        fail("cannot connect to {} / {}: {}", options_.control, options_.data, e.what());
    }
    lastData_ = probeSent_ = Clock::now();
    // Our own topic, for what only we asked for (snapshots, resends): the other viewers of the
    // stream are not sent it again. Random, so two viewers' never clash or prefix each other.
    std::random_device random;
    ownTopic_ = fmt::format("{}{:08x}{:08x}", wire::kOwnTopicMark, random(), random());
    data_.set(zmq::sockopt::subscribe, ownTopic_);
}

Client::~Client() = default;

void Client::connectData(const std::string& endpoint) {
    try {
        data_.connect(endpoint);
    } catch (const zmq::error_t& e) {
        fail("cannot connect to {}: {}", endpoint, e.what());
    }
}

bool Client::holds(const NodeKey& key) const {
    return ingest_ && ingest_->holds(key);
}

bool Client::holdsAll(std::span<const NodeKey> keys) const {
    return ingest_ && ingest_->holdsAll(keys);
}

void Client::send(uint32_t id, wire::Control body) {
    const std::vector<uint8_t> bytes =
        wire::encode(wire::ControlMessage{wire::kProtocolVersion, id, std::move(body)});
    // Queued while the server is away (ZeroMQ reconnects); past the high-water mark the
    // request is lost, which its timeout covers.
    (void)control_.send(zmq::buffer(bytes), zmq::send_flags::dontwait);
}

std::optional<wire::ControlMessage> Client::request(wire::Control body) {
    const uint32_t id = nextId_++;
    waitingFor_ = id;
    reply_.reset();
    send(id, std::move(body));
    const Clock::time_point deadline = Clock::now() + options_.requestTimeout;
    while (!reply_ && Clock::now() < deadline) pump(until(deadline));
    waitingFor_ = 0;
    return std::exchange(reply_, std::nullopt);
}

template <typename T> T Client::expect(wire::Control body, const char* what) {
    const std::optional<wire::ControlMessage> answer = request(std::move(body));
    if (!answer) {
        lost_ = true;
        fail("{}: no answer from {} within {} ms", what, options_.control,
             options_.requestTimeout.count());
    }
    if (const auto* e = std::get_if<wire::ErrorReply>(&answer->body))
        fail("{}: the server refused: {} ({})", what, e->message, wire::errorCodeName(e->code));
    if (const auto* t = std::get_if<T>(&answer->body)) return *t;
    ++stats_.badMessages;
    fail("{}: the server answered with message type {}", what, answer->body.index() + 1);
}

const wire::Welcome& Client::connect() {
    wire::Welcome w =
        expect<wire::Welcome>(wire::Hello{wire::kProtocolVersion, options_.name}, "hello");
    if (w.protocolVersion != wire::kProtocolVersion)
        fail("hello: the server speaks protocol {}, this client {}", w.protocolVersion,
             wire::kProtocolVersion);
    welcome_ = std::move(w);
    return welcome_;
}

wire::Joined Client::join(const std::string& stream, const std::string& volume, bool create) {
    const auto meta = std::find_if(welcome_.volumes.begin(), welcome_.volumes.end(),
                                   [&](const auto& v) { return v.name == volume; });
    if (meta == welcome_.volumes.end())
        fail("join {}: the server has no volume named {} (connect() first)", stream, volume);
    // The cache holds one volume's nodes: the same name must still mean the same volume.
    if (ingest_ && !(*meta == meta_))
        fail("join {}: volume {} is not the volume this client holds ({})", stream, volume,
             meta_.name);
    const wire::Joined joined =
        expect<wire::Joined>(wire::JoinStream{stream, volume, create}, "join");
    if (!ingest_) {
        meta_ = *meta;
        ingest_ = std::make_unique<NodeIngest>(meta_);
    }
    if (topic_ != joined.dataTopic) {
        if (!topic_.empty()) data_.set(zmq::sockopt::unsubscribe, topic_);
        topic_ = joined.dataTopic;
        data_.set(zmq::sockopt::subscribe, topic_);
    }
    stream_ = stream;
    epoch_ = joined.epoch;
    resetSequences(joined.nextSequence);
    lastData_ = Clock::now();
    if (joined.nextSequence > 0) snapshot();
    return joined;
}

int EpochProgress::iterationsDone() const {
    if (complete()) return std::numeric_limits<int>::max();
    int done = 0;
    for (const auto& [iteration, last] : iterationLast)
        if (last < through) done = std::max(done, iteration);
    return done;
}

wire::FoveaAccepted Client::setFovea(const FoveaRequest& request, Scheme scheme,
                                     const ViewNeeds& needs) {
    wire::SetFovea set;
    set.stream = stream_;
    set.centre = request.centre;
    set.size = request.size;
    set.scheme = scheme;
    set.pixelMm = needs.pixelMm;
    std::optional<TransparencyTest> cull;
    if (needs.cull) {
        set.tfUnits = needs.cull->units == TransferFunction::Units::Physical
                          ? wire::TfUnits::Physical
                          : wire::TfUnits::Normalized;
        for (const TransferFunction::Point& p : needs.cull->points)
            set.transferFunction.push_back({p.value, p.r, p.g, p.b, p.a});
        // As the server decides, from what a viewer knows of the volume; the padding taken as
        // zero, which only ever keeps more.
        cull.emplace(*needs.cull, ingest_->volume().info(), meta_.valueMin, meta_.valueMax,
                     PadMode::Zero, meta_.maxError);
    }
    const wire::FoveaAccepted accepted = expect<wire::FoveaAccepted>(set, "set fovea");
    fovea_ = set;
    cull_ = std::move(cull);
    if (accepted.nodesScheduled == 0) {
        // An epoch with nothing to send (and no envelope to say so): complete at once.
        progress_ = EpochProgress{};
        progress_->epoch = accepted.epoch;
        progress_->firstSequence = progress_->through = accepted.firstSequence;
        progress_->pixelMm = set.pixelMm;
    }
    epoch_ = accepted.epoch;
    return accepted;
}

wire::SnapshotDone Client::snapshot() {
    // Wanted from the start now; asked for as a whole, so no Resend repeats it at once.
    base_ = 0;
    prefix_ = 0;
    const Clock::time_point now = Clock::now();
    std::fill(asked_.begin(), asked_.end(), now);
    const wire::SnapshotDone done =
        expect<wire::SnapshotDone>(wire::Snapshot{stream_, ownTopic_}, "snapshot");
    if (done.first <= done.last && done.last < seen_.size())
        known_ = std::max(known_, done.last + 1);
    while (prefix_ < known_ && seen_[prefix_]) ++prefix_;
    return done;
}

void Client::leave() {
    if (stream_.empty()) return;
    send(nextId_++, wire::Leave{stream_});
    data_.set(zmq::sockopt::unsubscribe, topic_);
    topic_.clear();
    stream_.clear();
    fovea_.reset();
}

void Client::resetSequences(uint64_t next) {
    const size_t n = static_cast<size_t>(layout().nodeCount()); // each node published once
    next = std::min<uint64_t>(next, n);
    base_ = known_ = prefix_ = next;
    seen_.assign(n, 0);
    ingest_->forgetSequences(); // a new sequence space
    progress_.reset();
    asked_.assign(n, Clock::time_point{});
}

int Client::poll(std::chrono::milliseconds timeout) {
    maintain();
    const int added = pump(timeout);
    maintain();
    keepFovea();
    return added;
}

void Client::keepFovea() {
    if (!ingest_ || lost_) return;
    std::optional<FoveaRequest> current;
    if (fovea_) current = fovea_->request();
    if (const auto& s = ingest_->streamFovea(); s && s->epoch > epoch_) current = s->request;
    if (current &&
        (!keptFor_ || keptFor_->centre != current->centre || keptFor_->size != current->size)) {
        keptFor_ = current;
        keep_ = foveatedNodeSet(layout(), *current);
        // Nodes the new fovea needs that were evicted: the stream published them already, so
        // they come only if asked for.
        std::vector<wire::SequenceRange> ranges;
        for (const NodeKey& key : keep_) {
            const uint64_t q = ingest_->sequenceOf(key);
            if (holds(key) || q >= seen_.size()) continue;
            // Transparent under the function sent now: the server would not send it either.
            if (const auto range = ingest_->rangeOf(key); cull_ && range) {
                IndexEntry entry;
                entry.valueMin = range->first;
                entry.valueMax = range->second;
                if (cull_->transparent(layout(), key, entry)) continue;
            }
            ++stats_.refetched;
            ranges.push_back({q, q});
            if (ranges.size() == wire::kMaxRanges) {
                send(nextId_++, wire::Resend{stream_, std::move(ranges), ownTopic_});
                ranges.clear();
            }
        }
        if (!ranges.empty()) send(nextId_++, wire::Resend{stream_, std::move(ranges), ownTopic_});
    }
    if (options_.cacheBudget <= 0 || ingest_->cache().bytes() <= options_.cacheBudget) return;
    const std::array<int64_t, 3> centre =
        keptFor_ ? keptFor_->centre : std::array<int64_t, 3>{0, 0, 0};
    stats_.evicted += ingest_->evict(options_.cacheBudget, keep_, centre).size();
}

int Client::pump(std::chrono::milliseconds timeout) {
    zmq::pollitem_t items[] = {{control_.handle(), 0, ZMQ_POLLIN, 0},
                               {data_.handle(), 0, ZMQ_POLLIN, 0}};
    try {
        zmq::poll(items, 2, timeout);
    } catch (const zmq::error_t& e) {
        if (e.num() == EINTR) return 0;
        throw;
    }
    int added = 0;
    if (items[0].revents & ZMQ_POLLIN) receiveControl();
    if (items[1].revents & ZMQ_POLLIN) added += receiveData();
    return added;
}

void Client::receiveControl() {
    for (int n = 0; n < kBatch; ++n) {
        zmq::message_t frame;
        const size_t frames = receiveFrames(control_, &frame, 1);
        if (frames == 0) return;
        std::optional<wire::ControlMessage> m;
        std::string why = "not one frame";
        if (frames != 1 || !(m = wire::decodeControl(bytesOf(frame), &why))) {
            refuse("control", why);
            continue;
        }
        const bool isError = std::holds_alternative<wire::ErrorReply>(m->body);
        if (isError) ++stats_.errorsReceived;
        if (waitingFor_ != 0 && m->requestId == waitingFor_) {
            reply_ = std::move(m);
        } else if (probeId_ != 0 && m->requestId == probeId_) {
            probeId_ = 0;
            const auto* joined = std::get_if<wire::Joined>(&m->body);
            // A stream that does not know us, or whose sequences went back, is a new server's.
            if (!joined || joined->nextSequence < known_)
                lost_ = true;
            else
                known_ = std::min<uint64_t>(std::max(known_, joined->nextSequence), seen_.size());
        }
        // Anything else answers a request given up on (queued while the server was away).
    }
}

int Client::receiveData() {
    int added = 0;
    for (int n = 0; n < kBatch; ++n) {
        zmq::message_t frames[3];
        const size_t count = receiveFrames(data_, frames, 3);
        if (count == 0) break;
        if (count != 3) {
            refuse("data", fmt::format("{} frames, not [topic][envelope][payload]", count));
            continue;
        }
        const std::string_view topic = frames[0].to_string_view();
        if (topic != topic_ && topic != ownTopic_) {
            ++stats_.otherTopics; // SUB matches prefixes: stream "a" also gets "ab"
            continue;
        }
        std::string why;
        const std::optional<wire::NodeEnvelope> envelope =
            wire::decodeEnvelope(bytesOf(frames[1]), &why);
        if (!envelope) {
            refuse("data", why);
            continue;
        }
        if (options_.onMessage && envelope->stream == stream_)
            options_.onMessage(*envelope, bytesOf(frames[1]), bytesOf(frames[2]));
        added += accept(*envelope, bytesOf(frames[2]));
    }
    return added;
}

int Client::accept(const wire::NodeEnvelope& e, std::span<const uint8_t> payload) {
    if (!ingest_ || e.stream != stream_ || e.sequence >= seen_.size()) {
        refuse("data", fmt::format("stream {} sequence {}: not of the stream joined", e.stream,
                                   e.sequence));
        return 0;
    }
    if (options_.dropForTest && options_.dropForTest(e)) {
        ++stats_.droppedForTest;
        return 0;
    }
    switch (ingest_->accept(e, payload)) {
    case NodeIngest::Result::Refused:
        // Neither held nor seen: the real node under this sequence may still come, or be asked.
        refuse("data", fmt::format("node {} {} {} {}: not of the volume's layout, or its payload "
                                   "not what the envelope says",
                                   e.key.level, e.key.x, e.key.y, e.key.z));
        return 0;
    case NodeIngest::Result::Duplicate:
        ++stats_.duplicates;
        lastData_ = Clock::now();
        markSeen(e.sequence);
        noteProgress(e);
        return 0;
    case NodeIngest::Result::Added:
        break;
    }
    lastData_ = Clock::now();
    markSeen(e.sequence);
    noteProgress(e);
    ++stats_.nodes;
    stats_.bytes += payload.size();
    return 1;
}

void Client::refuse(const char* socket, const std::string& why) {
    ++stats_.badMessages;
    if (loggedBad_) return;
    loggedBad_ = true;
    const std::string line =
        fmt::format("refused a {} message ({}); later ones are counted, not logged", socket, why);
    if (options_.log)
        options_.log(line);
    else
        fmt::print(stderr, "fovea client: {}\n", line);
}

void Client::markSeen(uint64_t sequence) {
    if (sequence < base_) return;
    seen_[sequence] = 1;
    known_ = std::max(known_, sequence + 1);
    while (prefix_ < known_ && seen_[prefix_]) ++prefix_;
}

void Client::noteProgress(const wire::NodeEnvelope& e) {
    if (e.epochNodes == 0 || (progress_ && progress_->epoch > e.epoch)) return;
    if (!progress_ || progress_->epoch != e.epoch) {
        progress_ = EpochProgress{};
        progress_->epoch = e.epoch;
        progress_->firstSequence = e.epochFirstSequence;
        progress_->nodes = e.epochNodes;
        progress_->pixelMm = e.pixelMm;
        progress_->through = e.epochFirstSequence;
        progress_->foveaSequences = e.foveaSequences;
    }
    progress_->iterationLast[e.iteration] = e.iterationLastSequence;
    EpochProgress& p = *progress_;
    const uint64_t end = std::min<uint64_t>(p.firstSequence + p.nodes, seen_.size());
    while (p.through < end && seen_[p.through]) ++p.through;
}

void Client::maintain() {
    const Clock::time_point now = Clock::now();
    if (probeId_ != 0 && now - probeSent_ > options_.requestTimeout) {
        probeId_ = 0;
        lost_ = true;
    }
    if (lost_) {
        if (now - lastAttempt_ >= options_.requestTimeout) reconnect();
        return;
    }
    if (stream_.empty()) return;
    if (probeId_ == 0 && now - lastData_ >= options_.probeInterval &&
        now - probeSent_ >= options_.probeInterval) {
        probeId_ = nextId_++;
        probeSent_ = now;
        send(probeId_, wire::JoinStream{stream_, meta_.name, false});
    }
    askMissing();
}

void Client::askMissing() {
    const Clock::time_point now = Clock::now();
    std::vector<wire::SequenceRange> ranges;
    const auto flush = [&] {
        if (ranges.empty()) return;
        ++stats_.resendRequests;
        send(nextId_++, wire::Resend{stream_, std::move(ranges), ownTopic_});
        ranges.clear();
    };
    for (uint64_t q = std::max(prefix_, base_); q < known_; ++q) {
        if (seen_[q]) continue;
        if (asked_[q] == Clock::time_point{}) {
            // Just found missing: it may still be in our socket (a probe can run ahead of a
            // starved viewer's reading), so it is asked for only if still missing later.
            asked_[q] = now;
            continue;
        }
        if (now - asked_[q] < options_.resendAfter) continue;
        asked_[q] = now;
        ++stats_.sequencesAsked;
        if (!ranges.empty() && ranges.back().last + 1 == q)
            ranges.back().last = q;
        else
            ranges.push_back({q, q});
        if (ranges.size() == wire::kMaxRanges) flush();
    }
    flush();
}

void Client::reconnect() {
    lastAttempt_ = Clock::now();
    ++stats_.reconnects;
    probeId_ = 0; // its answer, if any, comes from the old server's session
    try {
        connect();
        if (!stream_.empty()) {
            // The restarted server's stream starts a new sequence space; the cache stays, so
            // nodes already held are recognised and not decoded again.
            join(stream_, meta_.name, true);
            if (fovea_) {
                // The same request again, transfer function and pixel size included.
                const wire::SetFovea set = *fovea_;
                epoch_ = expect<wire::FoveaAccepted>(set, "set fovea").epoch;
            }
        }
        lost_ = false;
        lastData_ = probeSent_ = Clock::now();
    } catch (const Error&) {
        lost_ = true; // tried again after another timeout
    }
}

} // namespace fovea::transport
