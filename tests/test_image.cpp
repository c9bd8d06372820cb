#include "image.h"

#include <cmath>
#include <gtest/gtest.h>
#include <limits>
#include <random>

using namespace fovea;

namespace {

// Premultiplied, so every colour channel is at most the opacity.
Rgba randomColour(std::mt19937& rng) {
    std::uniform_real_distribution<float> unit(0.0f, 1.0f);
    const float a = unit(rng);
    return {unit(rng) * a, unit(rng) * a, unit(rng) * a, a};
}

Image randomImage(int width, int height, std::mt19937& rng) {
    Image image(width, height);
    for (Rgba& p : image.pixels()) p = randomColour(rng);
    return image;
}

void expectNear(const Rgba& a, const Rgba& b, float tolerance) {
    EXPECT_NEAR(a.r, b.r, tolerance);
    EXPECT_NEAR(a.g, b.g, tolerance);
    EXPECT_NEAR(a.b, b.b, tolerance);
    EXPECT_NEAR(a.a, b.a, tolerance);
}

} // namespace

TEST(Image, startsTransparentWithTheGivenSize) {
    const Image image(5, 3);
    EXPECT_EQ(image.width(), 5);
    EXPECT_EQ(image.height(), 3);
    EXPECT_EQ(image.pixels().size(), 15u);
    for (const Rgba& p : image.pixels()) EXPECT_EQ(p, Rgba{});
    EXPECT_TRUE(Image().empty());
}

TEST(Image, overIsAssociativeOnPremultipliedColours) {
    // Partial images of a ray split into segments are combined in any grouping.
    std::mt19937 rng(1);
    for (int i = 0; i < 10000; ++i) {
        const Rgba a = randomColour(rng), b = randomColour(rng), c = randomColour(rng);
        expectNear(over(over(a, b), c), over(a, over(b, c)), 1e-6f);
    }
}

TEST(Image, overAnOpaqueFrontHidesTheBackAndATransparentFrontShowsIt) {
    const Rgba back{0.2f, 0.1f, 0.05f, 0.5f};
    EXPECT_EQ(over(Rgba{0.3f, 0.4f, 0.5f, 1}, back), (Rgba{0.3f, 0.4f, 0.5f, 1}));
    EXPECT_EQ(over(Rgba{}, back), back);
}

TEST(Image, composeOverUnderAndMaxAgreeWithPerPixelOperations) {
    std::mt19937 rng(2);
    const Image first = randomImage(7, 5, rng), second = randomImage(7, 5, rng);
    Image overed = first, undered = first, maxed = first;
    composeOver(overed, second);
    composeUnder(undered, second);
    composeMax(maxed, second);
    for (int y = 0; y < 5; ++y)
        for (int x = 0; x < 7; ++x) {
            const Rgba& f = first.at(x, y);
            const Rgba& s = second.at(x, y);
            EXPECT_EQ(overed.at(x, y), over(f, s));
            EXPECT_EQ(undered.at(x, y), over(s, f));
            EXPECT_EQ(maxed.at(x, y), (Rgba{std::max(f.r, s.r), std::max(f.g, s.g),
                                            std::max(f.b, s.b), std::max(f.a, s.a)}));
        }
}

TEST(Image, toRgb8RoundsClampsAndCompositesOverTheBackground) {
    Image image(4, 1);
    image.at(0, 0) = {0.4f / 255, 1.6f / 255, 254.4f / 255, 1}; // rounds to nearest
    image.at(1, 0) = {-0.5f, 1.5f, 0.25f, 1};                   // clamps
    image.at(2, 0) = {0, 0, 0, 0};                              // shows the background
    image.at(3, 0) = {0.25f, 0, 0, 0.5f};                       // half over the background
    const Rgba background{0.2f, 0.4f, 1.0f, 1};
    const std::vector<uint8_t> rgb = toRgb8(image, background);
    ASSERT_EQ(rgb.size(), 12u);
    EXPECT_EQ(rgb[0], 0);
    EXPECT_EQ(rgb[1], 2);
    EXPECT_EQ(rgb[2], 254);
    EXPECT_EQ(rgb[3], 0);
    EXPECT_EQ(rgb[4], 255);
    EXPECT_EQ(rgb[5], 64); // 0.25 * 255 = 63.75
    EXPECT_EQ(rgb[6], 51); // 0.2 * 255
    EXPECT_EQ(rgb[7], 102);
    EXPECT_EQ(rgb[8], 255);
    EXPECT_EQ(rgb[9], 89); // (0.25 + 0.5 * 0.2) * 255 = 89.25
    EXPECT_EQ(rgb[10], 51);
    EXPECT_EQ(rgb[11], 128); // 0.5 * 255 = 127.5 exactly, half rounds up
}

TEST(Image, toRgb8DefaultsToOpaqueBlack) {
    Image image(1, 1);
    image.at(0, 0) = {0.5f, 0.25f, 0, 0.5f};
    EXPECT_EQ(toRgb8(image), (std::vector<uint8_t>{128, 64, 0}));
}

TEST(Image, maxChannelDifferenceFindsTheLargestChannelAnywhere) {
    Image a(3, 2), b(3, 2);
    EXPECT_EQ(maxChannelDifference(a, b), 0);
    b.at(1, 0).g = 0.25f;
    b.at(2, 1).a = -0.5f;
    EXPECT_DOUBLE_EQ(maxChannelDifference(a, b), 0.5);
    EXPECT_DOUBLE_EQ(maxChannelDifference(b, a), 0.5);
}

TEST(Image, maxChannelDifferenceOfDifferentSizesIsInfinite) {
    EXPECT_EQ(maxChannelDifference(Image(3, 2), Image(2, 3)),
              std::numeric_limits<double>::infinity());
}

TEST(Image, clearMakesEveryPixelTransparentAndKeepsTheSize) {
    std::mt19937 rng(3);
    Image image = randomImage(6, 4, rng);
    const Rgba* storage = image.pixels().data();
    image.clear();
    EXPECT_EQ(image.width(), 6);
    EXPECT_EQ(image.height(), 4);
    EXPECT_EQ(image.pixels().data(), storage);
    for (const Rgba& p : image.pixels()) EXPECT_EQ(p, Rgba{});
}
