#pragma once

#include "image.h"
#include "volume.h"

#include <string>
#include <string_view>
#include <vector>

namespace fovea {

// How samples along a ray make a pixel.
enum class RenderMode : uint8_t {
    EmissionAbsorption = 1, // front-to-back over compositing (the thesis's equation, §3.4.1)
    Mip = 2,                // per channel maximum of the classified samples (uncorrected)
    Xray = 3,               // absorption only: the pixel is 1 - exp(-Σ σ·Δ), grey
};

std::string_view renderModeName(RenderMode mode);

// A 1D transfer function: piecewise linear RGBA over control points. Colour is straight (not
// premultiplied); alpha is the opacity of one reference length (the volume's smallest voxel
// spacing), so renderers correct it for their own step: α' = 1 - (1 - α)^(step / reference).
struct TransferFunction {
    enum class Units : uint8_t {
        Normalized = 1, // 0 .. 1 over the volume's stored value range (MRI: no absolute scale)
        Physical = 2,   // stored · scale + offset (CT: Hounsfield units)
    };
    struct Point {
        double value = 0;
        float r = 0, g = 0, b = 0, a = 0;
    };
    std::string name;
    Units units = Units::Normalized;
    std::vector<Point> points; // sorted by value; constant beyond the first and the last
    RenderMode mode = RenderMode::EmissionAbsorption;
    // Gradient shading (emission-absorption only; see kShadeAmbient): for surface-like functions.
    bool shading = false;
};

// Gradient shading, as VolPack shades: one white headlight (from the viewer), lighting both
// faces alike (|n·l|), in premultiplied form colour' = colour·(ambient + diffuse·|n·l|) +
// specular·|n·h|^shininess·alpha, with h = l for a headlight. A zero gradient leaves the colour
// as it is.
inline constexpr double kShadeAmbient = 0.2, kShadeDiffuse = 0.7, kShadeSpecular = 0.3;
inline constexpr int kShadeShininess = 20;
inline double shininess(double c) {
    double r = 1;
    for (int e = kShadeShininess; e > 0; e >>= 1, c *= c)
        if (e & 1) r *= c;
    return r;
}

// "mri-grey", "mri-skin", "mri-brain", "ct-bone", "ct-soft-tissue".
std::vector<std::string_view> transferFunctionPresetNames();
// Throws Error listing the presets when `name` is not one.
TransferFunction transferFunctionPreset(std::string_view name);
// A preset name, or a JSON file path: {"units": "normalized"|"physical", "mode": "ea"|"mip"|"xray",
// "points": [[value, r, g, b, a], ...]}. Throws Error naming the file and the problem.
TransferFunction loadTransferFunction(const std::string& presetOrPath);
TransferFunction parseTransferFunctionJson(std::string_view json, const std::string& name);

// A transfer function bound to one volume's stored value range and one step length: what the
// renderers read per sample. Entries are premultiplied and opacity-corrected for the step.
class ClassifyTable {
public:
    static constexpr int kBins = 4096;

    ClassifyTable() = default;
    // valueMin/valueMax: the stored (integer) range samples fall in; stepMm / referenceMm is the
    // opacity correction exponent.
    ClassifyTable(const TransferFunction& tf, const VolumeInfo& info, double valueMin,
                  double valueMax, double stepMm, double referenceMm);

    RenderMode mode() const { return mode_; }
    // How stored values map to bins over [valueMin, valueMax]; shared with LayeredVolume, which
    // keeps its bricks' ranges as bins so that a render need not bin them again.
    struct Binning {
        float lo = 0, scale = 1;
    };
    static Binning binning(double valueMin, double valueMax);
    static int binOf(float value, Binning b) {
        float f = (value - b.lo) * b.scale + 0.5f;
        f = f < 0 ? 0 : (f > kBins - 1 ? kBins - 1 : f);
        return static_cast<int>(f);
    }
    int bin(float value) const { return binOf(value, binning_); }
    // One sample's premultiplied colour and opacity.
    const Rgba& sample(float value) const { return table_[static_cast<size_t>(bin(value))]; }
    const Rgba& entry(int bin) const { return table_[static_cast<size_t>(bin)]; }
    // Whether a bin's opacity is above zero, from a table small enough to stay in L1.
    bool opaque(int bin) const { return opaqueBin_[static_cast<size_t>(bin)] != 0; }
    const uint8_t* opaqueBins() const { return opaqueBin_.data(); }
    // n equal samples in one step, the closed form (thesis §3.4.1): opacity 1 - (1 - α)^n and the
    // colour scaled to match, computed as -expm1(n·log1p(-α)) so that α near 0 or 1 and n up to
    // 2^20 neither underflow nor round to nothing.
    Rgba run(float value, int64_t n) const;
    // True when every value in [lo, hi] classifies to zero opacity: such space can be skipped.
    bool transparent(float lo, float hi) const;
    // The same over bins first <= last.
    bool transparentBins(int first, int last) const {
        return opaqueBefore_[static_cast<size_t>(last) + 1] ==
               opaqueBefore_[static_cast<size_t>(first)];
    }

private:
    RenderMode mode_ = RenderMode::EmissionAbsorption;
    Binning binning_;
    std::vector<Rgba> table_;           // kBins entries
    std::vector<double> logTransmit_;   // log1p(-α) per bin
    std::vector<int32_t> opaqueBefore_; // bins with α > 0 before each bin (kBins + 1)
    std::vector<uint8_t> opaqueBin_;    // per bin: α > 0
};

} // namespace fovea
