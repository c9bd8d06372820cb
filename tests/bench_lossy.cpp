// Fovea's lossy store beside zfp (LLNL's compressed floating-point arrays, Debian libzfp-dev,
// linked by this benchmark alone, never by the product): bytes against rendered-image PSNR on
// Debian mricron-data's MRI head ch2.nii.gz (181x217x181 u8, 1 mm).
//
// Ours: `fovea prep --max-error E` (prepareStore with PrepOptions::maxError = E, default layout
// k = 8, m = 16: the head padded to 256³ in 4 layers, lifting, context codec) for each E, the
// whole store file counted (header, node codes and index), rebuilt at full resolution by
// reconstructLayer. zfp: a float copy of the same 181x217x181 voxels (the original extent: zfp
// needs no padding), compressed whole by zfp_compress into one stream with zfp_write_header's
// full header, the stream's bytes counted, decompressed and rounded to the stored type's
// integers, clamped to its range as our reconstruction is. Both are measured on the same voxels.
//
// Quality: each reconstruction is rendered by the ray-cast truth renderer (raycast.h, default
// options) under "mri-grey" and "mri-skin" at yaw 30 / pitch 20, 256x256, over the original's
// value range (a viewer renders a store over its header's range), and compared by PSNR with
// the same render of the original. Also the volume's PSNR (peak = the original's value range)
// and its largest voxel error.
//
// Matching: for each E and preset, zfp's fixed-accuracy tolerance is found by a bracketed search
// (powers of two, then false position on log2 of the tolerance) to give the rendered PSNR ours
// gives, to ±0.1 dB; fixed-rate likewise (bits per value, which zfp quantizes to 1/64 for 3D
// blocks of 64 values). zfp's accuracy mode
// rounds a tolerance down to a power of two (zfp_stream_set_accuracy), so a tolerance t between
// powers of two is reached by compressing s·v with tolerance 2^floor(log2 t), s = 2^floor / t
// in (1/2, 1], and dividing by s after decompression; s travels with the stream (8 bytes are
// counted for it). Lossless E = 0 is matched by zfp's reversible mode. zfp's plain power-of-two
// tolerances, rates and fixed precisions are swept as well, as curves beside ours.
//
// Time, side by side in one run (fastest of --repeats, one thread each): our preparation
// (to a file under the temp dir) and full-resolution reconstruction (Store::open +
// reconstructLayer) beside zfp_compress and zfp_decompress (in memory) at the matched
// accuracy for mri-grey.
//
// Run: meson test -C build --benchmark lossy -v   (or build/tests/bench_lossy directly)
//   --csv PATH        writes every measured point (also FOVEA_LOSSY_CSV); plot it with
//                     tools/plot_lossy.py
//   --errors 0,1,...  the stated errors E (default 0,1,2,4,8,16,32,64)
//   --repeats N       timing runs per case (default 3)
//   --threads N       rendering threads (default 2; the images do not depend on it)
// Skips (exit 0) when ch2.nii.gz is not installed (FOVEA_MRI_DIR overrides the folder). Exits 1
// when a store's reconstruction breaks its stated bound.
#include "error.h"
#include "metrics.h"
#include "prep.h"
#include "raycast.h"
#include "reconstruct.h"
#include "store.h"
#include "test_util.h"
#include "transfer_function.h"
#include "view.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>
#include <zfp.h>

