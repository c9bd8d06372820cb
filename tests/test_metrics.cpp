#include "error.h"
#include "metrics.h"
#include "png_io.h"
#include "test_util.h"

#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <gtest/gtest.h>
#include <limits>
#include <png.h>
#include <random>
#include <zlib.h>

using namespace fovea;
using fovea::testing::errorOf;
using fovea::testing::readFile;
using fovea::testing::TempDir;
using fovea::testing::writeFile;

namespace {

Image filled(int width, int height, Rgba colour) {
    Image image(width, height);
    for (Rgba& p : image.pixels()) p = colour;
    return image;
}

Image grey(int width, int height, float value) {
    return filled(width, height, {value, value, value, 1});
}

// Smooth structure, so that SSIM has something to lose.
Image smoothImage(int width, int height) {
    Image image(width, height);
    for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x) {
            const float v = 0.5f + 0.3f * std::sin(x * 0.3f) * std::cos(y * 0.2f);
            image.at(x, y) = {v, 0.8f * v, 0.5f + 0.1f * std::sin(x * 0.1f + y * 0.1f), 1};
        }
    return image;
}

// The same noise pattern at any amplitude, so that only the amplitude varies.
Image plusNoise(const Image& image, float amplitude) {
    std::mt19937 rng(7);
    std::normal_distribution<float> noise(0.0f, 1.0f);
    Image out = image;
    for (Rgba& p : out.pixels()) {
        p.r += amplitude * noise(rng);
        p.g += amplitude * noise(rng);
        p.b += amplitude * noise(rng);
    }
    return out;
}

Rgb8Image randomRgb8(int width, int height, uint32_t seed) {
    std::mt19937 rng(seed);
    Rgb8Image image{width, height, std::vector<uint8_t>(static_cast<size_t>(width) * height * 3)};
    for (uint8_t& v : image.rgb) v = static_cast<uint8_t>(rng());
    return image;
}

// A PNG in a form writePng never produces, written with libpng directly.
struct RawPng {
    int width = 0, height = 0, bitDepth = 8, colourType = PNG_COLOR_TYPE_RGB;
    bool interlaced = false;
    std::vector<uint8_t> rows; // as stored: packed below 8 bits, big-endian at 16
    std::vector<png_color> palette;
    std::vector<png_byte> transparency;
};

struct RawWriter {
    std::FILE* file = nullptr;
    png_structp png = nullptr;
    png_infop info = nullptr;
};

// Only plain data in this frame, since libpng's default error handler longjmps into it.
bool writeRawRows(RawWriter* w, const RawPng* raw, png_bytepp rows) {
    if (setjmp(png_jmpbuf(w->png))) return false;
    png_init_io(w->png, w->file);
    png_set_IHDR(w->png, w->info, static_cast<png_uint_32>(raw->width),
                 static_cast<png_uint_32>(raw->height), raw->bitDepth, raw->colourType,
                 raw->interlaced ? PNG_INTERLACE_ADAM7 : PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    if (!raw->palette.empty())
        png_set_PLTE(w->png, w->info, raw->palette.data(), static_cast<int>(raw->palette.size()));
    if (!raw->transparency.empty())
        png_set_tRNS(w->png, w->info, raw->transparency.data(),
                     static_cast<int>(raw->transparency.size()), nullptr);
    png_write_info(w->png, w->info);
    png_write_image(w->png, rows);
    png_write_end(w->png, nullptr);
    return true;
}

void writeRawPng(const std::string& path, const RawPng& raw) {
    const size_t stride = raw.rows.size() / static_cast<size_t>(raw.height);
    std::vector<png_bytep> rows;
    for (int y = 0; y < raw.height; ++y)
        rows.push_back(const_cast<png_bytep>(raw.rows.data() + static_cast<size_t>(y) * stride));
    RawWriter w;
    w.file = std::fopen(path.c_str(), "wb");
    ASSERT_NE(w.file, nullptr);
    w.png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
    ASSERT_NE(w.png, nullptr);
    w.info = png_create_info_struct(w.png);
    const bool ok = writeRawRows(&w, &raw, rows.data());
    png_destroy_write_struct(&w.png, &w.info);
    std::fclose(w.file);
    ASSERT_TRUE(ok);
}

void appendChunk(std::string& png, const char* type, const std::string& data) {
    const auto be32 = [&](uint32_t v) {
        for (int shift = 24; shift >= 0; shift -= 8) png.push_back(static_cast<char>(v >> shift));
    };
    be32(static_cast<uint32_t>(data.size()));
    const std::string body = std::string(type, 4) + data;
    png += body;
    be32(static_cast<uint32_t>(
        crc32(0, reinterpret_cast<const Bytef*>(body.data()), static_cast<uInt>(body.size()))));
}

} // namespace

