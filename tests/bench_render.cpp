// Our renderers beside VolPack (Lacroute & Levoy's shear-warp library, Debian libvolpack1-dev),
// side by side in one run, on one core, on Debian mricron-data's MRI heads:
//   ch2.nii.gz        181x217x181 u8 1 mm; VolPack gets it zero-padded to 256³ (the volume our
//                     store pads it to: Layout(dims, {}).padded(), the head centred in it) and,
//                     for reference, unpadded; images 256² and 512²;
//   ch2better.nii.gz  301x370x316 u8 0.5 mm; VolPack gets it unpadded (VolPack needs no padding;
//                     our store pads it to 512³ but renders the original extent); image 256².
// Every renderer sees the same view (yaw 30, pitch 20, zoom 1: the largest side fits the image)
// and the "mri-skin" preset: VolPack's opacity table is the preset's alpha sampled per 8-bit
// density (the stored u8 value), our renderers read the preset itself. Ours render a Volume of
// the original extent (the padding is never rendered).
//
// VolPack, set up as its examples do (vpVolumeNormals, vpSetClassifierTable, vpClassifyVolume,
// vpSetLookupShader + vpShadeTable, vpRenderClassifiedVolume), in three classified volumes:
//   shaded       voxel {normal u16 (VP_NORM_SIZE), density u8, gradient magnitude u8}, opacity
//                over density, RGB lookup shader indexed by the normal, one material of the
//                preset's colour, one headlight (vpShadeTable every frame: the light follows
//                the camera), lit as our shading lights (kShadeAmbient and on: ambient 0.2 and
//                diffuse 0.7 of the colour, specular 0.3 white, shininess 20, both sides);
//                against it our shear-warp with the preset as it is (mri-skin shades);
//   unshaded     our model exactly: voxel {density as a u16 colour index, density u8}, the shade
//                table is the preset's colour per density, no lighting; emission-absorption;
//                ours get the preset with shading off;
//   translucent  unshaded with every alpha scaled by 0.1 (ours get the same scaled preset).
// VP_MIN_VOXEL_OPACITY 0 (only fully transparent voxels are dropped, as our skipEmpty does) and
// VP_MAX_RAY_OPACITY 1 - 1/512 (our default early termination). VolPack is single-threaded.
//
// Reported per case: fastest frame (frame_ms; fastest of all iterations of all repetitions),
// the non-zero pixels of the image (a case whose image is empty fails instead of timing
// nothing), classification (vpClassifyVolume) apart from rendering, VolPack's classified-volume
// bytes (vpGeti VP_VIEW_[XYZ]_SIZE) and RSS growth around the first classification, and ours:
// LayeredVolume::fromVolume time, bytes of tile values and RSS growth. A summary after the run
// prints the ratios measured in it ("shear-warp / volpack = X") and how close the images are.
//
// Run: meson test -C build --benchmark render -v   (or build/tests/bench_render directly)
// Skips (exit 0) when ch2.nii.gz is not installed (FOVEA_MRI_DIR overrides the folder).
// FOVEA_BENCH_IMAGES=<folder> writes each case's last image there as PPM (over black).
#include "layered_volume.h"
#include "layout.h"
#include "raycast.h"
#include "shear_warp.h"
#include "test_util.h"
#include "transfer_function.h"
#include "view.h"

#include <algorithm>
#include <benchmark/benchmark.h>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <sched.h>
#include <string>
#include <unordered_set>
#include <vector>
#include <volpack.h> // C; the header itself declares extern "C" under __cplusplus

namespace {

using namespace fovea;

constexpr double kYaw = 30, kPitch = 20;
constexpr const char* kPreset = "mri-skin";
constexpr float kTranslucentScale = 0.1f;
constexpr double kMinVoxelOpacity = 0.0;           // VolPack drops voxels at or below this
constexpr double kMaxRayOpacity = 1.0 - 1.0 / 512; // = RenderOptions::terminationTransmittance
constexpr int kClassifyIterations = 3;             // fastest of these
constexpr double kFrameMinTime = 1.0;              // seconds of frames per case (fastest kept)
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// ---------------------------------------------------------------------------------------------
// Small utilities: timing, one core, memory.

using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

std::vector<int> g_cpus; // the CPUs this process may run on, from sched_getaffinity at start

// Pins the calling thread (and the threads it creates from now on) to the first n allowed CPUs.
void pinToCores(int n) {
    if (g_cpus.empty()) return;
    cpu_set_t set;
    CPU_ZERO(&set);
    for (int i = 0; i < n && i < static_cast<int>(g_cpus.size()); ++i) CPU_SET(g_cpus[i], &set);
    sched_setaffinity(0, sizeof set, &set);
}

double rssMB() {
    std::ifstream status("/proc/self/status");
    std::string line;
    while (std::getline(status, line))
        if (line.rfind("VmRSS:", 0) == 0) return std::strtod(line.c_str() + 6, nullptr) / 1024.0;
    return kNaN;
}

constexpr double kMiB = 1024.0 * 1024.0;

// Fastest times and other figures for the summary, by key ("ch2/256/shear-warp-t1").
std::map<std::string, double> g_best;
std::map<std::string, double> g_figures;
std::map<std::string, Image> g_images; // last image per case, for the agreement summary

void recordBest(const std::string& key, double ms) {
    auto [it, inserted] = g_best.try_emplace(key, ms);
    if (!inserted) it->second = std::min(it->second, ms);
}
double lookup(const std::map<std::string, double>& map, const std::string& key) {
    const auto it = map.find(key);
    return it == map.end() ? kNaN : it->second;
}

int64_t nonzeroPixels(const Image& image) {
    int64_t n = 0;
    for (const Rgba& p : image.pixels()) n += p.a * 255.0f >= 0.5f ? 1 : 0;
    return n;
}

uint8_t byte(float v) {
    return static_cast<uint8_t>(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f));
}

