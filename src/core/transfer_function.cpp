#include "transfer_function.h"

#include "error.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

namespace fovea {

std::string_view renderModeName(RenderMode mode) {
    switch (mode) {
    case RenderMode::EmissionAbsorption:
        return "ea";
    case RenderMode::Mip:
        return "mip";
    case RenderMode::Xray:
        return "xray";
    }
    return "unknown";
}

namespace {

using Units = TransferFunction::Units;
using Point = TransferFunction::Point;

struct Preset {
    std::string_view name;
    Units units;
    std::vector<Point> points;
    bool shading; // surfaces read better lit; translucent functions show no surface to light
};

// The values and their reasons are tabled in docs/transfer-functions.md; keep the two in step.
// MRI presets are normalized because MRI intensities have no absolute scale (ch2: u8, air 0,
// grey matter ~0.33, white matter ~0.44, scalp fat above 0.5); CT presets are in Hounsfield units.
const std::vector<Preset>& presets() {
    static const std::vector<Preset> all = {
        {"mri-grey",
         Units::Normalized,
         {{0.00, 0.00f, 0.00f, 0.00f, 0.000f},
          {0.06, 0.06f, 0.06f, 0.06f, 0.000f},
          {1.00, 1.00f, 1.00f, 1.00f, 0.050f}},
         false},
        {"mri-skin",
         Units::Normalized,
         {{0.00, 0.93f, 0.75f, 0.62f, 0.00f},
          {0.08, 0.93f, 0.75f, 0.62f, 0.00f},
          {0.18, 0.93f, 0.75f, 0.62f, 0.85f},
          {1.00, 0.98f, 0.86f, 0.76f, 0.90f}},
         true},
        {"mri-brain",
         Units::Normalized,
         {{0.00, 0.00f, 0.00f, 0.00f, 0.000f},
          {0.22, 0.55f, 0.30f, 0.30f, 0.000f},
          {0.32, 0.85f, 0.55f, 0.55f, 0.015f},
          {0.45, 0.95f, 0.85f, 0.80f, 0.030f},
          {1.00, 1.00f, 1.00f, 1.00f, 0.080f}},
         false},
        {"ct-bone",
         Units::Physical,
         {{-1024, 0.95f, 0.92f, 0.82f, 0.00f},
          {200, 0.95f, 0.92f, 0.82f, 0.00f},
          {400, 0.95f, 0.92f, 0.82f, 0.80f},
          {1000, 1.00f, 0.98f, 0.92f, 0.90f}},
         true},
        {"ct-soft-tissue",
         Units::Physical,
         {{-1024, 0.85f, 0.60f, 0.40f, 0.000f},
          {-200, 0.85f, 0.60f, 0.40f, 0.000f},
          {-100, 0.85f, 0.60f, 0.40f, 0.010f},
          {40, 0.80f, 0.20f, 0.15f, 0.040f},
          {100, 0.90f, 0.30f, 0.25f, 0.050f},
          {200, 0.95f, 0.92f, 0.85f, 0.005f},
          {400, 0.95f, 0.92f, 0.85f, 0.010f}},
         false},
    };
    return all;
}

std::string presetList() {
    std::string list;
    for (const Preset& p : presets()) {
        if (!list.empty()) list += ", ";
        list += p.name;
    }
    return list;
}

bool isPreset(std::string_view name) {
    return std::any_of(presets().begin(), presets().end(),
                       [&](const Preset& p) { return p.name == name; });
}

// Shared by the parser and the table so that a function built in code meets the same rules as
// one read from a file.
void validate(const TransferFunction& tf, const std::string& what) {
    if (tf.points.empty()) fail("{}: transfer function has no points", what);
    for (size_t i = 0; i < tf.points.size(); ++i) {
        const Point& p = tf.points[i];
        if (!std::isfinite(p.value)) fail("{}: point {}: value is not finite", what, i);
        if (i > 0 && !(p.value > tf.points[i - 1].value))
            fail("{}: point {}: value {} does not increase on {}", what, i, p.value,
                 tf.points[i - 1].value);
        for (float c : {p.r, p.g, p.b, p.a})
            if (!(c >= 0 && c <= 1))
                fail("{}: point {}: colour and alpha must be in [0, 1], got {}", what, i, c);
    }
}

Point interpolate(const std::vector<Point>& points, double x) {
    if (x <= points.front().value) return points.front();
    if (x >= points.back().value) return points.back();
    const auto hi = std::upper_bound(points.begin(), points.end(), x,
                                     [](double v, const Point& p) { return v < p.value; });
    const Point& p1 = *hi;
    const Point& p0 = *(hi - 1);
    const double t = (x - p0.value) / (p1.value - p0.value);
    auto mix = [t](float a, float b) {
        return static_cast<float>(static_cast<double>(a) + t * (static_cast<double>(b) - a));
    };
    return {x, mix(p0.r, p1.r), mix(p0.g, p1.g), mix(p0.b, p1.b), mix(p0.a, p1.a)};
}

} // namespace

std::vector<std::string_view> transferFunctionPresetNames() {
    std::vector<std::string_view> names;
    for (const Preset& p : presets()) names.push_back(p.name);
    return names;
}

TransferFunction transferFunctionPreset(std::string_view name) {
    for (const Preset& p : presets())
        if (p.name == name) {
            TransferFunction tf;
            tf.name = std::string(p.name);
            tf.units = p.units;
            tf.points = p.points;
            tf.shading = p.shading;
            return tf;
        }
    fail("unknown transfer function preset '{}' (presets: {})", name, presetList());
}

TransferFunction parseTransferFunctionJson(std::string_view json, const std::string& name) {
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(json.begin(), json.end());
    } catch (const nlohmann::json::exception& e) {
        fail("{}: transfer function is not JSON: {}", name, e.what());
    }
    if (!j.is_object()) fail("{}: transfer function must be a JSON object with \"points\"", name);

