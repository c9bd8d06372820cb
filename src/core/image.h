#pragma once

#include <cstdint>
#include <span>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace fovea {

// Premultiplied RGBA: colour already multiplied by its opacity, so compositing is one
// multiply-add per channel and partial images compose associatively (front over back).
struct Rgba {
    float r = 0, g = 0, b = 0, a = 0;
    bool operator==(const Rgba&) const = default;
};

// front over back (Porter-Duff, premultiplied).
inline Rgba over(const Rgba& front, const Rgba& back) {
    const float t = 1.0f - front.a;
    return {front.r + t * back.r, front.g + t * back.g, front.b + t * back.b, front.a + t * back.a};
}

#if defined(__SSE2__)
// Pixels as four lanes (r, g, b, a), for the hot loops that compose or interpolate images: the
// same operations per channel as over() and a scalar lerp, so the same bits.
inline __m128 loadPixel(const Rgba& p) {
    return _mm_loadu_ps(&p.r);
}
inline void storePixel(Rgba& p, __m128 v) {
    _mm_storeu_ps(&p.r, v);
}
inline __m128 overLanes(__m128 front, __m128 back) {
    const __m128 t =
        _mm_sub_ps(_mm_set1_ps(1.0f), _mm_shuffle_ps(front, front, _MM_SHUFFLE(3, 3, 3, 3)));
    return _mm_add_ps(front, _mm_mul_ps(t, back));
}
// x + t · (y - x) per channel.
inline __m128 lerpLanes(__m128 x, __m128 y, __m128 t) {
    return _mm_add_ps(x, _mm_mul_ps(t, _mm_sub_ps(y, x)));
}
#endif

// [x0, x1) x [y0, y1) in pixels (users clip it to the image).
struct PixelWindow {
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
    bool empty() const { return x1 <= x0 || y1 <= y0; }
};

// An image of premultiplied RGBA floats, row by row from the top left; starts transparent.
class Image {
public:
    Image() = default;
    Image(int width, int height);

    int width() const { return width_; }
    int height() const { return height_; }
    bool empty() const { return pixels_.empty(); }
    Rgba& at(int x, int y) { return pixels_[static_cast<size_t>(y) * width_ + x]; }
    const Rgba& at(int x, int y) const { return pixels_[static_cast<size_t>(y) * width_ + x]; }
    std::span<Rgba> pixels() { return pixels_; }
    std::span<const Rgba> pixels() const { return pixels_; }
    // Back to transparent, keeping the allocation (hot paths reuse images).
    void clear();

private:
    int width_ = 0, height_ = 0;
    std::vector<Rgba> pixels_;
};

// accum = accum over back, pixel by pixel (same size).
void composeOver(Image& accum, const Image& back);
// accum = front over accum, pixel by pixel (same size).
void composeUnder(Image& accum, const Image& front);
// accum = max(accum, other) per channel: how maximum-intensity images of disjoint ray segments
// combine.
void composeMax(Image& accum, const Image& other);

// The image over an opaque background, each channel rounded to 8 bits: width·height·3 bytes.
std::vector<uint8_t> toRgb8(const Image& image, Rgba background = {0, 0, 0, 1});
// Largest |a - b| over every channel of every pixel; infinity when the sizes differ.
double maxChannelDifference(const Image& a, const Image& b);

} // namespace fovea