// Mean |a - b| over the RGBA channels of every pixel, in 8-bit steps.
double meanDifference8(const Image& a, const Image& b) {
    if (a.width() != b.width() || a.height() != b.height() || a.empty()) return kNaN;
    double sum = 0;
    for (size_t i = 0; i < a.pixels().size(); ++i) {
        const Rgba& p = a.pixels()[i];
        const Rgba& q = b.pixels()[i];
        sum += std::abs(byte(p.r) - byte(q.r)) + std::abs(byte(p.g) - byte(q.g)) +
               std::abs(byte(p.b) - byte(q.b)) + std::abs(byte(p.a) - byte(q.a));
    }
    return sum / (4.0 * static_cast<double>(a.pixels().size()));
}

void writeImage(const std::string& key, const Image& image) {
    const char* dir = std::getenv("FOVEA_BENCH_IMAGES");
    if (!dir || image.empty()) return;
    std::string name = key;
    std::replace(name.begin(), name.end(), '/', '_');
    std::ofstream out(std::string(dir) + "/" + name + ".ppm", std::ios::binary);
    out << "P6\n" << image.width() << " " << image.height() << "\n255\n";
    for (const Rgba& p : image.pixels()) { // premultiplied over black: the colour itself
        const uint8_t rgb[3] = {byte(p.r), byte(p.g), byte(p.b)};
        out.write(reinterpret_cast<const char*>(rgb), 3);
    }
}

// ---------------------------------------------------------------------------------------------
// The data sets and the transfer function as VolPack sees it.

struct Dataset {
    std::string name;
    Volume volume;        // the original extent, as the readers give it
    Dims padded{0, 0, 0}; // what our store pads it to
    double valueMin = 0, valueMax = 0;
    bool rawDensity = true;       // the 8-bit density is the stored value itself (u8 data)
    std::vector<uint8_t> density; // original extent, x fastest
    std::unique_ptr<LayeredVolume> layered;
    std::vector<int> sides; // image sizes
};

std::vector<std::unique_ptr<Dataset>> g_datasets;

// The stored value an 8-bit VolPack density stands for.
double storedValueOf(const Dataset& d, int density) {
    if (d.rawDensity) return density;
    return d.valueMin + density * (d.valueMax - d.valueMin) / 255.0;
}

TransferFunction::Point evaluate(const TransferFunction& tf, double x) {
    const auto& p = tf.points;
    if (p.empty()) return {};
    if (x <= p.front().value) return p.front();
    if (x >= p.back().value) return p.back();
    size_t i = 1;
    while (i + 1 < p.size() && p[i].value <= x) ++i;
    const auto& a = p[i - 1];
    const auto& b = p[i];
    const double span = b.value - a.value;
    const auto t = static_cast<float>(span > 0 ? (x - a.value) / span : 1.0);
    return {x, a.r + t * (b.r - a.r), a.g + t * (b.g - a.g), a.b + t * (b.b - a.b),
            a.a + t * (b.a - a.a)};
}

// The preset at an 8-bit density: normalized units span the volume's stored [min, max] (what
// raycast and LayeredVolume use), physical ones are stored · scale + offset.
TransferFunction::Point tfAtDensity(const TransferFunction& tf, const Dataset& d, int density) {
    const double stored = storedValueOf(d, density);
    double x = stored;
    if (tf.units == TransferFunction::Units::Normalized)
        x = d.valueMax > d.valueMin ? (stored - d.valueMin) / (d.valueMax - d.valueMin) : 0.0;
    else
        x = stored * d.volume.info.scale + d.volume.info.offset;
    return evaluate(tf, x);
}

TransferFunction scaledAlpha(TransferFunction tf, float scale) {
    for (auto& p : tf.points) p.a *= scale;
    tf.name += " (alpha x0.1)";
    return tf;
}

TransferFunction withShading(TransferFunction tf, bool shading) {
    tf.shading = shading;
    return tf;
}

// The preset without its lighting: our model of VolPack's unshaded case.
const TransferFunction& presetTf() {
    static const TransferFunction tf = withShading(transferFunctionPreset(kPreset), false);
    return tf;
}
// The preset as it is, lit (mri-skin shades): against VolPack's shaded case.
const TransferFunction& shadedTf() {
    static const TransferFunction tf = withShading(transferFunctionPreset(kPreset), true);
    return tf;
}
const TransferFunction& translucentTf() {
    static const TransferFunction tf = scaledAlpha(presetTf(), kTranslucentScale);
    return tf;
}

// ---------------------------------------------------------------------------------------------
// VolPack.

enum class VpMode { Shaded, Unshaded, Translucent };
const char* modeName(VpMode mode) {
    switch (mode) {
    case VpMode::Shaded:
        return "shaded";
    case VpMode::Unshaded:
        return "unshaded";
    case VpMode::Translucent:
        return "translucent";
    }
    return "?";
}

// VolPack's voxels: 4 bytes each, the shading field first (VolPack stores the shading fields in
// the classified volume; a lookup shader's colour index must be a 2-byte field).
struct ShadedVoxel {
    uint16_t normal;  // vpVolumeNormals' encoded normal, 0 .. VP_NORM_MAX
    uint8_t density;  // the 8-bit density the opacity table reads
    uint8_t gradient; // gradient magnitude, 0 .. VP_GRAD_MAX (computed; not classified)
};
struct UnshadedVoxel {
    uint16_t colour; // the density again, as the colour table's index
    uint8_t density;
    uint8_t unused;
};
static_assert(sizeof(ShadedVoxel) == 4 && sizeof(UnshadedVoxel) == 4);