    TransferFunction tf;
    tf.name = name;
    for (const auto& [key, value] : j.items()) {
        if (key == "name") {
            if (!value.is_string()) fail("{}: \"name\" must be a string", name);
            tf.name = value.get<std::string>();
        } else if (key == "units") {
            const std::string units = value.is_string() ? value.get<std::string>() : value.dump();
            if (units == "normalized")
                tf.units = Units::Normalized;
            else if (units == "physical")
                tf.units = Units::Physical;
            else
                fail("{}: unknown units {} (normalized or physical)", name, units);
        } else if (key == "mode") {
            const std::string mode = value.is_string() ? value.get<std::string>() : value.dump();
            if (mode == "ea")
                tf.mode = RenderMode::EmissionAbsorption;
            else if (mode == "mip")
                tf.mode = RenderMode::Mip;
            else if (mode == "xray")
                tf.mode = RenderMode::Xray;
            else
                fail("{}: unknown mode {} (ea, mip or xray)", name, mode);
        } else if (key == "shading") {
            if (!value.is_boolean())
                fail("{}: \"shading\" must be true or false, got {}", name, value.dump());
            tf.shading = value.get<bool>();
        } else if (key != "points") {
            // A misspelt key would otherwise be silently ignored and its intent lost.
            fail("{}: unknown key \"{}\" (name, units, mode, shading, points)", name, key);
        }
    }

    const auto points = j.find("points");
    if (points == j.end()) fail("{}: transfer function has no \"points\"", name);
    if (!points->is_array()) fail("{}: \"points\" must be an array of [value, r, g, b, a]", name);
    if (points->empty()) fail("{}: \"points\" needs at least one point", name);
    for (size_t i = 0; i < points->size(); ++i) {
        const nlohmann::json& p = (*points)[i];
        if (!p.is_array() || p.size() != 5)
            fail("{}: point {} must be [value, r, g, b, a], got {}", name, i, p.dump());
        double v[5];
        for (size_t k = 0; k < 5; ++k) {
            if (!p[k].is_number()) fail("{}: point {}: {} is not a number", name, i, p[k].dump());
            v[k] = p[k].get<double>();
            if (!std::isfinite(v[k])) fail("{}: point {}: number is not finite", name, i);
        }
        for (size_t k = 1; k < 5; ++k)
            if (!(v[k] >= 0 && v[k] <= 1))
                fail("{}: point {}: colour and alpha must be in [0, 1], got {}", name, i, v[k]);
        tf.points.push_back({v[0], static_cast<float>(v[1]), static_cast<float>(v[2]),
                             static_cast<float>(v[3]), static_cast<float>(v[4])});
    }
    validate(tf, name);
    return tf;
}

TransferFunction loadTransferFunction(const std::string& presetOrPath) {
    if (isPreset(presetOrPath)) return transferFunctionPreset(presetOrPath);
    std::error_code ec;
    if (!std::filesystem::is_regular_file(presetOrPath, ec))
        fail("transfer function '{}' is neither a preset ({}) nor a readable file", presetOrPath,
             presetList());
    // Anything this large is not a transfer function; refuse before reading it all.
    constexpr uintmax_t kMaxBytes = 16u << 20;
    if (std::filesystem::file_size(presetOrPath, ec) > kMaxBytes)
        fail("{}: too large for a transfer function (over {} bytes)", presetOrPath, kMaxBytes);
    std::ifstream in(presetOrPath, std::ios::binary);
    if (!in) fail("{}: cannot open transfer function file", presetOrPath);
    std::ostringstream text;
    text << in.rdbuf();
    if (in.bad()) fail("{}: cannot read transfer function file", presetOrPath);
    return parseTransferFunctionJson(text.str(), presetOrPath);
}

