// Model no more than a scene needs (issue 5, item 4), measured on ch2.nii.gz padded to 256^3:
// for each transfer-function preset, the bytes a schedule sends with and without culling by the
// viewer's transfer function, and the final image's PSNR (whole and fovea window) against the
// unculled one; and the bytes sub-pixel deferral puts last at several image sizes. The schedules
// are shaped by the server's own call (shapeSchedule) and rendered by the viewer's path
// (renderSchedule: the nodes decoded from the store into a node cache, shear-warp). Prints a
// table and writes bench_culling.csv (FOVEA_CSV_DIR, default the working directory).
#include "foveated_render.h"
#include "metrics.h"
#include "phantoms.h"
#include "prep.h"
#include "progressive.h"
#include "readers.h"
#include "schedule.h"
#include "store.h"
#include "test_util.h"
#include "view_culling.h"

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fmt/core.h>
#include <fstream>

using namespace fovea;

namespace {

int64_t bytesOf(const Store& store, const Schedule& schedule) {
    int64_t bytes = 0;
    for (const auto& it : schedule.iterations)
        for (const NodeKey& k : it) bytes += store.entry(k).size;
    return bytes;
}

// The final image of a schedule: every node at once (the order does not change the end).
Image finalImage(const Store& store, const Schedule& schedule, const FoveaRequest& fovea,
                 const TransferFunction& tf, const View& view) {
    Schedule one;
    one.scheme = schedule.scheme;
    one.iterations.emplace_back();
    for (const auto& it : schedule.iterations)
        one.iterations[0].insert(one.iterations[0].end(), it.begin(), it.end());
    std::sort(one.iterations[0].begin(), one.iterations[0].end()); // parents first
    Image last;
    RenderOptions options;
    options.threads = 2;
    renderSchedule(store, one, fovea, tf, view, options, -1,
                   [&](const IterationReport&, const Image& image) { last = image; });
    return last;
}

std::string db(double v) {
    return std::isinf(v) ? std::string("inf") : fmt::format("{:.1f}", v);
}

} // namespace

int main() {
    fovea::testing::TempDir dir;
    const std::string path = dir.file("ch2.fvs");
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
    csv << "kind,request,preset,image,nodes,bytes,nodes_shaped,bytes_shaped,saved_percent,"
           "psnr_whole_db,psnr_fovea_db\n";

    fmt::print("volume: {} padded to {}x{}x{}, L = {}; view 0,0 at {}x{} (pixel {:.3f} mm)\n\n",
               source, layout.padded()[0], layout.padded()[1], layout.padded()[2],
               layout.maxLayer(), view.width, view.height, camera.pixelMm);
    fmt::print("Culling by transfer function (region-based schedule)\n");
    fmt::print("{:<30} {:<15} {:>7} {:>10} {:>7} {:>10} {:>7} {:>8} {:>8}\n", "request", "preset",
               "nodes", "bytes", "culled", "bytes", "saved", "PSNR", "fovea");
    for (const auto& [name, fovea] : requests) {
        const Schedule whole = makeSchedule(layout, fovea, Scheme::RegionBased);
        const int64_t nodes = static_cast<int64_t>(
            std::accumulate(whole.iterations.begin(), whole.iterations.end(), size_t{0},
                            [](size_t n, const auto& it) { return n + it.size(); }));
        const int64_t bytes = bytesOf(store, whole);
        const PixelWindow window = projectBox(camera, shellBoxes(layout, fovea).back());
        for (const std::string_view preset : transferFunctionPresetNames()) {
            const TransferFunction tf = transferFunctionPreset(preset);
            Schedule culled = whole;
            ViewNeeds needs;
            needs.cull = tf;
            const ScheduleShape shape = shapeSchedule(culled, store, needs);
            const int64_t kept = bytesOf(store, culled);
            const Image a = finalImage(store, whole, fovea, tf, view);
            const Image b = finalImage(store, culled, fovea, tf, view);
            const double pWhole = psnr(a, b), pFovea = psnr(a, b, window);
            const double saved = 100.0 * static_cast<double>(bytes - kept) / bytes;
            fmt::print("{:<30} {:<15} {:>7} {:>10} {:>7} {:>10} {:>6.1f}% {:>8} {:>8}\n", name,
                       preset, nodes, bytes, shape.culled, kept, saved, db(pWhole), db(pFovea));
            csv << fmt::format("cull,{},{},{}x{},{},{},{},{},{:.2f},{},{}\n", name, preset,
                               view.width, view.height, nodes, bytes, nodes - shape.culled, kept,
                               saved, db(pWhole), db(pFovea));
        }
    }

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
            csv << fmt::format("defer,{},none,{}x{},{},{},{},{},{:.2f},,\n", name, side, side,
                               shape.deferred, shape.deferredBytes, shape.deferred,
                               shape.deferredBytes, share);
        }
    }
    fmt::print("\nwrote {}\n", csvPath.string());
    return 0;
}
