#include "server.h"

#include "error.h"
#include "schedule.h"
#include "view_culling.h"

#include <algorithm>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fmt/core.h>
#include <set>

namespace fovea::transport {

namespace {

// Payload frames point into the store's mapping, which outlives the socket: nothing to free.
void keepMapped(void*, void*) {}

constexpr size_t kMaxStreams = 1024;
constexpr int kBatch = 256; // messages between looks at the control socket
constexpr std::chrono::milliseconds kIdlePoll{50};

// A name the wire accepts (printable ASCII, no space) from a file stem.
std::string volumeName(const std::string& path) {
    std::string name = std::filesystem::path(path).stem().string();
    if (name.size() > wire::kMaxStringBytes - 8) name.resize(wire::kMaxStringBytes - 8);
    for (char& c : name) {
        const auto byte = static_cast<unsigned char>(c);
        if (byte <= 0x20 || byte >= 0x7f) c = '_';
    }
    return name.empty() ? "volume" : name;
}

wire::VolumeMeta metaOf(const Store& store, std::string name) {
    const StoreHeader& h = store.header();
    wire::VolumeMeta v;
    v.name = std::move(name);
    v.dims = h.dims;
    v.padded = h.padded;
    v.spacing = h.spacing;
    v.voxelType = h.sourceType;
    v.storedType = h.storedType;
    v.transform = h.transform;
    v.k = h.k;
    v.m = h.m;
    v.maxLayer = h.maxLayer;
    v.codec = h.codec;
    v.nodeCount = h.nodeCount;
    v.valueMin = h.valueMin;
    v.valueMax = h.valueMax;
    v.description =
        h.description.substr(0, std::min(h.description.find('\0'), size_t{wire::kMaxStringBytes}));
    v.coefficientBits = h.coefficientBits;
    v.scale = h.scale;
    v.offset = h.offset;
    v.maxError = h.maxError;
    return v;
}

// What a SetFovea asks to leave out or put off. A transfer function the classify table refuses
// (the wire allows repeated values, a TransferFunction does not) culls nothing.
ViewNeeds needsOf(const wire::SetFovea& set, const Store& store) {
    ViewNeeds needs;
    needs.pixelMm = set.pixelMm;
    if (set.transferFunction.empty()) return needs;
    TransferFunction tf;
    tf.name = "SetFovea.transfer_function";
    tf.units = set.tfUnits == wire::TfUnits::Physical ? TransferFunction::Units::Physical
                                                      : TransferFunction::Units::Normalized;
    for (const wire::TfPoint& p : set.transferFunction)
        tf.points.push_back({p.value, p.r, p.g, p.b, p.a});
    try {
        (void)TransparencyTest(tf, store.header());
        needs.cull = std::move(tf);
    } catch (const Error&) {
    }
    return needs;
}

std::string boundEndpoint(zmq::socket_t& socket, const std::string& endpoint, const char* what) {
    try {
        socket.bind(endpoint);
    } catch (const zmq::error_t& e) {
        fail("{} endpoint {}: cannot bind: {}", what, endpoint, e.what());
    }
    return socket.get(zmq::sockopt::last_endpoint);
}

} // namespace

struct Server::Stream {
    struct Sent {
        int64_t node = 0;
        uint32_t epoch = 0;
        uint16_t iteration = 0;
    };
    struct Fresh {
        int64_t node = 0;
        uint16_t iteration = 0;
    };
    std::string name;
    size_t volume = 0;
    uint32_t epoch = 0;
    std::vector<wire::SetFovea> foveas; // by epoch - 1: what each epoch's nodes were sent for
    // By epoch - 1: its sequences first .. first + nodes - 1, where each iteration ends, and
    // how many of them hold the full-resolution fovea.
    struct Plan {
        uint64_t first = 0, nodes = 0;
        std::vector<uint64_t> iterationLast; // by iteration - 1
        uint64_t foveaSequences = 0;
    };
    std::vector<Plan> plans;
    std::vector<Sent> sent;         // by sequence: what went out, to send it again alike
    std::vector<uint8_t> published; // by node index
    std::deque<Fresh> fresh;        // the current schedule's nodes not yet published
    uint64_t spare = 0;             // sequences left for announcing epochs that add nothing
    // Sequences to publish again, each on the topic it was asked for on: the stream's, or the
    // asking viewer's own (so the stream's other viewers are not sent it again). Repeated
    // requests queue a (sequence, topic) once.
    struct Resend {
        uint64_t sequence = 0;
        std::string topic;
    };
    std::deque<Resend> resends;
    std::set<std::pair<uint64_t, std::string>> resendQueued;
    bool busy() const { return !fresh.empty() || !resends.empty(); }
    void queueResend(uint64_t sequence, const std::string& topic) {
        if (!resendQueued.emplace(sequence, topic).second) return;
        resends.push_back({sequence, topic});
    }
    // The new epoch's nodes not yet published, in schedule order, and its Plan. `fovea`: the
    // full-resolution fovea's nodes (region-based's first iteration), culled or not.
    void plan(const Schedule& schedule, const Layout& layout, const std::vector<NodeKey>& fovea) {
        Plan& p = plans.emplace_back();
        p.first = sent.size();
        const std::set<NodeKey> wanted(fovea.begin(), fovea.end());
        for (size_t i = 0; i < schedule.iterations.size(); ++i) {
            for (const NodeKey& key : schedule.iterations[i]) {
                const int64_t node = layout.indexOf(key);
                if (published[static_cast<size_t>(node)]) continue;
                fresh.push_back({node, static_cast<uint16_t>(i + 1)});
                if (wanted.count(key)) p.foveaSequences = fresh.size();
            }
            // An iteration that adds nothing ends where the one before did.
            p.iterationLast.push_back(p.first + std::max<uint64_t>(fresh.size(), 1) - 1);
        }
        // An epoch that adds nothing still announces itself (and that it is complete) with one
        // node it needs sent again: the schedule's first, an average block. With no spare
        // sequence left only its requester learns of it (FoveaAccepted: nothing scheduled).
        if (fresh.empty() && spare > 0 && !schedule.iterations.empty() &&
            !schedule.iterations[0].empty()) {
            --spare;
            fresh.push_back({layout.indexOf(schedule.iterations[0][0]), 1});
            for (uint64_t& last : p.iterationLast) last = p.first;
        }
        p.nodes = fresh.size();
    }
};

Server::Server(ServerOptions options)
    : options_(std::move(options)), context_(1), control_(context_, zmq::socket_type::router),
      data_(context_, zmq::socket_type::pub), bucket_(options_.bytesPerSecond) {
    if (options_.stores.empty()) fail("serve: no store given");
    if (options_.stores.size() > wire::kMaxVolumes)
        fail("serve: {} stores, at most {} can be served", options_.stores.size(),
             wire::kMaxVolumes);
    std::set<std::string> names;
    for (const std::string& path : options_.stores) {
        stores_.push_back(Store::open(path));
        std::string name = volumeName(path);
        for (int n = 2; names.count(name); ++n) name = fmt::format("{}-{}", volumeName(path), n);
        names.insert(name);
        volumes_.push_back(metaOf(stores_.back(), name));
        // Nodes wholly in padding are never scheduled: their sequences are free for epochs that
        // announce themselves with a node sent again, so a stream never publishes more
        // sequences than the volume has nodes (which a viewer relies on to bound its books).
        const Layout& layout = stores_.back().layout();
        uint64_t spare = 0;
        for (int64_t i = 0; i < layout.nodeCount(); ++i)
            spare += layout.touchesVolume(layout.keyOf(i)) ? 0 : 1;
        spareSequences_.push_back(spare);
    }
    for (const Store& store : stores_) gains_.emplace_back(store); // stores_ moves no more
    if (options_.precomputeGains)
        for (NodeGainCache& gains : gains_) gains.computeAll();
    wire::Welcome welcome{wire::kProtocolVersion, options_.name, volumes_};
    std::string why;
    if (!wire::validate(wire::ControlMessage{wire::kProtocolVersion, 0, welcome}, &why))
        fail("serve: the stores cannot be described to viewers: {}", why);

    control_.set(zmq::sockopt::linger, 0);
    // Far above any control message: libzmq drops the peer beyond it, below it we count.
    control_.set(zmq::sockopt::maxmsgsize, static_cast<int64_t>(16 * wire::kMaxControlBytes));
    data_.set(zmq::sockopt::linger, 0);
    data_.set(zmq::sockopt::sndhwm, options_.sendHighWaterMark);
    controlEndpoint_ = boundEndpoint(control_, options_.control, "control");
    dataEndpoint_ = boundEndpoint(data_, options_.data, "data");
}

Server::~Server() {
    stop();
}

void Server::start() {
    if (thread_.joinable()) return;
    stopFlag_ = false;
    thread_ = std::thread([this] { run(stopFlag_); });
}

void Server::stop() {
    stopFlag_ = true;
    if (thread_.joinable()) thread_.join();
}

ServerStats Server::stats() const {
    ServerStats s;
    s.controlMessages = stats_.controlMessages;
    s.badMessages = stats_.badMessages;
    s.errorsSent = stats_.errorsSent;
    s.nodesPublished = stats_.nodesPublished;
    s.nodesResent = stats_.nodesResent;
    s.bytesPublished = stats_.bytesPublished;
    s.streams = stats_.streams;
    s.nodesCulled = stats_.nodesCulled;
    s.nodesDeferred = stats_.nodesDeferred;
    return s;
}

void Server::note(std::string_view line) {
    if (options_.log)
        options_.log(line);
    else
        fmt::print(stderr, "fovea serve: {}\n", line);
}

void Server::run(const std::atomic<bool>& stopFlag) {
    while (!stopFlag) {
        zmq::pollitem_t items[] = {{control_.handle(), 0, ZMQ_POLLIN, 0}};
        try {
            zmq::poll(items, 1, pollTimeout());
            if (items[0].revents & ZMQ_POLLIN) receiveControl();
            publishSome();
        } catch (const zmq::error_t& e) {
            if (e.num() == EINTR) continue; // a signal: the flag says whether to go on
            note(fmt::format("socket error: {}", e.what()));
        }
    }
}

std::chrono::milliseconds Server::pollTimeout() {
    const bool busy = std::any_of(streams_.begin(), streams_.end(),
                                  [](const auto& s) { return s.second->busy(); });
    if (!busy) return kIdlePoll;
    const auto wait = bucket_.wait(TokenBucket::Clock::now());
    return std::min(kIdlePoll, std::chrono::ceil<std::chrono::milliseconds>(wait));
}

void Server::receiveControl() {
    for (int n = 0; n < kBatch; ++n) {
        zmq::message_t peer;
        if (!control_.recv(peer, zmq::recv_flags::dontwait)) return;
        // Read every frame of the message, keeping only what a request can have.
        zmq::message_t body;
        size_t frames = 1;
        for (bool more = peer.more(); more;) {
            zmq::message_t frame;
            (void)control_.recv(frame, zmq::recv_flags::none);
            more = frame.more();
            if (++frames == 2) body = std::move(frame);
        }
        if (frames != 2) {
            refuse(&peer, fmt::format("{} frames where a request has 1", frames - 1));
            continue;
        }
        handle(peer,
               std::span<const uint8_t>(static_cast<const uint8_t*>(body.data()), body.size()));
    }
}

void Server::refuse(const zmq::message_t* peer, const std::string& why) {
    ++stats_.badMessages;
    if (!loggedBad_) {
        loggedBad_ = true;
        note(
            fmt::format("refused a control message ({}); later ones are counted, not logged", why));
    }
    if (peer) replyError(*peer, 0, wire::ErrorCode::BadMessage, why);
}

void Server::reply(const zmq::message_t& peer, uint32_t requestId, wire::Control body) {
    const std::vector<uint8_t> bytes =
        wire::encode(wire::ControlMessage{wire::kProtocolVersion, requestId, std::move(body)});
    // A ROUTER drops what it cannot route; dontwait keeps a stalled peer from stalling us.
    if (control_.send(zmq::buffer(peer.data(), peer.size()),
                      zmq::send_flags::sndmore | zmq::send_flags::dontwait))
        (void)control_.send(zmq::buffer(bytes), zmq::send_flags::dontwait);
}

void Server::replyError(const zmq::message_t& peer, uint32_t requestId, wire::ErrorCode code,
                        std::string message) {
    ++stats_.errorsSent;
    if (message.size() > wire::kMaxStringBytes) message.resize(wire::kMaxStringBytes);
    std::replace(message.begin(), message.end(), '\0', ' ');
    reply(peer, requestId, wire::ErrorReply{code, std::move(message)});
}

void Server::handle(const zmq::message_t& peer, std::span<const uint8_t> bytes) {
    std::string why;
    const std::optional<wire::ControlMessage> decoded = wire::decodeControl(bytes, &why);
    if (!decoded) {
        refuse(&peer, why);
        return;
    }
    const uint32_t id = decoded->requestId;
    const auto error = [&](wire::ErrorCode code, std::string message) {
        replyError(peer, id, code, std::move(message));
    };
    const auto findStream = [&](const std::string& name) -> Stream* {
        auto it = streams_.find(name);
        if (it != streams_.end()) return it->second.get();
        error(wire::ErrorCode::UnknownStream, fmt::format("no stream named {}", name));
        return nullptr;
    };
    ++stats_.controlMessages;
    const wire::Control& body = decoded->body;

    if (const auto* hello = std::get_if<wire::Hello>(&body)) {
        if (hello->protocolVersion != wire::kProtocolVersion)
            return error(wire::ErrorCode::VersionMismatch,
                         fmt::format("protocol {} asked, this server speaks {}",
                                     hello->protocolVersion, wire::kProtocolVersion));
        return reply(peer, id, wire::Welcome{wire::kProtocolVersion, options_.name, volumes_});
    }

    if (const auto* join = std::get_if<wire::JoinStream>(&body)) {
        auto it = streams_.find(join->stream);
        if (it == streams_.end()) {
            if (!join->create) return (void)findStream(join->stream);
            const auto v = std::find_if(volumes_.begin(), volumes_.end(),
                                        [&](const auto& m) { return m.name == join->volume; });
            if (v == volumes_.end())
                return error(wire::ErrorCode::UnknownVolume,
                             fmt::format("no volume named {}", join->volume));
            if (streams_.size() >= kMaxStreams)
                return error(
                    wire::ErrorCode::TooLarge,
                    fmt::format("{} streams already, the most one server holds", streams_.size()));
            auto stream = std::make_unique<Stream>();
            stream->name = join->stream;
            stream->volume = static_cast<size_t>(v - volumes_.begin());
            stream->published.assign(static_cast<size_t>(v->nodeCount), 0);
            stream->spare = spareSequences_[stream->volume];
            it = streams_.emplace(join->stream, std::move(stream)).first;
            stats_.streams = streams_.size();
        } else if (!join->volume.empty() && volumes_[it->second->volume].name != join->volume) {
            return error(wire::ErrorCode::UnknownVolume,
                         fmt::format("stream {} shows volume {}, not {}", join->stream,
                                     volumes_[it->second->volume].name, join->volume));
        }
        const Stream& s = *it->second;
        return reply(peer, id, wire::Joined{s.name, s.epoch, s.sent.size(), s.name});
    }

    if (const auto* set = std::get_if<wire::SetFovea>(&body)) {
        Stream* s = findStream(set->stream);
        if (!s) return;
        const Layout& layout = stores_[s->volume].layout();
        try {
            validateFovea(layout, set->request());
        } catch (const Error& e) {
            return error(wire::ErrorCode::BadFovea, e.what());
        }
        // The rest of the old schedule is dropped unsent: what the new one needs is in it again.
        ++s->epoch;
        s->foveas.push_back(*set);
        s->foveas.back().transferFunction.clear(); // centre, size, scheme, pixel_mm are sent on
        s->fresh.clear();
        Schedule schedule = streamSchedule(gains_[s->volume], *set);
        // What the viewer cannot see is left out, what is finer than its pixels goes last.
        const ScheduleShape shape =
            shapeSchedule(schedule, stores_[s->volume], needsOf(*set, stores_[s->volume]));
        stats_.nodesCulled += static_cast<uint64_t>(shape.culled);
        stats_.nodesDeferred += static_cast<uint64_t>(shape.deferred);
        const Schedule regions = makeSchedule(layout, set->request(), Scheme::RegionBased);
        s->plan(schedule, layout,
                regions.iterations.empty() ? std::vector<NodeKey>{} : regions.iterations.front());
        return reply(peer, id,
                     wire::FoveaAccepted{s->name, s->epoch, s->sent.size(), s->fresh.size()});
    }

    if (const auto* resend = std::get_if<wire::Resend>(&body)) {
        Stream* s = findStream(resend->stream);
        if (!s) return;
        // Sorted and walked once, so overlapping ranges cost no more than the sequences
        // published; those not yet published are not there to resend.
        std::vector<wire::SequenceRange> ranges = resend->ranges;
        std::sort(ranges.begin(), ranges.end(),
                  [](const auto& a, const auto& b) { return a.first < b.first; });
        uint64_t next = 0;
        for (const wire::SequenceRange& r : ranges)
            for (uint64_t q = std::max(r.first, next); q <= r.last && q < s->sent.size(); ++q) {
                s->queueResend(q, resend->topic.empty() ? s->name : resend->topic);
                next = q + 1;
            }
        return;
    }

    if (const auto* snapshot = std::get_if<wire::Snapshot>(&body)) {
        Stream* s = findStream(snapshot->stream);
        if (!s) return;
        const std::string& topic = snapshot->topic.empty() ? s->name : snapshot->topic;
        for (uint64_t q = 0; q < s->sent.size(); ++q) s->queueResend(q, topic);
        // Answered at once with the range the republished nodes cover, so a viewer knows what
        // to wait for; the nodes follow on the data socket at the paced rate.
        const uint64_t n = s->sent.size();
        return reply(peer, id,
                     wire::SnapshotDone{s->name, n ? uint64_t{0} : uint64_t{1}, n ? n - 1 : 0});
    }

    if (const auto* leave = std::get_if<wire::Leave>(&body)) {
        // A stream outlives its viewers: another may be on it, or come back to it.
        (void)findStream(leave->stream);
        return;
    }

    // A server's own messages (Welcome, Joined, ...) are not requests.
    --stats_.controlMessages;
    refuse(&peer, fmt::format("message type {} is not a request", body.index() + 1));
}

bool Server::publishSome() {
    for (int n = 0; n < kBatch; ++n) {
        if (!bucket_.ready(TokenBucket::Clock::now())) return true;
        // Round robin: the first busy stream after the one served last.
        Stream* next = nullptr;
        auto it = streams_.upper_bound(nextStream_);
        for (size_t k = 0; k < streams_.size() && !next; ++k, ++it) {
            if (it == streams_.end()) it = streams_.begin();
            if (it->second->busy()) next = it->second.get();
        }
        if (!next) return false;
        nextStream_ = next->name;
        if (!next->resends.empty()) {
            const Stream::Resend r = std::move(next->resends.front());
            next->resends.pop_front();
            next->resendQueued.erase({r.sequence, r.topic});
            // Counted before it goes, so the stats are never behind what a viewer holds.
            ++stats_.nodesResent;
            publish(*next, r.sequence, r.topic);
        } else {
            const Stream::Fresh f = next->fresh.front();
            next->fresh.pop_front();
            next->sent.push_back({f.node, next->epoch, f.iteration});
            next->published[static_cast<size_t>(f.node)] = 1;
            ++stats_.nodesPublished;
            publish(*next, next->sent.size() - 1, next->name);
        }
    }
    return true;
}

wire::NodeEnvelope storedNodeEnvelope(const Store& store, const NodeKey& key) {
    const IndexEntry& entry = store.entry(key);
    wire::NodeEnvelope e;
    e.key = key;
    e.codec = entry.codec;
    e.flags = entry.flags;
    e.payloadSize = entry.size;
    e.coefficientCount = static_cast<uint32_t>(store.layout().coefficientsIn(key));
    e.checksum = entry.checksum;
    e.valueMin = entry.valueMin;
    e.valueMax = entry.valueMax;
    return e;
}

Schedule streamSchedule(NodeGainCache& gains, const wire::SetFovea& fovea) {
    const Store& store = gains.store();
    // A node's envelope as published (the stored fields, the stream's and the fovea's) and
    // its topic, the stream's name.
    wire::NodeEnvelope sample = storedNodeEnvelope(store, store.layout().keyOf(0));
    sample.stream = fovea.stream;
    sample.foveaCentre = fovea.centre;
    sample.foveaSize = fovea.size;
    sample.scheme = fovea.scheme;
    sample.pixelMm = fovea.pixelMm;
    wire::EnvelopeWriter writer;
    ScheduleOptions options;
    options.nodeOverheadBytes =
        static_cast<double>(fovea.stream.size() + writer.write(sample).size());
    return makeSchedule(gains, fovea.request(), fovea.scheme, options);
}

void Server::publish(Stream& stream, uint64_t sequence, const std::string& topic) {
    const Stream::Sent& sent = stream.sent[sequence];
    const Store& store = stores_[stream.volume];
    wire::NodeEnvelope e = storedNodeEnvelope(store, store.layout().keyOf(sent.node));
    e.stream = stream.name;
    e.sequence = sequence;
    e.epoch = sent.epoch;
    e.iteration = sent.iteration;
    const wire::SetFovea& fovea = stream.foveas[sent.epoch - 1];
    e.foveaCentre = fovea.centre;
    e.foveaSize = fovea.size;
    e.scheme = fovea.scheme;
    e.pixelMm = fovea.pixelMm;
    const Stream::Plan& plan = stream.plans[sent.epoch - 1];
    e.epochFirstSequence = plan.first;
    e.epochNodes = plan.nodes;
    e.iterationLastSequence = plan.iterationLast[sent.iteration - 1];
    e.foveaSequences = plan.foveaSequences;
    const std::span<const uint8_t> envelope = envelopes_.write(e);
    const std::span<const uint8_t> code = store.code(sent.node);
    zmq::message_t payload(const_cast<uint8_t*>(code.data()), code.size(), keepMapped, nullptr);
    stats_.bytesPublished += code.size();
    // PUB never blocks: past the high-water mark it drops, and the viewer's gap check repairs.
    (void)data_.send(zmq::buffer(topic), zmq::send_flags::sndmore);
    (void)data_.send(zmq::buffer(envelope.data(), envelope.size()), zmq::send_flags::sndmore);
    (void)data_.send(payload, zmq::send_flags::none);
    bucket_.take(topic.size() + envelope.size() + code.size());
}

} // namespace fovea::transport
