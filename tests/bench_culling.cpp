// Model no more than a scene needs (issue 5, item 4), measured on ch2.nii.gz padded to 256^3:
// for each transfer-function preset, the bytes the server publishes over loopback with and
// without culling by the viewer's transfer function (a real Server, and a Client per stream,
// each until its epoch is complete), and the streamed final image's PSNR (whole and fovea
// window) against the unculled stream's; and the bytes sub-pixel deferral puts last at several
// image sizes (the server's own shapeSchedule). Prints the tables and writes bench_culling.csv
// (into FOVEA_CSV_DIR, default the working directory).
#include "client.h"
#include "error.h"
#include "metrics.h"
#include "phantoms.h"
#include "prep.h"
#include "progressive.h"
#include "readers.h"
#include "schedule.h"
#include "server.h"
#include "store.h"
#include "test_util.h"
#include "view_culling.h"

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fmt/core.h>
#include <fstream>
#include <memory>

using namespace fovea;
using namespace std::chrono_literals;

namespace {

int64_t bytesOf(const Store& store, const Schedule& schedule) {
    int64_t bytes = 0;
    for (const auto& it : schedule.iterations)
        for (const NodeKey& k : it) bytes += store.entry(k).size;
    return bytes;
}

// One viewer's stream over loopback: a fresh stream (nothing published on it yet), the fovea
// set with or without the transfer function, polled until its epoch is complete.
struct Streamed {
    uint64_t nodes = 0;     // nodes the client took
    uint64_t published = 0; // payload bytes the server published for it
    std::unique_ptr<transport::Client> client;
};

Streamed stream(const transport::Server& server, const std::string& name, const FoveaRequest& fovea,
                const ViewNeeds& needs) {
    transport::ClientOptions o;
    o.control = server.controlEndpoint();
    o.data = server.dataEndpoint();
    o.requestTimeout = 4000ms;
    Streamed s;
    s.client = std::make_unique<transport::Client>(o);
    s.client->connect();
    s.client->join(name, "ch2", true);
    const uint64_t before = server.stats().bytesPublished;
    s.client->setFovea(fovea, Scheme::RegionBased, needs);
    const auto deadline = std::chrono::steady_clock::now() + 120s;
    while (!(s.client->epochProgress() && s.client->epochProgress()->complete())) {
        if (std::chrono::steady_clock::now() > deadline) fail("stream {}: not complete", name);
        s.client->poll(5ms);
    }
    s.nodes = s.client->stats().nodes;
    s.published = server.stats().bytesPublished - before;
    return s;
}

// What the viewer shows once everything has come: its held volume, rendered by shear-warp.
Image render(const transport::Client& client, const FoveaRequest& fovea, const TransferFunction& tf,
             const View& view) {
    RenderOptions options;
    options.threads = 2;
    ProgressiveRenderer renderer(tf, view, options);
    renderer.setFovea(client.layout(), fovea);
    return renderer.update(client.volume());
}

size_t keysCount(const Schedule& schedule) {
    size_t n = 0;
    for (const auto& it : schedule.iterations) n += it.size();
    return n;
}

// Share of pixels the image shows anything in (opacity of at least one 8-bit step).
double shown(const Image& image) {
    size_t n = 0;
    for (const Rgba& p : image.pixels()) n += p.a >= 1.0f / 255 ? 1 : 0;
    return 100.0 * static_cast<double>(n) / static_cast<double>(image.pixels().size());
}

std::string db(double v) {
    return std::isinf(v) ? std::string("inf") : fmt::format("{:.1f}", v);
}

} // namespace

