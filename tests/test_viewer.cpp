// The viewer's parts without a person at the mouse: scripts, the session over real sockets
// (following a shared stream's fovea, the rate limit, the overlay's figures) and the SDL window
// through SDL's dummy video driver.
#include "error.h"
#include "foveated_render.h"
#include "metrics.h"
#include "prep.h"
#include "readers.h"
#include "render_test_util.h"
#include "sdl_window.h"
#include "server.h"
#include "store.h"
#include "test_util.h"
#include "view_script.h"
#include "view_session.h"

#include <chrono>
#include <gtest/gtest.h>
#include <map>

using namespace fovea;
using namespace fovea::apps;
using namespace std::chrono_literals;
using fovea::testing::errorOf;
using fovea::testing::TempDir;

namespace {

// A started server of one store on loopback tcp, wildcard ports, its notices silenced.
std::unique_ptr<transport::Server> serveOnLoopback(const std::string& store,
                                                   uint64_t bytesPerSecond = 0) {
    transport::ServerOptions o;
    o.stores = {store};
    o.bytesPerSecond = bytesPerSecond;
    o.control = o.data = "tcp://127.0.0.1:*";
    o.log = [](std::string_view) {};
    auto server = std::make_unique<transport::Server>(std::move(o));
    server->start();
    return server;
}

struct Fixture {
    TempDir dir;
    std::string store = dir.file("v.fvs");
    std::unique_ptr<transport::Server> server;
    Fixture() {
        MemorySource source(fovea::testing::seededVolume({40, 36, 30}, VoxelType::U8, 11));
        prepareStore(source, store, PrepOptions{});
        server = serveOnLoopback(store);
    }
    ViewSessionOptions session(const std::string& stream) const {
        ViewSessionOptions o;
        o.client.control = server->controlEndpoint();
        o.client.data = server->dataEndpoint();
        o.client.requestTimeout = 2000ms;
        o.client.probeInterval = 40ms;
        o.stream = stream;
        o.view = fovea::testing::makeView(30, -20, 48, 40);
        o.tf = fovea::testing::testTf();
        o.render = fovea::testing::exact();
        return o;
    }
};

Fixture& fixture() {
    static Fixture f; // one store and server for the suite: preparing is slow under sanitizers
    return f;
}

bool runUntil(std::vector<ViewSession*> sessions, const std::function<bool()>& done,
              std::chrono::milliseconds limit = 8000ms) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < deadline) {
        for (ViewSession* s : sessions) s->step(10ms);
        if (done()) return true;
    }
    return false;
}

} // namespace

TEST(ViewScript, parsesEveryCommandAndNamesTheLineOfAMistake) {
    const auto steps = parseScript("# a path\n"
                                   "0 fovea 10,20,30\n"
                                   "0 size 12   # smaller\n"
                                   "\n"
                                   "150 scheme coarse-to-fine\n"
                                   "200 view 30,-20\n"
                                   "250 tf mri-skin\n",
                                   "path.txt");
    ASSERT_EQ(steps.size(), 5u);
    EXPECT_EQ(steps[0].centre, (std::array<int64_t, 3>{10, 20, 30}));
    EXPECT_EQ(steps[1].size, 12);
    EXPECT_EQ(steps[2].at, 150ms);
    EXPECT_EQ(steps[2].scheme, Scheme::CoarseToFine);
    EXPECT_EQ(steps[3].view, (std::pair<double, double>{30, -20}));
    EXPECT_EQ(steps[4].tf, "mri-skin");

    const auto error = [](const std::string& text) {
        return errorOf([&] { parseScript(text, "s"); });
    };
    EXPECT_NE(error("0 fovea 1,2,3\n5 jump 3\n").find("s:2: unknown command 'jump'"),
              std::string::npos);
    EXPECT_NE(error("100 size 3\n50 size 4\n").find("s:2: time 50 ms comes before"),
              std::string::npos);
    EXPECT_NE(error("0 fovea 1,2\n").find("s:1:"), std::string::npos);
    EXPECT_NE(error("0 size x\n").find("s:1: size 'x'"), std::string::npos);
    EXPECT_NE(error("0 size 0\n").find("at least 1"), std::string::npos);
    EXPECT_NE(error("-5 size 3\n").find("time '-5'"), std::string::npos);
    EXPECT_NE(error("0 size 3 4\n").find("unexpected '4'"), std::string::npos);
    EXPECT_NE(error("0 scheme fastest\n").find("scheme fastest"), std::string::npos);
    EXPECT_NE(errorOf([] { loadScript("/nonexistent/path.txt"); }).find("cannot open"),
              std::string::npos);
}