namespace {

using namespace fovea;

constexpr double kYaw = 30, kPitch = 20;
constexpr int kImageSide = 256;
constexpr std::array<const char*, 2> kPresets{"mri-grey", "mri-skin"};
constexpr double kMatchDb = 0.1; // how close a matched zfp setting's rendered PSNR must come
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

struct Options {
    std::string csv;
    std::vector<int> errors{0, 1, 2, 4, 8, 16, 32, 64};
    int repeats = 3;
    int threads = 2;
};

Options parseOptions(int argc, char** argv) {
    Options o;
    if (const char* env = std::getenv("FOVEA_LOSSY_CSV")) o.csv = env;
    for (int i = 1; i < argc; ++i) {
        const std::string arg = argv[i];
        const bool hasValue = i + 1 < argc;
        if (arg == "--csv" && hasValue) {
            o.csv = argv[++i];
        } else if (arg == "--errors" && hasValue) {
            o.errors.clear();
            for (const char* p = argv[++i]; *p;) {
                char* end = nullptr;
                o.errors.push_back(static_cast<int>(std::strtol(p, &end, 10)));
                if (end == p) fail("--errors {}: expected numbers separated by commas", argv[i]);
                p = *end == ',' ? end + 1 : end;
            }
        } else if (arg == "--repeats" && hasValue) {
            o.repeats = std::max(1, std::atoi(argv[++i]));
        } else if (arg == "--threads" && hasValue) {
            o.threads = std::max(1, std::atoi(argv[++i]));
        } else {
            fail("unknown argument {} (expected --csv PATH, --errors LIST, --repeats N, "
                 "--threads N)",
                 arg);
        }
    }
    return o;
}

// ---------------------------------------------------------------------------------------------
// Quality of a reconstruction: against the original voxels and through the truth renderer.

struct Quality {
    double volumePsnr = kNaN; // dB, peak = the original's value range
    int64_t maxError = 0;     // largest |voxel - original|
    double meanError = 0;     // mean of voxel - original: a bias every ray integrates
    std::array<double, kPresets.size()> renderPsnr{};
};

class Judge {
public:
    Judge(const Volume& original, int threads) : original_(original) {
        const auto [lo, hi] = std::ranges::minmax(original.voxels);
        range_ = {static_cast<double>(lo), static_cast<double>(hi)};
        options_.threads = threads;
        options_.valueRange = range_;
        view_.yawDegrees = kYaw;
        view_.pitchDegrees = kPitch;
        view_.width = view_.height = kImageSide;
        for (size_t p = 0; p < kPresets.size(); ++p) {
            tfs_[p] = transferFunctionPreset(kPresets[p]);
            truth_[p] = raycast(original, tfs_[p], view_, options_);
        }
    }