struct VpVolume {
    vpContext* vpc = nullptr;
    VpMode mode = VpMode::Shaded;
    Dims dims{0, 0, 0};   // VolPack's volume
    Dims offset{0, 0, 0}; // where the original extent sits in it
    std::vector<uint8_t> voxels;
    std::vector<float> opacity; // per density; VolPack keeps the pointer
    std::vector<float> colour;  // lookup shader table; VolPack keeps the pointer
    std::vector<uint8_t> image; // RGBA, VolPack's rows bottom-up
    int side = 0;
    double normalsMs = kNaN;
    bool classified = false;
    double classifiedBytes = 0, rssGrowthMB = kNaN;
    std::string error;

    VpVolume() = default;
    VpVolume(const VpVolume&) = delete;
    VpVolume& operator=(const VpVolume&) = delete;
    ~VpVolume() {
        if (vpc) vpDestroyContext(vpc);
    }
    bool ok(vpResult result, const char* what) {
        if (result == VP_OK) return true;
        if (error.empty()) error = std::string(what) + ": " + vpGetErrorString(vpGetError(vpc));
        return false;
    }
};

std::map<std::string, std::unique_ptr<VpVolume>> g_vp;

std::string vpLabel(const Dataset& d, bool padded) {
    const Dims& dims = padded ? d.padded : d.volume.info.dims;
    return d.name + (padded ? "-pad" : "") + "/" + std::to_string(dims[0]) + "x" +
           std::to_string(dims[1]) + "x" + std::to_string(dims[2]);
}

// Orthographic view matching makeCamera: VolPack maps voxel v to object coordinates
// (v - dims/2) / maxdim, then VP_MODEL, VP_VIEW, VP_PROJECT (the default window ±0.5) and its
// viewport: image x = W (eye x + 0.5), image row = H (eye y + 0.5), eye z along the rays
// (checked against raycast: the cut face of ch2's neck, seen from below, must match). VP_MODEL
// moves the centre of the original extent, (dims - 1)/2 as our camera has it, to the origin;
// VP_VIEW's rows are our camera's right, down and forward in mm (a rotation), scaled so that
// one image width is pixelMm · W. Image row 0 is then our top row.
bool vpSetView(VpVolume& v, const Dataset& d, int side) {
    const VolumeInfo& info = d.volume.info;
    const View view{kYaw, kPitch, side, side, 1.0};
    const Camera cam = makeCamera(view, info.dims, info.spacing);
    const double maxdim = static_cast<double>(std::max({v.dims[0], v.dims[1], v.dims[2]}));
    vpMatrix4 model, eye;
    vpIdentity4(model);
    vpIdentity4(eye);
    Vec3 forwardObject{};
    for (int a = 0; a < 3; ++a) {
        const double s = info.spacing[a];
        const double right = cam.du[a] * s / cam.pixelMm; // unit vectors in mm
        const double down = cam.dv[a] * s / cam.pixelMm;
        const double forward = cam.direction[a] * s;
        const double k = maxdim * s / (cam.pixelMm * side);
        eye[0][a] = k * right;
        eye[1][a] = k * down;
        eye[2][a] = k * forward;
        model[a][3] = (static_cast<double>(v.dims[a]) / 2 - static_cast<double>(v.offset[a]) -
                       (static_cast<double>(info.dims[a]) - 1) / 2) /
                      maxdim;
        forwardObject[a] = cam.direction[a]; // the ray direction in voxel (= object) axes
    }
    v.side = side;
    v.image.assign(static_cast<size_t>(side) * side * 4, 0);
    bool good = v.ok(vpSetImage(v.vpc, v.image.data(), side, side, side * 4, VP_RGBA), "image");
    good = good && v.ok(vpCurrentMatrix(v.vpc, VP_PROJECT), "matrix") &&
           v.ok(vpIdentityMatrix(v.vpc), "matrix") &&
           v.ok(vpWindow(v.vpc, VP_PARALLEL, -0.5, 0.5, -0.5, 0.5, -0.5, 0.5), "window") &&
           v.ok(vpCurrentMatrix(v.vpc, VP_MODEL), "matrix") &&
           v.ok(vpSetMatrix(v.vpc, model), "model") &&
           v.ok(vpCurrentMatrix(v.vpc, VP_VIEW), "matrix") && v.ok(vpSetMatrix(v.vpc, eye), "view");
    if (good && v.mode == VpMode::Shaded) // a headlight: the light travels along the rays
        good = v.ok(vpSetLight(v.vpc, VP_LIGHT0, VP_DIRECTION, forwardObject[0], forwardObject[1],
                               forwardObject[2]),
                    "light");
    return good;
}