TEST(SdlWindow, theDummyDriversWindowShowsExactlyTheFrame) {
    SdlWindow window("test", 48, 40, "dummy");
    EXPECT_EQ(window.driver(), "dummy");
    Image image(48, 40);
    for (int y = 0; y < 40; ++y)
        for (int x = 0; x < 48; ++x) {
            const float a = static_cast<float>(x) / 47.0f;
            image.at(x, y) = Rgba{a * 0.8f, a * static_cast<float>(y) / 39.0f, 0.2f * a, a};
        }
    window.present(image, {});
    EXPECT_EQ(window.readPixels(), toRgb8(image));
    // The overlay draws over the top-left corner only (when the font is installed).
    window.present(image, {"fovea 1,2,3"});
    const std::vector<uint8_t> withText = window.readPixels();
    const std::vector<uint8_t> plain = toRgb8(image);
    if (window.hasFont()) {
        EXPECT_NE(withText, plain);
        for (int y = 30; y < 40; ++y)
            for (int x = 0; x < 48 * 3; ++x)
                EXPECT_EQ(withText[static_cast<size_t>(y * 48 * 3 + x)],
                          plain[static_cast<size_t>(y * 48 * 3 + x)]);
    }
    EXPECT_FALSE(window.poll().quit);
}

TEST(ViewSession, convergesToTheOfflineImageAndReportsItsMilestones) {
    Fixture& f = fixture();
    ViewSessionOptions o = f.session("converge");
    const FoveaRequest fovea{{12, 20, 14}, 10};
    o.fovea = fovea;
    ViewSession session(o);
    session.start();
    ASSERT_TRUE(runUntil({&session}, [&] { return session.complete(); }));
    const Store store = Store::open(f.store);
    const Schedule schedule = makeSchedule(store.layout(), fovea, Scheme::RegionBased);
    Image offline;
    renderSchedule(store, schedule, fovea, o.tf, o.view, o.render, -1,
                   [&](const IterationReport&, const Image& image) { offline = image; });
    EXPECT_EQ(maxChannelDifference(session.image(), offline), 0.0);

    const ViewStatus s = session.status();
    EXPECT_EQ(s.foveaFullResolution, 1.0);
    ASSERT_EQ(s.shellLayers.size(), static_cast<size_t>(store.layout().maxLayer() + 1));
    EXPECT_EQ(s.shellLayers.back(), (std::pair<int, int>{s.maxLayer, s.maxLayer}));
    const nlohmann::json summary = session.summary();
    ASSERT_EQ(summary["requests"].size(), 1u);
    const auto& r = summary["requests"][0];
    EXPECT_LE(r["first_image_ms"].get<double>(), r["complete_ms"].get<double>());
    EXPECT_LE(r["full_res_fovea_ms"].get<double>(), r["complete_ms"].get<double>());
    EXPECT_EQ(summary["last_frame_hash"], fmt::format("{:016x}", imageChecksum(offline)));
}