    Quality judge(const Volume& rebuilt) const {
        if (rebuilt.info.dims != original_.info.dims)
            fail("reconstruction is {}x{}x{}, the original {}x{}x{}", rebuilt.info.dims[0],
                 rebuilt.info.dims[1], rebuilt.info.dims[2], original_.info.dims[0],
                 original_.info.dims[1], original_.info.dims[2]);
        Quality q;
        double squares = 0, sum = 0;
        for (size_t i = 0; i < original_.voxels.size(); ++i) {
            const int64_t d = int64_t{rebuilt.voxels[i]} - original_.voxels[i];
            q.maxError = std::max(q.maxError, d < 0 ? -d : d);
            squares += static_cast<double>(d * d);
            sum += static_cast<double>(d);
        }
        const double n = static_cast<double>(original_.voxels.size());
        const double mse = squares / n;
        q.meanError = sum / n;
        const double peak = range_[1] - range_[0];
        q.volumePsnr = mse == 0 ? kInf : 10 * std::log10(peak * peak / mse);
        for (size_t p = 0; p < kPresets.size(); ++p)
            q.renderPsnr[p] = psnr(truth_[p], raycast(rebuilt, tfs_[p], view_, options_));
        return q;
    }

private:
    const Volume& original_;
    std::array<double, 2> range_{};
    RaycastOptions options_;
    View view_;
    std::array<TransferFunction, kPresets.size()> tfs_;
    std::array<Image, kPresets.size()> truth_;
};

// ---------------------------------------------------------------------------------------------
// Ours: a lossy store per stated error.

struct OursPoint {
    int maxError = 0;
    uint64_t bytes = 0;
    int32_t measuredError = 0; // what preparation reported
    Quality quality;
    double compressMs = kInf, decompressMs = kInf;
};

OursPoint measureOurs(const Volume& original, int maxError, const Judge& judge, int repeats) {
    testing::TempDir dir;
    const std::string path = dir.file("ch2.fvs");
    PrepOptions options;
    options.maxError = maxError;
    OursPoint point;
    point.maxError = maxError;
    for (int r = 0; r < repeats; ++r) {
        MemorySource source(original); // the copy is outside the timed part
        const auto t0 = Clock::now();
        const PrepReport report = prepareStore(source, path, options);
        point.compressMs = std::min(point.compressMs, msSince(t0));
        point.bytes = report.storeBytes;
        point.measuredError = report.measuredError;
    }
    Volume rebuilt;
    for (int r = 0; r < repeats; ++r) {
        const auto t0 = Clock::now();
        const Store store = Store::open(path);
        rebuilt = reconstructLayer(store, store.layout().maxLayer());
        point.decompressMs = std::min(point.decompressMs, msSince(t0));
        if (store.fileSize() != point.bytes)
            fail("store of E = {}: file {} bytes, preparation said {}", maxError, store.fileSize(),
                 point.bytes);
    }
    point.quality = judge.judge(rebuilt);
    return point;
}

// ---------------------------------------------------------------------------------------------
// zfp over a float copy of the original extent.

enum class ZfpMode { Accuracy, Rate, Precision, Reversible };

const char* modeName(ZfpMode mode) {
    switch (mode) {
    case ZfpMode::Accuracy:
        return "accuracy";
    case ZfpMode::Rate:
        return "rate";
    case ZfpMode::Precision:
        return "precision";
    case ZfpMode::Reversible:
        return "reversible";
    }
    return "?";
}

struct ZfpSetting {
    ZfpMode mode = ZfpMode::Accuracy;
    double value = 0; // tolerance (voxel units), bits per value, bit planes; unused if reversible
    auto operator<=>(const ZfpSetting&) const = default;
};

struct ZfpPoint {
    ZfpSetting setting;
    uint64_t bytes = 0; // the whole stream, header included (+ 8 for a scale other than 1)
    Quality quality;
};

class Zfp {
public:
    Zfp(const Volume& original, const Judge& judge) : original_(original), judge_(judge) {
        values_.assign(original.voxels.begin(), original.voxels.end());
        scaled_.resize(values_.size());
        decoded_.resize(values_.size());
        rebuilt_.info = original.info;
        rebuilt_.voxels.resize(values_.size());
    }

    // Compresses at `setting` into stream_ (its size is returned); the scale used is kept for
    // decompress().
    size_t compress(const ZfpSetting& setting) {
        const float* input = values_.data();
        scale_ = 1;
        zfp_stream* zfp = zfp_stream_open(nullptr);
        switch (setting.mode) {
        case ZfpMode::Accuracy: {
            const double floorTolerance = std::exp2(std::floor(std::log2(setting.value)));
            scale_ = floorTolerance / setting.value; // (1/2, 1]; exactly 1 for a power of two
            if (scale_ != 1) {
                const float s = static_cast<float>(scale_);
                for (size_t i = 0; i < values_.size(); ++i) scaled_[i] = values_[i] * s;
                input = scaled_.data();
            }
            zfp_stream_set_accuracy(zfp, floorTolerance);
            break;
        }
        case ZfpMode::Rate:
            zfp_stream_set_rate(zfp, setting.value, zfp_type_float, 3, zfp_false);
            break;
        case ZfpMode::Precision:
            zfp_stream_set_precision(zfp, static_cast<unsigned>(setting.value));
            break;
        case ZfpMode::Reversible:
            zfp_stream_set_reversible(zfp);
            break;
        }
        zfp_field* field = makeField(const_cast<float*>(input));
        stream_.resize(zfp_stream_maximum_size(zfp, field));
        bitstream* bits = stream_open(stream_.data(), stream_.size());
        zfp_stream_set_bit_stream(zfp, bits);
        zfp_stream_rewind(zfp);
        const size_t header = zfp_write_header(zfp, field, ZFP_HEADER_FULL);
        const size_t size = header ? zfp_compress(zfp, field) : 0;
        zfp_field_free(field);
        zfp_stream_close(zfp);
        stream_close(bits);
        if (size == 0) fail("zfp_compress failed at {} {}", modeName(setting.mode), setting.value);
        streamBytes_ = size;
        return size;
    }