// A context with its voxels, normals, tables and shading, not yet classified.
VpVolume& vpVolume(const Dataset& d, bool padded, VpMode mode) {
    const std::string key = vpLabel(d, padded) + "/" + modeName(mode);
    auto& slot = g_vp[key];
    if (slot) return *slot;
    slot = std::make_unique<VpVolume>();
    VpVolume& v = *slot;
    v.mode = mode;
    const Dims& dims = d.volume.info.dims;
    v.dims = padded ? d.padded : dims;
    for (int a = 0; a < 3; ++a) v.offset[a] = (v.dims[a] - dims[a]) / 2;
    const int64_t n = voxelCount(v.dims);
    std::vector<uint8_t> density(static_cast<size_t>(n), 0);
    for (int64_t z = 0; z < dims[2]; ++z)
        for (int64_t y = 0; y < dims[1]; ++y) {
            const uint8_t* src = d.density.data() + (z * dims[1] + y) * dims[0];
            uint8_t* dst = density.data() +
                           ((z + v.offset[2]) * v.dims[1] + y + v.offset[1]) * v.dims[0] +
                           v.offset[0];
            std::copy(src, src + dims[0], dst);
        }

    v.vpc = vpCreateContext();
    const int xlen = static_cast<int>(v.dims[0]), ylen = static_cast<int>(v.dims[1]);
    bool good = v.ok(vpSetVolumeSize(v.vpc, xlen, ylen, static_cast<int>(v.dims[2])), "size");
    v.voxels.assign(static_cast<size_t>(n) * 4, 0);
    if (mode == VpMode::Shaded) {
        good = good && v.ok(vpSetVoxelSize(v.vpc, sizeof(ShadedVoxel), 3, 1, 1), "voxel") &&
               v.ok(vpSetVoxelField(v.vpc, 0, VP_NORM_SIZE, offsetof(ShadedVoxel, normal),
                                    VP_NORM_MAX),
                    "field") &&
               v.ok(vpSetVoxelField(v.vpc, 1, VP_SCALAR_SIZE, offsetof(ShadedVoxel, density),
                                    VP_SCALAR_MAX),
                    "field") &&
               v.ok(vpSetVoxelField(v.vpc, 2, VP_GRAD_SIZE, offsetof(ShadedVoxel, gradient),
                                    VP_GRAD_MAX),
                    "field");
    } else {
        good = good && v.ok(vpSetVoxelSize(v.vpc, sizeof(UnshadedVoxel), 2, 1, 1), "voxel") &&
               v.ok(vpSetVoxelField(v.vpc, 0, 2, offsetof(UnshadedVoxel, colour), 255), "field") &&
               v.ok(vpSetVoxelField(v.vpc, 1, 1, offsetof(UnshadedVoxel, density), 255), "field");
    }
    good = good && v.ok(vpSetRawVoxels(v.vpc, v.voxels.data(), static_cast<int>(v.voxels.size()), 4,
                                       xlen * 4, xlen * ylen * 4),
                        "voxels");
    if (good && mode == VpMode::Shaded) {
        const auto t0 = Clock::now();
        good = v.ok(vpVolumeNormals(v.vpc, density.data(), static_cast<int>(n), 1, 2, 0),
                    "vpVolumeNormals");
        v.normalsMs = msSince(t0);
    } else if (good) {
        auto* voxel = reinterpret_cast<UnshadedVoxel*>(v.voxels.data());
        for (int64_t i = 0; i < n; ++i) voxel[i] = {density[i], density[i], 0};
    }

    // Opacity over density: the preset's alpha (of one reference length: one voxel here, as
    // VolPack's opacity correction also assumes) per 8-bit density.
    const TransferFunction& tf = mode == VpMode::Translucent ? translucentTf() : presetTf();
    v.opacity.resize(256);
    int peak = 0;
    for (int i = 0; i < 256; ++i) {
        v.opacity[i] = std::clamp(tfAtDensity(tf, d, i).a, 0.0f, 1.0f);
        if (v.opacity[i] > v.opacity[peak]) peak = i;
    }
    good = good &&
           v.ok(vpSetClassifierTable(v.vpc, 0, 1, v.opacity.data(), 256 * sizeof(float)),
                "classifier") &&
           v.ok(vpSetd(v.vpc, VP_MIN_VOXEL_OPACITY, kMinVoxelOpacity), "min opacity") &&
           v.ok(vpSetd(v.vpc, VP_MAX_RAY_OPACITY, kMaxRayOpacity), "max ray opacity") &&
           v.ok(vpEnable(v.vpc, VP_DEPTH_CUE, 0), "depth cue");

    if (mode == VpMode::Shaded) {
        // One material of the preset's colour where it is most opaque; ambient, diffuse and a
        // white specular highlight; one white light along the rays (set with the view), lighting
        // both sides: vpVolumeNormals' normals point up the gradient, into the head, so a
        // one-sided headlight leaves much of the scalp dark.
        const auto c = tfAtDensity(tf, d, peak);
        v.colour.assign(static_cast<size_t>(VP_NORM_MAX + 1) * 3, 0.0f);
        good = good &&
               v.ok(vpSetLookupShader(v.vpc, 3, 1, 0, v.colour.data(),
                                      static_cast<int>(v.colour.size() * sizeof(float)), 0, nullptr,
                                      0),
                    "shader") &&
               v.ok(vpSetMaterial(v.vpc, VP_MATERIAL0, VP_AMBIENT, VP_BOTH_SIDES,
                                  kShadeAmbient * c.r, kShadeAmbient * c.g, kShadeAmbient * c.b),
                    "material") &&
               v.ok(vpSetMaterial(v.vpc, VP_MATERIAL0, VP_DIFFUSE, VP_BOTH_SIDES,
                                  kShadeDiffuse * c.r, kShadeDiffuse * c.g, kShadeDiffuse * c.b),
                    "material") &&
               v.ok(vpSetMaterial(v.vpc, VP_MATERIAL0, VP_SPECULAR, VP_BOTH_SIDES, kShadeSpecular,
                                  kShadeSpecular, kShadeSpecular),
                    "material") &&
               v.ok(vpSetMaterial(v.vpc, VP_MATERIAL0, VP_SHINYNESS, VP_BOTH_SIDES, kShadeShininess,
                                  0, 0),
                    "material") &&
               v.ok(vpSetLight(v.vpc, VP_LIGHT0, VP_COLOR, 1, 1, 1), "light") &&
               v.ok(vpEnable(v.vpc, VP_LIGHT0, 1), "light") &&
               v.ok(vpEnable(v.vpc, VP_LIGHT_BOTH_SIDES, 1), "light");
    } else {
        // No lighting: the colour table is the preset's straight colour per density (VolPack
        // shade values run 0 .. 255 and are multiplied by the voxel's opacity when compositing).
        v.colour.resize(256 * 3);
        for (int i = 0; i < 256; ++i) {
            const auto c = tfAtDensity(tf, d, i);
            v.colour[i * 3 + 0] = 255.0f * std::clamp(c.r, 0.0f, 1.0f);
            v.colour[i * 3 + 1] = 255.0f * std::clamp(c.g, 0.0f, 1.0f);
            v.colour[i * 3 + 2] = 255.0f * std::clamp(c.b, 0.0f, 1.0f);
        }
        good = good && v.ok(vpSetLookupShader(v.vpc, 3, 1, 0, v.colour.data(),
                                              static_cast<int>(v.colour.size() * sizeof(float)), 0,
                                              nullptr, 0),
                            "shader");
    }
    if (good) vpSetView(v, d, d.sides.front());
    return v;
}

