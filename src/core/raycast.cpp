#include "raycast.h"

#include "error.h"
#include "parallel.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

namespace fovea {

namespace {

constexpr int kBrickShift = 3; // bricks of 8^3 voxels
constexpr int64_t kBrick = int64_t{1} << kBrickShift;

// Samples a hair outside the box are rounding, not misses: an axis-aligned ray through a face
// must not lose its samples to a direction component of 1e-17.
constexpr double kDomainSlack = 1e-9;

// Per brick: whether every value a trilinear sample inside it can take classifies to nothing.
// A sample whose floor lies in the brick reads voxels up to floor + 1, hence the border voxel on
// the + side.
std::vector<uint8_t> transparentBricks(const Volume& volume, const ClassifyTable& table,
                                       const std::array<int64_t, 3>& bricks, int threads) {
    const Dims& dims = volume.info.dims;
    std::vector<uint8_t> out(static_cast<size_t>(bricks[0] * bricks[1] * bricks[2]), 0);
    parallelFor(bricks[2], threads, [&](int64_t bz) {
        const int64_t z0 = bz * kBrick, z1 = std::min(z0 + kBrick, dims[2] - 1);
        for (int64_t by = 0; by < bricks[1]; ++by) {
            const int64_t y0 = by * kBrick, y1 = std::min(y0 + kBrick, dims[1] - 1);
            for (int64_t bx = 0; bx < bricks[0]; ++bx) {
                const int64_t x0 = bx * kBrick, x1 = std::min(x0 + kBrick, dims[0] - 1);
                int32_t lo = std::numeric_limits<int32_t>::max();
                int32_t hi = std::numeric_limits<int32_t>::min();
                for (int64_t z = z0; z <= z1; ++z)
                    for (int64_t y = y0; y <= y1; ++y) {
                        const int32_t* row = volume.voxels.data() + volume.index(0, y, z);
                        for (int64_t x = x0; x <= x1; ++x) {
                            lo = std::min(lo, row[x]);
                            hi = std::max(hi, row[x]);
                        }
                    }
                // Float interpolation of values beyond 2^24 may round a hair past the corners'
                // range; widening only makes skipping more cautious.
                float flo = static_cast<float>(lo), fhi = static_cast<float>(hi);
                flo -= std::fabs(flo) * 1e-6f;
                fhi += std::fabs(fhi) * 1e-6f;
                out[static_cast<size_t>((bz * bricks[1] + by) * bricks[0] + bx)] =
                    table.transparent(flo, fhi) ? 1 : 0;
            }
        }
    });
    return out;
}

struct Tracer {
    const int32_t* voxels = nullptr;
    std::array<double, 3> hi{};      // dims - 1: the sampled domain is [0, hi]
    std::array<int64_t, 3> last{};   // largest lower corner of a trilinear cell
    std::array<int64_t, 3> stride{}; // voxel index step per axis; 0 on an axis of one voxel
    std::array<double, 3> step{};    // voxel coordinates per sample
    const ClassifyTable* table = nullptr;
    RenderMode mode = RenderMode::EmissionAbsorption;
    float termination = 0;
    // Empty-space skipping, when bricksTransparent is set.
    const uint8_t* bricksTransparent = nullptr;
    std::array<int64_t, 3> bricks{};
    // Gradient shading (TransferFunction::shading): the unit vector towards the viewer in mm
    // and the spacing, to take the gradient in mm.
    bool shade = false;
    std::array<double, 3> light{};
    std::array<double, 3> spacing{1, 1, 1};

    // The trilinear field of the voxels extended by zeros beyond the domain (a cut through the
    // volume is a face, lit as one), at any point.
    float fieldZero(double x, double y, double z) const {
        const double p[3] = {x, y, z};
        int64_t i[3];
        float f[3];
        for (int a = 0; a < 3; ++a) {
            i[a] = static_cast<int64_t>(std::floor(p[a]));
            f[a] = static_cast<float>(p[a] - static_cast<double>(i[a]));
        }
        auto at = [&](int64_t dx, int64_t dy, int64_t dz) {
            const int64_t q[3] = {i[0] + dx, i[1] + dy, i[2] + dz};
            for (int a = 0; a < 3; ++a)
                if (q[a] < 0 || static_cast<double>(q[a]) > hi[a]) return 0.0f;
            return static_cast<float>(
                voxels[q[0] * stride[0] + q[1] * stride[1] + q[2] * stride[2]]);
        };
        auto lerp = [](float a, float b, float t) { return a + t * (b - a); };
        const float c00 = lerp(at(0, 0, 0), at(1, 0, 0), f[0]);
        const float c10 = lerp(at(0, 1, 0), at(1, 1, 0), f[0]);
        const float c01 = lerp(at(0, 0, 1), at(1, 0, 1), f[0]);
        const float c11 = lerp(at(0, 1, 1), at(1, 1, 1), f[0]);
        return lerp(lerp(c00, c10, f[1]), lerp(c01, c11, f[1]), f[2]);
    }