TEST(Metrics, psnrOfIdenticalImagesIsInfinite) {
    const Image image = smoothImage(9, 7);
    EXPECT_EQ(psnr(image, image), std::numeric_limits<double>::infinity());
}

TEST(Metrics, psnrOfAKnownMeanSquaredErrorIsTenLog10OfItsInverse) {
    const Image a = grey(8, 4, 0.5f);
    Image b = a;
    for (Rgba& p : b.pixels()) p.r += 0.125f; // one channel in three: MSE = 0.125^2 / 3
    EXPECT_NEAR(psnr(a, b), 10 * std::log10(3 / (0.125 * 0.125)), 1e-9);
}

TEST(Metrics, psnrComparesColoursOverBlackSoInvisibleAlphaDoesNotCount) {
    // Transparent and opaque black look the same over black; half-transparent grey does not.
    EXPECT_EQ(psnr(filled(3, 3, {0, 0, 0, 0}), filled(3, 3, {0, 0, 0, 1})),
              std::numeric_limits<double>::infinity());
    EXPECT_NEAR(psnr(filled(3, 3, {0.5f, 0.5f, 0.5f, 0.5f}), filled(3, 3, {0, 0, 0, 1})),
                10 * std::log10(4.0), 1e-9);
}

TEST(Metrics, psnrIgnoresDifferencesOutsideTheWindow) {
    const Image a = grey(4, 4, 0);
    Image b = a;
    b.at(3, 2) = {1, 1, 1, 1};
    EXPECT_NEAR(psnr(a, b), 10 * std::log10(16.0), 1e-9); // MSE 1/16
    EXPECT_EQ(psnr(a, b, PixelWindow{0, 0, 3, 4}), std::numeric_limits<double>::infinity());
    EXPECT_EQ(psnr(a, b, PixelWindow{0, 0, 4, 2}), std::numeric_limits<double>::infinity());
    EXPECT_NEAR(psnr(a, b, PixelWindow{3, 2, 4, 3}), 0, 1e-12); // MSE 1
    EXPECT_NEAR(psnr(a, b, PixelWindow{2, 2, 4, 4}), 10 * std::log10(4.0), 1e-9);
}

TEST(Metrics, psnrClipsTheWindowToTheImage) {
    const Image a = grey(5, 3, 0.2f);
    const Image b = plusNoise(a, 0.05f);
    EXPECT_DOUBLE_EQ(psnr(a, b, PixelWindow{-10, -10, 100, 100}), psnr(a, b));
    EXPECT_DOUBLE_EQ(psnr(a, b, PixelWindow{3, -4, 9, 2}), psnr(a, b, PixelWindow{3, 0, 5, 2}));
}

TEST(Metrics, psnrThrowsWhenTheSizesDiffer) {
    const std::string message = errorOf([] { psnr(Image(4, 3), Image(3, 4)); });
    EXPECT_NE(message.find("4x3"), std::string::npos) << message;
    EXPECT_NE(message.find("3x4"), std::string::npos) << message;
}

TEST(Metrics, psnrThrowsWhenTheWindowIsEmptyAfterClipping) {
    const Image a(4, 4);
    EXPECT_THROW(psnr(a, a, PixelWindow{2, 1, 2, 3}), Error);
    EXPECT_THROW(psnr(a, a, PixelWindow{3, 3, 1, 1}), Error);
    EXPECT_THROW(psnr(a, a, PixelWindow{4, 0, 8, 4}), Error);
    EXPECT_THROW(psnr(a, a, PixelWindow{-5, -5, 0, 4}), Error);
    EXPECT_THROW(psnr(Image(), Image()), Error);
}

TEST(Metrics, ssimOfIdenticalImagesIsOne) {
    const Image image = plusNoise(smoothImage(40, 30), 0.1f);
    EXPECT_NEAR(ssim(image, image), 1, 1e-12);
    EXPECT_NEAR(ssim(image, image, PixelWindow{3, 4, 20, 10}), 1, 1e-12);
    EXPECT_NEAR(ssim(grey(1, 1, 0.3f), grey(1, 1, 0.3f)), 1, 1e-12);
}