// vpClassifyVolume once; returns its milliseconds (NaN on failure).
double vpClassify(VpVolume& v) {
    if (!v.error.empty()) return kNaN;
    const double rss0 = rssMB();
    const auto t0 = Clock::now();
    if (!v.ok(vpClassifyVolume(v.vpc), "vpClassifyVolume")) return kNaN;
    const double ms = msSince(t0);
    const double rss1 = rssMB();
    if (!v.classified) v.rssGrowthMB = rss1 - rss0; // later ones reuse the freed memory
    v.classified = true;
    int x = 0, y = 0, z = 0;
    vpGeti(v.vpc, VP_VIEW_X_SIZE, &x);
    vpGeti(v.vpc, VP_VIEW_Y_SIZE, &y);
    vpGeti(v.vpc, VP_VIEW_Z_SIZE, &z);
    v.classifiedBytes = static_cast<double>(x) + y + z;
    return ms;
}

VpVolume& vpClassified(const Dataset& d, bool padded, VpMode mode) {
    VpVolume& v = vpVolume(d, padded, mode);
    if (!v.classified) vpClassify(v);
    return v;
}

// VolPack's RGBA pixels as our premultiplied image.
Image vpImage(const VpVolume& v) {
    Image image(v.side, v.side);
    const uint8_t* p = v.image.data();
    for (Rgba& pixel : image.pixels()) {
        pixel = {p[0] / 255.0f, p[1] / 255.0f, p[2] / 255.0f, p[3] / 255.0f};
        p += 4;
    }
    return image;
}

void bmVpClassify(benchmark::State& state, const Dataset* d, bool padded, VpMode mode) {
    pinToCores(1);
    VpVolume& v = vpVolume(*d, padded, mode);
    double best = kNaN;
    for (auto _ : state) {
        const double ms = vpClassify(v);
        if (std::isnan(ms)) break;
        best = std::isnan(best) ? ms : std::min(best, ms);
    }
    if (!v.error.empty()) return state.SkipWithError(v.error.c_str());
    const std::string key = vpLabel(*d, padded) + "/" + modeName(mode);
    recordBest(key + "/classify", best);
    g_figures[key + "/classified MB"] = v.classifiedBytes / kMiB;
    g_figures[key + "/voxels MB"] = static_cast<double>(v.voxels.size()) / kMiB;
    g_figures[key + "/rss growth MB"] = v.rssGrowthMB;
    state.counters["classify_ms"] = best;
    state.counters["classified_MB"] = v.classifiedBytes / kMiB;
    state.counters["rss_growth_MB"] = v.rssGrowthMB;
    state.counters["voxels_MB"] = static_cast<double>(v.voxels.size()) / kMiB;
    if (mode == VpMode::Shaded) state.counters["normals_ms"] = v.normalsMs;
}

void bmVpRender(benchmark::State& state, const Dataset* d, bool padded, VpMode mode, int side) {
    pinToCores(1);
    VpVolume& v = vpClassified(*d, padded, mode);
    if (v.error.empty()) vpSetView(v, *d, side);
    auto frame = [&] {
        return (mode != VpMode::Shaded || v.ok(vpShadeTable(v.vpc), "vpShadeTable")) &&
               v.ok(vpRenderClassifiedVolume(v.vpc), "vpRenderClassifiedVolume");
    };
    if (!v.error.empty() || !frame()) return state.SkipWithError(v.error.c_str()); // warm-up
    double best = std::numeric_limits<double>::infinity();
    for (auto _ : state) {
        const auto t0 = Clock::now();
        frame();
        best = std::min(best, msSince(t0));
    }
    const Image image = vpImage(v);
    const int64_t nonzero = nonzeroPixels(image);
    if (nonzero == 0) return state.SkipWithError("VolPack rendered an empty image");
    const std::string key = d->name + "/" + std::to_string(side) + "/volpack-" +
                            (padded ? "pad-" : "") + modeName(mode);
    recordBest(key, best);
    g_images[key] = image;
    writeImage(key, image);
    int axis = -1, width = 0, height = 0;
    vpGeti(v.vpc, VP_VIEW_AXIS, &axis);
    vpGeti(v.vpc, VP_INTERMEDIATE_WIDTH, &width);
    vpGeti(v.vpc, VP_INTERMEDIATE_HEIGHT, &height);
    state.counters["frame_ms"] = best;
    state.counters["nonzero_px"] = static_cast<double>(nonzero);
    state.counters["view_axis"] = axis;
    state.counters["intermediate_px"] = static_cast<double>(width) * height;
}

