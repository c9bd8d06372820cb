// The transport over real sockets (tcp on 127.0.0.1, wildcard ports), on ch2.nii.gz padded to
// 256^3 (a Shepp-Logan phantom of ch2's extent when mricron-data is absent), each figure beside
// what it is judged against, measured in the same run:
// 1. a whole-stream publish (every node, no rate limit) received by one Client and by a bare
//    SUB, against plain cppzmq PUB/SUB sending as many 3-frame messages of the same sizes
//    (target: the server at 80% of plain or better);
// 2. one stream fanned out to 1, 8 and 32 clients (and bare SUBs), a thread each;
// 3. time to the first image and to the full-resolution fovea at 50KB/s, 1MB/s and 30Mbit/s for
//    both schemes, the thesis's fovea (100,105,75) size 50, beside the thesis's Table 3 (whose
//    link the thesis does not name). The whole schedule is about 320 kB on the wire, so even
//    50KB/s runs to the end in about 6.5 s a phase; each phase is capped at kPhaseCap anyway;
// 4. a fovea move by a quarter of its size: the bytes of the new epoch against a fresh stream's
//    request of the new fovea (target: 30% or less), and the time to its full resolution;
// 5. a viewer's memory after the thesis's schedule: cache tiles, layer values, held volume.
#include "client.h"
#include "foveation.h"
#include "pacing.h"
#include "phantoms.h"
#include "prep.h"
#include "readers.h"
#include "schedule.h"
#include "server.h"
#include "store.h"
#include "test_util.h"
#include "wire.h"

#include <algorithm>
#include <atomic>
#include <benchmark/benchmark.h>
#include <chrono>
#include <cstdio>
#include <fmt/core.h>
#include <iterator>
#include <latch>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

using namespace fovea;
using namespace std::chrono_literals;
using transport::Client;
using transport::ClientOptions;
using transport::Server;
using transport::ServerOptions;