TEST(Metrics, ssimOfFlatImagesIsTheLuminanceTermEverywhereIncludingTheBorder) {
    // Zero variance leaves (2 mu_a mu_b + C1) / (mu_a^2 + mu_b^2 + C1); were the clipped
    // neighbourhoods at the border not renormalised, their means would be too dark.
    const double a = 0.5, b = double{0.6f}, c1 = 0.01 * 0.01;
    const double expected = (2 * a * b + c1) / (a * a + b * b + c1);
    EXPECT_NEAR(ssim(grey(20, 13, 0.5f), grey(20, 13, 0.6f)), expected, 1e-9);
    EXPECT_NEAR(ssim(grey(20, 13, 0.5f), grey(20, 13, 0.6f), PixelWindow{0, 0, 1, 1}), expected,
                1e-9);
}

TEST(Metrics, ssimFallsAsNoiseGrows) {
    const Image clean = smoothImage(64, 48);
    double previous = 1;
    for (float amplitude : {0.003f, 0.01f, 0.03f, 0.1f, 0.3f}) {
        const double s = ssim(clean, plusNoise(clean, amplitude));
        EXPECT_LT(s, previous) << amplitude;
        previous = s;
    }
    EXPECT_LT(previous, 0.5);
}

TEST(Metrics, ssimIsSymmetric) {
    const Image a = smoothImage(33, 17);
    const Image b = plusNoise(a, 0.05f);
    EXPECT_NEAR(ssim(a, b), ssim(b, a), 1e-12);
    EXPECT_NEAR(ssim(a, b, PixelWindow{5, 2, 20, 9}), ssim(b, a, PixelWindow{5, 2, 20, 9}), 1e-12);
}

TEST(Metrics, ssimSeesDifferencesWithinTheGaussianReachOfTheWindowOnly) {
    const Image a = smoothImage(40, 40);
    const PixelWindow window{0, 0, 20, 20};
    Image far = a;
    far.at(25, 10) = {1, 0, 1, 1}; // six pixels beyond the window: outside every neighbourhood
    EXPECT_DOUBLE_EQ(ssim(a, far, window), 1);
    Image near = a;
    near.at(24, 10) = {1, 0, 1, 1}; // five beyond: the edge of the 11x11 neighbourhoods
    EXPECT_LT(ssim(a, near, window), 1);
}

TEST(Metrics, ssimThrowsOnSizeMismatchAndEmptyWindow) {
    EXPECT_THROW(ssim(Image(4, 3), Image(4, 4)), Error);
    EXPECT_THROW(ssim(Image(4, 4), Image(4, 4), PixelWindow{1, 1, 1, 4}), Error);
}

TEST(Metrics, fovealErrorOfAUniformErrorIsItsRmseWhateverTheWeighting) {
    const Image a = grey(16, 9, 0.25f);
    Image b = a;
    for (Rgba& p : b.pixels()) p.g += 0.5f;
    for (const FovealWeighting w :
         {FovealWeighting{0, 0, 1}, FovealWeighting{8, 4.5, 0.1}, FovealWeighting{-100, 30, 1000}})
        EXPECT_NEAR(fovealWeightedError(a, b, w), std::sqrt(0.25 / 3), 1e-12);
}

TEST(Metrics, fovealErrorWeighsPixelsByHyperbolicFalloffFromTheirCentres) {
    // Pixel centres at d = 0 and d = 1: weights 1 and 1/2; the error sits in the second pixel.
    const Image a = grey(2, 1, 0);
    Image b = a;
    b.at(1, 0).r = 0.5f;
    EXPECT_NEAR(fovealWeightedError(a, b, {0.5, 0.5, 1}), std::sqrt(0.5 * 0.25 / 1.5 / 3), 1e-12);
}

TEST(Metrics, fovealErrorWeighsTheSameErrorMoreNearTheCentreThanFarAway) {
    const Image a = grey(32, 32, 0.5f);
    Image nearCentre = a, farAway = a;
    nearCentre.at(5, 6).b = 0;
    farAway.at(28, 30).b = 0;
    const FovealWeighting gaze{5.5, 6.5, 2};
    EXPECT_GT(fovealWeightedError(a, nearCentre, gaze), 2 * fovealWeightedError(a, farAway, gaze));
}

TEST(Metrics, fovealErrorThrowsOnSizeMismatchAndANonPositiveRadius) {
    EXPECT_THROW(fovealWeightedError(Image(2, 2), Image(2, 3), {}), Error);
    EXPECT_THROW(fovealWeightedError(Image(2, 2), Image(2, 2), {0, 0, 0}), Error);
    EXPECT_THROW(fovealWeightedError(Image(2, 2), Image(2, 2), {0, 0, -1}), Error);
    EXPECT_THROW(fovealWeightedError(Image(), Image(), {}), Error);
}