ClassifyTable::ClassifyTable(const TransferFunction& tf, const VolumeInfo& info, double valueMin,
                             double valueMax, double stepMm, double referenceMm)
    : mode_(tf.mode) {
    validate(tf, tf.name.empty() ? std::string("transfer function") : tf.name);
    // A maximum does not accumulate along the ray: its opacity must not depend on the step.
    const double exponent = tf.mode == RenderMode::Mip ? 1.0 : stepMm / referenceMm;
    if (!std::isfinite(valueMin) || !std::isfinite(valueMax))
        fail("transfer function '{}': value range [{}, {}] is not finite", tf.name, valueMin,
             valueMax);
    if (!(std::isfinite(exponent) && exponent >= 0))
        fail("transfer function '{}': step {} mm over reference {} mm is not a usable exponent",
             tf.name, stepMm, referenceMm);
    if (!(valueMax > valueMin)) valueMax = valueMin + 1;
    const double range = valueMax - valueMin;
    const double scale = (kBins - 1) / range;
    binning_ = binning(valueMin, valueMax);

    table_.assign(kBins, Rgba{});
    logTransmit_.assign(kBins, 0.0);
    opaqueBefore_.assign(kBins + 1, 0);
    opaqueBin_.assign(kBins, 0);
    for (int b = 0; b < kBins; ++b) {
        const double stored = valueMin + b / scale;
        const double x = tf.units == Units::Normalized ? b / static_cast<double>(kBins - 1)
                                                       : stored * info.scale + info.offset;
        const Point p = interpolate(tf.points, x);
        const double alpha = std::clamp(static_cast<double>(p.a), 0.0, 1.0);
        double corrected = alpha >= 1 ? 1.0 : -std::expm1(exponent * std::log1p(-alpha));
        // The float entry and the double log must agree on "zero", or transparent() would skip
        // space whose closed form is not quite nothing.
        if (static_cast<float>(corrected) == 0) corrected = 0;
        const float a = static_cast<float>(corrected);
        Rgba& e = table_[static_cast<size_t>(b)];
        if (mode_ == RenderMode::Xray)
            e = {a, a, a, a};
        else
            e = {static_cast<float>(p.r * corrected), static_cast<float>(p.g * corrected),
                 static_cast<float>(p.b * corrected), a};
        logTransmit_[static_cast<size_t>(b)] =
            corrected >= 1 ? -std::numeric_limits<double>::infinity() : std::log1p(-corrected);
        opaqueBin_[static_cast<size_t>(b)] = a > 0 ? 1 : 0;
        opaqueBefore_[static_cast<size_t>(b) + 1] =
            opaqueBefore_[static_cast<size_t>(b)] + (a > 0 ? 1 : 0);
    }
}

ClassifyTable::Binning ClassifyTable::binning(double valueMin, double valueMax) {
    if (!(valueMax > valueMin)) valueMax = valueMin + 1;
    return {static_cast<float>(valueMin), static_cast<float>((kBins - 1) / (valueMax - valueMin))};
}

Rgba ClassifyTable::run(float value, int64_t n) const {
    if (table_.empty() || n <= 0) return {};
    const size_t b = static_cast<size_t>(bin(value));
    const Rgba& e = table_[b];
    // Equal samples under a maximum are one sample.
    if (n == 1 || mode_ == RenderMode::Mip) return e;
    if (e.a <= 0) return {};
    if (e.a >= 1) return e;
    const double opacity = -std::expm1(static_cast<double>(n) * logTransmit_[b]);
    // In double, so that the colour of a tiny α scales with the opacity the log form preserved
    // instead of with a float product that has already rounded.
    const double ea = e.a;
    auto channel = [&](float c) {
        return static_cast<float>(std::min(static_cast<double>(c) / ea, 1.0) * opacity);
    };
    return {channel(e.r), channel(e.g), channel(e.b), static_cast<float>(opacity)};
}

bool ClassifyTable::transparent(float lo, float hi) const {
    if (std::isnan(lo) || std::isnan(hi)) return false;
    if (opaqueBefore_.empty()) return true;
    if (lo > hi) std::swap(lo, hi);
    const size_t first = static_cast<size_t>(bin(lo));
    const size_t last = static_cast<size_t>(bin(hi));
    return opaqueBefore_[last + 1] == opaqueBefore_[first];
}

} // namespace fovea