    // Decodes stream_ (parameters from its header) into rebuilt_: rounded, clamped to the stored
    // type's range as our reconstruction clamps.
    void decompress() {
        zfp_stream* zfp = zfp_stream_open(nullptr);
        bitstream* bits = stream_open(stream_.data(), streamBytes_);
        zfp_stream_set_bit_stream(zfp, bits);
        zfp_stream_rewind(zfp);
        zfp_field* field = zfp_field_alloc();
        const bool ok = zfp_read_header(zfp, field, ZFP_HEADER_FULL) != 0;
        zfp_field_set_pointer(field, decoded_.data());
        const bool decoded = ok && field->type == zfp_type_float &&
                             zfp_field_size(field, nullptr) == decoded_.size() &&
                             zfp_decompress(zfp, field) != 0;
        zfp_field_free(field);
        zfp_stream_close(zfp);
        stream_close(bits);
        if (!decoded) fail("zfp_decompress failed");
        const double lo = static_cast<double>(voxelTypeMin(original_.info.storedType));
        const double hi = static_cast<double>(voxelTypeMax(original_.info.storedType));
        const double unscale = 1 / scale_;
        for (size_t i = 0; i < decoded_.size(); ++i)
            rebuilt_.voxels[i] =
                static_cast<int32_t>(std::clamp(std::nearbyint(decoded_[i] * unscale), lo, hi));
    }

    const ZfpPoint& measure(const ZfpSetting& setting) {
        const auto it = cache_.find(setting);
        if (it != cache_.end()) return it->second;
        ZfpPoint point;
        point.setting = setting;
        point.bytes = compress(setting) + (scale_ != 1 ? 8 : 0);
        decompress();
        point.quality = judge_.judge(rebuilt_);
        return cache_.emplace(setting, point).first->second;
    }

    // Fastest compress and decompress of `setting`, in ms.
    std::array<double, 2> time(const ZfpSetting& setting, int repeats) {
        std::array<double, 2> best{kInf, kInf};
        for (int r = 0; r < repeats; ++r) {
            auto t0 = Clock::now();
            compress(setting);
            best[0] = std::min(best[0], msSince(t0));
            t0 = Clock::now();
            decompress();
            best[1] = std::min(best[1], msSince(t0));
        }
        return best;
    }

    // The setting of `mode` (accuracy or rate) whose rendered PSNR under preset p is within
    // kMatchDb of `target`. PSNR falls with the tolerance and rises with the rate: the powers of
    // two 2^gridLo .. 2^gridHi (measured once for every target, and charted) bracket the target,
    // then false position on log2 of the value (Illinois variant: the stale end's residual is
    // halved) narrows the bracket. Without an exact match (a step in the curve) the closest point
    // that reaches target - kMatchDb, or failing that the closest of all.
    const ZfpPoint& match(ZfpMode mode, size_t p, double target, int gridLo, int gridHi) {
        const double sign = mode == ZfpMode::Rate ? 1 : -1;
        const ZfpPoint* best = nullptr;
        // h rises with x = log2 of the value; it crosses zero at the target.
        auto h = [&](double x) {
            const ZfpPoint& point = measure({mode, std::exp2(x)});
            const double d = point.quality.renderPsnr[p] - target;
            const bool reaches = d >= -kMatchDb;
            if (!best) {
                best = &point;
            } else {
                const double bd = best->quality.renderPsnr[p] - target;
                const bool bestReaches = bd >= -kMatchDb;
                if (reaches != bestReaches ? reaches : std::fabs(d) < std::fabs(bd)) best = &point;
            }
            return sign * d;
        };
        auto found = [&] { return std::fabs(best->quality.renderPsnr[p] - target) <= kMatchDb; };
        // The first grid point where h turns non-negative closes the bracket.
        double a = gridLo, ha = h(a);
        if (ha >= 0 || found()) return *best;
        double b = a, hb = ha;
        for (int x = gridLo + 1; x <= gridHi; ++x) {
            b = x;
            hb = h(b);
            if (hb >= 0) break;
            a = b;
            ha = hb;
        }
        if (hb < 0 || found()) return *best; // beyond the grid: its closest end
        int stale = 0;
        for (int step = 0; step < 24; ++step) {
            double c = std::isfinite(hb) ? b - hb * (b - a) / (hb - ha) : (a + b) / 2;
            c = std::clamp(c, a + 0.02 * (b - a), b - 0.02 * (b - a));
            const double hc = h(c);
            if (found()) break;
            if (hc < 0) {
                a = c;
                ha = hc;
                if (stale == -1) hb /= 2;
                stale = -1;
            } else {
                b = c;
                hb = hc;
                if (stale == 1) ha /= 2;
                stale = 1;
            }
        }
        return *best;
    }

private:
    zfp_field* makeField(float* data) const {
        const Dims& d = original_.info.dims;
        return zfp_field_3d(data, zfp_type_float, static_cast<size_t>(d[0]),
                            static_cast<size_t>(d[1]), static_cast<size_t>(d[2]));
    }