// ---------------------------------------------------------------------------------------------
// Ours.

double layeredValueBytes(const LayeredVolume& volume) {
    std::unordered_set<const Tile*> seen;
    double bytes = 0;
    const Dims& grid = volume.cellGrid();
    for (int64_t z = 0; z < grid[2]; ++z)
        for (int64_t y = 0; y < grid[1]; ++y)
            for (int64_t x = 0; x < grid[0]; ++x) {
                const Tile* tile = volume.cellTile(x, y, z);
                if (tile && seen.insert(tile).second)
                    bytes += static_cast<double>(tile->values.size() * sizeof(float));
            }
    return bytes;
}

// LayeredVolume::fromVolume over the store's layout; returns its milliseconds.
double buildLayered(Dataset& d) {
    const double rss0 = rssMB();
    const auto t0 = Clock::now();
    auto layered = std::make_unique<LayeredVolume>(
        LayeredVolume::fromVolume(d.volume, Layout(d.volume.info.dims, LayoutParams{})));
    const double ms = msSince(t0);
    if (!d.layered) g_figures[d.name + "/ours rss growth MB"] = rssMB() - rss0;
    d.layered = std::move(layered);
    g_figures[d.name + "/ours values MB"] = layeredValueBytes(*d.layered) / kMiB;
    return ms;
}

const LayeredVolume& layered(Dataset& d) {
    if (!d.layered) buildLayered(d);
    return *d.layered;
}

void bmOursBuild(benchmark::State& state, Dataset* d) {
    pinToCores(1);
    double best = std::numeric_limits<double>::infinity();
    try {
        for (auto _ : state) best = std::min(best, buildLayered(*d));
    } catch (const std::exception& e) {
        return state.SkipWithError(e.what());
    }
    recordBest(d->name + "/ours-build", best);
    state.counters["build_ms"] = best;
    state.counters["values_MB"] = lookup(g_figures, d->name + "/ours values MB");
    state.counters["rss_growth_MB"] = lookup(g_figures, d->name + "/ours rss growth MB");
    if (d->layered &&
        (d->layered->valueMin() != d->valueMin || d->layered->valueMax() != d->valueMax))
        std::printf("note: %s: LayeredVolume range [%g, %g], VolPack's table assumed [%g, %g]\n",
                    d->name.c_str(), d->layered->valueMin(), d->layered->valueMax(), d->valueMin,
                    d->valueMax);
}

enum class Ours { ShearWarp, Raycast };

enum class Look { Unshaded, Translucent, Shaded };

void bmOurs(benchmark::State& state, Dataset* d, Ours renderer, int threads, Look look, int side) {
    pinToCores(threads);
    const TransferFunction& tf = look == Look::Translucent ? translucentTf()
                                 : look == Look::Shaded    ? shadedTf()
                                                           : presetTf();
    const View view{kYaw, kPitch, side, side, 1.0};
    Image image;
    auto frame = [&] {
        if (renderer == Ours::ShearWarp) {
            RenderOptions options;
            options.threads = threads;
            image = renderShearWarp(layered(*d), tf, view, options);
        } else {
            RaycastOptions options;
            options.threads = threads;
            image = raycast(d->volume, tf, view, options);
        }
    };
    double best = std::numeric_limits<double>::infinity();
    try {
        frame(); // warm-up (and the LayeredVolume, if the build benchmark was filtered out)
        if (image.empty()) return state.SkipWithError("the renderer returned an empty image");
        for (auto _ : state) {
            const auto t0 = Clock::now();
            frame();
            best = std::min(best, msSince(t0));
        }
    } catch (const std::exception& e) {
        return state.SkipWithError(e.what());
    }
    const int64_t nonzero = nonzeroPixels(image);
    if (nonzero == 0) return state.SkipWithError("the renderer's image has no opaque pixel");
    const std::string key = d->name + "/" + std::to_string(side) + "/" +
                            (renderer == Ours::ShearWarp ? "shear-warp" : "raycast") +
                            (look == Look::Translucent ? "-translucent"
                             : look == Look::Shaded    ? "-shaded"
                                                       : "") +
                            "-t" + std::to_string(threads);
    recordBest(key, best);
    g_images[key] = image;
    writeImage(key, image);
    state.counters["frame_ms"] = best;
    state.counters["nonzero_px"] = static_cast<double>(nonzero);
}

// ---------------------------------------------------------------------------------------------
// Registration and the summary.

std::unique_ptr<Dataset> loadDataset(const std::string& file, const std::string& name,
                                     std::vector<int> sides) {
    const auto path = testing::mriPath(file);
    auto volume = path ? testing::readMri(*path) : std::nullopt;
    if (!volume) return nullptr;
    auto d = std::make_unique<Dataset>();
    d->name = name;
    d->volume = std::move(*volume);
    d->sides = std::move(sides);
    d->padded = Layout(d->volume.info.dims, LayoutParams{}).padded();
    const auto [lo, hi] = std::minmax_element(d->volume.voxels.begin(), d->volume.voxels.end());
    d->valueMin = *lo;
    d->valueMax = *hi;
    d->rawDensity = d->valueMin >= 0 && d->valueMax <= 255;
    d->density.resize(d->volume.voxels.size());
    for (size_t i = 0; i < d->density.size(); ++i) {
        const double v = d->volume.voxels[i];
        d->density[i] = static_cast<uint8_t>(
            d->rawDensity ? v
                          : std::lround((v - d->valueMin) * 255.0 / (d->valueMax - d->valueMin)));
    }
    return d;
}

