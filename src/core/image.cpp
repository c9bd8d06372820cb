#include "image.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>

namespace fovea {

Image::Image(int width, int height)
    : width_(width), height_(height), pixels_(static_cast<size_t>(width) * height) {
    assert(width >= 0 && height >= 0);
}

void Image::clear() {
    std::fill(pixels_.begin(), pixels_.end(), Rgba{});
}

void composeOver(Image& accum, const Image& back) {
    assert(accum.width() == back.width() && accum.height() == back.height());
    auto a = accum.pixels();
    auto b = back.pixels();
    for (size_t i = 0; i < a.size(); ++i) a[i] = over(a[i], b[i]);
}

void composeUnder(Image& accum, const Image& front) {
    assert(accum.width() == front.width() && accum.height() == front.height());
    auto a = accum.pixels();
    auto f = front.pixels();
    for (size_t i = 0; i < a.size(); ++i) a[i] = over(f[i], a[i]);
}

void composeMax(Image& accum, const Image& other) {
    assert(accum.width() == other.width() && accum.height() == other.height());
    auto a = accum.pixels();
    auto o = other.pixels();
    for (size_t i = 0; i < a.size(); ++i)
        a[i] = {std::max(a[i].r, o[i].r), std::max(a[i].g, o[i].g), std::max(a[i].b, o[i].b),
                std::max(a[i].a, o[i].a)};
}

std::vector<uint8_t> toRgb8(const Image& image, Rgba background) {
    std::vector<uint8_t> out;
    out.reserve(image.pixels().size() * 3);
    auto byte = [](float v) {
        return static_cast<uint8_t>(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f));
    };
    for (const Rgba& p : image.pixels()) {
        const Rgba c = over(p, background);
        out.push_back(byte(c.r));
        out.push_back(byte(c.g));
        out.push_back(byte(c.b));
    }
    return out;
}

double maxChannelDifference(const Image& a, const Image& b) {
    if (a.width() != b.width() || a.height() != b.height())
        return std::numeric_limits<double>::infinity();
    double worst = 0;
    auto pa = a.pixels();
    auto pb = b.pixels();
    for (size_t i = 0; i < pa.size(); ++i) {
        worst = std::max(
            {worst, std::fabs(double{pa[i].r} - pb[i].r), std::fabs(double{pa[i].g} - pb[i].g),
             std::fabs(double{pa[i].b} - pb[i].b), std::fabs(double{pa[i].a} - pb[i].a)});
    }
    return worst;
}

} // namespace fovea