int main() try {
    fovea::testing::TempDir dir;
    const std::string path = dir.file("ch2.fvs"); // served as the volume "ch2"
    std::string source = "ch2.nii.gz";
    if (const auto mri = fovea::testing::mriPath("ch2.nii.gz")) {
        prepareStore(*openVolume(*mri), path, PrepOptions{});
    } else {
        PhantomSpec spec;
        spec.kind = "shepp-logan";
        spec.dims = {181, 217, 181};
        prepareStore(*makePhantom(spec), path, PrepOptions{});
        source = "shepp-logan 181x217x181 (mricron-data not installed)";
    }
    const Store store = Store::open(path);
    const Layout& layout = store.layout();
    const Dims& d = layout.dims();
    const std::vector<std::pair<std::string, FoveaRequest>> requests = {
        {"thesis fovea (100,105,75) 50", FoveaRequest{{100, 105, 75}, 50}},
        {"whole volume", FoveaRequest{{d[0] / 2, d[1] / 2, d[2] / 2}, 1 << 12}},
    };
    View view;
    view.width = view.height = 256;
    const Camera camera = makeCamera(view, layout.dims(), store.header().spacing);

    const char* csvDir = std::getenv("FOVEA_CSV_DIR");
    const std::filesystem::path csvPath =
        std::filesystem::path(csvDir ? csvDir : ".") / "bench_culling.csv";
    std::ofstream csv(csvPath);
    csv << "kind,request,preset,image,nodes,bytes,nodes_shaped,bytes_shaped,percent,"
           "psnr_whole_db,psnr_fovea_db,shown_percent,max_difference,psnr_oblique_db\n";

    fmt::print("volume: {} padded to {}x{}x{}, L = {}; view 0,0 at {}x{} (pixel {:.3f} mm)\n\n",
               source, layout.padded()[0], layout.padded()[1], layout.padded()[2],
               layout.maxLayer(), view.width, view.height, camera.pixelMm);

    transport::ServerOptions so;
    so.stores = {path};
    so.control = so.data = "tcp://127.0.0.1:*";
    so.log = [](std::string_view) {};
    transport::Server server(so);
    server.start();

    fmt::print(
        "Culling by transfer function (region-based; payload bytes published on loopback)\n");
    View oblique = view;
    oblique.yawDegrees = 30;
    oblique.pitchDegrees = -20;
    fmt::print("{:<30} {:<15} {:>6} {:>10} {:>6} {:>10} {:>7} {:>6} {:>8} {:>8} {:>9} {:>8}\n",
               "request", "preset", "nodes", "bytes", "culled", "bytes", "saved", "shown", "PSNR",
               "fovea", "max diff", "30,-20");
    int streams = 0;
    for (const auto& [name, fovea] : requests) {
        const Schedule whole = makeSchedule(layout, fovea, Scheme::RegionBased);
        const Streamed all = stream(server, fmt::format("all-{}", streams++), fovea, {});
        if (static_cast<int64_t>(all.published) != bytesOf(store, whole))
            fail("{}: published {} bytes, the schedule holds {}", name, all.published,
                 bytesOf(store, whole));
        const PixelWindow window = projectBox(camera, shellBoxes(layout, fovea).back());
        for (const std::string_view preset : transferFunctionPresetNames()) {
            const TransferFunction tf = transferFunctionPreset(preset);
            ViewNeeds needs;
            needs.cull = tf;
            const Streamed culled = stream(server, fmt::format("cull-{}", streams++), fovea, needs);
            // Cross-check: the server sent exactly its schedule as shapeSchedule shapes it.
            Schedule shaped = whole;
            const ScheduleShape shape = shapeSchedule(shaped, store, needs);
            if (static_cast<int64_t>(culled.published) != bytesOf(store, shaped))
                fail("{} {}: published {} bytes, the shaped schedule holds {}", name, preset,
                     culled.published, bytesOf(store, shaped));
            const Image a = render(*all.client, fovea, tf, view);
            const Image b = render(*culled.client, fovea, tf, view);
            const double pWhole = psnr(a, b), pFovea = psnr(a, b, window);
            const double pOblique = psnr(render(*all.client, fovea, tf, oblique),
                                         render(*culled.client, fovea, tf, oblique));
            const double saved = 100.0 * static_cast<double>(all.published - culled.published) /
                                 static_cast<double>(all.published);
            fmt::print("{:<30} {:<15} {:>6} {:>10} {:>6} {:>10} {:>6.2f}% {:>5.1f}% {:>8} {:>8} "
                       "{:>9.2g} {:>8}\n",
                       name, preset, all.nodes, all.published, shape.culled, culled.published,
                       saved, shown(a), db(pWhole), db(pFovea), maxChannelDifference(a, b),
                       db(pOblique));
            csv << fmt::format("cull,{},{},{}x{},{},{},{},{},{:.3f},{},{},{:.2f},{:.3g},{}\n", name,
                               preset, view.width, view.height, all.nodes, all.published,
                               culled.nodes, culled.published, saved, db(pWhole), db(pFovea),
                               shown(a), maxChannelDifference(a, b), db(pOblique));
        }
    }
    server.stop();

    fmt::print("\nSub-pixel deferral (region-based; view 0,0, zoom 1; no culling)\n");
    fmt::print("{:<30} {:>9} {:>9} {:>9} {:>10} {:>10} {:>7}\n", "request", "image", "pixel mm",
               "deferred", "bytes", "of bytes", "share");
    for (const auto& [name, fovea] : requests) {
        const Schedule whole = makeSchedule(layout, fovea, Scheme::RegionBased);
        const int64_t bytes = bytesOf(store, whole);
        for (int side : {64, 128, 256, 512}) {
            View v;
            v.width = v.height = side;
            const double pixel = makeCamera(v, layout.dims(), store.header().spacing).pixelMm;
            Schedule s = whole;
            ViewNeeds needs;
            needs.pixelMm = pixel;
            const ScheduleShape shape = shapeSchedule(s, store, needs);
            const double share = 100.0 * static_cast<double>(shape.deferredBytes) / bytes;
            fmt::print("{:<30} {:>9} {:>9.3f} {:>9} {:>10} {:>10} {:>6.1f}%\n", name,
                       fmt::format("{}x{}", side, side), pixel, shape.deferred, shape.deferredBytes,
                       bytes, share);
            csv << fmt::format("defer,{},none,{}x{},{},{},{},{},{:.2f},,,,,\n", name, side, side,
                               static_cast<int64_t>(keysCount(whole)), bytes, shape.deferred,
                               shape.deferredBytes, share);
        }
    }
    fmt::print("\nwrote {}\n", csvPath.string());
    return 0;
} catch (const std::exception& e) {
    fmt::print(stderr, "bench_culling: {}\n", e.what());
    return 1;
}
