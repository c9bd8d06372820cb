#include "metrics.h"

#include "error.h"
#include "parallel.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <thread>
#include <vector>
#include <xxhash.h>

namespace fovea {

namespace {

void requireSameSize(const Image& a, const Image& b, const char* metric) {
    if (a.width() != b.width() || a.height() != b.height())
        fail("{}: the images differ in size ({}x{} and {}x{})", metric, a.width(), a.height(),
             b.width(), b.height());
}

PixelWindow clippedWindow(const Image& a, const Image& b, const std::optional<PixelWindow>& window,
                          const char* metric) {
    requireSameSize(a, b, metric);
    PixelWindow w = window.value_or(PixelWindow{0, 0, a.width(), a.height()});
    w.x0 = std::max(w.x0, 0);
    w.y0 = std::max(w.y0, 0);
    w.x1 = std::min(w.x1, a.width());
    w.y1 = std::min(w.y1, a.height());
    if (w.x0 >= w.x1 || w.y0 >= w.y1)
        fail("{}: the window is empty within the {}x{} image", metric, a.width(), a.height());
    return w;
}

// Every measure compares what shows over opaque black (toRgb8's default background), and over
// black a premultiplied colour shows as its own r, g, b.
double squaredRgbError(const Rgba& a, const Rgba& b) {
    const double dr = double{a.r} - b.r, dg = double{a.g} - b.g, db = double{a.b} - b.b;
    return dr * dr + dg * dg + db * db;
}

double luminance(const Rgba& p) {
    return 0.299 * p.r + 0.587 * p.g + 0.114 * p.b;
}

constexpr int kRadius = 5;
constexpr int kTaps = 2 * kRadius + 1;
constexpr double kSigma = 1.5;
constexpr double kC1 = 0.01 * 0.01, kC2 = 0.03 * 0.03;
// Columns per step. GCC at -O2 vectorises only loops whose trip count it knows, and unrolls
// none unless told, so the inner loops run over fixed blocks of a row padded to whole blocks, all
// 11 taps always apply (zeros stand for what lies outside the image), the tap loops are unrolled
// and the taps paired (the Gaussian is symmetric). That makes about 25 ms for a megapixel on one
// core with SSE2. Float would be twice as fast but lose four digits: the variances are
// differences of squares, and C2 is only 9e-4.
constexpr size_t kBlock = 16;

// Unnormalised: every neighbourhood is divided by the sum of the taps that fall in the image.
std::array<double, kTaps> gaussianTaps() {
    std::array<double, kTaps> taps{};
    for (int k = -kRadius; k <= kRadius; ++k)
        taps[static_cast<size_t>(k + kRadius)] = std::exp(-k * k / (2 * kSigma * kSigma));
    return taps;
}

// The local statistics SSIM needs: the means of a, b, a² + b² (only the sum of the variances
// enters the formula) and ab.
enum Stat { A, B, Squares, Product, kStats };

// The sum of the SSIM index over rows [yBegin, yEnd) of the window.
double ssimSum(const Image& a, const Image& b, const PixelWindow& w, int yBegin, int yEnd) {
    const int width = a.width(), height = a.height();
    const size_t nx = static_cast<size_t>(w.x1 - w.x0);
    const size_t span = (nx + kBlock - 1) / kBlock * kBlock; // output columns, whole blocks
    const auto taps = gaussianTaps();

    // 1 / the sum of the taps that land inside the image, per output column.
    std::vector<double> columnNorm(span, 1.0);
    for (size_t i = 0; i < nx; ++i) {
        double sum = 0;
        for (int k = -kRadius; k <= kRadius; ++k) {
            const int x = w.x0 + static_cast<int>(i) + k;
            if (x >= 0 && x < width) sum += taps[static_cast<size_t>(k + kRadius)];
        }
        columnNorm[i] = 1 / sum;
    }

    // Statistics of one image row around the window, from image column lineStart on. Zeros
    // outside the image make the plain 11-tap sum equal the clipped one.
    const size_t lineLength = span + 2 * kRadius;
    const int lineStart = w.x0 - kRadius;
    const int xBegin = std::max(lineStart, 0);
    const int xEnd = std::min(lineStart + static_cast<int>(lineLength), width);
    std::array<std::vector<double>, kStats> line;
    for (auto& l : line) l.assign(lineLength, 0.0);
    // The horizontal pass of the last 11 rows: all that the vertical pass needs at once.
    std::vector<double> ring(static_cast<size_t>(kTaps) * kStats * span);
    const std::vector<double> zeros(span);
    const auto ringRow = [&](int row, int stat) {
        return ring.data() + (static_cast<size_t>(row % kTaps) * kStats + stat) * span;
    };
    const auto horizontal = [&](int y) {
        for (int x = xBegin; x < xEnd; ++x) {
            const size_t j = static_cast<size_t>(x - lineStart);
            const double la = luminance(a.at(x, y)), lb = luminance(b.at(x, y));
            line[A][j] = la;
            line[B][j] = lb;
            line[Squares][j] = la * la + lb * lb;
            line[Product][j] = la * lb;
        }
        for (int s = 0; s < kStats; ++s) {
            const double* in = line[static_cast<size_t>(s)].data();
            double* out = ringRow(y, s);
            for (size_t i = 0; i < span; i += kBlock) {
                std::array<double, kBlock> sum{};
                for (size_t j = 0; j < kBlock; ++j) sum[j] = taps[kRadius] * in[i + j + kRadius];
#pragma GCC unroll 5
                for (size_t k = 0; k < kRadius; ++k)
                    for (size_t j = 0; j < kBlock; ++j)
                        sum[j] += taps[k] * (in[i + j + k] + in[i + j + kTaps - 1 - k]);
                for (size_t j = 0; j < kBlock; ++j) out[i + j] = sum[j] * columnNorm[i + j];
            }
        }
    };

    double total = 0;
    int next = std::max(yBegin - kRadius, 0); // the first row the horizontal pass has not done
    for (int y = yBegin; y < yEnd; ++y) {
        for (; next <= std::min(y + kRadius, height - 1); ++next) horizontal(next);
        // Rows outside the image read zeros, like the columns of the horizontal pass.
        std::array<std::array<const double*, kTaps>, kStats> rows{};
        double norm = 0;
        for (int k = -kRadius; k <= kRadius; ++k) {
            const int row = y + k;
            const bool inside = row >= 0 && row < height;
            if (inside) norm += taps[static_cast<size_t>(k + kRadius)];
            for (int s = 0; s < kStats; ++s)
                rows[static_cast<size_t>(s)][static_cast<size_t>(k + kRadius)] =
                    inside ? ringRow(row, s) : zeros.data();
        }
        const double inv = 1 / norm;
        for (size_t i = 0; i < span; i += kBlock) {
            std::array<std::array<double, kBlock>, kStats> mean{};
            for (size_t s = 0; s < kStats; ++s) {
                // A local accumulator stays in registers; one indexed by s would not.
                std::array<double, kBlock> sum{};
                for (size_t j = 0; j < kBlock; ++j)
                    sum[j] = taps[kRadius] * rows[s][kRadius][i + j];
#pragma GCC unroll 5
                for (size_t k = 0; k < kRadius; ++k)
                    for (size_t j = 0; j < kBlock; ++j)
                        sum[j] += taps[k] * (rows[s][k][i + j] + rows[s][kTaps - 1 - k][i + j]);
                mean[s] = sum;
            }
            std::array<double, kBlock> index{};
            for (size_t j = 0; j < kBlock; ++j) {
                const double ma = mean[A][j] * inv, mb = mean[B][j] * inv;
                const double variances = mean[Squares][j] * inv - ma * ma - mb * mb;
                const double covariance = mean[Product][j] * inv - ma * mb;
                index[j] = ((2 * ma * mb + kC1) * (2 * covariance + kC2)) /
                           ((ma * ma + mb * mb + kC1) * (variances + kC2));
            }
            for (size_t j = 0; j < std::min(kBlock, nx - i); ++j) total += index[j];
        }
    }
    return total;
}

} // namespace

double psnr(const Image& a, const Image& b, std::optional<PixelWindow> window) {
    const PixelWindow w = clippedWindow(a, b, window, "psnr");
    double sum = 0;
    for (int y = w.y0; y < w.y1; ++y)
        for (int x = w.x0; x < w.x1; ++x) sum += squaredRgbError(a.at(x, y), b.at(x, y));
    if (sum == 0) return std::numeric_limits<double>::infinity();
    const double count = 3.0 * (w.x1 - w.x0) * (w.y1 - w.y0);
    return 10 * std::log10(1 / (sum / count));
}

double ssim(const Image& a, const Image& b, std::optional<PixelWindow> window) {
    const PixelWindow w = clippedWindow(a, b, window, "ssim");
    // Bands of a fixed height, summed in order, so that the result does not depend on the
    // number of threads. Each band redoes 10 rows of the horizontal pass.
    constexpr int kBandRows = 128;
    const int bands = (w.y1 - w.y0 + kBandRows - 1) / kBandRows;
    std::vector<double> sums(static_cast<size_t>(bands));
    const auto band = [&](int64_t i) {
        const int y = w.y0 + static_cast<int>(i) * kBandRows;
        sums[static_cast<size_t>(i)] = ssimSum(a, b, w, y, std::min(y + kBandRows, w.y1));
    };
    parallelFor(bands, static_cast<int>(std::thread::hardware_concurrency()), band);
    double total = 0;
    for (double sum : sums) total += sum;
    return total / (static_cast<double>(w.x1 - w.x0) * (w.y1 - w.y0));
}

double fovealWeightedError(const Image& a, const Image& b, const FovealWeighting& weighting) {
    requireSameSize(a, b, "fovealWeightedError");
    if (a.empty()) fail("fovealWeightedError: the images are empty");
    if (!(weighting.radius > 0) || !std::isfinite(weighting.radius))
        fail("fovealWeightedError: the radius must be positive and finite, not {}",
             weighting.radius);
    double weighted = 0, weights = 0;
    for (int y = 0; y < a.height(); ++y)
        for (int x = 0; x < a.width(); ++x) {
            const double dx = x + 0.5 - weighting.cx, dy = y + 0.5 - weighting.cy;
            const double d = std::sqrt(dx * dx + dy * dy);
            const double weight = 1 / (1 + d / weighting.radius);
            weighted += weight * squaredRgbError(a.at(x, y), b.at(x, y));
            weights += weight;
        }
    return std::sqrt(weighted / weights / 3);
}

uint64_t imageChecksum(const Image& image) {
    const std::vector<uint8_t> rgb = toRgb8(image);
    return XXH3_64bits(rgb.data(), rgb.size());
}

} // namespace fovea