TEST(Metrics, imageChecksumChangesWithOneEightBitLevelButNotBelowHalfALevel) {
    const Image image = filled(5, 4, {100.0f / 255, 50.0f / 255, 20.0f / 255, 1});
    const uint64_t base = imageChecksum(image);
    EXPECT_EQ(imageChecksum(image), base);
    Image nudged = image;
    nudged.at(2, 1).g += 0.4f / 255;
    EXPECT_EQ(imageChecksum(nudged), base);
    Image stepped = image;
    stepped.at(2, 1).g += 1.0f / 255;
    EXPECT_NE(imageChecksum(stepped), base);
}

TEST(Metrics, imageChecksumIsOfWhatShowsOverBlack) {
    // Same pixels over black, different premultiplied alpha.
    EXPECT_EQ(imageChecksum(filled(2, 2, {0, 0, 0, 0})), imageChecksum(filled(2, 2, {0, 0, 0, 1})));
}

TEST(Png, writeThenReadRoundTripsExactlyAtOddSizes) {
    TempDir dir;
    for (const auto& [width, height] : {std::pair{7, 3}, std::pair{1, 1}, std::pair{3, 64}}) {
        const Rgb8Image image = randomRgb8(width, height, static_cast<uint32_t>(width * height));
        writePngRgb8(dir.file("a.png"), image);
        const Rgb8Image back = readPng(dir.file("a.png"));
        EXPECT_EQ(back.width, width);
        EXPECT_EQ(back.height, height);
        EXPECT_EQ(back.rgb, image.rgb);
    }
    EXPECT_FALSE(std::filesystem::exists(dir.file("a.png.partial")));
}

TEST(Png, writePngStoresWhatToRgb8Shows) {
    TempDir dir;
    const Image image = plusNoise(filled(7, 3, {0.2f, 0.1f, 0.3f, 0.5f}), 0.1f);
    const Rgba background{0.1f, 0.9f, 0.4f, 1};
    writePng(dir.file("a.png"), image, background);
    const Rgb8Image back = readPng(dir.file("a.png"));
    EXPECT_EQ(back.width, 7);
    EXPECT_EQ(back.height, 3);
    EXPECT_EQ(back.rgb, toRgb8(image, background));
}

TEST(Png, writeThrowsNamingThePathAndLeavesNothingBehind) {
    TempDir dir;
    const std::string missing = dir.file("no/such/dir/a.png");
    const std::string message = errorOf([&] { writePngRgb8(missing, randomRgb8(2, 2, 1)); });
    EXPECT_NE(message.find(missing), std::string::npos) << message;
    EXPECT_THROW(writePngRgb8(dir.file("a.png"), {2, 2, std::vector<uint8_t>(11)}), Error);
    EXPECT_THROW(writePng(dir.file("a.png"), Image()), Error);
    EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
}

TEST(Png, readConvertsGreyAlphaPaletteLowAndSixteenBitDepthsToRgbOverBlack) {
    TempDir dir;
    const auto read = [&](const RawPng& raw) {
        writeRawPng(dir.file("raw.png"), raw);
        const Rgb8Image image = readPng(dir.file("raw.png"));
        EXPECT_EQ(image.width, raw.width);
        EXPECT_EQ(image.height, raw.height);
        return image.rgb;
    };
    using Bytes = std::vector<uint8_t>;
    // Straight alpha over black: 200 * 128 / 255 = 100.4.
    EXPECT_EQ(read({2, 1, 8, PNG_COLOR_TYPE_GRAY_ALPHA, false, {200, 128, 50, 255}, {}, {}}),
              (Bytes{100, 100, 100, 50, 50, 50}));
    EXPECT_EQ(read({8, 1, 1, PNG_COLOR_TYPE_GRAY, false, {0b10110000}, {}, {}}),
              (Bytes{255, 255, 255, 0, 0, 0, 255, 255, 255, 255, 255, 255,
                     0,   0,   0,   0, 0, 0, 0,   0,   0,   0,   0,   0}));
    EXPECT_EQ(read({3, 1, 16, PNG_COLOR_TYPE_GRAY, false, {0xff, 0xff, 0, 0, 0x80, 0x80}, {}, {}}),
              (Bytes{255, 255, 255, 0, 0, 0, 128, 128, 128}));
    EXPECT_EQ(read({1,
                    1,
                    16,
                    PNG_COLOR_TYPE_RGB_ALPHA,
                    false,
                    {0xff, 0xff, 0, 0, 0x80, 0x80, 0x80, 0x80},
                    {},
                    {}}),
              (Bytes{128, 0, 64}));
    // Indices 0, 1, 2 at two bits; entry 1 half transparent through tRNS.
    EXPECT_EQ(read({3,
                    1,
                    2,
                    PNG_COLOR_TYPE_PALETTE,
                    false,
                    {0b00011000},
                    {{255, 0, 0}, {0, 255, 0}, {0, 0, 255}},
                    {255, 128}}),
              (Bytes{255, 0, 0, 0, 128, 0, 0, 0, 255}));
}