namespace {

using Clock = std::chrono::steady_clock;

double secondsSince(Clock::time_point t0) {
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

struct Setup {
    fovea::testing::TempDir dir;
    std::string path;
    std::string source; // what the store was made from, for the output
    std::optional<Store> store;
};

const Setup& setup() {
    static std::unique_ptr<Setup> s = [] {
        auto out = std::make_unique<Setup>();
        out->path = out->dir.file("ch2.fvs"); // served as the volume "ch2"
        std::unique_ptr<VolumeSource> source;
        if (const auto mri = fovea::testing::mriPath("ch2.nii.gz")) {
            source = openVolume(*mri);
            out->source = "ch2.nii.gz";
        } else {
            PhantomSpec spec;
            spec.kind = "shepp-logan";
            spec.dims = {181, 217, 181};
            source = makePhantom(spec);
            out->source = "shepp-logan 181x217x181 (mricron-data not installed)";
        }
        prepareStore(*source, out->path, PrepOptions{});
        out->store = Store::open(out->path);
        return out;
    }();
    return *s;
}

const Store& store() {
    return *setup().store;
}

const FoveaRequest kThesisFovea{{100, 105, 75}, 50};
// A quarter of the fovea's size along x: 50 / 4 = 12.5, taken as 12.
const FoveaRequest kMovedFovea{{112, 105, 75}, 50};

FoveaRequest wholeVolume() {
    const Dims& d = store().layout().dims();
    return FoveaRequest{{d[0] / 2, d[1] / 2, d[2] / 2}, 1 << 12}; // every ROI is its whole layer
}

ServerOptions serverOptions(uint64_t rate = 0) {
    ServerOptions o;
    o.stores = {setup().path};
    o.control = "tcp://127.0.0.1:*";
    o.data = "tcp://127.0.0.1:*";
    o.bytesPerSecond = rate;
    o.log = [](std::string_view) {};
    return o;
}

ClientOptions clientOptions(const Server& server) {
    ClientOptions o;
    o.control = server.controlEndpoint();
    o.data = server.dataEndpoint();
    o.requestTimeout = 5000ms; // two shared cores, 32 clients
    return o;
}

// The slow joiner, openly: a SUB's subscription reaches the PUB some time after join() returns;
// this pause (outside every timed part) makes a lost head, and the resends it costs, unlikely.
// Resends are counted and printed, so a run where it was not enough shows.
void settle() {
    std::this_thread::sleep_for(30ms);
}

std::vector<NodeKey> flatten(const Schedule& schedule) {
    std::vector<NodeKey> keys;
    for (const auto& it : schedule.iterations) keys.insert(keys.end(), it.begin(), it.end());
    return keys;
}

// A data message's frame sizes, as the server sends node `key` as `sequence` of a fresh stream.
struct Frames {
    NodeKey key;
    size_t topic = 0, envelope = 0, payload = 0;
    size_t total() const { return topic + envelope + payload; }
};

std::vector<Frames> framesOf(const Schedule& schedule, const std::string& stream) {
    const Store& s = store();
    wire::EnvelopeWriter writer;
    std::vector<Frames> out;
    for (size_t i = 0; i < schedule.iterations.size(); ++i)
        for (const NodeKey& key : schedule.iterations[i]) {
            // The fields Server::publish fills: FlatBuffers leaves out defaults, so sizes vary.
            wire::NodeEnvelope e = transport::storedNodeEnvelope(s, key);
            e.stream = stream;
            e.sequence = out.size();
            e.epoch = 1;
            e.iteration = static_cast<uint16_t>(i + 1);
            out.push_back({key, stream.size(), writer.write(e).size(), e.payloadSize});
        }
    return out;
}

size_t totalBytes(const std::vector<Frames>& frames) {
    size_t n = 0;
    for (const Frames& f : frames) n += f.total();
    return n;
}

// Wire bytes sent until every one of `keys` has gone out, in send order.
size_t bytesUntil(const std::vector<Frames>& frames, std::span<const NodeKey> keys) {
    const std::set<NodeKey> wanted(keys.begin(), keys.end());
    size_t bytes = 0, upTo = 0, seen = 0;
    for (const Frames& f : frames) {
        bytes += f.total();
        if (wanted.count(f.key) && ++seen == wanted.size()) upTo = bytes;
    }
    return upTo;
}

// Every root (layer-0 cell) the schedule holds: a complete coarse image.
std::vector<NodeKey> averageBlocks(std::span<const NodeKey> keys) {
    std::vector<NodeKey> out;
    for (const NodeKey& k : keys)
        if (k.level == kAverageLevel) out.push_back(k);
    return out;
}

// The finest level's nodes covering ROI_L, with their ancestors (without which they cannot be
// reconstructed): the fovea at full resolution.
std::vector<NodeKey> fullResolutionKeys(const Layout& layout, const FoveaRequest& fovea) {
    const int L = layout.maxLayer();
    const BlockRange r = blocksCovering(layout, L, roisPerLayer(layout, fovea)[L]);
    std::set<NodeKey> keys;
    for (const NodeKey& k : foveatedNodeSet(layout, fovea)) {
        if (k.level != r.level) continue;
        if (k.x < r.begin[0] || k.x > r.end[0] || k.y < r.begin[1] || k.y > r.end[1] ||
            k.z < r.begin[2] || k.z > r.end[2])
            continue;
        for (std::optional<NodeKey> a = k; a; a = layout.parent(*a)) keys.insert(*a);
    }
    return {keys.begin(), keys.end()};
}

// A set of keys to hold, and when the client first held them all (seconds from the request).
struct Milestone {
    std::vector<NodeKey> keys;
    double seconds = -1;
};

// Polls until every milestone is reached; false when `limit` came first.
bool pollUntil(Client& client, std::vector<Milestone*> milestones, Clock::time_point t0,
               std::chrono::seconds limit) {
    const auto deadline = t0 + limit;
    for (;;) {
        bool all = true;
        for (Milestone* m : milestones) {
            if (m->seconds < 0 && client.holdsAll(m->keys)) m->seconds = secondsSince(t0);
            all = all && m->seconds >= 0;
        }
        if (all) return true;
        if (Clock::now() > deadline) return false;
        client.poll(5ms);
    }
}

// A fresh viewer on a new stream, joined and subscribed, before anything is timed.
std::unique_ptr<Client> joinedClient(const Server& server, const std::string& stream,
                                     bool create = true) {
    auto client = std::make_unique<Client>(clientOptions(server));
    client->connect();
    client->join(stream, "ch2", create);
    return client;
}

// ---- 1. Whole-stream throughput ----------------------------------------------------------------

struct Throughput {
    double seconds = 1e9; // the fastest run
    double first = 0;     // until the first message arrived, in that run
    uint64_t nodes = 0, bytes = 0, resends = 0;
};
std::map<std::string, Throughput> g_whole;

void report(benchmark::State& state, const std::string& name, double best, double first,
            size_t nodes, size_t bytes, uint64_t resends) {
    Throughput& t = g_whole[name];
    t.seconds = best;
    t.first = first;
    t.nodes = nodes;
    t.bytes = bytes;
    t.resends = resends;
    state.counters["nodes_per_s"] = static_cast<double>(nodes) / best;
    state.counters["MB_per_s"] = static_cast<double>(bytes) / best / 1e6;
    state.counters["resends"] = static_cast<double>(resends);
}

// Plain cppzmq, same process, loopback tcp, a context per side (as the server and a client have):
// the same count of [topic][envelope][payload] messages of the same sizes, nothing else.
// With `zeroCopy` the payload frames point into one buffer, as the server's into the mapping.
void wholeStreamPlain(benchmark::State& state, bool zeroCopy) {
    const std::vector<Frames> frames =
        framesOf(makeSchedule(store().layout(), wholeVolume(), Scheme::RegionBased), "w0");
    zmq::context_t pubContext(1), subContext(1);
    zmq::socket_t pub(pubContext, zmq::socket_type::pub), sub(subContext, zmq::socket_type::sub);
    pub.set(zmq::sockopt::linger, 0);
    pub.set(zmq::sockopt::sndhwm, 1 << 20); // as the server's
    sub.set(zmq::sockopt::linger, 0);
    sub.set(zmq::sockopt::rcvhwm, 1 << 20); // as the client's
    sub.set(zmq::sockopt::rcvtimeo, 5000);
    pub.bind("tcp://127.0.0.1:*");
    sub.connect(pub.get(zmq::sockopt::last_endpoint));
    sub.set(zmq::sockopt::subscribe, "");
    // The slow joiner: probe until the subscription has arrived, then drain the probes.
    for (;;) {
        (void)pub.send(zmq::str_buffer("probe"), zmq::send_flags::none);
        zmq::pollitem_t item{sub.handle(), 0, ZMQ_POLLIN, 0};
        if (zmq::poll(&item, 1, 10ms) > 0) break;
    }
    sub.set(zmq::sockopt::rcvtimeo, 50);
    for (zmq::message_t m; sub.recv(m);) {
    }
    sub.set(zmq::sockopt::rcvtimeo, 5000);

    size_t largest = 0;
    for (const Frames& f : frames) largest = std::max({largest, f.envelope, f.payload});
    const std::vector<uint8_t> bytes(largest, 0x5a);
    const std::string topic = "w0";
    double best = 1e9, bestFirst = 0;
    for (auto _ : state) {
        const auto t0 = Clock::now();
        std::thread sender([&] {
            for (const Frames& f : frames) {
                (void)pub.send(zmq::buffer(topic), zmq::send_flags::sndmore);
                (void)pub.send(zmq::buffer(bytes.data(), f.envelope), zmq::send_flags::sndmore);
                if (zeroCopy) {
                    zmq::message_t payload(
                        const_cast<uint8_t*>(bytes.data()), f.payload, [](void*, void*) {},
                        nullptr);
                    (void)pub.send(payload, zmq::send_flags::none);
                } else {
                    (void)pub.send(zmq::buffer(bytes.data(), f.payload), zmq::send_flags::none);
                }
            }
        });
        size_t received = 0;
        double first = 0;
        for (; received < frames.size(); ++received) {
            zmq::message_t part;
            bool ok = true;
            for (int p = 0; p < 3 && ok; ++p) ok = sub.recv(part).has_value();
            if (!ok) break;
            if (received == 0) first = secondsSince(t0);
        }
        const double seconds = secondsSince(t0);
        sender.join();
        if (received != frames.size()) {
            state.SkipWithError("plain PUB/SUB lost messages");
            return;
        }
        state.SetIterationTime(seconds);
        if (seconds < best) {
            best = seconds;
            bestFirst = first;
        }
    }
    report(state, zeroCopy ? "plain, zero-copy payload" : "plain", best, bestFirst, frames.size(),
           totalBytes(frames), 0);
}

// A DEALER speaking the control protocol directly, so a bare SUB can take the data alone.
class RawControl {
public:
    RawControl(zmq::context_t& context, const std::string& endpoint)
        : socket_(context, zmq::socket_type::dealer) {
        socket_.set(zmq::sockopt::linger, 0);
        socket_.connect(endpoint);
    }
    void send(wire::Control body) {
        const auto bytes = wire::encode(wire::ControlMessage{wire::kProtocolVersion, ++id_, body});
        (void)socket_.send(zmq::buffer(bytes), zmq::send_flags::none);
    }
    bool answered() {
        zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
        if (zmq::poll(&item, 1, 5000ms) == 0) return false;
        zmq::message_t reply;
        (void)socket_.recv(reply);
        const auto m =
            wire::decodeControl({static_cast<const uint8_t*>(reply.data()), reply.size()});
        return m && !std::holds_alternative<wire::ErrorReply>(m->body);
    }

private:
    zmq::socket_t socket_;
    uint32_t id_ = 0;
};

// Our server's send path alone: a bare SUB counts the messages of the stream, decoding nothing.
void wholeStreamServer(benchmark::State& state) {
    Server server(serverOptions());
    server.start();
    const Schedule schedule = makeSchedule(store().layout(), wholeVolume(), Scheme::RegionBased);
    const size_t nodes = flatten(schedule).size();
    zmq::context_t context(1);
    RawControl control(context, server.controlEndpoint());
    double bestFirst = 0;
    zmq::socket_t sub(context, zmq::socket_type::sub);
    sub.set(zmq::sockopt::linger, 0);
    sub.set(zmq::sockopt::rcvhwm, 1 << 20);
    sub.set(zmq::sockopt::rcvtimeo, 5000);
    sub.connect(server.dataEndpoint());
    sub.set(zmq::sockopt::subscribe, "");
    settle();
    double best = 1e9;
    int run = 0;
    size_t bytes = 0;
    for (auto _ : state) {
        const std::string stream = fmt::format("w{}", run++);
        control.send(wire::JoinStream{stream, "ch2", true});
        if (!control.answered()) {
            state.SkipWithError("join: no answer");
            return;
        }
        const auto t0 = Clock::now();
        wire::SetFovea set;
        set.stream = stream;
        set.centre = wholeVolume().centre;
        set.size = wholeVolume().size;
        control.send(set);
        size_t received = 0;
        double first = 0;
        bytes = 0;
        while (received < nodes) {
            zmq::message_t parts[3];
            bool ok = true;
            for (int p = 0; p < 3 && ok; ++p) ok = sub.recv(parts[p]).has_value();
            if (!ok) break;
            if (parts[0].to_string_view() != stream) continue;
            if (received++ == 0) first = secondsSince(t0);
            bytes += parts[0].size() + parts[1].size() + parts[2].size();
        }
        const double seconds = secondsSince(t0);
        if (received != nodes || !control.answered()) {
            state.SkipWithError("the bare SUB missed messages (slow joiner?)");
            return;
        }
        state.SetIterationTime(seconds);
        if (seconds < best) {
            best = seconds;
            bestFirst = first;
        }
    }
    report(state, "server -> bare SUB", best, bestFirst, nodes, bytes, server.stats().nodesResent);
}

// What a viewer sees: each node verified, decoded into the cache and placed in the held volume.
void wholeStreamClient(benchmark::State& state) {
    Server server(serverOptions());
    server.start();
    const Schedule schedule = makeSchedule(store().layout(), wholeVolume(), Scheme::RegionBased);
    const std::vector<NodeKey> keys = flatten(schedule);
    double best = 1e9;
    int run = 0;
    size_t bytes = 0;
    for (auto _ : state) {
        const std::string stream = fmt::format("w{}", run++);
        auto client = joinedClient(server, stream); // a fresh cache
        settle();
        const auto t0 = Clock::now();
        client->setFovea(wholeVolume(), Scheme::RegionBased);
        while (client->stats().nodes < keys.size() && secondsSince(t0) < 60) client->poll(5ms);
        const double seconds = secondsSince(t0);
        if (!client->holdsAll(keys)) {
            state.SkipWithError("the client did not converge within 60 s");
            return;
        }
        bytes = totalBytes(framesOf(schedule, stream));
        state.SetIterationTime(seconds);
        best = std::min(best, seconds);
    }
    report(state, "server -> Client", best, 0, keys.size(), bytes, server.stats().nodesResent);
}

// ---- 2. Fan-out ----------------------------------------------------------------------------

struct FanOut {
    double seconds = 1e9;    // the fastest run
    uint64_t bytesEach = 0;  // wire bytes of the stream
    uint64_t resends = 0;    // nodes the server republished, all runs
    uint64_t asked = 0;      // sequences the clients asked for again, all runs
    uint64_t duplicates = 0; // messages of nodes already held, all runs
};
std::map<int, FanOut> g_fanOut, g_fanOutBare;

// The server's side of fan-out alone: bare SUBs (a context each, as viewers in processes of their
// own), a thread each, counting the stream's messages.
void fanOutBare(benchmark::State& state) {
    const int viewers = static_cast<int>(state.range(0));
    Server server(serverOptions());
    server.start();
    const Schedule schedule = makeSchedule(store().layout(), wholeVolume(), Scheme::RegionBased);
    const size_t nodes = flatten(schedule).size();
    zmq::context_t context(1);
    RawControl control(context, server.controlEndpoint());
    std::vector<std::unique_ptr<zmq::context_t>> contexts;
    std::vector<zmq::socket_t> subs;
    for (int i = 0; i < viewers; ++i) {
        contexts.push_back(std::make_unique<zmq::context_t>(1));
        zmq::socket_t& sub = subs.emplace_back(*contexts.back(), zmq::socket_type::sub);
        sub.set(zmq::sockopt::linger, 0);
        sub.set(zmq::sockopt::rcvhwm, 1 << 20);
        sub.set(zmq::sockopt::rcvtimeo, 10000);
        sub.connect(server.dataEndpoint());
        sub.set(zmq::sockopt::subscribe, "");
    }
    settle();
    FanOut& result = g_fanOutBare[viewers];
    int run = 0;
    for (auto _ : state) {
        const std::string stream = fmt::format("b{}", run++);
        control.send(wire::JoinStream{stream, "ch2", true});
        if (!control.answered()) {
            state.SkipWithError("join: no answer");
            return;
        }
        std::latch start(1);
        std::vector<double> finished(static_cast<size_t>(viewers), 1e9);
        std::vector<size_t> received(static_cast<size_t>(viewers), 0);
        Clock::time_point t0;
        std::vector<std::thread> threads;
        for (int i = 0; i < viewers; ++i)
            threads.emplace_back([&, i] {
                zmq::socket_t& sub = subs[static_cast<size_t>(i)];
                size_t& n = received[static_cast<size_t>(i)];
                start.wait();
                while (n < nodes) {
                    zmq::message_t parts[3];
                    bool ok = true;
                    for (int p = 0; p < 3 && ok; ++p) ok = sub.recv(parts[p]).has_value();
                    if (!ok) break;
                    if (parts[0].to_string_view() == stream) ++n;
                }
                finished[static_cast<size_t>(i)] = secondsSince(t0);
            });
        t0 = Clock::now();
        start.count_down();
        wire::SetFovea set;
        set.stream = stream;
        set.centre = wholeVolume().centre;
        set.size = wholeVolume().size;
        control.send(set);
        for (auto& t : threads) t.join();
        const bool accepted = control.answered();
        if (!accepted ||
            std::any_of(received.begin(), received.end(), [&](size_t n) { return n != nodes; })) {
            state.SkipWithError("a bare SUB missed messages");
            return;
        }
        const double seconds = *std::max_element(finished.begin(), finished.end());
        state.SetIterationTime(seconds);
        result.seconds = std::min(result.seconds, seconds);
    }
    result.bytesEach = totalBytes(framesOf(schedule, "b0"));
    result.resends = server.stats().nodesResent;
    state.counters["aggregate_MB_per_s"] =
        static_cast<double>(result.bytesEach) * viewers / result.seconds / 1e6;
}

void fanOut(benchmark::State& state) {
    const int viewers = static_cast<int>(state.range(0));
    Server server(serverOptions());
    server.start();
    const Schedule schedule = makeSchedule(store().layout(), wholeVolume(), Scheme::RegionBased);
    const std::vector<NodeKey> keys = flatten(schedule);
    FanOut& result = g_fanOut[viewers];
    int run = 0;
    for (auto _ : state) {
        const std::string stream = fmt::format("f{}", run++);
        std::vector<std::unique_ptr<Client>> clients;
        for (int i = 0; i < viewers; ++i) clients.push_back(joinedClient(server, stream, i == 0));
        settle();
        std::latch start(1);
        std::vector<double> finished(static_cast<size_t>(viewers), 1e9);
        Clock::time_point t0;
        std::vector<std::thread> threads;
        for (int i = 0; i < viewers; ++i)
            threads.emplace_back([&, i] {
                Client& c = *clients[static_cast<size_t>(i)];
                start.wait();
                if (i == 0) c.setFovea(wholeVolume(), Scheme::RegionBased);
                while (c.stats().nodes < keys.size() && secondsSince(t0) < 120) c.poll(5ms);
                finished[static_cast<size_t>(i)] = secondsSince(t0);
            });
        t0 = Clock::now();
        start.count_down();
        for (auto& t : threads) t.join();
        const double seconds = *std::max_element(finished.begin(), finished.end());
        for (const auto& c : clients)
            if (!c->holdsAll(keys)) {
                state.SkipWithError("a client did not converge within 120 s");
                return;
            }
        for (const auto& c : clients) {
            result.duplicates += c->stats().duplicates;
            result.asked += c->stats().sequencesAsked;
        }
        state.SetIterationTime(seconds);
        result.seconds = std::min(result.seconds, seconds);
    }
    result.bytesEach = totalBytes(framesOf(schedule, "f0"));
    result.resends = server.stats().nodesResent;
    state.counters["viewers"] = viewers;
    state.counters["aggregate_MB_per_s"] =
        static_cast<double>(result.bytesEach) * viewers / result.seconds / 1e6;
    state.counters["resends"] = static_cast<double>(result.resends);
    state.counters["duplicates"] = static_cast<double>(result.duplicates);
}

// ---- 3 and 4. Paced streams: first image, full-resolution fovea, a fovea move --------------

struct Paced {
    std::string rate;
    Scheme scheme = Scheme::RegionBased;
    std::vector<double> iterations; // seconds until each iteration was wholly held
    double firstImage = -1, fullResolution = -1;
    double predictedFirst = 0, predictedFull = 0; // wire bytes / rate, less the bucket's burst
    size_t bytesFirst = 0, bytesFull = 0;
    bool capped = false;
    uint64_t moveBytes = 0, freshBytes = 0; // payload bytes the server published
    uint64_t moveNodes = 0, freshNodes = 0;
    uint64_t expectedMove = 0; // payload of W_f(moved) less W_f(first), from the sets
    double moveFullResolution = -1, freshFullResolution = -1;
    uint64_t resends = 0;
};
std::vector<Paced> g_paced;

// Generous against the ~6 s the slowest phase needs at 50KB/s (about 310 kB on the wire).
constexpr std::chrono::seconds kPhaseCap{40};

void paced(benchmark::State& state, const char* rateText, Scheme scheme) {
    const uint64_t rate = transport::parseRate(rateText);
    const Layout& layout = store().layout();
    const Schedule schedule = makeSchedule(layout, kThesisFovea, scheme);
    const std::vector<NodeKey> all = flatten(schedule);
    const std::vector<Frames> frames = framesOf(schedule, "p");
    Paced r;
    r.rate = rateText;
    r.scheme = scheme;
    for (auto _ : state) {
        Server server(serverOptions(rate));
        server.start();
        std::vector<Milestone> iterations(schedule.iterations.size());
        std::vector<NodeKey> sofar;
        for (size_t i = 0; i < iterations.size(); ++i) {
            sofar.insert(sofar.end(), schedule.iterations[i].begin(), schedule.iterations[i].end());
            iterations[i].keys = sofar;
        }
        Milestone first{averageBlocks(all)}, full{fullResolutionKeys(layout, kThesisFovea)};
        std::vector<Milestone*> wanted{&first, &full};
        for (Milestone& m : iterations) wanted.push_back(&m);

        auto viewer = joinedClient(server, "p");
        settle();
        auto t0 = Clock::now();
        viewer->setFovea(kThesisFovea, scheme);
        r.capped = !pollUntil(*viewer, wanted, t0, kPhaseCap);
        r.firstImage = first.seconds;
        r.fullResolution = full.seconds;
        for (const Milestone& m : iterations) r.iterations.push_back(m.seconds);
        state.SetIterationTime(full.seconds > 0 ? full.seconds : secondsSince(t0));

        // The move: only what the stream never published goes out in the new epoch.
        settle(); // the server counts a node after sending it: a client can hold it first
        const transport::ServerStats before = server.stats();
        Milestone moved{fullResolutionKeys(layout, kMovedFovea)};
        Milestone movedAll{foveatedNodeSet(layout, kMovedFovea)};
        t0 = Clock::now();
        viewer->setFovea(kMovedFovea, scheme);
        r.capped = !pollUntil(*viewer, {&moved, &movedAll}, t0, kPhaseCap) || r.capped;
        settle();
        const transport::ServerStats afterMove = server.stats();
        r.moveBytes = afterMove.bytesPublished - before.bytesPublished;
        r.moveNodes = afterMove.nodesPublished - before.nodesPublished;
        r.moveFullResolution = moved.seconds;
        {
            // foveatedNodeSet is in index order, not NodeKey's: sorted for set_difference.
            std::vector<NodeKey> held = foveatedNodeSet(layout, kThesisFovea);
            std::vector<NodeKey> next = movedAll.keys, added;
            std::sort(held.begin(), held.end());
            std::sort(next.begin(), next.end());
            std::set_difference(next.begin(), next.end(), held.begin(), held.end(),
                                std::back_inserter(added));
            for (const NodeKey& k : added) r.expectedMove += store().entry(k).size;
        }

        // The same fovea asked for afresh, by a new viewer on a new stream.
        auto fresh = joinedClient(server, "q");
        settle();
        Milestone freshFull{moved.keys}, freshAll{movedAll.keys};
        t0 = Clock::now();
        fresh->setFovea(kMovedFovea, scheme);
        r.capped = !pollUntil(*fresh, {&freshFull, &freshAll}, t0, kPhaseCap) || r.capped;
        settle();
        const transport::ServerStats afterFresh = server.stats();
        r.freshBytes = afterFresh.bytesPublished - afterMove.bytesPublished;
        r.freshNodes = afterFresh.nodesPublished - afterMove.nodesPublished;
        r.freshFullResolution = freshFull.seconds;
        r.resends = afterFresh.nodesResent;

        const double burst = std::max(1.0, static_cast<double>(rate) / 50); // TokenBucket's
        r.bytesFirst = bytesUntil(frames, first.keys);
        r.bytesFull = bytesUntil(frames, full.keys);
        r.predictedFirst = std::max(0.0, static_cast<double>(r.bytesFirst) - burst) / rate;
        r.predictedFull = std::max(0.0, static_cast<double>(r.bytesFull) - burst) / rate;
    }
    state.counters["first_image_s"] = r.firstImage;
    state.counters["full_res_fovea_s"] = r.fullResolution;
    state.counters["move_bytes_ratio"] =
        r.freshBytes ? static_cast<double>(r.moveBytes) / static_cast<double>(r.freshBytes) : 0;
    state.counters["move_full_res_s"] = r.moveFullResolution;
    state.counters["resends"] = static_cast<double>(r.resends);
    g_paced.push_back(r);
}

// ---- 5. A viewer's memory --------------------------------------------------------------------

struct Memory {
    size_t nodes = 0, payload = 0;
    size_t tileValues = 0, tileNormals = 0, layerValues = 0, entries = 0, volume = 0, index = 0;
    size_t total() const {
        return tileValues + tileNormals + layerValues + entries + volume + index;
    }
};
std::optional<Memory> g_memory;

// Counted from what the client holds: NodeCache keeps per tile its float values and normals,
// and below the finest layer its int64 layer values (not reachable from outside: counted as
// side^3); the LayeredVolume a pointer and a generation per cell and a word per brick; the client
// a held flag, a seen flag and a time point per node of the layout.
void viewerMemory(benchmark::State& state) {
    Server server(serverOptions());
    server.start();
    const Layout& layout = store().layout();
    const std::vector<NodeKey> keys =
        flatten(makeSchedule(layout, kThesisFovea, Scheme::RegionBased));
    Memory m;
    for (auto _ : state) {
        auto viewer = joinedClient(server, "m");
        settle();
        Milestone all{keys};
        const auto t0 = Clock::now();
        viewer->setFovea(kThesisFovea, Scheme::RegionBased);
        if (!pollUntil(*viewer, {&all}, t0, kPhaseCap)) {
            state.SkipWithError("the client did not converge");
            return;
        }
        state.SetIterationTime(all.seconds);
        m = Memory{};
        m.nodes = keys.size();
        m.payload = viewer->stats().bytes;
        const NodeCache& cache = viewer->cache();
        for (const NodeKey& k : keys) {
            const Tile* t = cache.tile(k);
            if (!t) continue;
            m.tileValues += sizeof(Tile) + t->values.capacity() * sizeof(float);
            m.tileNormals += t->normals.capacity() * sizeof(uint16_t);
            if (t->layer < layout.maxLayer()) m.layerValues += t->values.size() * sizeof(int64_t);
            // A std::map node (about 4 words) around the key, a shared_ptr and a vector, and
            // make_shared's control block.
            m.entries += 4 * sizeof(void*) + sizeof(NodeKey) + sizeof(std::shared_ptr<Tile>) +
                         sizeof(std::vector<int64_t>) + 2 * sizeof(void*);
        }
        const LayeredVolume& v = viewer->volume();
        m.volume = static_cast<size_t>(voxelCount(v.cellGrid())) *
                       (sizeof(std::shared_ptr<const Tile>) + sizeof(uint64_t)) +
                   static_cast<size_t>(voxelCount(v.brickGrid())) * sizeof(uint32_t);
        m.index = static_cast<size_t>(layout.nodeCount()) * (2 + sizeof(Clock::time_point));
    }
    g_memory = m;
    state.counters["viewer_MiB"] = static_cast<double>(m.total()) / (1 << 20);
    state.counters["payload_KiB"] = static_cast<double>(m.payload) / 1024;
}

BENCHMARK_CAPTURE(wholeStreamPlain, copied, false)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(40);
BENCHMARK_CAPTURE(wholeStreamPlain, zeroCopy, true)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(40);
BENCHMARK(wholeStreamServer)->Unit(benchmark::kMillisecond)->UseManualTime()->Iterations(40);
BENCHMARK(wholeStreamClient)->Unit(benchmark::kMillisecond)->UseManualTime()->Iterations(8);
BENCHMARK(fanOutBare)
    ->Arg(1)
    ->Arg(8)
    ->Arg(32)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(5);
BENCHMARK(fanOut)
    ->Arg(1)
    ->Arg(8)
    ->Arg(32)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(3);
BENCHMARK(viewerMemory)->Unit(benchmark::kMillisecond)->UseManualTime()->Iterations(1);
BENCHMARK_CAPTURE(paced, regionBased_30Mbit, "30Mbit/s", Scheme::RegionBased)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(1);
BENCHMARK_CAPTURE(paced, coarseToFine_30Mbit, "30Mbit/s", Scheme::CoarseToFine)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(1);
BENCHMARK_CAPTURE(paced, regionBased_1MB, "1MB/s", Scheme::RegionBased)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(1);
BENCHMARK_CAPTURE(paced, coarseToFine_1MB, "1MB/s", Scheme::CoarseToFine)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(1);
BENCHMARK_CAPTURE(paced, regionBased_50KB, "50KB/s", Scheme::RegionBased)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(1);
BENCHMARK_CAPTURE(paced, coarseToFine_50KB, "50KB/s", Scheme::CoarseToFine)
    ->Unit(benchmark::kMillisecond)
    ->UseManualTime()
    ->Iterations(1);

void printSummary() {
    const Layout& layout = store().layout();
    const Dims& p = layout.padded();
    std::printf("\nTransport over tcp 127.0.0.1, %s padded to %lldx%lldx%lld (%lld nodes in the "
                "layout); fastest of the runs:\n",
                setup().source.c_str(), static_cast<long long>(p[0]), static_cast<long long>(p[1]),
                static_cast<long long>(p[2]), static_cast<long long>(layout.nodeCount()));

    if (g_whole.count("plain")) {
        // Judged against the faster of the two plain runs.
        Throughput plain = g_whole.at("plain");
        if (g_whole.count("plain, zero-copy payload") &&
            g_whole.at("plain, zero-copy payload").seconds < plain.seconds)
            plain = g_whole.at("plain, zero-copy payload");
        std::printf("\n1. Whole stream, no rate limit: %llu messages, %.2f MB on the wire "
                    "(topic + envelope + payload)\n",
                    static_cast<unsigned long long>(plain.nodes), plain.bytes / 1e6);
        std::printf("   %-26s %9s %9s %12s %9s %9s %8s\n", "", "ms", "first ms", "nodes/s", "MB/s",
                    "vs plain", "resends");
        for (const char* name :
             {"plain", "plain, zero-copy payload", "server -> bare SUB", "server -> Client"}) {
            if (!g_whole.count(name)) continue;
            const Throughput& t = g_whole.at(name);
            std::printf("   %-26s %9.2f %9.2f %12.0f %9.1f %8.0f%% %8llu\n", name, t.seconds * 1e3,
                        t.first * 1e3, t.nodes / t.seconds, t.bytes / t.seconds / 1e6,
                        100.0 * plain.seconds / t.seconds,
                        static_cast<unsigned long long>(t.resends));
        }
        std::printf("   Payload frames leave the server zero-copy, pointing into the store's mmap "
                    "(server.cpp: zmq::message_t\n   over store.code() with a no-op free); topic "
                    "and envelope are copied into their frames. 'vs plain' is against the faster "
                    "plain run.\n");
    }

    if (!g_fanOut.empty() || !g_fanOutBare.empty()) {
        std::printf("\n2. Fan-out of one whole stream, a thread per viewer, until all hold it "
                    "(resends, asked, duplicates: all runs):\n");
        std::printf("   %-8s %8s %10s %16s %10s %10s %11s\n", "viewer", "count", "ms",
                    "aggregate MB/s", "resends", "asked", "duplicates");
        for (const auto* table : {&g_fanOutBare, &g_fanOut})
            for (const auto& [n, f] : *table)
                std::printf("   %-8s %8d %10.1f %16.1f %10llu %10llu %11llu\n",
                            table == &g_fanOut ? "Client" : "bare SUB", n, f.seconds * 1e3,
                            static_cast<double>(f.bytesEach) * n / f.seconds / 1e6,
                            static_cast<unsigned long long>(f.resends),
                            static_cast<unsigned long long>(f.asked),
                            static_cast<unsigned long long>(f.duplicates));
    }

    if (!g_paced.empty()) {
        // The thesis (Table 3, human head 256^3, same fovea) gives transmit time per iteration;
        // it names no link for them (its text speaks of networks of "tens of KB per second").
        std::printf("\n3. Thesis fovea (100,105,75) size 50, paced; seconds from SetFovea. "
                    "first = every root held (a complete\n   coarse image), full = ROI_L's "
                    "finest nodes and their ancestors held; it1..it4 = each iteration's own "
                    "time\n   (until it was wholly held, less the previous), as the thesis "
                    "lists them; pred = wire bytes / rate.\n");
        std::printf("   %-9s %-14s %7s %7s %7s %7s %7s %7s %7s %7s %6s\n", "rate", "scheme",
                    "first", "pred", "full", "pred", "it1", "it2", "it3", "it4", "capped");
        std::printf("   %-9s %-14s %7s %7s %7.3f %7s %7.3f %7.3f %7.4f %7.3f\n", "thesis",
                    "region-based", "-", "", 0.5998, "", 0.381, 0.125, 0.0938, 0.0);
        std::printf("   %-9s %-14s %7.4f %7s %7.4f %7s %7.4f %7.4f %7.4f %7.4f\n", "thesis",
                    "coarse-to-fine", 0.1468, "", 0.5118, "", 0.1468, 0.1154, 0.1404, 0.1092);
        for (const Paced& r : g_paced) {
            std::printf("   %-9s %-14s %7.3f %7.3f %7.3f %7.3f", r.rate.c_str(),
                        std::string(schemeName(r.scheme)).c_str(), r.firstImage, r.predictedFirst,
                        r.fullResolution, r.predictedFull);
            double previous = 0;
            for (double s : r.iterations) {
                std::printf(" %7.3f", s < 0 ? -1.0 : s - previous);
                previous = std::max(previous, s);
            }
            for (size_t i = r.iterations.size(); i < 4; ++i) std::printf(" %7s", "");
            std::printf(" %6s\n", r.capped ? "yes" : "no");
        }
        std::printf("   Thesis times: region-based's first displayed image is iteration I (the "
                    "fovea at full resolution, 0.381 s),\n   coarse-to-fine's full fovea is "
                    "its last iteration (0.5118 s in all). Wire bytes to first / full here:\n");
        for (const Paced& r : g_paced)
            if (r.rate == g_paced.front().rate)
                std::printf("   %-14s first %zu B, full %zu B\n",
                            std::string(schemeName(r.scheme)).c_str(), r.bytesFirst, r.bytesFull);

        std::printf("\n4. Fovea moved by 12 voxels along x to (112,105,75): payload bytes of the "
                    "new epoch against a new stream's\n   request of the same fovea, and seconds "
                    "until its full resolution is held:\n");
        std::printf("   %-9s %-14s %10s %10s %10s %7s %8s %9s %9s %8s\n", "rate", "scheme",
                    "move B", "expected", "fresh B", "ratio", "nodes", "move s", "fresh s",
                    "resends");
        for (const Paced& r : g_paced)
            std::printf("   %-9s %-14s %10llu %10llu %10llu %6.1f%% %4llu/%-4llu %8.3f %9.3f "
                        "%8llu\n",
                        r.rate.c_str(), std::string(schemeName(r.scheme)).c_str(),
                        static_cast<unsigned long long>(r.moveBytes),
                        static_cast<unsigned long long>(r.expectedMove),
                        static_cast<unsigned long long>(r.freshBytes),
                        r.freshBytes ? 100.0 * r.moveBytes / r.freshBytes : 0.0,
                        static_cast<unsigned long long>(r.moveNodes),
                        static_cast<unsigned long long>(r.freshNodes), r.moveFullResolution,
                        r.freshFullResolution, static_cast<unsigned long long>(r.resends));
    }

    if (g_memory) {
        const Memory& m = *g_memory;
        const auto mib = [](size_t b) { return static_cast<double>(b) / (1 << 20); };
        std::printf("\n5. One viewer after the thesis fovea's whole schedule (%zu nodes, %.1f KiB "
                    "of payload), counted:\n",
                    m.nodes, m.payload / 1024.0);
        std::printf("   tile values (float)            %8.2f MiB\n", mib(m.tileValues));
        std::printf("   tile normals (16-bit)          %8.2f MiB\n", mib(m.tileNormals));
        std::printf("   layer values (int64, coarse)   %8.2f MiB\n", mib(m.layerValues));
        std::printf("   cache map entries              %8.2f MiB\n", mib(m.entries));
        std::printf("   held volume (cells, bricks)    %8.2f MiB\n", mib(m.volume));
        std::printf("   client per-node flags, times   %8.2f MiB\n", mib(m.index));
        std::printf("   total                          %8.2f MiB (%.0fx the payload)\n",
                    mib(m.total()), static_cast<double>(m.total()) / m.payload);
    }
}

} // namespace

int main(int argc, char** argv) {
    benchmark::Initialize(&argc, argv);
    (void)setup(); // prepared once, before any timing
    benchmark::RunSpecifiedBenchmarks();
    benchmark::Shutdown();
    printSummary();
    return 0;
}
