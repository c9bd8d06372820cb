// The server and the client over real sockets (tcp on 127.0.0.1 with wildcard ports, and ipc in
// a temp dir): what a viewer ends up holding and rendering must equal the offline path, through
// fovea moves, losses, junk and restarts.
#include "client.h"
#include "error.h"
#include "foveal_priority.h"
#include "foveated_render.h"
#include "metrics.h"
#include "pacing.h"
#include "prep.h"
#include "progressive.h"
#include "recording.h"
#include "render_test_util.h"
#include "replay.h"
#include "schedule.h"
#include "server.h"
#include "store.h"
#include "test_util.h"
#include "wire.h"

#include <algorithm>
#include <chrono>
#include <fmt/core.h>
#include <gtest/gtest.h>
#include <iterator>
#include <map>
#include <memory>
#include <numeric>
#include <set>
#include <string>
#include <thread>
#include <zmq.hpp>

using namespace fovea;
using namespace std::chrono_literals;
using fovea::testing::errorOf;
using fovea::testing::exact;
using fovea::testing::TempDir;
using fovea::testing::testTf;
using transport::Client;
using transport::ClientOptions;
using transport::Server;
using transport::ServerOptions;

namespace {

using Clock = std::chrono::steady_clock;

View testView() {
    View v;
    v.yawDegrees = 30;
    v.pitchDegrees = -20;
    v.width = 40;
    v.height = 40;
    return v;
}

// One prepared store per test binary: preparing is the slow part under sanitizers.
struct Prepared {
    TempDir dir;
    std::string path;
};

const Prepared& prepared(const Dims& dims, uint32_t seed) {
    static std::map<std::pair<Dims, uint32_t>, std::unique_ptr<Prepared>> cache;
    auto& p = cache[{dims, seed}];
    if (!p) {
        p = std::make_unique<Prepared>();
        p->path = p->dir.file(fmt::format("v{}.fvs", seed));
        MemorySource source(fovea::testing::seededVolume(dims, VoxelType::U8, seed));
        prepareStore(source, p->path, PrepOptions{});
    }
    return *p;
}
const Prepared& smallStore() {
    return prepared({40, 36, 30}, 7);
}

std::vector<NodeKey> keysOf(const Schedule& schedule) {
    std::vector<NodeKey> keys;
    for (const auto& it : schedule.iterations) keys.insert(keys.end(), it.begin(), it.end());
    return keys;
}

// The offline path the viewer must match: the schedule fed from the store, rendered progressively.
Image offlineImage(const Store& store, const Schedule& schedule, const FoveaRequest& fovea) {
    Image last;
    renderSchedule(store, schedule, fovea, testTf(), testView(), exact(), -1,
                   [&](const IterationReport&, const Image& image) { last = image; });
    return last;
}

// Where a server binds: wildcard tcp ports, or ipc files in a temp dir.
struct Endpoints {
    std::string control, data;
};
Endpoints endpointsFor(const std::string& kind, const TempDir& dir) {
    if (kind == "tcp") return {"tcp://127.0.0.1:*", "tcp://127.0.0.1:*"};
    return {"ipc://" + dir.file("control"), "ipc://" + dir.file("data")};
}

ServerOptions serverOptions(const Endpoints& e, uint64_t rate = 0) {
    ServerOptions o;
    o.stores = {smallStore().path};
    o.control = e.control;
    o.data = e.data;
    o.bytesPerSecond = rate;
    o.log = [](std::string_view) {}; // the tests count instead
    return o;
}

ClientOptions clientOptions(const Server& server) {
    ClientOptions o;
    o.control = server.controlEndpoint();
    o.data = server.dataEndpoint();
    o.requestTimeout = 2000ms; // generous: sanitizer builds on two cores
    o.probeInterval = 40ms;
    o.resendAfter = 300ms;
    return o;
}

// A viewer: a client and the progressive renderer its caller runs after each batch.
struct Viewer {
    Client client;
    ProgressiveRenderer renderer{testTf(), testView(), exact()};
    explicit Viewer(ClientOptions options) : client(std::move(options)) {}

    void start(const std::string& stream, bool create = true) {
        client.connect();
        client.join(stream, "v7", create);
    }
    void setFovea(const FoveaRequest& fovea, Scheme scheme = Scheme::RegionBased) {
        client.setFovea(fovea, scheme);
        renderer.setFovea(client.layout(), fovea);
    }
    // One poll; renders when nodes came. True once every key is held.
    bool step(std::span<const NodeKey> keys) {
        if (client.poll(20ms) > 0) renderer.update(client.volume());
        return client.holdsAll(keys);
    }
    const Image& image() { return renderer.update(client.volume()); }
};

// Polls every viewer until all hold `keys`, or the time is up.
bool converge(std::vector<Viewer*> viewers, std::span<const NodeKey> keys,
              std::chrono::milliseconds limit = 8000ms) {
    const auto deadline = Clock::now() + limit;
    while (Clock::now() < deadline) {
        bool all = true;
        for (Viewer* v : viewers) all = v->step(keys) && all;
        if (all) return true;
    }
    return false;
}

class Transport : public ::testing::TestWithParam<std::string> {
protected:
    TempDir dir;
};

} // namespace