TEST(Png, readHandlesInterlacedImages) {
    TempDir dir;
    const Rgb8Image image = randomRgb8(7, 5, 3);
    writeRawPng(dir.file("i.png"), {7, 5, 8, PNG_COLOR_TYPE_RGB, true, image.rgb, {}, {}});
    EXPECT_EQ(readPng(dir.file("i.png")).rgb, image.rgb);
}

TEST(Png, readOfATruncatedFileThrowsNamingThePath) {
    TempDir dir;
    writePngRgb8(dir.file("a.png"), randomRgb8(31, 17, 2));
    const std::string bytes = readFile(dir.file("a.png"));
    writeFile(dir.file("cut.png"), bytes.substr(0, bytes.size() / 2));
    const std::string message = errorOf([&] { readPng(dir.file("cut.png")); });
    EXPECT_NE(message.find(dir.file("cut.png")), std::string::npos) << message;
    EXPECT_NE(message.find("truncated"), std::string::npos) << message;
}

TEST(Png, readRefusesEveryTruncationAndSurvivesEveryCorruptedByte) {
    TempDir dir;
    writePngRgb8(dir.file("a.png"), randomRgb8(7, 3, 4));
    const std::string bytes = readFile(dir.file("a.png"));
    for (size_t size = 0; size < bytes.size(); ++size) {
        writeFile(dir.file("cut.png"), bytes.substr(0, size));
        EXPECT_THROW(readPng(dir.file("cut.png")), Error) << size;
    }
    for (size_t i = 0; i < bytes.size(); ++i)
        for (const uint8_t mask : {0x01, 0xff}) {
            std::string corrupt = bytes;
            corrupt[i] = static_cast<char>(corrupt[i] ^ mask);
            writeFile(dir.file("bad.png"), corrupt);
            try {
                const Rgb8Image image = readPng(dir.file("bad.png"));
                EXPECT_EQ(image.rgb.size(), static_cast<size_t>(image.width) * image.height * 3);
            } catch (const Error&) {
            }
        }
}

TEST(Png, readRefusesAHeaderClaimingMorePixelsThanItAccepts) {
    TempDir dir;
    std::string png = "\x89PNG\r\n\x1a\n";
    // 50000 x 50000, 8-bit RGB: a few bytes asking for 7.5 GB.
    appendChunk(png, "IHDR", std::string("\0\0\xc3\x50\0\0\xc3\x50\x08\x02\0\0\0", 13));
    appendChunk(png, "IDAT", std::string("\x78\x9c\x63\0\0\0\x01\0\x01", 9));
    appendChunk(png, "IEND", "");
    writeFile(dir.file("huge.png"), png);
    const std::string message = errorOf([&] { readPng(dir.file("huge.png")); });
    EXPECT_NE(message.find(dir.file("huge.png")), std::string::npos) << message;
    EXPECT_NE(message.find("50000x50000"), std::string::npos) << message;
}

TEST(Png, readOfATextFileThrowsNamingThePath) {
    TempDir dir;
    writeFile(dir.file("notes.png"), "these are not the pixels you are looking for\n");
    const std::string message = errorOf([&] { readPng(dir.file("notes.png")); });
    EXPECT_NE(message.find(dir.file("notes.png")), std::string::npos) << message;
    EXPECT_NE(message.find("not a PNG"), std::string::npos) << message;
}

TEST(Png, readOfAMissingPathOrADirectoryThrowsNamingThePath) {
    TempDir dir;
    const std::string missing = dir.file("missing.png");
    const std::string message = errorOf([&] { readPng(missing); });
    EXPECT_NE(message.find(missing), std::string::npos) << message;
    EXPECT_NE(errorOf([&] { readPng(dir.path().string()); }).find(dir.path().string()),
              std::string::npos);
}