void registerDataset(Dataset* d, bool volpackPadded) {
    const auto ms = benchmark::kMillisecond;
    std::vector<bool> paddings{false};
    if (volpackPadded && d->padded != d->volume.info.dims) paddings.insert(paddings.begin(), true);
    for (const bool padded : paddings)
        for (const VpMode mode : {VpMode::Shaded, VpMode::Unshaded, VpMode::Translucent})
            benchmark::RegisterBenchmark(
                ("volpack/" + vpLabel(*d, padded) + "/classify/" + modeName(mode)).c_str(),
                bmVpClassify, d, padded, mode)
                ->Iterations(kClassifyIterations)
                ->Unit(ms)
                ->UseRealTime();
    benchmark::RegisterBenchmark(("ours/" + d->name + "/LayeredVolume::fromVolume").c_str(),
                                 bmOursBuild, d)
        ->Iterations(2)
        ->Unit(ms)
        ->UseRealTime();
    for (const int side : d->sides) {
        const std::string size = std::to_string(side) + "x" + std::to_string(side);
        for (const bool padded : paddings)
            for (const VpMode mode : {VpMode::Shaded, VpMode::Unshaded, VpMode::Translucent})
                benchmark::RegisterBenchmark(
                    ("volpack/" + vpLabel(*d, padded) + "/" + size + "/" + modeName(mode)).c_str(),
                    bmVpRender, d, padded, mode, side)
                    ->MinTime(kFrameMinTime)
                    ->Unit(ms)
                    ->UseRealTime();
        for (const int threads : {1, 2})
            benchmark::RegisterBenchmark(
                ("ours/" + d->name + "/" + size + "/shear-warp/threads:" + std::to_string(threads))
                    .c_str(),
                bmOurs, d, Ours::ShearWarp, threads, Look::Unshaded, side)
                ->MinTime(kFrameMinTime)
                ->Unit(ms)
                ->UseRealTime()
                ->MeasureProcessCPUTime();
        for (const int threads : {1, 2})
            benchmark::RegisterBenchmark(("ours/" + d->name + "/" + size +
                                          "/shear-warp/shaded/threads:" + std::to_string(threads))
                                             .c_str(),
                                         bmOurs, d, Ours::ShearWarp, threads, Look::Shaded, side)
                ->MinTime(kFrameMinTime)
                ->Unit(ms)
                ->UseRealTime()
                ->MeasureProcessCPUTime();
        benchmark::RegisterBenchmark(
            ("ours/" + d->name + "/" + size + "/shear-warp/translucent/threads:1").c_str(), bmOurs,
            d, Ours::ShearWarp, 1, Look::Translucent, side)
            ->MinTime(kFrameMinTime)
            ->Unit(ms)
            ->UseRealTime();
        benchmark::RegisterBenchmark(
            ("ours/" + d->name + "/" + size + "/raycast/threads:1").c_str(), bmOurs, d,
            Ours::Raycast, 1, Look::Unshaded, side)
            ->MinTime(0.5)
            ->Unit(ms)
            ->UseRealTime();
    }
}

std::string format(double v, const char* unit = " ms") {
    if (std::isnan(v) || std::isinf(v)) return "n/a";
    char buffer[64];
    std::snprintf(buffer, sizeof buffer, "%.2f%s", v, unit);
    return buffer;
}
std::string ratio(double a, double b) {
    if (std::isnan(a) || std::isnan(b) || std::isinf(a) || std::isinf(b) || b <= 0) return "n/a";
    char buffer[64];
    std::snprintf(buffer, sizeof buffer, "%.3f", a / b);
    return buffer;
}