    // The sample lit as kShadeAmbient describes, with the normal from central differences of
    // that field one voxel either side, in mm.
    Rgba lit(const Rgba& s, double x, double y, double z) const {
        double g[3], len = 0;
        for (int a = 0; a < 3; ++a) {
            double lo[3] = {x, y, z}, up[3] = {x, y, z};
            lo[a] -= 1;
            up[a] += 1;
            g[a] = static_cast<double>(fieldZero(up[0], up[1], up[2]) -
                                       fieldZero(lo[0], lo[1], lo[2])) /
                   (2 * spacing[a]);
            len += g[a] * g[a];
        }
        if (!(len > 0)) return s;
        const double c =
            std::fabs(g[0] * light[0] + g[1] * light[1] + g[2] * light[2]) / std::sqrt(len);
        const float d = static_cast<float>(kShadeAmbient + kShadeDiffuse * c);
        const float sp = static_cast<float>(kShadeSpecular * shininess(c)) * s.a;
        return {std::min(s.r * d + sp, s.a), std::min(s.g * d + sp, s.a),
                std::min(s.b * d + sp, s.a), s.a};
    }

    // The range of k for which p0 + k·step lies in the domain; empty when first > last.
    std::pair<int64_t, int64_t> clip(const Vec3& p0) const {
        double t0 = -std::numeric_limits<double>::infinity();
        double t1 = std::numeric_limits<double>::infinity();
        for (int a = 0; a < 3; ++a) {
            const double lo = -kDomainSlack - p0[a], up = hi[a] + kDomainSlack - p0[a];
            if (step[a] == 0) {
                if (lo > 0 || up < 0) return {1, 0};
                continue;
            }
            double u0 = lo / step[a], u1 = up / step[a];
            if (u0 > u1) std::swap(u0, u1);
            t0 = std::max(t0, u0);
            t1 = std::min(t1, u1);
        }
        if (!(t0 <= t1)) return {1, 0};
        return {static_cast<int64_t>(std::ceil(t0)), static_cast<int64_t>(std::floor(t1))};
    }

    // The first k after `k` that may lie outside brick (b[0], b[1], b[2]). It is the analytic
    // exit less one, so that rounding in the division can only make the jump short, never long:
    // a sample in the next brick is never skipped, which keeps skipping exact.
    int64_t brickExit(const Vec3& p0, int64_t k, const std::array<int64_t, 3>& b,
                      int64_t kEnd) const {
        double exit = static_cast<double>(kEnd);
        for (int a = 0; a < 3; ++a) {
            if (step[a] > 0) {
                exit = std::min(
                    exit, std::ceil((static_cast<double>((b[a] + 1) * kBrick) - p0[a]) / step[a]));
            } else if (step[a] < 0) {
                exit = std::min(
                    exit, std::floor((static_cast<double>(b[a] * kBrick) - p0[a]) / step[a]) + 1);
            }
        }
        return std::max(k + 1, static_cast<int64_t>(exit) - 1);
    }

    Rgba trace(const Vec3& p0) const {
        if (mode == RenderMode::Mip)
            return bricksTransparent ? march<true, true>(p0) : march<true, false>(p0);
        return bricksTransparent ? march<false, true>(p0) : march<false, false>(p0);
    }

    // One loop per mode and skipping choice, so that the per-sample path carries no test of
    // either; the axes are spelt out so that everything stays in registers.
    template <bool kMip, bool kSkip> Rgba march(const Vec3& p0) const {
        const auto [kFirst, kLast] = clip(p0);
        const double px = p0[0], py = p0[1], pz = p0[2];
        const double ux = step[0], uy = step[1], uz = step[2];
        const double hx = hi[0], hy = hi[1], hz = hi[2];
        const int64_t lx = last[0], ly = last[1], lz = last[2];
        const int64_t sx = stride[0], sy = stride[1], sz = stride[2];
        const float stop = termination;
        // a + f·(b - a) rather than (1 - f)·a + f·b: with rounding it never leaves [a, b], so a
        // sample never classifies outside its brick's range.
        auto lerp = [](float a, float b, float f) { return a + f * (b - a); };
        auto load = [](const int32_t* v, int64_t i) { return static_cast<float>(v[i]); };
        Rgba acc;
        for (int64_t k = kFirst; k <= kLast;) {
            // Positions come from k alone, never from a running sum, so a skipped stretch leaves
            // the samples after it unchanged.
            const double kd = static_cast<double>(k);
            const double x = std::clamp(px + kd * ux, 0.0, hx);
            const double y = std::clamp(py + kd * uy, 0.0, hy);
            const double z = std::clamp(pz + kd * uz, 0.0, hz);
            const int64_t ix = std::min(static_cast<int64_t>(x), lx);
            const int64_t iy = std::min(static_cast<int64_t>(y), ly);
            const int64_t iz = std::min(static_cast<int64_t>(z), lz);
            if constexpr (kSkip) {
                const std::array<int64_t, 3> b{ix >> kBrickShift, iy >> kBrickShift,
                                               iz >> kBrickShift};
                if (bricksTransparent[(b[2] * bricks[1] + b[1]) * bricks[0] + b[0]]) {
                    k = brickExit(p0, k, b, kLast + 1);
                    continue;
                }
            }
            const float fx = static_cast<float>(x - static_cast<double>(ix));
            const float fy = static_cast<float>(y - static_cast<double>(iy));
            const float fz = static_cast<float>(z - static_cast<double>(iz));
            const int32_t* v = voxels + ix * sx + iy * sy + iz * sz;
            const float c00 = lerp(load(v, 0), load(v, sx), fx);
            const float c10 = lerp(load(v, sy), load(v, sy + sx), fx);
            const float c01 = lerp(load(v, sz), load(v, sz + sx), fx);
            const float c11 = lerp(load(v, sz + sy), load(v, sz + sy + sx), fx);
            const float value = lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz);
            const Rgba& entry = table->sample(value);
            const Rgba s = shade && entry.a > 0 ? lit(entry, x, y, z) : entry;
            if constexpr (kMip) {
                acc = {std::max(acc.r, s.r), std::max(acc.g, s.g), std::max(acc.b, s.b),
                       std::max(acc.a, s.a)};
            } else {
                acc = over(acc, s);
                if (stop > 0 && 1.0f - acc.a < stop) break;
            }
            ++k;
        }
        return acc;
    }
};

} // namespace

