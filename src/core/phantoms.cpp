#include "phantoms.h"

#include "error.h"
#include "reader_util.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <vector>

namespace fovea {

namespace {

constexpr double kPi = std::numbers::pi;

double coordinate(int64_t i, int64_t n) {
    return n == 1 ? 0.0 : -1.0 + 2.0 * static_cast<double>(i) / static_cast<double>(n - 1);
}

// Maps a value in [0, 1] onto the stored type's range.
class ValueScale {
public:
    explicit ValueScale(VoxelType type)
        : lo_(static_cast<double>(voxelTypeMin(type))),
          span_(static_cast<double>(voxelTypeMax(type)) - lo_) {}
    int32_t operator()(double unit) const {
        return static_cast<int32_t>(std::llround(lo_ + std::clamp(unit, 0.0, 1.0) * span_));
    }

private:
    double lo_, span_;
};

VolumeInfo phantomInfo(const PhantomSpec& spec, std::string description) {
    if (!isInteger(spec.type))
        fail("phantom {}: type {} is not an integer type; use u8, i16 or u16", spec.kind,
             voxelTypeName(spec.type));
    validateDims(spec.dims, voxelTypeBytes(spec.type), "phantom " + spec.kind);
    VolumeInfo info;
    info.dims = spec.dims;
    info.spacing = spec.spacing;
    info.sourceType = spec.type;
    info.storedType = spec.type;
    info.description = std::move(description);
    return info;
}

class MarschnerLobbSource final : public VolumeSource {
public:
    explicit MarschnerLobbSource(const PhantomSpec& spec)
        : info_(
              phantomInfo(spec, fmt::format("Marschner-Lobb phantom {}x{}x{} {} (alpha {}, "
                                            "f_M {})",
                                            spec.dims[0], spec.dims[1], spec.dims[2],
                                            voxelTypeName(spec.type), spec.alpha, spec.frequency))),
          alpha_(spec.alpha), frequency_(spec.frequency), scale_(spec.type) {}
    const VolumeInfo& info() const override { return info_; }

    void readBox(const Box& box, std::span<int32_t> out) override {
        checkBox(box, info_.dims, out.size(), info_.description);
        const Dims& d = info_.dims;
        const size_t plane = static_cast<size_t>(box.size[0] * box.size[1]);
        // The radial term depends on x and y only: one table for the box's plane serves all z.
        std::vector<double> radial(plane);
        size_t i = 0;
        for (int64_t y = 0; y < box.size[1]; ++y) {
            const double yc = coordinate(box.origin[1] + y, d[1]);
            for (int64_t x = 0; x < box.size[0]; ++x) {
                const double xc = coordinate(box.origin[0] + x, d[0]);
                const double r = std::sqrt(xc * xc + yc * yc);
                radial[i++] =
                    alpha_ * (1.0 + std::cos(2.0 * kPi * frequency_ * std::cos(kPi * r / 2.0)));
            }
        }
        const double norm = 1.0 / (2.0 * (1.0 + alpha_));
        for (int64_t z = 0; z < box.size[2]; ++z) {
            const double axial = 1.0 - std::sin(kPi * coordinate(box.origin[2] + z, d[2]) / 2.0);
            int32_t* row = out.data() + static_cast<size_t>(z) * plane;
            for (size_t j = 0; j < plane; ++j) row[j] = scale_((axial + radial[j]) * norm);
        }
    }

private:
    VolumeInfo info_;
    double alpha_, frequency_;
    ValueScale scale_;
};

struct Ellipsoid {
    double cx, cy, cz;         // center
    double a, b, c;            // half axes along the rotated x, y and z
    double phi;                // rotation about z, degrees
    double original, modified; // additive intensity: Kak & Slaney, Yu-Ye-Wang
};

// Kak & Slaney, Principles of Computerized Tomographic Imaging (1988), table 3.2.
constexpr std::array<Ellipsoid, 10> kSheppLogan{{
    {0.0, 0.0, 0.0, 0.69, 0.92, 0.90, 0, 2.0, 1.0},
    {0.0, 0.0, 0.0, 0.6624, 0.874, 0.88, 0, -0.98, -0.8},
    {-0.22, 0.0, -0.25, 0.41, 0.16, 0.21, 108, -0.02, -0.2},
    {0.22, 0.0, -0.25, 0.31, 0.11, 0.22, 72, -0.02, -0.2},
    {0.0, 0.35, -0.25, 0.21, 0.25, 0.50, 0, 0.02, 0.2},
    {0.0, 0.1, -0.25, 0.046, 0.046, 0.046, 0, 0.02, 0.2},
    {-0.08, -0.65, -0.25, 0.046, 0.023, 0.02, 0, 0.01, 0.1},
    {0.06, -0.65, -0.25, 0.046, 0.023, 0.02, 90, 0.01, 0.1},
    {0.06, -0.105, 0.625, 0.056, 0.04, 0.10, 90, 0.02, 0.2},
    {0.0, 0.1, 0.625, 0.056, 0.056, 0.10, 0, -0.02, -0.2},
}};

class SheppLoganSource final : public VolumeSource {
public:
    explicit SheppLoganSource(const PhantomSpec& spec)
        : info_(phantomInfo(spec, fmt::format("Shepp-Logan phantom {}x{}x{} {} ({} contrast)",
                                              spec.dims[0], spec.dims[1], spec.dims[2],
                                              voxelTypeName(spec.type),
                                              spec.modifiedContrast ? "modified" : "original"))),
          scale_(spec.type) {
        // (p - c)^T M (p - c) <= 1 with M = R diag(1/a^2, 1/b^2, 1/c^2) R^T, R about z by phi.
        for (const Ellipsoid& e : kSheppLogan) {
            const double t = e.phi * kPi / 180.0, cs = std::cos(t), sn = std::sin(t);
            const double ia = 1.0 / (e.a * e.a), ib = 1.0 / (e.b * e.b);
            Form f;
            f.cx = e.cx, f.cy = e.cy, f.cz = e.cz;
            f.xx = cs * cs * ia + sn * sn * ib;
            f.xy = cs * sn * (ia - ib);
            f.yy = sn * sn * ia + cs * cs * ib;
            f.zz = 1.0 / (e.c * e.c);
            f.value = spec.modifiedContrast ? e.modified : e.original;
            forms_.push_back(f);
        }
        // The skull's intensity is the brightest value: it maps to the type's maximum.
        peak_ = spec.modifiedContrast ? kSheppLogan[0].modified : kSheppLogan[0].original;
    }
    const VolumeInfo& info() const override { return info_; }