TEST(Pacing, parsesRatesInBytesAndBits) {
    EXPECT_EQ(transport::parseRate("0"), 0u);
    EXPECT_EQ(transport::parseRate("1000"), 1000u);
    EXPECT_EQ(transport::parseRate("50KB/s"), 50'000u);
    EXPECT_EQ(transport::parseRate("1MB/s"), 1'000'000u);
    EXPECT_EQ(transport::parseRate("1.5MiB/s"), 1'572'864u);
    EXPECT_EQ(transport::parseRate("30Mbit/s"), 3'750'000u);
    EXPECT_EQ(transport::parseRate("800kbit"), 100'000u);
    EXPECT_EQ(transport::parseRate("2gb/s"), 2'000'000'000u);
    for (const char* bad : {"", "fast", "10 parsecs", "-5KB/s", "1e3", "KB/s", "5XB/s"})
        EXPECT_THROW(transport::parseRate(bad), Error) << bad;
}

TEST(Pacing, tokenBucketLetsABurstThroughThenWaits) {
    transport::TokenBucket bucket(100'000, 1000);
    const auto now = transport::TokenBucket::Clock::now();
    ASSERT_TRUE(bucket.ready(now));
    bucket.take(5000); // larger than the burst: goes out, and the debt is paid in waiting
    EXPECT_FALSE(bucket.ready(now));
    EXPECT_GE(bucket.wait(now), 40ms);
    EXPECT_TRUE(bucket.ready(now + 60ms));
    EXPECT_TRUE(transport::TokenBucket(0).ready(now));
}

TEST_P(Transport, clientConvergesToTheOfflineImage) {
    Server server(serverOptions(endpointsFor(GetParam(), dir)));
    server.start();
    const Store store = Store::open(smallStore().path);
    const FoveaRequest fovea{{20, 14, 11}, 8};
    const Schedule schedule = makeSchedule(store.layout(), fovea, Scheme::RegionBased);
    const std::vector<NodeKey> keys = keysOf(schedule);

    Viewer viewer(clientOptions(server));
    const wire::Welcome& welcome = viewer.client.connect();
    ASSERT_EQ(welcome.volumes.size(), 1u);
    EXPECT_EQ(welcome.volumes[0].name, "v7");
    EXPECT_EQ(welcome.volumes[0].nodeCount, store.layout().nodeCount());
    const wire::Joined joined = viewer.client.join("s", "v7", true);
    EXPECT_EQ(joined.nextSequence, 0u);
    const wire::FoveaAccepted accepted = viewer.client.setFovea(fovea, Scheme::RegionBased);
    viewer.renderer.setFovea(store.layout(), fovea);
    EXPECT_EQ(accepted.firstSequence, 0u);
    EXPECT_EQ(accepted.nodesScheduled, keys.size());

    ASSERT_TRUE(converge({&viewer}, keys));
    EXPECT_EQ(viewer.client.stats().nodes, keys.size());
    EXPECT_EQ(viewer.client.stats().badMessages, 0u);
    EXPECT_EQ(server.stats().nodesPublished, keys.size());
    EXPECT_EQ(maxChannelDifference(viewer.image(), offlineImage(store, schedule, fovea)), 0.0);
}

TEST_P(Transport, fourViewersOfOneStreamEndWithTheSameImage) {
    Server server(serverOptions(endpointsFor(GetParam(), dir)));
    server.start();
    const Store store = Store::open(smallStore().path);
    const FoveaRequest fovea{{5, 30, 25}, 10};
    const Schedule schedule = makeSchedule(store.layout(), fovea, Scheme::CoarseToFine);
    const std::vector<NodeKey> keys = keysOf(schedule);

    Viewer a(clientOptions(server)), b(clientOptions(server)), c(clientOptions(server));
    a.start("shared");
    b.start("shared", false);
    c.start("shared", false);
    a.setFovea(fovea, Scheme::CoarseToFine);
    b.renderer.setFovea(store.layout(), fovea);
    c.renderer.setFovea(store.layout(), fovea);
    ASSERT_TRUE(converge({&a, &b, &c}, keys));

    // Everything has gone out: the late joiner catches up from a snapshot alone, sent on its
    // own topic, so the others are not sent everything again.
    const auto duplicates = [&] {
        return a.client.stats().duplicates + b.client.stats().duplicates +
               c.client.stats().duplicates;
    };
    const uint64_t before = duplicates();
    Viewer late(clientOptions(server));
    late.client.connect();
    const wire::Joined joined = late.client.join("shared", "v7", false);
    EXPECT_EQ(joined.nextSequence, keys.size());
    late.renderer.setFovea(store.layout(), fovea);
    ASSERT_TRUE(converge({&late}, keys));
    EXPECT_EQ(late.client.stats().nodes, keys.size());
    EXPECT_EQ(server.stats().nodesPublished, keys.size()); // published once, resent to `late`
    EXPECT_GE(server.stats().nodesResent, keys.size());
    for (Viewer* v : {&a, &b, &c}) v->client.poll(50ms); // a snapshot on the stream's topic shows
    EXPECT_EQ(duplicates(), before);

    const Image offline = offlineImage(store, schedule, fovea);
    for (Viewer* v : {&a, &b, &c, &late}) {
        EXPECT_EQ(maxChannelDifference(v->image(), offline), 0.0);
        // Whoever set it, every viewer learns the stream's fovea from the envelopes.
        const auto& streamFovea = v->client.streamFovea();
        ASSERT_TRUE(streamFovea.has_value());
        EXPECT_EQ(streamFovea->request.centre, fovea.centre);
        EXPECT_EQ(streamFovea->request.size, fovea.size);
        EXPECT_EQ(streamFovea->scheme, Scheme::CoarseToFine);
        EXPECT_EQ(streamFovea->epoch, a.client.epoch());
    }
}

TEST_P(Transport, aFoveaMovePublishesOnlyTheNodesItAdds) {
    const Store store = Store::open(smallStore().path);
    const Layout& layout = store.layout();
    // Paced so the whole store takes about half a second: nodes come in several batches.
    uint64_t total = 0;
    for (int64_t i = 0; i < layout.nodeCount(); ++i) total += store.entry(i).size;
    Server server(serverOptions(endpointsFor(GetParam(), dir), 2 * total));
    server.start();
    const FoveaRequest first{{8, 8, 8}, 8}, second{{32, 28, 22}, 8};
    const std::vector<NodeKey> w1 = foveatedNodeSet(layout, first);
    const std::vector<NodeKey> w2 = foveatedNodeSet(layout, second);
    std::vector<NodeKey> added, both;
    std::set_difference(w2.begin(), w2.end(), w1.begin(), w1.end(), std::back_inserter(added));
    std::set_union(w1.begin(), w1.end(), w2.begin(), w2.end(), std::back_inserter(both));
    ASSERT_FALSE(added.empty());
    ASSERT_LT(added.size(), w2.size()); // the move shares the coarse nodes

    Viewer viewer(clientOptions(server));
    viewer.start("move");
    viewer.setFovea(first);
    ASSERT_TRUE(converge({&viewer}, w1));
    viewer.setFovea(second);
    // New shells redo every part that has samples once; after that an update redoes only the
    // parts whose regions the arriving nodes changed.
    std::vector<std::pair<int, int>> updates; // parts rendered, of parts
    const auto deadline = Clock::now() + 8s;
    while (!viewer.client.holdsAll(w2) && Clock::now() < deadline)
        if (viewer.client.poll(20ms) > 0) {
            viewer.renderer.update(viewer.client.volume());
            const auto& u = viewer.renderer.lastUpdate();
            updates.push_back({u.partsRendered, u.partsTotal});
        }
    ASSERT_TRUE(viewer.client.holdsAll(w2));
    ASSERT_GE(updates.size(), 2u);
    for (size_t i = 1; i < updates.size(); ++i) EXPECT_LT(updates[i].first, updates[i].second);
    viewer.renderer.update(viewer.client.volume()); // whatever came inside setFovea
    viewer.renderer.update(viewer.client.volume());
    EXPECT_EQ(viewer.renderer.lastUpdate().partsRendered, 0); // nothing new: nothing redone
    EXPECT_EQ(server.stats().nodesPublished, both.size());
    EXPECT_EQ(viewer.client.stats().nodes, both.size());
    EXPECT_EQ(viewer.client.epoch(), 2u);
    EXPECT_TRUE(viewer.client.holdsAll(w1)); // the cache survives the move

    // The held volume is the union: the offline render of the union at the new fovea.
    const Schedule unionSchedule{Scheme::RegionBased, {both}};
    EXPECT_EQ(maxChannelDifference(viewer.image(), offlineImage(store, unionSchedule, second)),
              0.0);
}

TEST_P(Transport, lostMessagesAreAskedForAgainAndRepaired) {
    Server server(serverOptions(endpointsFor(GetParam(), dir)));
    server.start();
    const Store store = Store::open(smallStore().path);
    const FoveaRequest fovea{{20, 18, 15}, 12};
    const Schedule schedule = makeSchedule(store.layout(), fovea, Scheme::RegionBased);
    const std::vector<NodeKey> keys = keysOf(schedule);
    ASSERT_GT(keys.size(), 10u);

    // Every third sequence and the very last are lost the first time they come: gaps in the
    // middle show at the next message, the lost tail only to the client's probe.
    std::set<uint64_t> lost;
    const uint64_t last = keys.size() - 1;
    ClientOptions options = clientOptions(server);
    options.dropForTest = [&](const wire::NodeEnvelope& e) {
        return (e.sequence % 3 == 1 || e.sequence == last) && lost.insert(e.sequence).second;
    };
    Viewer viewer(std::move(options));
    viewer.start("lossy");
    viewer.setFovea(fovea);
    ASSERT_TRUE(converge({&viewer}, keys));
    EXPECT_TRUE(lost.count(last));
    EXPECT_EQ(viewer.client.stats().droppedForTest, lost.size());
    EXPECT_GE(viewer.client.stats().resendRequests, 1u);
    EXPECT_GE(server.stats().nodesResent, lost.size());
    EXPECT_EQ(viewer.client.stats().nodes, keys.size());
    EXPECT_EQ(maxChannelDifference(viewer.image(), offlineImage(store, schedule, fovea)), 0.0);
}

TEST_P(Transport, junkOnEitherSocketIsCountedAndTheProtocolGoesOn) {
    Server server(serverOptions(endpointsFor(GetParam(), dir)));
    server.start();
    const Store store = Store::open(smallStore().path);

    // Control junk from a raw DEALER: each one answered with an Error (a ROUTER knows the peer).
    zmq::context_t context;
    zmq::socket_t raw(context, zmq::socket_type::dealer);
    raw.set(zmq::sockopt::linger, 0);
    raw.connect(server.controlEndpoint());
    const std::vector<uint8_t> hello =
        wire::encode(wire::ControlMessage{wire::kProtocolVersion, 9, wire::Hello{}});
    const std::vector<uint8_t> welcome =
        wire::encode(wire::ControlMessage{wire::kProtocolVersion, 10, wire::Welcome{1, "me", {}}});
    const std::vector<std::vector<std::string>> junk = {
        {"garbage"},
        {""},
        {std::string(reinterpret_cast<const char*>(hello.data()), hello.size() / 2)},
        {std::string(wire::kMaxControlBytes + 100, 'x')},
        {"one", "two", "three"},
        {std::string(reinterpret_cast<const char*>(hello.data()), hello.size()), "extra"},
        {std::string(reinterpret_cast<const char*>(welcome.data()), welcome.size())},
    };
    for (const auto& message : junk)
        for (size_t i = 0; i < message.size(); ++i)
            raw.send(zmq::buffer(message[i]),
                     i + 1 < message.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
    size_t errors = 0;
    const auto deadline = Clock::now() + 5s;
    while (errors < junk.size() && Clock::now() < deadline) {
        zmq::pollitem_t item{raw.handle(), 0, ZMQ_POLLIN, 0};
        zmq::poll(&item, 1, 50ms);
        zmq::message_t reply;
        while (raw.recv(reply, zmq::recv_flags::dontwait)) {
            const auto m =
                wire::decodeControl({static_cast<const uint8_t*>(reply.data()), reply.size()});
            ASSERT_TRUE(m);
            EXPECT_TRUE(std::holds_alternative<wire::ErrorReply>(m->body));
            ++errors;
        }
    }
    EXPECT_EQ(errors, junk.size());
    EXPECT_EQ(server.stats().badMessages, junk.size());

    // Data junk from a second publisher the client also listens to, on the client's topic.
    ClientOptions options = clientOptions(server);
    std::vector<std::string> logged;
    options.log = [&](std::string_view line) { logged.emplace_back(line); };
    Viewer viewer(std::move(options));
    viewer.start("junk");
    zmq::socket_t pub(context, zmq::socket_type::pub);
    pub.set(zmq::sockopt::linger, 0);
    pub.bind("tcp://127.0.0.1:*");
    viewer.client.connectData(pub.get(zmq::sockopt::last_endpoint));
    wire::NodeEnvelope e;
    e.stream = "junk";
    e.key = store.layout().keyOf(0);
    e.coefficientCount = static_cast<uint32_t>(store.layout().coefficientsIn(e.key));
    e.payloadSize = 4;
    e.checksum = 1; // not the payload's
    const std::vector<uint8_t> envelope = wire::encode(e);
    const std::string env(reinterpret_cast<const char*>(envelope.data()), envelope.size());
    e.checksum = checksum(std::span<const uint8_t>(reinterpret_cast<const uint8_t*>("abcd"), 4));
    const std::vector<uint8_t> matching = wire::encode(e); // a payload that will not decode
    const std::vector<std::vector<std::string>> dataJunk = {
        {"junk"},
        {"junk", "garbage", "x"},
        {"junk", env.substr(0, env.size() - 3), "abcd"},
        {"junk", env, "abcd"},
        {"junk", std::string(reinterpret_cast<const char*>(matching.data()), matching.size()),
         "abcd"},
        {"junk", env, "abcd", "more", "frames"},
    };
    // The slow joiner, openly: the subscription reaches the new publisher at some point.
    const auto until = Clock::now() + 5s;
    while (viewer.client.stats().badMessages < 2 * dataJunk.size() && Clock::now() < until) {
        for (const auto& message : dataJunk)
            for (size_t i = 0; i < message.size(); ++i)
                pub.send(zmq::buffer(message[i]),
                         i + 1 < message.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
        viewer.client.poll(20ms);
    }
    EXPECT_GE(viewer.client.stats().badMessages, 2 * dataJunk.size());
    EXPECT_EQ(viewer.client.stats().nodes, 0u);
    // Logged once, with the reason; the rest only counted.
    ASSERT_EQ(logged.size(), 1u);
    EXPECT_NE(logged[0].find("refused a data message ("), std::string::npos) << logged[0];

    // Both sides still speak the protocol.
    const FoveaRequest fovea{{10, 10, 10}, 6};
    const Schedule schedule = makeSchedule(store.layout(), fovea, Scheme::RegionBased);
    viewer.setFovea(fovea);
    ASSERT_TRUE(converge({&viewer}, keysOf(schedule)));
    EXPECT_EQ(maxChannelDifference(viewer.image(), offlineImage(store, schedule, fovea)), 0.0);
    EXPECT_THROW(viewer.client.setFovea({{400, 0, 0}, 4}, Scheme::RegionBased), Error);
}

TEST_P(Transport, pacingHoldsTheStreamToItsByteRate) {
    const uint64_t rate = 200'000;
    const Prepared& big = prepared({64, 64, 48}, 11);
    ServerOptions options = serverOptions(endpointsFor(GetParam(), dir), rate);
    options.stores = {big.path};
    Server server(std::move(options));
    server.start();
    const Store store = Store::open(big.path);
    const FoveaRequest fovea{{32, 32, 24}, 1000}; // every node
    const std::vector<NodeKey> keys =
        keysOf(makeSchedule(store.layout(), fovea, Scheme::RegionBased));

    ClientOptions co = clientOptions(server);
    Client client(co);
    client.connect();
    client.join("paced", "v11", true);
    const auto t0 = Clock::now();
    client.setFovea(fovea, Scheme::RegionBased);
    const auto deadline = t0 + 10s;
    while (!client.holdsAll(keys) && Clock::now() < deadline) client.poll(20ms);
    const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    ASSERT_TRUE(client.holdsAll(keys));
    const double bytes = static_cast<double>(server.stats().bytesPublished);
    ASSERT_GE(bytes, 100'000); // enough for the bound to mean something
    // A lower bound only: the burst (rate / 50) may go at once, the rest at the rate.
    EXPECT_GE(seconds, 0.9 * (bytes - rate / 50.0) / static_cast<double>(rate))
        << bytes << " bytes in " << seconds << " s";
}

TEST_P(Transport, aRestartedServerIsRejoinedAndTheCacheKept) {
    const Store store = Store::open(smallStore().path);
    const FoveaRequest fovea{{20, 18, 15}, 1000};
    const Schedule schedule = makeSchedule(store.layout(), fovea, Scheme::RegionBased);
    const std::vector<NodeKey> keys = keysOf(schedule);
    const uint64_t total =
        std::accumulate(keys.begin(), keys.end(), uint64_t{0},
                        [&](uint64_t s, const NodeKey& k) { return s + store.entry(k).size; });
    // Paced to about a second, so the restart comes mid-stream.
    auto server = std::make_unique<Server>(serverOptions(endpointsFor(GetParam(), dir), total));
    server->start();
    const Endpoints same{server->controlEndpoint(), server->dataEndpoint()};

    ClientOptions options = clientOptions(*server);
    options.requestTimeout = 300ms;
    Viewer viewer(std::move(options));
    viewer.start("restart");
    viewer.setFovea(fovea);
    const auto deadline = Clock::now() + 5s;
    while (viewer.client.stats().nodes < keys.size() / 3 && Clock::now() < deadline)
        viewer.step(keys);
    const uint64_t before = viewer.client.stats().nodes;
    ASSERT_GT(before, 0u);
    ASSERT_LT(before, keys.size());
    std::vector<NodeKey> held;
    for (const NodeKey& k : keys)
        if (viewer.client.holds(k)) held.push_back(k);

    server.reset();
    server = std::make_unique<Server>(serverOptions(same)); // unpaced now
    server->start();
    ASSERT_TRUE(converge({&viewer}, keys));
    EXPECT_GE(viewer.client.stats().reconnects, 1u);
    EXPECT_TRUE(viewer.client.holdsAll(held));
    // Each node decoded once: what came again was recognised as held.
    EXPECT_EQ(viewer.client.stats().nodes, keys.size());
    EXPECT_GE(viewer.client.stats().duplicates, held.size());
    EXPECT_EQ(maxChannelDifference(viewer.image(), offlineImage(store, schedule, fovea)), 0.0);
}

INSTANTIATE_TEST_SUITE_P(Sockets, Transport, ::testing::Values("tcp", "ipc"),
                         [](const auto& p) { return p.param; });

TEST(TransportSchemes, theServerSendsTheStoresOrderForOurSchemes) {
    for (const Scheme scheme : {Scheme::FovealPriority, Scheme::FoveaFirst}) {
        SCOPED_TRACE(std::string(schemeName(scheme)));
        TempDir dir;
        Server server(serverOptions(endpointsFor("tcp", dir)));
        server.start();
        const Store store = Store::open(smallStore().path);
        const FoveaRequest fovea{{20, 14, 11}, 8};
        wire::SetFovea asked;
        asked.stream = "s";
        asked.centre = fovea.centre;
        asked.size = fovea.size;
        asked.scheme = scheme;
        NodeGainCache gains(store);
        const Schedule schedule = transport::streamSchedule(gains, asked);
        const std::vector<NodeKey> keys = keysOf(schedule);
        // The store's order, not the layout's prior: the server must have used the store.
        EXPECT_NE(keys, keysOf(makeSchedule(store.layout(), fovea, scheme)));
        if (scheme == Scheme::FovealPriority) {
            EXPECT_EQ(keys, keysOf(makeSchedule(store, fovea, scheme)));
        }

        // A plain SUB beside the viewer records the order of what is published.
        zmq::context_t context(1);
        zmq::socket_t sub(context, zmq::socket_type::sub);
        sub.set(zmq::sockopt::linger, 0);
        sub.set(zmq::sockopt::rcvtimeo, 3000);
        sub.connect(server.dataEndpoint());
        sub.set(zmq::sockopt::subscribe, "s");
        Viewer viewer(clientOptions(server));
        viewer.start("s");
        std::this_thread::sleep_for(300ms); // the slow joiner: let the subscription arrive
        const wire::FoveaAccepted accepted = viewer.client.setFovea(fovea, scheme);
        viewer.renderer.setFovea(store.layout(), fovea);
        EXPECT_EQ(accepted.nodesScheduled, keys.size());
        // The full-resolution fovea's nodes: the envelopes say after how many sequences all
        // are out.
        const std::vector<NodeKey> fullFovea =
            makeSchedule(store.layout(), fovea, Scheme::RegionBased).iterations.front();
        uint64_t foveaSequences = 0;
        for (size_t i = 0; i < keys.size(); ++i)
            if (std::find(fullFovea.begin(), fullFovea.end(), keys[i]) != fullFovea.end())
                foveaSequences = i + 1;
        std::vector<NodeKey> order;
        while (order.size() < keys.size()) {
            std::vector<zmq::message_t> parts;
            for (bool more = true; more;) {
                zmq::message_t m;
                if (!sub.recv(m)) break;
                more = m.more();
                parts.push_back(std::move(m));
            }
            if (parts.size() != 3) break;
            const auto e = wire::decodeEnvelope(
                {static_cast<const uint8_t*>(parts[1].data()), parts[1].size()});
            ASSERT_TRUE(e);
            EXPECT_EQ(e->scheme, scheme);
            EXPECT_EQ(e->foveaSequences, foveaSequences);
            order.push_back(e->key);
        }
        EXPECT_EQ(order, keys);
        ASSERT_TRUE(converge({&viewer}, keys));
        EXPECT_EQ(maxChannelDifference(viewer.image(), offlineImage(store, schedule, fovea)), 0.0);
    }
}

namespace {

// A replay's frames, each a checksum, and its last image: the frames follow the stream's fovea
// from the envelopes, as a viewer of a shared stream does.
struct Replayed {
    std::vector<uint64_t> frames;
    Image last;
    transport::ReplayStats stats;
};
Replayed replayFile(const std::string& path, transport::ReplayOptions options) {
    transport::RecordingReader reader(path);
    transport::NodeIngest ingest(reader.volume());
    ProgressiveRenderer renderer(testTf(), testView(), exact());
    uint32_t epoch = 0;
    Replayed out;
    out.stats = transport::replay(reader, ingest, options, [&](const auto& in, uint64_t) {
        const auto& fovea = in.streamFovea();
        if (fovea && fovea->epoch != epoch) {
            epoch = fovea->epoch;
            renderer.setFovea(in.layout(), fovea->request);
        }
        out.last = renderer.update(in.volume());
        out.frames.push_back(imageChecksum(out.last));
    });
    return out;
}

} // namespace

TEST(Recording, aRecordedStreamReplaysToBitIdenticalFramesEveryTime) {
    TempDir dir;
    Server server(serverOptions({"tcp://127.0.0.1:*", "tcp://127.0.0.1:*"}));
    server.start();
    const Store store = Store::open(smallStore().path);
    const FoveaRequest first{{8, 8, 8}, 8}, second{{30, 26, 20}, 10};
    const std::vector<NodeKey> w1 = foveatedNodeSet(store.layout(), first);
    const std::vector<NodeKey> w2 = foveatedNodeSet(store.layout(), second);

    // The recorder is a second viewer of the stream; a lossy link makes it record resends too.
    Viewer steering(clientOptions(server));
    steering.start("recorded");
    ClientOptions options = clientOptions(server);
    std::set<uint64_t> lost;
    options.dropForTest = [&](const wire::NodeEnvelope& e) {
        return e.sequence % 5 == 2 && lost.insert(e.sequence).second;
    };
    std::unique_ptr<transport::RecordingWriter> writer;
    const auto t0 = Clock::now();
    options.onMessage = [&](const wire::NodeEnvelope&, std::span<const uint8_t> envelope,
                            std::span<const uint8_t> payload) {
        const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - t0);
        writer->write(static_cast<uint64_t>(ns.count()), envelope, payload);
    };
    Viewer recorder(std::move(options));
    recorder.client.connect();
    const wire::Joined joined = recorder.client.join("recorded", "v7", false);
    writer = std::make_unique<transport::RecordingWriter>(dir.file("s.fovrec"),
                                                          recorder.client.volumeMeta(), joined);
    steering.setFovea(first, Scheme::CoarseToFine);
    recorder.renderer.setFovea(store.layout(), first);
    ASSERT_TRUE(converge({&steering, &recorder}, w1));
    steering.setFovea(second);
    ASSERT_TRUE(converge({&steering, &recorder}, w2));
    writer->flush();
    ASSERT_FALSE(lost.empty());
    EXPECT_GT(writer->messages(), recorder.client.stats().nodes); // the resends are in it

    transport::ReplayOptions fast;
    fast.frameInterval = 5ms;
    const Replayed a = replayFile(dir.file("s.fovrec"), fast);
    const Replayed b = replayFile(dir.file("s.fovrec"), fast);
    ASSERT_GE(a.frames.size(), 2u);
    EXPECT_EQ(a.frames, b.frames);
    EXPECT_EQ(a.stats.added, recorder.client.stats().nodes);
    EXPECT_EQ(a.stats.refused, 0u);
    EXPECT_FALSE(a.stats.truncated);
    // Paced as recorded, the frames are the same: they are cut on the recording's clock.
    transport::ReplayOptions paced = fast;
    paced.pace = transport::ReplayOptions::Pace::AsRecorded;
    EXPECT_EQ(replayFile(dir.file("s.fovrec"), paced).frames, a.frames);
    // Re-timed to a slow link, fewer nodes fit a frame: more frames, the same end.
    transport::ReplayOptions slow = fast;
    slow.bytesPerSecond = 20'000;
    const Replayed c = replayFile(dir.file("s.fovrec"), slow);
    EXPECT_GT(c.frames.size(), a.frames.size());
    EXPECT_EQ(c.frames.back(), a.frames.back());

    // The end is the live viewers' image of the union of both foveas, at the second fovea.
    std::vector<NodeKey> both;
    std::set_union(w1.begin(), w1.end(), w2.begin(), w2.end(), std::back_inserter(both));
    EXPECT_EQ(
        maxChannelDifference(a.last, offlineImage(store, {Scheme::RegionBased, {both}}, second)),
        0.0);
    recorder.renderer.setFovea(store.layout(), second);
    EXPECT_EQ(maxChannelDifference(a.last, recorder.image()), 0.0);
}

TEST(Recording, tornCorruptAndForeignFilesAreToldApart) {
    TempDir dir;
    Server server(serverOptions({"tcp://127.0.0.1:*", "tcp://127.0.0.1:*"}));
    server.start();
    ClientOptions options = clientOptions(server);
    std::unique_ptr<transport::RecordingWriter> writer;
    options.onMessage = [&](const wire::NodeEnvelope&, std::span<const uint8_t> envelope,
                            std::span<const uint8_t> payload) {
        writer->write(writer->messages() * 1000, envelope, payload);
    };
    Viewer viewer(std::move(options));
    viewer.client.connect();
    const wire::Joined joined = viewer.client.join("torn", "v7", true);
    viewer.renderer.setFovea(viewer.client.layout(), {{20, 18, 15}, 12});
    const std::string path = dir.file("t.fovrec");
    writer = std::make_unique<transport::RecordingWriter>(path, viewer.client.volumeMeta(), joined);
    const FoveaRequest fovea{{20, 18, 15}, 12};
    const Schedule schedule = makeSchedule(viewer.client.layout(), fovea, Scheme::RegionBased);
    viewer.setFovea(fovea);
    ASSERT_TRUE(converge({&viewer}, keysOf(schedule)));
    writer->flush();
    const uint64_t messages = writer->messages();
    const std::string whole = fovea::testing::readFile(path);

    const auto variant = [&](const std::string& bytes) {
        const std::string p = dir.file("v.fovrec");
        fovea::testing::writeFile(p, bytes);
        return p;
    };
    // Cut anywhere past the header: the complete messages replay, the torn one is reported.
    for (size_t cut = whole.size() - 1; cut > whole.size() / 2; cut -= whole.size() / 7) {
        transport::RecordingReader reader(variant(whole.substr(0, cut)));
        transport::NodeIngest ingest(reader.volume());
        const auto stats = transport::replay(reader, ingest, {}, [](const auto&, uint64_t) {});
        EXPECT_TRUE(stats.truncated) << cut;
        EXPECT_LT(stats.messages, messages) << cut;
        EXPECT_GT(stats.added, 0u) << cut;
    }
    // Cut in the header, or not a recording at all: an error that says so.
    EXPECT_NE(errorOf([&] {
                  transport::RecordingReader r(variant(whole.substr(0, 20)));
              }).find("cut off"),
              std::string::npos);
    std::string foreign = whole;
    foreign[0] = 'X';
    EXPECT_NE(errorOf([&] {
                  transport::RecordingReader r(variant(foreign));
              }).find("not a Fovea recording"),
              std::string::npos);
    // A length past the wire's limits in the first message: corrupt, said with its offset.
    const size_t firstMessage = whole.size() - [&] {
        size_t rest = 0; // the messages' bytes: everything after the header
        transport::RecordingReader r(path);
        transport::RecordedMessage m;
        while (r.next(m)) rest += 16 + m.envelopeBytes.size() + m.payload.size();
        return rest;
    }();
    std::string corrupt = whole;
    corrupt[firstMessage + 11] = '\x7f'; // the envelope length's top byte
    EXPECT_NE(errorOf([&] {
                  transport::RecordingReader r(variant(corrupt));
                  transport::RecordedMessage m;
                  while (r.next(m)) {
                  }
              }).find("message 0 at byte"),
              std::string::npos);
    // A flipped byte inside an envelope: that message is refused by the verifier or the
    // payload check, the rest replay.
    std::string flipped = whole;
    flipped[firstMessage + 16 + 6] ^= '\x5a';
    transport::RecordingReader reader(variant(flipped));
    transport::NodeIngest ingest(reader.volume());
    const auto stats = transport::replay(reader, ingest, {}, [](const auto&, uint64_t) {});
    EXPECT_FALSE(stats.truncated);
    EXPECT_EQ(stats.added + stats.refused + stats.duplicates, messages);
    EXPECT_GE(stats.added, messages - 1);
}

TEST_P(Transport, aCacheBudgetEvictsFarNodesAndAFoveaComingBackFetchesThemAgain) {
    Server server(serverOptions(endpointsFor(GetParam(), dir)));
    server.start();
    const Store store = Store::open(smallStore().path);
    const Layout& layout = store.layout();
    const FoveaRequest a{{5, 5, 5}, 6}, b{{34, 30, 25}, 6};
    const std::vector<NodeKey> wa = foveatedNodeSet(layout, a), wb = foveatedNodeSet(layout, b);

    // Unbounded: each fovea's nodes alone, and both. The budget holds either fovea but not both.
    const auto bytesHolding = [&](const std::string& stream, std::vector<FoveaRequest> foveas) {
        Viewer measure(clientOptions(server));
        measure.start(stream);
        for (const FoveaRequest& f : foveas) {
            measure.setFovea(f);
            EXPECT_TRUE(converge({&measure}, foveatedNodeSet(layout, f)));
        }
        return measure.client.cache().bytes();
    };
    const int64_t onlyA = bytesHolding("only-a", {a}), onlyB = bytesHolding("only-b", {b});
    const int64_t both = bytesHolding("both", {a, b});
    ASSERT_LT(std::max(onlyA, onlyB), both);
    ClientOptions options = clientOptions(server);
    const int64_t budget = (std::max(onlyA, onlyB) + both) / 2;
    options.cacheBudget = budget;
    Viewer viewer(std::move(options));
    viewer.start("bounded");
    viewer.setFovea(a);
    ASSERT_TRUE(converge({&viewer}, wa));
    viewer.setFovea(b);
    const auto deadline = Clock::now() + 8s;
    while (!viewer.client.holdsAll(wb) && Clock::now() < deadline) {
        viewer.step(wb);
        EXPECT_LE(viewer.client.cache().bytes(), budget) << "after a poll";
    }
    ASSERT_TRUE(viewer.client.holdsAll(wb));
    viewer.step(wb); // a poll after the last arrival, which may have come inside setFovea
    EXPECT_LE(viewer.client.cache().bytes(), budget);
    EXPECT_GT(viewer.client.stats().evicted, 0u)
        << onlyA << " " << onlyB << " " << both << " " << viewer.client.cache().bytes();
    EXPECT_FALSE(viewer.client.holdsAll(wa)); // some of a's fine nodes made room

    // Back to a: what was evicted is asked for again and comes; b's far nodes go instead.
    viewer.setFovea(a);
    ASSERT_TRUE(converge({&viewer}, wa));
    EXPECT_GT(viewer.client.stats().refetched, 0u);
    EXPECT_LE(viewer.client.cache().bytes(), budget);
    // The image is the offline render of exactly the nodes held now.
    std::vector<NodeKey> held;
    for (int64_t i = 0; i < layout.nodeCount(); ++i)
        if (viewer.client.holds(layout.keyOf(i))) held.push_back(layout.keyOf(i));
    EXPECT_EQ(
        maxChannelDifference(viewer.image(), offlineImage(store, {Scheme::RegionBased, {held}}, a)),
        0.0);
}

TEST(Culling, anEpochThatAddsNothingStillAnnouncesItselfComplete) {
    TempDir dir;
    Server server(serverOptions(endpointsFor("tcp", dir)));
    server.start();
    const Store store = Store::open(smallStore().path);
    const FoveaRequest fovea{{20, 14, 11}, 8};
    const std::vector<NodeKey> keys =
        keysOf(makeSchedule(store.layout(), fovea, Scheme::RegionBased));
    Viewer viewer(clientOptions(server));
    viewer.start("again");
    viewer.setFovea(fovea);
    ASSERT_TRUE(converge({&viewer}, keys));
    const auto deadline = Clock::now() + 8000ms;
    while (!(viewer.client.epochProgress() && viewer.client.epochProgress()->complete()) &&
           Clock::now() < deadline)
        viewer.client.poll(20ms);
    ASSERT_TRUE(viewer.client.epochProgress()->complete());
    EXPECT_EQ(viewer.client.epochProgress()->nodes, keys.size());
    // The same fovea again: nothing new to send, yet one node (sent again) says the epoch is done.
    const wire::FoveaAccepted again = viewer.client.setFovea(fovea, Scheme::RegionBased);
    EXPECT_EQ(again.nodesScheduled, 1u);
    while (!(viewer.client.epochProgress()->epoch == again.epoch &&
             viewer.client.epochProgress()->complete()) &&
           Clock::now() < deadline)
        viewer.client.poll(20ms);
    EXPECT_EQ(viewer.client.epochProgress()->epoch, again.epoch);
    EXPECT_TRUE(viewer.client.epochProgress()->complete());
    EXPECT_EQ(viewer.client.stats().nodes, keys.size()); // nothing decoded twice
    EXPECT_EQ(server.stats().nodesPublished, keys.size() + 1);
}

TEST(Culling, withoutSpareSequencesAnEmptyEpochIsCompleteForItsRequesterAtOnce) {
    // 32³ fills its root grid: no node lies wholly in padding, so no sequence is spare for an
    // announcement (a stream never publishes more sequences than the volume has nodes).
    TempDir dir;
    ServerOptions o = serverOptions(endpointsFor("tcp", dir));
    o.stores = {prepared({32, 32, 32}, 3).path};
    Server server(o);
    server.start();
    const Store store = Store::open(o.stores[0]);
    const FoveaRequest fovea{{16, 16, 16}, 8};
    const std::vector<NodeKey> keys =
        keysOf(makeSchedule(store.layout(), fovea, Scheme::RegionBased));
    Client client(clientOptions(server));
    client.connect();
    client.join("full", "v3", true);
    client.setFovea(fovea, Scheme::RegionBased);
    const auto deadline = Clock::now() + 8000ms;
    while (!client.holdsAll(keys) && Clock::now() < deadline) client.poll(20ms);
    ASSERT_TRUE(client.holdsAll(keys));
    const wire::FoveaAccepted again = client.setFovea(fovea, Scheme::RegionBased);
    EXPECT_EQ(again.nodesScheduled, 0u);
    ASSERT_TRUE(client.epochProgress().has_value());
    EXPECT_EQ(client.epochProgress()->epoch, again.epoch);
    EXPECT_TRUE(client.epochProgress()->complete());
    EXPECT_EQ(server.stats().nodesPublished, keys.size());
}