    const Volume& original_;
    const Judge& judge_;
    std::vector<float> values_, scaled_, decoded_;
    std::vector<uint8_t> stream_;
    size_t streamBytes_ = 0;
    double scale_ = 1;
    Volume rebuilt_;
    std::map<ZfpSetting, ZfpPoint> cache_;
};

// ---------------------------------------------------------------------------------------------
// Output.

std::string db(double v) {
    if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
    char s[32];
    std::snprintf(s, sizeof s, "%.2f", v);
    return s;
}

struct Row { // one CSV line
    std::string preset, codec, mode;
    double setting = 0;
    uint64_t bytes = 0;
    Quality quality;
    size_t presetIndex = 0;
    std::optional<int> matchError; // the E whose rendered PSNR this zfp setting matches
    double compressMs = kNaN, decompressMs = kNaN;
};

void writeCsv(const std::string& path, const std::vector<Row>& rows, int64_t voxels) {
    std::ofstream out(path);
    if (!out) fail("{}: cannot write the CSV", path);
    out << "preset,codec,mode,setting,bytes,bits_per_voxel,render_psnr,volume_psnr,max_error,"
           "mean_error,match_error,compress_ms,decompress_ms\n";
    auto num = [](double v) {
        if (std::isnan(v)) return std::string();
        if (std::isinf(v)) return std::string(v > 0 ? "inf" : "-inf");
        char s[32];
        std::snprintf(s, sizeof s, "%.6g", v);
        return std::string(s);
    };
    for (const Row& r : rows)
        out << r.preset << ',' << r.codec << ',' << r.mode << ',' << num(r.setting) << ','
            << r.bytes << ',' << num(8.0 * static_cast<double>(r.bytes) / voxels) << ','
            << num(r.quality.renderPsnr[r.presetIndex]) << ',' << num(r.quality.volumePsnr) << ','
            << r.quality.maxError << ',' << num(r.quality.meanError) << ','
            << (r.matchError ? std::to_string(*r.matchError) : std::string()) << ','
            << num(r.compressMs) << ',' << num(r.decompressMs) << '\n';
    if (!out.flush()) fail("{}: write failed", path);
}

int run(const Options& options) {
    const auto path = testing::mriPath("ch2.nii.gz");
    if (!path) {
        std::printf("bench_lossy: ch2.nii.gz (mricron-data) not installed; skipped\n");
        return 0;
    }
    const auto head = testing::readMri(*path);
    if (!head) fail("{}: unreadable", *path);
    const Volume& original = *head;
    const int64_t voxels = voxelCount(original.info.dims);
    const auto [lo, hi] = std::ranges::minmax(original.voxels);
    std::printf("ch2.nii.gz %lldx%lldx%lld %s (%lld voxels, %lld raw bytes, values %d..%d); "
                "renders %dx%d yaw %.0f pitch %.0f over the original's range\n",
                static_cast<long long>(original.info.dims[0]),
                static_cast<long long>(original.info.dims[1]),
                static_cast<long long>(original.info.dims[2]),
                std::string(voxelTypeName(original.info.storedType)).c_str(),
                static_cast<long long>(voxels),
                static_cast<long long>(voxels * voxelTypeBytes(original.info.storedType)), lo, hi,
                kImageSide, kImageSide, kYaw, kPitch);
    const Judge judge(original, options.threads);
    Zfp zfp(original, judge);

    std::vector<OursPoint> ours;
    bool boundBroken = false;
    for (int e : options.errors) {
        ours.push_back(measureOurs(original, e, judge, options.repeats));
        const OursPoint& o = ours.back();
        if (o.quality.maxError > e || o.measuredError != o.quality.maxError) {
            std::printf("BOUND BROKEN: E = %d, reconstruction max error %lld, prep reported %d\n",
                        e, static_cast<long long>(o.quality.maxError), o.measuredError);
            boundBroken = true;
        }
    }

    std::vector<Row> rows;
    // zfp's own settings as curves: plain power-of-two tolerances, precisions, lossless.
    std::vector<const ZfpPoint*> sweep;
    for (int e = -1; e <= 10; ++e) sweep.push_back(&zfp.measure({ZfpMode::Accuracy, std::exp2(e)}));
    for (int e = -4; e <= 5; ++e) sweep.push_back(&zfp.measure({ZfpMode::Rate, std::exp2(e)}));
    for (int bits = 4; bits <= 16; ++bits)
        sweep.push_back(&zfp.measure({ZfpMode::Precision, 1.0 * bits}));
    const ZfpPoint& reversible = zfp.measure({ZfpMode::Reversible, 0});
    sweep.push_back(&reversible);

    // Timing at mri-grey's accuracy match, per E.
    std::map<int, std::array<double, 2>> zfpTimes;

    for (size_t p = 0; p < kPresets.size(); ++p) {
        std::printf("\n%s: bytes at equal rendered PSNR (zfp accuracy and rate matched to "
                    "within %.1f dB of ours)\n",
                    kPresets[p], kMatchDb);
        std::printf("%4s | %9s %7s %7s %4s %6s | %8s %9s %7s %7s %4s %6s %6s | %6s %9s %7s %6s\n",
                    "E", "fovea B", "img dB", "vol dB", "err", "bias", "zfp tol", "zfp B", "img dB",
                    "vol dB", "err", "bias", "ratio", "bpv", "rate B", "img dB", "ratio");
        for (const OursPoint& o : ours) {
            const double target = o.quality.renderPsnr[p];
            Row mine{kPresets[p], "fovea", "max-error", double(o.maxError), o.bytes,
                     o.quality,   p,       o.maxError,  o.compressMs,       o.decompressMs};
            rows.push_back(mine);
            const bool exact = std::isinf(target);
            // A zfp PSNR that no setting brought within kMatchDb of ours is starred.
            auto shown = [&](double v) {
                const bool close = std::fabs(v - target) <= kMatchDb || (exact && std::isinf(v));
                return db(v) + (close ? "" : "*");
            };
            const ZfpPoint& acc =
                exact ? reversible : zfp.match(ZfpMode::Accuracy, p, target, -1, 10);
            Row accRow{kPresets[p],
                       "zfp",
                       modeName(acc.setting.mode),
                       acc.setting.value,
                       acc.bytes,
                       acc.quality,
                       p,
                       o.maxError};
            if (p == 0) {
                zfpTimes[o.maxError] = zfp.time(acc.setting, options.repeats);
                accRow.compressMs = zfpTimes[o.maxError][0];
                accRow.decompressMs = zfpTimes[o.maxError][1];
            }
            rows.push_back(accRow);
            const ZfpPoint* rate = nullptr;
            if (!exact) {
                rate = &zfp.match(ZfpMode::Rate, p, target, -4, 5);
                rows.push_back({kPresets[p], "zfp", "rate", rate->setting.value, rate->bytes,
                                rate->quality, p, o.maxError});
            }
            std::printf(
                "%4d | %9llu %7s %7s %4lld %+6.3f | %8s %9llu %7s %7s %4lld %+6.3f %6.2f | %6s "
                "%9s %7s %6s\n",
                o.maxError, static_cast<unsigned long long>(o.bytes), db(target).c_str(),
                db(o.quality.volumePsnr).c_str(), static_cast<long long>(o.quality.maxError),
                o.quality.meanError, exact ? "lossless" : db(acc.setting.value).c_str(),
                static_cast<unsigned long long>(acc.bytes),
                shown(acc.quality.renderPsnr[p]).c_str(), db(acc.quality.volumePsnr).c_str(),
                static_cast<long long>(acc.quality.maxError), acc.quality.meanError,
                static_cast<double>(o.bytes) / static_cast<double>(acc.bytes),
                rate ? db(rate->setting.value).c_str() : "-",
                rate ? std::to_string(rate->bytes).c_str() : "-",
                rate ? shown(rate->quality.renderPsnr[p]).c_str() : "-",
                rate ? db(static_cast<double>(o.bytes) / static_cast<double>(rate->bytes)).c_str()
                     : "-");
        }
        for (const ZfpPoint* s : sweep)
            rows.push_back({kPresets[p], "zfp", modeName(s->setting.mode), s->setting.value,
                            s->bytes, s->quality, p, std::nullopt});
    }
    std::printf("(ratio: fovea bytes / zfp bytes at the same rendered PSNR; bpv: zfp rate in "
                "bits per value; err: largest voxel error; bias: mean voxel error; *: not within "
                "0.1 dB)\n");

    std::printf("\nzfp's own settings (the curves): bytes, volume dB, max error, rendered dB "
                "per preset\n");
    for (const ZfpPoint* s : sweep) {
        std::printf("  %-10s %7s %9llu %7s %5lld", modeName(s->setting.mode),
                    db(s->setting.value).c_str(), static_cast<unsigned long long>(s->bytes),
                    db(s->quality.volumePsnr).c_str(), static_cast<long long>(s->quality.maxError));
        for (size_t p = 0; p < kPresets.size(); ++p)
            std::printf(" %7s", db(s->quality.renderPsnr[p]).c_str());
        std::printf("\n");
    }

    std::printf("\ntime, fastest of %d, one thread (zfp at mri-grey's accuracy match; ours "
                "writes a file, zfp memory):\n",
                options.repeats);
    std::printf("%4s | %10s %10s | %10s %10s | %8s %8s\n", "E", "prep ms", "rebuild ms", "zfp c ms",
                "zfp d ms", "c ratio", "d ratio");
    for (const OursPoint& o : ours) {
        const auto& z = zfpTimes[o.maxError];
        std::printf("%4d | %10.1f %10.1f | %10.1f %10.1f | %8.2f %8.2f\n", o.maxError, o.compressMs,
                    o.decompressMs, z[0], z[1], o.compressMs / z[0], o.decompressMs / z[1]);
    }
    std::printf("(ratio: fovea / zfp)\n");

    if (!options.csv.empty()) {
        writeCsv(options.csv, rows, voxels);
        std::printf("wrote %s (%zu rows)\n", options.csv.c_str(), rows.size());
    }
    return boundBroken ? 1 : 0;
}

} // namespace

int main(int argc, char** argv) {
    std::setvbuf(stdout, nullptr, _IOLBF, 0); // lines as they come, also into a log file
    try {
        return run(parseOptions(argc, argv));
    } catch (const fovea::Error& e) {
        std::fprintf(stderr, "bench_lossy: %s\n", e.what());
        return 1;
    }
}
