// `fovea bench thesis`: the thesis's Tables 3 and 4 (§4) through the real server and client on
// loopback, paced to emulated links, with every figure beside the thesis's own. docs/RESULTS.md
// explains each difference; tools/results regenerates the CSVs and charts.
#include "cli_util.h"
#include "commands.h"
#include "error.h"
#include "foveal_priority.h"
#include "metrics.h"
#include "pacing.h"
#include "phantoms.h"
#include "png_io.h"
#include "prep.h"
#include "progressive.h"
#include "raycast.h"
#include "readers.h"
#include "reconstruct.h"
#include "server.h"
#include "store.h"
#include "thesis_bench.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <fmt/core.h>
#include <map>
#include <optional>
#include <tuple>

namespace fovea::apps {

namespace {

// The bench runs every scheme of kSchemes (schedule.h), in its order ("Scheme 1", "Scheme 2",
// ... in the tables); the thesis's numbers exist for its two.

constexpr const char* kDefaultRates = "50KB/s,1MB/s,30Mbit/s";
constexpr const char* kShortRate = "1MB/s";

// One row of the thesis's tables: "618 BLKs ... 0.381/0.0472 sec".
struct ThesisIteration {
    int blocks = 0;
    double transmit = 0, render = 0;
};
struct ThesisScheme {
    std::array<ThesisIteration, 4> iterations;
    ThesisIteration summary;
};
struct ThesisTable {
    const char* name;                    // Table 3, Table 4
    std::array<ThesisScheme, 2> schemes; // region-based, coarse-to-fine
};

// Table 3: human head, 256^3, fovea (100,105,75) size 50.
constexpr ThesisTable kTable3{
    "Table 3",
    {ThesisScheme{{{{618, 0.381, 0.0472}, {436, 0.125, 0.0154}, {95, 0.0938, 0.0156}, {0, 0, 0}}},
                  {1149, 0.5998, 0.0782}},
     ThesisScheme{{{{64, 0.1468, 0.047},
                    {189, 0.1154, 0.0222},
                    {448, 0.1404, 0.0156},
                    {448, 0.1092, 0.0158}}},
                  {1149, 0.5118, 0.1006}}}};
// Table 4: human dummy, 256^3, fovea (80,150,100) size 50.
constexpr ThesisTable kTable4{
    "Table 4",
    {ThesisScheme{{{{618, 0.372, 0.0441}, {107, 0.052, 0.0113}, {228, 0.1242, 0.0158}, {0, 0, 0}}},
                  {953, 0.5482, 0.0712}},
     ThesisScheme{{{{64, 0.1470, 0.045},
                    {252, 0.2041, 0.0126},
                    {189, 0.1012, 0.0125},
                    {448, 0.0861, 0.0230}}},
                  {953, 0.5384, 0.0931}}}};

// A volume the bench runs: one of the thesis's two settings, or one given on the command line.
struct Setting {
    std::string name;   // store file stem, CSV name
    std::string source; // volume file or phantom spec
    std::string about;  // what it is, for the output
    FoveaRequest fovea;
    const ThesisTable* thesis = nullptr;
    std::string tf = "mri-grey"; // unless --tf says otherwise
};

std::vector<Setting> presets(const std::string& dataDir) {
    return {
        {"ch2",
         dataDir + "/ch2.nii.gz",
         "human head (thesis: 'cross-section of human head', 256^3): ch2.nii.gz, the MNI "
         "Colin27 T1 MRI head of Debian's mricron-data",
         {{100, 105, 75}, 50},
         &kTable3,
         "mri-grey"},
        {"inia19",
         dataDir + "/inia19-t1-brain.nii.gz",
         "in the role of the thesis's 'human dummy' (256^3, not published): "
         "inia19-t1-brain.nii.gz, the INIA19 rhesus macaque T1 brain template of Debian's "
         "mricron-data (float32, 0.5 mm)",
         {{80, 150, 100}, 50},
         &kTable4,
         // Under mri-grey this skull-stripped brain peaks at 0.20 (no bright scalp), which would
         // flatter its PSNR by some 14 dB; mri-grey on a value axis 3x shorter gives ch2's
         // brightness (peak 0.79, mean 0.19). An opaque surface preset (mri-skin) would hide
         // the fovea behind the coarse shells in front of it.
         "mri-grey-x3"},
    };
}

// A preset, a JSON file, or mri-grey-x3: mri-grey with every control point's value divided by 3.
TransferFunction settingTransferFunction(const std::string& name) {
    if (name != "mri-grey-x3") return loadTransferFunction(name);
    TransferFunction tf = transferFunctionPreset("mri-grey");
    for (TransferFunction::Point& p : tf.points) p.value /= 3;
    tf.name = name;
    return tf;
}

struct BenchThesisArgs {
    std::vector<std::string> volumes;
    std::string rates;
    bool quick = false; // --short
    std::string source, name, fovea;
    int64_t foveaSize = 0;
    std::string work = "out/thesis";
    std::string out = "docs/results";
    std::string dataDir = "/usr/share/mricron/templates";
    std::string view = "0,0";
    int size = 256;
    std::string tf; // empty: each setting's own
    int repeats = 3;
    std::string rays = "full";
    int cap = 120;
    std::string frames; // where each iteration's image goes as PNG (empty: nowhere)
};

std::vector<std::string> splitList(const std::string& text) {
    std::vector<std::string> out;
    size_t start = 0;
    while (start <= text.size()) {
        const size_t comma = std::min(text.find(',', start), text.size());
        if (comma > start) out.push_back(text.substr(start, comma - start));
        start = comma + 1;
    }
    return out;
}

std::unique_ptr<VolumeSource> openInput(const std::string& input) {
    if (isPhantomSpec(input)) return makePhantom(parsePhantomSpec(input));
    if (!std::filesystem::exists(input)) fail("{}: not found", input);
    return openVolume(input);
}

// Keeps the store at `path` when its header says it was made from `source` (same extent,
// spacing, type and description) with the default options, and every checksum holds; prepares
// it afresh otherwise. The fovea is checked against the source first, before any work.
void prepareIfNeeded(const std::string& source, const std::string& path,
                     const FoveaRequest& fovea) {
    auto input = openInput(source);
    const VolumeInfo& info = input->info();
    validateFovea(Layout(info.dims, PrepOptions{}.layout), fovea);
    if (std::filesystem::exists(path)) {
        try {
            const Store store = Store::open(path);
            const StoreHeader& h = store.header();
            const PrepOptions defaults;
            const bool same = h.dims == info.dims && h.spacing == info.spacing &&
                              h.sourceType == info.sourceType &&
                              h.description == info.description.substr(0, 127) &&
                              h.transform == defaults.transform && h.codec == defaults.codec &&
                              h.pad == defaults.pad && h.maxError == 0 &&
                              h.k == defaults.layout.k && h.m == defaults.layout.m;
            if (same && validateStore(store, false).ok()) {
                fmt::print(stderr, "{}: reused\n", path);
                return;
            }
        } catch (const Error&) {
            // Unreadable or of another version: made again below.
        }
    }
    fmt::print(stderr, "{}: preparing from {}\n", path, source);
    prepareStore(*input, path, PrepOptions{});
}

// What one scheme at one rate measured, per iteration.
struct Row {
    int iteration = 0;
    int64_t nodes = 0, blocks = 0, payload = 0, wire = 0;
    int64_t cumBlocks = 0, cumPayload = 0, cumWire = 0;
    double held = -1, transmit = -1, predicted = 0;
    double decode = 0, render = 0, shown = 0;
    double psnrFovea = 0, psnrImage = 0, ssimFovea = 0, ssimImage = 0;
    double fovealRmse = 0; // fovealWeightedError against the truth, as `fovea bench render`'s
};
struct Run {
    Scheme scheme = Scheme::RegionBased;
    std::string rate;
    uint64_t bytesPerSecond = 0;
    std::vector<Row> rows;
    double firstImage = -1, fullResolution = -1;
    uint64_t resends = 0, duplicates = 0;
};

std::string roman(int n) {
    static const char* names[] = {"I", "II", "III", "IV", "V", "VI", "VII", "VIII", "IX", "X"};
    return n >= 1 && n <= 10 ? names[n - 1] : std::to_string(n);
}

std::string seconds(double s) {
    return s < 0 ? "-" : fmt::format("{:.4f}", s);
}

std::string pair(double transmit, double render) {
    return fmt::format("{}/{}", seconds(transmit), seconds(render));
}

std::string decibels(double db) {
    return std::isinf(db) ? "inf" : fmt::format("{:.1f}", db);
}

// The brightest channel of the truth over black and its mean: PSNR is taken against a peak of
// 1, so a dim image scores higher for the same relative error.
std::pair<double, double> brightness(const Image& image) {
    const std::vector<uint8_t> rgb = toRgb8(image);
    double peak = 0, sum = 0;
    for (uint8_t v : rgb) {
        peak = std::max(peak, v / 255.0);
        sum += v / 255.0;
    }
    return {peak, rgb.empty() ? 0.0 : sum / static_cast<double>(rgb.size())};
}

void printTable(const Setting& setting, const Store& store, const std::vector<Run>& runs,
                const std::vector<std::string>& rates, const View& view, const TransferFunction& tf,
                const PixelWindow& window, int repeats, const Image& truth) {
    const StoreHeader& h = store.header();
    const Layout& layout = store.layout();
    fmt::print("\n== {}: {}\n", setting.thesis ? setting.thesis->name : setting.name,
               setting.about);
    fmt::print("   {}x{}x{} {} ({:g}x{:g}x{:g} mm), zero-padded to {}x{}x{}, m = {}, k = {}, "
               "L = {}; fovea ({},{},{}) size {}\n",
               h.dims[0], h.dims[1], h.dims[2], voxelTypeName(h.sourceType), h.spacing[0],
               h.spacing[1], h.spacing[2], h.padded[0], h.padded[1], h.padded[2], layout.m(),
               layout.k(), layout.maxLayer(), setting.fovea.centre[0], setting.fovea.centre[1],
               setting.fovea.centre[2], setting.fovea.size);
    fmt::print("   view {:g},{:g} {}x{}, {}; fovea window [{},{}) x [{},{}). Transmit: until the "
               "iteration was wholly held at\n   the client, less the previous. Render: the "
               "client's decode + progressive update of it (fastest of {}). Seconds.\n",
               view.yawDegrees, view.pitchDegrees, view.width, view.height, tf.name, window.x0,
               window.x1, window.y0, window.y1, repeats);
    const auto [peak, mean] = brightness(truth);
    fmt::print(
        "   The truth (ray cast of the whole volume) peaks at {:.2f} with mean {:.3f}; PSNR is "
        "against a peak of 1.\n",
        peak, mean);
    const auto find = [&](Scheme scheme, const std::string& rate) -> const Run* {
        for (const Run& r : runs)
            if (r.scheme == scheme && r.rate == rate) return &r;
        return nullptr;
    };
    fmt::print("\n   {:<23} {:<30}   {}\n", "", "Data amount", "Transmit/Render time (s)");
    fmt::print("   {:<23} {:<9} {:<20}   {:<16}", "", "thesis", "ours", "thesis");
    for (const std::string& rate : rates) fmt::print(" {:<16}", rate);
    fmt::print(" {:>17} {:>13}\n", "PSNR fovea/whole", "SSIM f/w");
    const size_t iterations = runs.empty() ? 0 : runs.front().rows.size();
    for (size_t i = 0; i <= iterations; ++i) {
        const bool summary = i == iterations;
        for (size_t s = 0; s < std::size(kSchemes); ++s) {
            const Scheme scheme = kSchemes[s];
            const Run* any = find(scheme, rates.front());
            if (!any) continue;
            const std::string label = s > 0     ? ""
                                      : summary ? "Summary"
                                                : "Iteration " + roman(static_cast<int>(i + 1));
            std::string thesisBlocks = "-", thesisTimes = "-";
            if (setting.thesis && s < setting.thesis->schemes.size() &&
                (summary || i < setting.thesis->schemes[s].iterations.size())) {
                const ThesisIteration& t = summary ? setting.thesis->schemes[s].summary
                                                   : setting.thesis->schemes[s].iterations[i];
                thesisBlocks = fmt::format("{} BLKs", t.blocks);
                thesisTimes = pair(t.transmit, t.render);
            }
            const Row& last = any->rows.back();
            const Row& row = summary ? last : any->rows[i];
            const std::string ours =
                summary ? fmt::format("{} BLKs {:6.1f} kB", last.cumBlocks, last.cumPayload / 1e3)
                        : fmt::format("{} BLKs {:6.1f} kB", row.blocks, row.payload / 1e3);
            fmt::print("   {:<13} Scheme {:<2} {:>9} {:>20}   {:<16}", label, s + 1, thesisBlocks,
                       ours, thesisTimes);
            for (const std::string& rate : rates) {
                const Run* r = find(scheme, rate);
                if (!r) {
                    fmt::print(" {:<16}", "-");
                    continue;
                }
                double transmit = 0, render = 0;
                if (summary) {
                    transmit = r->rows.back().held;
                    for (const Row& x : r->rows) render += x.decode + x.render;
                } else {
                    transmit = r->rows[i].transmit;
                    render = r->rows[i].decode + r->rows[i].render;
                }
                fmt::print(" {:<16}", pair(transmit, render));
            }
            fmt::print(" {:>17} {:>13}\n", decibels(row.psnrFovea) + "/" + decibels(row.psnrImage),
                       fmt::format("{:.3f}/{:.3f}", row.ssimFovea, row.ssimImage));
        }
    }
    fmt::print("   ");
    for (size_t s = 0; s < std::size(kSchemes); ++s)
        fmt::print("{}Scheme {} = {}", s ? ", " : "", s + 1, schemeName(kSchemes[s]));
    fmt::print(". Ours: blocks as the thesis counts them (7 per detail node, 1 per average "
               "block) and payload kB.\n");

    fmt::print("\n   Time to first image / to full-resolution fovea (s)\n   {:<16} {:<16}", "",
               "thesis");
    for (const std::string& rate : rates) fmt::print(" {:<16}", rate);
    fmt::print("\n");
    for (size_t s = 0; s < std::size(kSchemes); ++s) {
        std::string thesis = "-";
        if (setting.thesis && s < setting.thesis->schemes.size()) {
            // Region-based shows the fovea at full resolution in its first iteration;
            // coarse-to-fine has it once the last has come.
            const ThesisScheme& t = setting.thesis->schemes[s];
            thesis = kSchemes[s] == Scheme::RegionBased
                         ? pair(t.iterations[0].transmit, t.iterations[0].transmit)
                         : pair(t.iterations[0].transmit, t.summary.transmit);
        }
        fmt::print("   {:<16} {:<16}", schemeName(kSchemes[s]), thesis);
        for (const std::string& rate : rates) {
            const Run* r = find(kSchemes[s], rate);
            fmt::print(" {:<16}", r ? pair(r->firstImage, r->fullResolution) : "-");
        }
        fmt::print("\n");
    }
    uint64_t resends = 0, duplicates = 0;
    for (const Run& r : runs) {
        resends += r.resends;
        duplicates += r.duplicates;
    }
    fmt::print("   resend requests {}, duplicates {} (all runs)\n", resends, duplicates);
}

void writeCsv(const std::string& path, const Setting& setting, const std::vector<Run>& runs) {
    std::FILE* file = std::fopen(path.c_str(), "w");
    if (!file) fail("{}: cannot write", path);
    fmt::print(file, "volume,scheme,rate,rate_bytes_per_s,iteration,nodes,blocks,payload_bytes,"
                     "wire_bytes,cum_blocks,cum_payload_bytes,cum_wire_bytes,held_s,transmit_s,"
                     "predicted_held_s,decode_s,render_s,shown_s,psnr_fovea,psnr_image,ssim_fovea,"
                     "ssim_image,foveal_rmse,first_image_s,full_res_fovea_s,resend_requests,"
                     "duplicates,thesis_blocks,thesis_transmit_s,thesis_render_s\n");
    for (const Run& r : runs) {
        size_t s = 0;
        while (s < std::size(kSchemes) && kSchemes[s] != r.scheme) ++s;
        for (const Row& x : r.rows) {
            std::string thesis = ",,";
            if (setting.thesis && s < setting.thesis->schemes.size() &&
                static_cast<size_t>(x.iteration) <= setting.thesis->schemes[s].iterations.size()) {
                const ThesisIteration& t =
                    setting.thesis->schemes[s].iterations[static_cast<size_t>(x.iteration - 1)];
                thesis = fmt::format("{},{},{}", t.blocks, t.transmit, t.render);
            }
            fmt::print(file,
                       "{},{},{},{},{},{},{},{},{},{},{},{},{:.6f},{:.6f},{:.6f},{:.6f},{:.6f},"
                       "{:.6f},{:.3f},{:.3f},{:.5f},{:.5f},{:.6f},{:.6f},{:.6f},{},{},{}\n",
                       setting.name, schemeName(r.scheme), r.rate, r.bytesPerSecond, x.iteration,
                       x.nodes, x.blocks, x.payload, x.wire, x.cumBlocks, x.cumPayload, x.cumWire,
                       x.held, x.transmit, x.predicted, x.decode, x.render, x.shown, x.psnrFovea,
                       x.psnrImage, x.ssimFovea, x.ssimImage, x.fovealRmse, r.firstImage,
                       r.fullResolution, r.resends, r.duplicates, thesis);
        }
    }
    std::fclose(file);
}

void runSetting(const Setting& setting, const BenchThesisArgs& args,
                const std::vector<std::string>& rates, const View& viewIn) {
    const TransferFunction tf = settingTransferFunction(args.tf.empty() ? setting.tf : args.tf);
    std::filesystem::create_directories(args.work);
    const std::string path = args.work + "/" + setting.name + ".fvs";
    prepareIfNeeded(setting.source, path, setting.fovea);
    const Store store = Store::open(path);
    const Layout& layout = store.layout();
    validateFovea(layout, setting.fovea);
    View view = viewIn;
    RenderOptions options;
    options.coarseRays = parseRays(args.rays);

    const Volume full = reconstructLayer(store, layout.maxLayer());
    const Image truth = raycast(full, tf, view, {});
    const Camera cam = makeCamera(view, layout.dims(), store.header().spacing);
    const PixelWindow window = projectBox(cam, shellBoxes(layout, setting.fovea).back());
    if (window.empty()) fail("{}: the fovea falls outside the image at this view", setting.name);
    const FovealWeighting weighting = fovealWeightingFor(cam, setting.fovea, window);
    if (!args.frames.empty()) {
        std::filesystem::create_directories(args.frames);
        writePng(fmt::format("{}/{}-truth.png", args.frames, setting.name), truth);
    }

    std::vector<Run> runs;
    NodeGainCache gains(store);
    for (Scheme scheme : kSchemes) {
        // The server's own schedule for the stream the bench's client joins.
        wire::SetFovea asked;
        asked.stream = kThesisStream;
        asked.centre = setting.fovea.centre;
        asked.size = setting.fovea.size;
        asked.scheme = scheme;
        const Schedule schedule = transport::streamSchedule(gains, asked);
        for (const std::string& rate : rates) {
            Run run;
            run.scheme = scheme;
            run.rate = rate;
            run.bytesPerSecond = transport::parseRate(rate);
            fmt::print(stderr, "{}: {} at {}\n", setting.name, schemeName(scheme), rate);
            const StreamRun stream = streamSchedule(path, run.bytesPerSecond, setting.fovea, scheme,
                                                    schedule, std::chrono::seconds(args.cap));
            if (!stream.complete)
                fail("{}: {} at {}: the schedule did not arrive within {} s (--cap)", setting.name,
                     schemeName(scheme), rate, args.cap);
            const std::vector<IterationRender> renders =
                renderReceived(stream, schedule, setting.fovea, tf, view, options, args.repeats);
            // Wire bytes of each node's first arrival.
            std::map<NodeKey, size_t> wire;
            for (const ReceivedMessage& m : stream.messages)
                wire.emplace(m.envelope.key, m.wireBytes);
            Row cum;
            double shown = 0, previousHeld = 0;
            for (size_t i = 0; i < schedule.iterations.size(); ++i) {
                Row x;
                x.iteration = static_cast<int>(i + 1);
                for (const NodeKey& key : schedule.iterations[i]) {
                    ++x.nodes;
                    x.blocks += layout.blocksIn(key);
                    x.payload += store.entry(key).size;
                    x.wire += static_cast<int64_t>(wire.at(key));
                }
                cum.cumBlocks += x.blocks;
                cum.cumPayload += x.payload;
                cum.cumWire += x.wire;
                x.cumBlocks = cum.cumBlocks;
                x.cumPayload = cum.cumPayload;
                x.cumWire = cum.cumWire;
                x.held = stream.heldSeconds[i];
                x.transmit = x.held - previousHeld;
                previousHeld = x.held;
                x.predicted =
                    static_cast<double>(x.cumWire) / static_cast<double>(run.bytesPerSecond);
                x.decode = renders[i].decodeSeconds;
                x.render = renders[i].renderSeconds;
                // Shown once held and the previous image is done: decode, then render.
                shown = std::max(shown, x.held) + x.decode + x.render;
                x.shown = shown;
                const Image& image = renders[i].image;
                x.psnrFovea = psnr(image, truth, window);
                x.psnrImage = psnr(image, truth);
                x.ssimFovea = ssim(image, truth, window);
                x.ssimImage = ssim(image, truth);
                x.fovealRmse = fovealWeightedError(image, truth, weighting);
                run.rows.push_back(x);
                // The images are the same at every rate (the same nodes): the first rate's.
                if (!args.frames.empty() && rate == rates.front())
                    writePng(fmt::format("{}/{}-{}-{}.png", args.frames, setting.name,
                                         schemeName(scheme), x.iteration),
                             image);
            }
            run.firstImage = stream.firstImageSeconds;
            run.fullResolution = stream.fullResolutionSeconds;
            run.resends = stream.resendRequests;
            run.duplicates = stream.duplicates;
            runs.push_back(std::move(run));
        }
    }
    std::filesystem::create_directories(args.out);
    const std::string csv = args.out + "/thesis-" + setting.name + ".csv";
    writeCsv(csv, setting, runs);
    printTable(setting, store, runs, rates, view, tf, window, args.repeats, truth);
    fmt::print("   wrote {}\n", csv);
}

bool plainName(const std::string& name) {
    return !name.empty() && std::all_of(name.begin(), name.end(), [](char c) {
        return std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_';
    });
}

int runBenchThesis(BenchThesisArgs args) {
    if (args.repeats < 1 || args.repeats > 100)
        fail("--repeats {}: expected 1 to 100", args.repeats);
    parseRays(args.rays); // checked before any store is prepared
    if (args.cap < 1 || args.cap > 3600) fail("--cap {}: expected 1 to 3600 seconds", args.cap);
    View view;
    std::tie(view.yawDegrees, view.pitchDegrees) = parseAngles(args.view, "--view");
    view.width = view.height = args.size;
    validateView(view);
    if (!args.tf.empty()) (void)settingTransferFunction(args.tf); // refused before any work

    std::vector<std::string> rates =
        splitList(args.rates.empty() ? (args.quick ? kShortRate : kDefaultRates) : args.rates);
    if (rates.empty()) fail("--rates '{}': expected a list such as {}", args.rates, kDefaultRates);
    for (const std::string& rate : rates)
        if (transport::parseRate(rate) == 0)
            fail("--rates {}: an emulated link needs a rate above 0", rate);

    std::vector<Setting> settings;
    if (!args.source.empty()) {
        if (!args.volumes.empty()) fail("--source and --volume: give one or the other");
        if (args.fovea.empty() || args.foveaSize < 1)
            fail("--source {}: give its --fovea X,Y,Z and --fovea-size", args.source);
        const std::string name = args.name.empty() ? "custom" : args.name;
        if (!plainName(name)) fail("--name '{}': letters, digits, - and _ only", name);
        settings.push_back({name, args.source, args.source,
                            FoveaRequest{parseTriple(args.fovea, "--fovea"), args.foveaSize},
                            nullptr});
    } else {
        if (!args.fovea.empty() || args.foveaSize != 0 || !args.name.empty())
            fail("--fovea, --fovea-size and --name go with --source");
        const std::vector<Setting> known = presets(args.dataDir);
        std::vector<std::string> wanted = args.volumes;
        if (wanted.empty())
            wanted = args.quick ? std::vector<std::string>{"ch2"}
                                : std::vector<std::string>{"ch2", "inia19"};
        for (const std::string& name : wanted) {
            const auto it = std::find_if(known.begin(), known.end(),
                                         [&](const Setting& s) { return s.name == name; });
            if (it == known.end()) fail("--volume {}: expected ch2 or inia19", name);
            if (!std::filesystem::exists(it->source))
                fail("{}: not found (install Debian's mricron-data, or give --data-dir)",
                     it->source);
            settings.push_back(*it);
        }
    }
    for (const Setting& setting : settings) runSetting(setting, args, rates, view);
    return 0;
}

} // namespace

void addBenchThesisCommand(CLI::App& bench, std::function<int()>& run) {
    auto args = std::make_shared<BenchThesisArgs>();
    CLI::App* app = bench.add_subcommand(
        "thesis", "The thesis's Tables 3 and 4 through the real server and client on emulated "
                  "links: blocks, bytes, transmit and render time, PSNR/SSIM per iteration");
    app->add_option("--volume", args->volumes, "ch2 (Table 3) or inia19 (Table 4); default both")
        ->take_all();
    app->add_option("--rates", args->rates,
                    fmt::format("Emulated link rates (default {})", kDefaultRates));
    app->add_flag("--short", args->quick,
                  fmt::format("One volume (ch2), one rate ({})", kShortRate));
    app->add_option("--source", args->source,
                    "Another volume (file or phantom spec) instead of the thesis's two");
    app->add_option("--name", args->name, "Its name, for the store and the CSV");
    app->add_option("--fovea", args->fovea, "Its fovea centre X,Y,Z");
    app->add_option("--fovea-size", args->foveaSize, "Its fovea size");
    app->add_option("--work", args->work, "Where the stores are prepared (reused when valid)")
        ->capture_default_str();
    app->add_option("--out", args->out, "Where the CSVs go")->capture_default_str();
    app->add_option("--data-dir", args->dataDir, "Where ch2.nii.gz and inia19-t1-brain.nii.gz are")
        ->capture_default_str();
    app->add_option("--view", args->view, "Yaw,pitch in degrees")->capture_default_str();
    app->add_option("--size", args->size, "Image side in pixels")->capture_default_str();
    app->add_option(
        "--tf", args->tf,
        "Transfer function preset, JSON file or mri-grey-x3 (default: mri-grey for ch2 and "
        "--source, mri-grey-x3 for inia19)");
    app->add_option("--rays", args->rays, kBenchRaysHelp);
    app->add_option("--repeats", args->repeats, "Renders per iteration; times are the fastest")
        ->capture_default_str();
    app->add_option("--cap", args->cap, "Seconds a run may take before it counts as failed")
        ->capture_default_str();
    app->add_option("--frames", args->frames, "Write each iteration's image (and the truth) here");
    run = [args] { return runBenchThesis(*args); };
    (void)app;
}

} // namespace fovea::apps