TEST(ViewSession, aSecondViewerFollowsTheFoveaTheFirstSets) {
    Fixture& f = fixture();
    // The watcher comes first, to a new stream, and sets no fovea: it waits for one.
    ViewSessionOptions w = f.session("shared");
    w.follow = true;
    ViewSession watching(w);
    watching.start();
    EXPECT_EQ(watching.client().epoch(), 0u);
    ViewSessionOptions o = f.session("shared");
    o.fovea = FoveaRequest{{8, 8, 8}, 8};
    ViewSession steering(o);
    steering.start();
    EXPECT_EQ(steering.client().epoch(), 1u);
    ASSERT_TRUE(runUntil({&steering, &watching},
                         [&] { return steering.complete() && watching.complete(); }));
    EXPECT_EQ(watching.fovea().centre, (std::array<int64_t, 3>{8, 8, 8}));

    steering.moveFovea({30, 25, 20});
    steering.setScheme(Scheme::CoarseToFine);
    ASSERT_TRUE(runUntil({&steering, &watching}, [&] {
        return steering.complete() && watching.complete() &&
               watching.fovea().centre == std::array<int64_t, 3>{30, 25, 20};
    }));
    EXPECT_EQ(watching.scheme(), Scheme::CoarseToFine);
    EXPECT_EQ(watching.status().foveaFullResolution, 1.0);
    EXPECT_EQ(maxChannelDifference(watching.image(), steering.image()), 0.0);
}

TEST(ViewSession, aMouseStormIsRateLimitedToOneRequestPerInterval) {
    Fixture& f = fixture();
    ViewSessionOptions o = f.session("storm");
    o.fovea = FoveaRequest{{20, 18, 15}, 6};
    o.foveaInterval = 200ms;
    ViewSession session(o);
    session.start();
    const uint32_t first = session.client().epoch();
    // 60 moves within about 0.3 s: two intervals, so at most two more requests.
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < 60; ++i) {
        session.moveFovea({5 + i % 30, 18, 15});
        session.step(5ms);
    }
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const uint32_t sent = session.client().epoch() - first;
    EXPECT_GE(sent, 1u);
    EXPECT_LE(sent, static_cast<uint32_t>(seconds / 0.2) + 1) << seconds << " s";
    // The last move is not lost: it goes out once its interval has passed.
    ASSERT_TRUE(runUntil({&session}, [&] { return session.complete(); }));
    EXPECT_EQ(session.fovea().centre, (std::array<int64_t, 3>{5 + 59 % 30, 18, 15}));
    EXPECT_EQ(session.summary()["requests"].back()["fovea"][0], 5 + 59 % 30);
}

TEST(ViewSession, theMouseMovesTheFoveaInThePlaneFacingTheViewer) {
    Fixture& f = fixture();
    ViewSessionOptions o = f.session("mouse");
    o.fovea = FoveaRequest{{20, 18, 15}, 6};
    o.view = fovea::testing::makeView(0, 0, 80, 80);
    ViewSession session(o);
    session.start();
    const Camera cam = makeCamera(o.view, {40, 36, 30}, {1, 1, 1});
    const auto centre = projectToImage(cam, {20, 18, 15});
    // At yaw 0 the image's axes are x and y: the depth (z) stays where the fovea is.
    const auto v = session.voxelAtPixel(centre[0] + 10, centre[1]);
    EXPECT_EQ(v[1], 18);
    EXPECT_EQ(v[2], 15);
    EXPECT_GT(v[0], 20);
    // Any view: the voxel found projects back under the mouse (within rounding to a voxel).
    View oblique = fovea::testing::makeView(35, 25, 80, 80);
    session.setView(oblique);
    const Camera cam2 = makeCamera(oblique, {40, 36, 30}, {1, 1, 1});
    const auto under = session.voxelAtPixel(45.5, 37.5);
    const auto back =
        projectToImage(cam2, {static_cast<double>(under[0]), static_cast<double>(under[1]),
                              static_cast<double>(under[2])});
    EXPECT_NEAR(back[0], 45.5, 1.5 / cam2.pixelMm);
    EXPECT_NEAR(back[1], 37.5, 1.5 / cam2.pixelMm);
    // Far outside the image: clamped into the volume.
    const auto clamped = session.voxelAtPixel(-1000, 5000);
    const Dims dims{40, 36, 30};
    for (int a = 0; a < 3; ++a) {
        EXPECT_GE(clamped[a], 0);
        EXPECT_LT(clamped[a], dims[a]);
    }
}