Image raycast(const Volume& volume, const TransferFunction& tf, const View& view,
              const RaycastOptions& options) {
    const Dims& dims = volume.info.dims;
    if (dims[0] < 1 || dims[1] < 1 || dims[2] < 1)
        fail("raycast: volume dimensions {}x{}x{} must all be at least 1", dims[0], dims[1],
             dims[2]);
    if (volume.voxels.empty() || static_cast<int64_t>(volume.voxels.size()) != voxelCount(dims))
        fail("raycast: volume holds {} voxels, its dimensions {}x{}x{} need {}",
             volume.voxels.size(), dims[0], dims[1], dims[2], voxelCount(dims));
    // Below a thousandth of a voxel a ray would take millions of samples for no visible gain.
    if (!(std::isfinite(options.stepVoxels) && options.stepVoxels >= 1e-3 &&
          options.stepVoxels <= 1e3))
        fail("raycast: step {} voxels must be in 0.001 .. 1000", options.stepVoxels);
    if (!(options.terminationTransmittance >= 0 && options.terminationTransmittance <= 1))
        fail("raycast: termination transmittance {} must be in 0 .. 1",
             options.terminationTransmittance);
    const Camera cam = makeCamera(view, dims, volume.info.spacing);

    std::array<double, 2> range;
    if (options.valueRange) {
        range = *options.valueRange;
        if (!(std::isfinite(range[0]) && std::isfinite(range[1]) && range[0] <= range[1]))
            fail("raycast: value range {} .. {} must be finite and ordered", range[0], range[1]);
    } else {
        const auto [minIt, maxIt] = std::minmax_element(volume.voxels.begin(), volume.voxels.end());
        range = {static_cast<double>(*minIt), static_cast<double>(*maxIt)};
    }
    const double stepMm = options.stepVoxels * cam.referenceMm;
    const ClassifyTable table(tf, volume.info, range[0], range[1], stepMm, cam.referenceMm);

    Tracer tracer;
    tracer.voxels = volume.voxels.data();
    tracer.table = &table;
    tracer.mode = table.mode();
    tracer.termination = static_cast<float>(options.terminationTransmittance);
    if (tf.shading && table.mode() == RenderMode::EmissionAbsorption) {
        tracer.shade = true;
        double len = 0;
        for (int a = 0; a < 3; ++a) {
            tracer.spacing[a] = volume.info.spacing[a];
            tracer.light[a] = cam.direction[a] * volume.info.spacing[a];
            len += tracer.light[a] * tracer.light[a];
        }
        for (double& c : tracer.light) c /= std::sqrt(len);
    }
    const std::array<int64_t, 3> strides{1, dims[0], dims[0] * dims[1]};
    for (int a = 0; a < 3; ++a) {
        tracer.hi[a] = static_cast<double>(dims[a] - 1);
        tracer.last[a] = std::max<int64_t>(dims[a] - 2, 0);
        tracer.stride[a] = dims[a] > 1 ? strides[static_cast<size_t>(a)] : 0;
        tracer.step[a] = stepMm * cam.direction[a];
    }
    std::vector<uint8_t> bricks;
    if (options.skipEmpty) {
        for (int a = 0; a < 3; ++a) tracer.bricks[a] = (dims[a] + kBrick - 1) / kBrick;
        bricks = transparentBricks(volume, table, tracer.bricks, options.threads);
        tracer.bricksTransparent = bricks.data();
    }

    Image image(cam.width, cam.height);
    parallelFor(cam.height, options.threads, [&](int64_t py) {
        const double y = static_cast<double>(py) + 0.5;
        for (int px = 0; px < cam.width; ++px) {
            const double x = px + 0.5;
            Vec3 p0;
            for (int a = 0; a < 3; ++a) p0[a] = cam.origin[a] + x * cam.du[a] + y * cam.dv[a];
            image.at(px, static_cast<int>(py)) = tracer.trace(p0);
        }
    });
    return image;
}

} // namespace fovea