void printSummary(const Dataset& d, bool volpackPadded) {
    const Dims& dims = d.volume.info.dims;
    const bool padded = volpackPadded && d.padded != dims;
    const std::string vpMain = padded ? "volpack-pad-" : "volpack-";
    std::printf("\n%s %lldx%lldx%lld (store pads to %lldx%lldx%lld; VolPack volume %s), %s, "
                "yaw %g pitch %g, fastest frame, one core unless threads:2\n",
                d.name.c_str(), static_cast<long long>(dims[0]), static_cast<long long>(dims[1]),
                static_cast<long long>(dims[2]), static_cast<long long>(d.padded[0]),
                static_cast<long long>(d.padded[1]), static_cast<long long>(d.padded[2]),
                padded ? "padded, head centred" : "unpadded", kPreset, kYaw, kPitch);
    for (const bool p : std::vector<bool>{true, false}) {
        if (p && !padded) continue;
        for (const VpMode mode : {VpMode::Shaded, VpMode::Unshaded, VpMode::Translucent}) {
            const std::string key = vpLabel(d, p) + "/" + modeName(mode);
            std::printf("  volpack %-20s classify %s, classified volume %s (RSS growth %s; raw "
                        "voxels %s)\n",
                        (std::string(p ? "padded " : "unpadded ") + modeName(mode)).c_str(),
                        format(lookup(g_best, key + "/classify")).c_str(),
                        format(lookup(g_figures, key + "/classified MB"), " MiB").c_str(),
                        format(lookup(g_figures, key + "/rss growth MB"), " MiB").c_str(),
                        format(lookup(g_figures, key + "/voxels MB"), " MiB").c_str());
        }
    }
    std::printf("  ours LayeredVolume::fromVolume       %s, tile values %s, RSS growth %s\n",
                format(lookup(g_best, d.name + "/ours-build")).c_str(),
                format(lookup(g_figures, d.name + "/ours values MB"), " MiB").c_str(),
                format(lookup(g_figures, d.name + "/ours rss growth MB"), " MiB").c_str());
    for (const int side : d.sides) {
        const std::string base = d.name + "/" + std::to_string(side) + "/";
        auto best = [&](const std::string& what) { return lookup(g_best, base + what); };
        const double vpUnshaded = best(vpMain + "unshaded");
        const double vpShaded = best(vpMain + "shaded");
        const double vpTranslucent = best(vpMain + "translucent");
        const double sw1 = best("shear-warp-t1"), sw2 = best("shear-warp-t2");
        const double swTranslucent = best("shear-warp-translucent-t1");
        const double swShaded1 = best("shear-warp-shaded-t1"),
                     swShaded2 = best("shear-warp-shaded-t2");
        const double rc = best("raycast-t1");
        std::printf("  %dx%d:\n", side, side);
        for (const bool p : std::vector<bool>{true, false}) {
            if (p && !padded) continue;
            const std::string prefix = p ? "volpack-pad-" : "volpack-";
            std::printf("    volpack %-9s shaded %s, unshaded %s, translucent %s\n",
                        p ? "padded" : "unpadded", format(best(prefix + "shaded")).c_str(),
                        format(best(prefix + "unshaded")).c_str(),
                        format(best(prefix + "translucent")).c_str());
        }
        std::printf("    ours shear-warp threads:1 %s, threads:2 %s, translucent %s; raycast %s\n",
                    format(sw1).c_str(), format(sw2).c_str(), format(swTranslucent).c_str(),
                    format(rc).c_str());
        std::printf("    shear-warp / volpack = %s  (threads:1 vs VolPack unshaded, %s volume)\n",
                    ratio(sw1, vpUnshaded).c_str(), padded ? "padded" : "unpadded");
        if (padded)
            std::printf(
                "    shear-warp / volpack = %s  (threads:1 vs VolPack unshaded, unpadded)\n",
                ratio(sw1, best("volpack-unshaded")).c_str());
        std::printf("    ours shaded shear-warp threads:1 %s, threads:2 %s\n",
                    format(swShaded1).c_str(), format(swShaded2).c_str());
        std::printf("    shear-warp / volpack = %s  (shaded, threads:1 vs VolPack shaded)\n",
                    ratio(swShaded1, vpShaded).c_str());
        std::printf(
            "    shear-warp / volpack = %s  (shaded, threads:2 vs VolPack shaded, one core)\n",
            ratio(swShaded2, vpShaded).c_str());
        std::printf("    shear-warp / volpack = %s  (threads:2 vs VolPack unshaded, one core)\n",
                    ratio(sw2, vpUnshaded).c_str());
        std::printf("    shear-warp / volpack = %s  (translucent, both unshaded)\n",
                    ratio(swTranslucent, vpTranslucent).c_str());
        std::printf("    raycast / volpack    = %s  (raycast threads:1 vs VolPack unshaded)\n",
                    ratio(rc, vpUnshaded).c_str());
        // How alike the images are (unshaded VolPack is our model; raycast is the ground truth).
        const auto image = [&](const std::string& what) -> const Image* {
            const auto it = g_images.find(base + what);
            return it == g_images.end() ? nullptr : &it->second;
        };
        const Image* truth = image("raycast-t1");
        for (const std::string& what : {vpMain + "unshaded", std::string("shear-warp-t1")}) {
            const Image* other = image(what);
            if (!other) continue;
            std::printf("    image %-22s %lld non-zero px", what.c_str(),
                        static_cast<long long>(nonzeroPixels(*other)));
            if (truth)
                std::printf(", raycast %lld; mean |difference| to raycast %.2f / 255",
                            static_cast<long long>(nonzeroPixels(*truth)),
                            meanDifference8(*other, *truth));
            std::printf("\n");
        }
        // Lit images differ in their lighting models' details (VolPack's normals are 13-bit
        // and from the whole volume's gradient); this says how far apart they are.
        const Image* vpLit = image(vpMain + "shaded");
        const Image* swLit = image("shear-warp-shaded-t1");
        if (vpLit && swLit)
            std::printf("    image shaded: mean |shear-warp - volpack| %.2f / 255\n",
                        meanDifference8(*swLit, *vpLit));
    }
}

} // namespace

int main(int argc, char** argv) {
    cpu_set_t allowed;
    CPU_ZERO(&allowed);
    if (sched_getaffinity(0, sizeof allowed, &allowed) == 0)
        for (int cpu = 0; cpu < CPU_SETSIZE; ++cpu)
            if (CPU_ISSET(cpu, &allowed)) g_cpus.push_back(cpu);

    benchmark::Initialize(&argc, argv);
    auto ch2 = loadDataset("ch2.nii.gz", "ch2", {256, 512});
    if (!ch2) {
        std::printf("bench_render: ch2.nii.gz (Debian mricron-data) not found: skipped\n");
        return 0;
    }
    try {
        (void)presetTf();
    } catch (const std::exception& e) {
        std::printf("bench_render: transfer function preset %s: %s\n", kPreset, e.what());
        return 1;
    }
    registerDataset(ch2.get(), true);
    g_datasets.push_back(std::move(ch2));
    if (auto better = loadDataset("ch2better.nii.gz", "ch2better", {256})) {
        registerDataset(better.get(), false);
        g_datasets.push_back(std::move(better));
    } else {
        std::printf("bench_render: ch2better.nii.gz not found: its cases are skipped\n");
    }

    benchmark::RunSpecifiedBenchmarks();
    benchmark::Shutdown();
    printSummary(*g_datasets[0], true);
    if (g_datasets.size() > 1) printSummary(*g_datasets[1], false);
    g_vp.clear();
    return 0;
}