    // Per row (fixed y, z) each ellipsoid covers one interval of x, found from a quadratic; the
    // interval does not depend on the box, so any box reads the same values as a whole read.
    void readBox(const Box& box, std::span<int32_t> out) override {
        checkBox(box, info_.dims, out.size(), info_.description);
        const Dims& d = info_.dims;
        std::vector<double> row(static_cast<size_t>(box.size[0]));
        size_t i = 0;
        for (int64_t z = 0; z < box.size[2]; ++z) {
            const double zc = coordinate(box.origin[2] + z, d[2]);
            for (int64_t y = 0; y < box.size[1]; ++y) {
                const double yc = coordinate(box.origin[1] + y, d[1]);
                std::fill(row.begin(), row.end(), 0.0);
                for (const Form& f : forms_) {
                    const double dy = yc - f.cy, dz = zc - f.cz;
                    // xx u^2 + 2 xy dy u + (yy dy^2 + zz dz^2 - 1) <= 0, u = x - cx
                    const double b = f.xy * dy;
                    const double c = f.yy * dy * dy + f.zz * dz * dz - 1.0;
                    const double disc = b * b - f.xx * c;
                    if (disc < 0) continue;
                    const double root = std::sqrt(disc);
                    const double x0 = f.cx + (-b - root) / f.xx, x1 = f.cx + (-b + root) / f.xx;
                    int64_t first = 0, last = -1;
                    if (d[0] == 1) {
                        if (x0 <= 0.0 && 0.0 <= x1) last = 0;
                    } else {
                        const double perUnit = static_cast<double>(d[0] - 1) / 2.0;
                        first = static_cast<int64_t>(std::ceil((x0 + 1.0) * perUnit));
                        last = static_cast<int64_t>(std::floor((x1 + 1.0) * perUnit));
                    }
                    first = std::max(first, box.origin[0]);
                    last = std::min(last, box.origin[0] + box.size[0] - 1);
                    for (int64_t x = first; x <= last; ++x)
                        row[static_cast<size_t>(x - box.origin[0])] += f.value;
                }
                for (const double v : row) out[i++] = scale_(v / peak_);
            }
        }
    }

private:
    struct Form {
        double cx, cy, cz, xx, xy, yy, zz, value;
    };
    VolumeInfo info_;
    ValueScale scale_;
    std::vector<Form> forms_;
    double peak_ = 1.0;
};

std::string_view canonicalKind(std::string_view kind) {
    if (kind == "marschner-lobb" || kind == "ml") return "marschner-lobb";
    if (kind == "shepp-logan" || kind == "sl") return "shepp-logan";
    return {};
}

std::vector<std::string_view> split(std::string_view text, char sep) {
    std::vector<std::string_view> parts;
    while (true) {
        const size_t at = text.find(sep);
        parts.push_back(text.substr(0, at));
        if (at == std::string_view::npos) return parts;
        text.remove_prefix(at + 1);
    }
}

} // namespace

std::unique_ptr<VolumeSource> makePhantom(const PhantomSpec& spec) {
    const std::string_view kind = canonicalKind(spec.kind);
    if (kind == "marschner-lobb") {
        if (!std::isfinite(spec.alpha) || spec.alpha <= -1.0 || !std::isfinite(spec.frequency))
            fail("phantom marschner-lobb: alpha must be > -1 and f_M finite");
        return std::make_unique<MarschnerLobbSource>(spec);
    }
    if (kind == "shepp-logan") return std::make_unique<SheppLoganSource>(spec);
    fail("phantom '{}': unknown kind; expected marschner-lobb or shepp-logan", spec.kind);
}

bool isPhantomSpec(std::string_view text) {
    const size_t colon = text.find(':');
    return colon != std::string_view::npos && !canonicalKind(text.substr(0, colon)).empty();
}

PhantomSpec parsePhantomSpec(std::string_view text) {
    const auto bad = [&](std::string_view why) -> PhantomSpec {
        fail("phantom spec '{}': {}; expected e.g. marschner-lobb:64x64x64:u8", text, why);
    };
    const auto parts = split(text, ':');
    if (parts.size() < 2 || parts.size() > 4) return bad("expected kind:dims[:type][:params]");
    PhantomSpec spec;
    const std::string_view kind = canonicalKind(parts[0]);
    if (kind.empty()) return bad("unknown kind (marschner-lobb or shepp-logan)");
    spec.kind = std::string(kind);

    const auto dims = split(parts[1], 'x');
    if (dims.size() != 1 && dims.size() != 3) return bad("dims must be XxYxZ or N");
    for (size_t a = 0; a < 3; ++a) {
        const auto n = parseInt(dims[dims.size() == 1 ? 0 : a]);
        if (!n) return bad("dims must be integers");
        spec.dims[a] = *n;
    }
    validateDims(spec.dims, 4, fmt::format("phantom spec '{}'", text));

    if (parts.size() >= 3 && !parts[2].empty()) {
        const auto type = voxelTypeFromName(parts[2]);
        if (!type || !isInteger(*type)) return bad("type must be u8, i16, u16 or i32");
        spec.type = *type;
    }
    if (parts.size() == 4) {
        for (const auto param : split(parts[3], ',')) {
            const size_t eq = param.find('=');
            if (eq == std::string_view::npos) return bad("parameters are key=value");
            const std::string_view key = param.substr(0, eq), value = param.substr(eq + 1);
            if (key == "alpha" || key == "fm") {
                const auto v = parseDouble(value);
                if (!v || !std::isfinite(*v)) return bad("alpha and fm take numbers");
                (key == "alpha" ? spec.alpha : spec.frequency) = *v;
            } else if (key == "contrast") {
                if (value != "modified" && value != "original")
                    return bad("contrast is modified or original");
                spec.modifiedContrast = value == "modified";
            } else if (key == "spacing") {
                const auto s = split(value, 'x');
                if (s.size() != 3) return bad("spacing is SXxSYxSZ");
                for (size_t a = 0; a < 3; ++a) {
                    const auto v = parseDouble(s[a]);
                    if (!v || !(*v > 0) || !std::isfinite(*v))
                        return bad("spacing takes positive numbers");
                    spec.spacing[a] = *v;
                }
            } else {
                return bad(
                    fmt::format("unknown parameter '{}' (alpha, fm, contrast, spacing)", key));
            }
        }
    }
    return spec;
}

} // namespace fovea