namespace {

// ch2.nii.gz padded to 256^3, served on loopback; none when mricron-data is absent.
struct Ch2Fixture {
    TempDir dir;
    std::string store = dir.file("ch2.fvs");
    std::unique_ptr<transport::Server> server;
    Ch2Fixture() {
        const auto mri = fovea::testing::mriPath("ch2.nii.gz");
        if (!mri) return;
        prepareStore(*openVolume(*mri), store, PrepOptions{});
        server = serveOnLoopback(store);
    }
    ViewSessionOptions session(const std::string& stream, const std::string& tf) const {
        ViewSessionOptions o;
        o.client.control = server->controlEndpoint();
        o.client.data = server->dataEndpoint();
        o.client.requestTimeout = 4000ms;
        o.client.probeInterval = 40ms;
        o.stream = stream;
        o.view = fovea::testing::makeView(30, -20, 96, 96);
        o.tf = transferFunctionPreset(tf);
        o.render = fovea::testing::exact();
        o.fovea = FoveaRequest{{100, 105, 75}, 50}; // the thesis's
        return o;
    }
};

Ch2Fixture& ch2() {
    static Ch2Fixture f;
    return f;
}

} // namespace

TEST(Culling, aCulledStreamSendsFewerBytesReachesItsMilestonesAndEndsWithin50dB) {
    Ch2Fixture& f = ch2();
    if (!f.server) GTEST_SKIP() << "ch2.nii.gz (mricron-data) not installed";
    // ct-bone read as Hounsfield units on the MRI: only ch2's brightest fat shows, so most of the
    // fovea's nodes are transparent; mri-brain leaves out a little air.
    for (const std::string tf : {"ct-bone", "mri-brain"}) {
        ViewSessionOptions all = f.session("all-" + tf, tf), culled = f.session("cull-" + tf, tf);
        culled.cull = true;
        ViewSession a(all), b(culled);
        a.start();
        b.start();
        ASSERT_TRUE(runUntil(
            {&a, &b}, [&] { return a.complete() && b.complete(); }, 30000ms))
            << tf;
        EXPECT_LT(b.client().stats().bytes, a.client().stats().bytes) << tf;
        ASSERT_TRUE(b.client().epochProgress().has_value());
        EXPECT_TRUE(b.client().epochProgress()->complete());
        const nlohmann::json summary = b.summary();
        EXPECT_FALSE(summary["time_to_full_res_fovea_ms"].is_null()) << tf;
        const ViewStatus s = b.status();
        EXPECT_EQ(s.foveaFullResolution, 1.0) << tf;
        if (tf == "ct-bone") {
            EXPECT_GT(s.foveaCulled, 0.0);
        }
        EXPECT_GE(psnr(a.image(), b.image()), 50.0) << tf;
    }
}

TEST(Culling, oursReachTheFullResolutionFoveaWhenTheServerSaysItsSequencesAreIn) {
    Ch2Fixture& f = ch2();
    if (!f.server) GTEST_SKIP() << "ch2.nii.gz (mricron-data) not installed";
    // ct-bone culls most of the fovea's nodes. Our schemes' cuts are the server's, so without
    // NodeEnvelope.fovea_sequences a viewer could count a culled fovea node only at the end.
    // Paced, so that what comes after the fovea takes time: at 50 KB/s several of the viewer's
    // polls even under a sanitizer on a loaded machine (at 200 KB/s one poll once took it all).
    const auto paced = serveOnLoopback(f.store, 50'000);
    for (const Scheme scheme : {Scheme::FoveaFirst, Scheme::FovealPriority}) {
        ViewSessionOptions o =
            f.session(std::string("fovea-") + std::string(schemeName(scheme)), "ct-bone");
        o.client.control = paced->controlEndpoint();
        o.client.data = paced->dataEndpoint();
        o.cull = true;
        o.scheme = scheme;
        ViewSession v(o);
        v.start();
        ASSERT_TRUE(runUntil(
            {&v}, [&] { return v.complete(); }, 30000ms))
            << schemeName(scheme);
        const auto& progress = v.client().epochProgress();
        ASSERT_TRUE(progress.has_value());
        ASSERT_TRUE(progress->foveaSequences.has_value());
        EXPECT_GT(*progress->foveaSequences, 0u);
        EXPECT_LE(*progress->foveaSequences, progress->nodes);
        if (scheme == Scheme::FoveaFirst) {
            // The fovea comes first: its sequences are a strict prefix of the epoch's, and the
            // viewer knows it is at full resolution before the rest has come.
            EXPECT_LT(*progress->foveaSequences, progress->nodes);
            const nlohmann::json r = v.summary()["requests"][0];
            EXPECT_LT(r["full_res_fovea_ms"].get<double>(), r["complete_ms"].get<double>());
        }
        EXPECT_EQ(v.status().foveaFullResolution, 1.0) << schemeName(scheme);
        EXPECT_FALSE(v.summary()["time_to_full_res_fovea_ms"].is_null()) << schemeName(scheme);
    }
}

TEST(Culling, subPixelNodesComeLastAndTheFinalImageIsTheSame) {
    Ch2Fixture& f = ch2();
    if (!f.server) GTEST_SKIP() << "ch2.nii.gz (mricron-data) not installed";
    ViewSessionOptions plain = f.session("plain", "mri-grey"),
                       deferred = f.session("defer", "mri-grey");
    plain.view.width = plain.view.height = deferred.view.width = deferred.view.height = 64;
    deferred.deferSubPixel = true; // 64 pixels over 217 mm: 3.4 mm, finer than layers 3 and 4
    // The stream's order is its sequences': a node resent (a viewer slow enough under load to
    // ask again for what it had not seen) arrives again later with its own sequence.
    std::map<uint64_t, int> levelOf;
    deferred.client.onMessage = [&](const wire::NodeEnvelope& e, std::span<const uint8_t>,
                                    std::span<const uint8_t>) {
        levelOf.emplace(e.sequence, e.key.level);
    };
    ViewSession a(plain), b(deferred);
    a.start();
    b.start();
    ASSERT_TRUE(runUntil(
        {&a, &b}, [&] { return a.complete() && b.complete(); }, 30000ms));
    std::vector<int> levels;
    for (const auto& [sequence, level] : levelOf) levels.push_back(level);
    // Levels 2 and 3 make 2 mm and 1 mm voxels: every one of them after every coarser node.
    const auto firstFine = std::find_if(levels.begin(), levels.end(), [](int l) { return l >= 2; });
    ASSERT_NE(firstFine, levels.end());
    EXPECT_TRUE(std::all_of(firstFine, levels.end(), [](int l) { return l >= 2; }));
    EXPECT_EQ(a.client().stats().bytes, b.client().stats().bytes);
    EXPECT_EQ(maxChannelDifference(a.image(), b.image()), 0.0);
}

TEST(Culling, aNewTransferFunctionAsksAgainForWhatTheOldOneCulled) {
    Ch2Fixture& f = ch2();
    if (!f.server) GTEST_SKIP() << "ch2.nii.gz (mricron-data) not installed";
    ViewSessionOptions plain = f.session("tf-plain", "mri-grey");
    ViewSessionOptions culled = f.session("tf-switch", "ct-bone"); // culls most of the fovea
    culled.cull = true;
    culled.foveaInterval = 0ms;
    ViewSession a(plain), b(culled);
    a.start();
    b.start();
    ASSERT_TRUE(runUntil(
        {&a, &b}, [&] { return a.complete() && b.complete(); }, 30000ms));
    const uint64_t before = b.client().stats().bytes;
    b.setTransferFunction(transferFunctionPreset("mri-grey"));
    ASSERT_TRUE(runUntil(
        {&b}, [&] { return b.complete(); }, 30000ms));
    EXPECT_GT(b.client().stats().bytes, before);
    EXPECT_EQ(b.summary()["requests"].size(), 2u);
    EXPECT_GE(psnr(a.image(), b.image()), 50.0);
}
