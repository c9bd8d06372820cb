#include "codec.h"
#include "error.h"
#include "haar.h"
#include "layout.h"
#include "test_util.h"

#include <cmath>
#include <cstring>
#include <gtest/gtest.h>
#include <limits>
#include <optional>
#include <random>
#include <string>
#include <vector>

using namespace fovea;

namespace {

constexpr CodecId kCodecs[] = {CodecId::Rle, CodecId::Context};

std::string describe(CodecId codec, const NodeShape& shape) {
    return std::string(codecName(codec)) + " k=" + std::to_string(shape.k) +
           " blocks=" + std::to_string(shape.blocks) + " level=" + std::to_string(shape.level);
}

NodeShape detailShape(int k, int level = 3) {
    return NodeShape{k, kSubbands, level};
}
NodeShape averageShape(int k) {
    return NodeShape{k, 1, kAverageLevel};
}
size_t countOf(const NodeShape& shape) {
    return static_cast<size_t>(shape.blocks) * shape.k * shape.k * shape.k;
}

template <typename T>
std::vector<uint8_t> encode(CodecId codec, const NodeShape& shape, const std::vector<T>& values) {
    std::vector<uint8_t> code;
    encodeNode(codec, shape, std::span<const T>(values), code);
    return code;
}

template <typename T>
std::vector<T> decode(CodecId codec, const NodeShape& shape, std::span<const uint8_t> code) {
    std::vector<T> values(countOf(shape));
    decodeNode(codec, shape, code, std::span<T>(values));
    return values;
}

// Encodes, decodes and compares; returns the code.
template <typename T>
std::vector<uint8_t> expectRoundTrip(CodecId codec, const NodeShape& shape,
                                     const std::vector<T>& values) {
    const std::vector<uint8_t> code = encode(codec, shape, values);
    EXPECT_EQ(decode<T>(codec, shape, code), values) << describe(codec, shape);
    return code;
}

// Laplacian-like details: mostly zero or small, signed, with a few large values.
template <typename T> std::vector<T> laplacian(size_t n, double scale, uint32_t seed) {
    std::mt19937 rng(seed);
    std::exponential_distribution<double> magnitude(1.0 / scale);
    std::bernoulli_distribution negative(0.5), large(0.01);
    std::vector<T> values(n);
    for (T& v : values) {
        double m = std::floor(magnitude(rng));
        if (large(rng)) m *= 50;
        const auto mag = static_cast<T>(std::min(m, 1e6));
        v = negative(rng) ? static_cast<T>(-mag) : mag;
    }
    return values;
}

// Smooth positive values, as in an average block.
template <typename T> std::vector<T> smooth(int k, T base, uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_int_distribution<int> noise(-2, 2);
    std::vector<T> values(static_cast<size_t>(k) * k * k);
    size_t i = 0;
    for (int z = 0; z < k; ++z)
        for (int y = 0; y < k; ++y)
            for (int x = 0; x < k; ++x)
                values[i++] =
                    static_cast<T>(base + 100 * std::sin(0.3 * x + 0.2 * y) + 7 * z + noise(rng));
    return values;
}

struct MriNode {
    NodeShape shape;
    std::vector<int64_t> values;
};

// Every node of ch2.nii.gz in the default layout (k = 8, L = 4), zero padded; empty when the
// file is absent.
std::vector<MriNode> mriNodes(Transform transform) {
    const auto path = fovea::testing::mriPath("ch2.nii.gz");
    const auto volume = path ? fovea::testing::readMri(*path) : std::nullopt;
    std::vector<MriNode> nodes;
    if (!volume) return nodes;
    fovea::testing::forEachStoredNode(
        *volume, transform, [&](const NodeShape& shape, std::span<const int32_t> values) {
            nodes.push_back(MriNode{shape, std::vector<int64_t>(values.begin(), values.end())});
        });
    return nodes;
}

template <typename T> std::vector<T> narrow(const std::vector<int64_t>& values) {
    return std::vector<T>(values.begin(), values.end());
}

template <typename T> class CodecRoundTrip : public ::testing::Test {};
using Widths = ::testing::Types<int32_t, int64_t>;
TYPED_TEST_SUITE(CodecRoundTrip, Widths);

} // namespace

TEST(Codec, namesRoundTripAndUnknownNamesAreRefused) {
    for (CodecId codec : kCodecs) EXPECT_EQ(codecFromName(codecName(codec)), codec);
    EXPECT_EQ(codecName(CodecId::Rle), "rle");
    EXPECT_EQ(codecName(CodecId::Context), "context");
    EXPECT_FALSE(codecFromName("zstd"));
    EXPECT_FALSE(codecFromName(codecName(static_cast<CodecId>(0))));
}

TYPED_TEST(CodecRoundTrip, allZeroNodesRoundTripAndCostOneContextByte) {
    using T = TypeParam;
    for (CodecId codec : kCodecs)
        for (int k : {2, 4, 8, 16})
            for (const NodeShape& shape : {detailShape(k), averageShape(k)}) {
                const auto code = expectRoundTrip(codec, shape, std::vector<T>(countOf(shape), 0));
                EXPECT_LE(code.size(), codec == CodecId::Context ? 1u : 4u);
            }
}

TYPED_TEST(CodecRoundTrip, randomLaplacianDetailsRoundTripForEveryBlockSide) {
    using T = TypeParam;
    for (CodecId codec : kCodecs)
        for (int k : {2, 4, 8, 16})
            for (double scale : {0.3, 3.0, 40.0}) {
                const NodeShape shape = detailShape(k);
                expectRoundTrip(codec, shape,
                                laplacian<T>(countOf(shape), scale, static_cast<uint32_t>(k)));
            }
}

TYPED_TEST(CodecRoundTrip, averageBlocksRoundTripForEveryBlockSide) {
    using T = TypeParam;
    for (CodecId codec : kCodecs)
        for (int k : {2, 4, 8, 16}) {
            const NodeShape shape = averageShape(k);
            expectRoundTrip(codec, shape, smooth<T>(k, T{128}, 1));
            expectRoundTrip(codec, shape, smooth<T>(k, T{1} << 29, 2));
            expectRoundTrip(codec, shape, laplacian<T>(countOf(shape), 1000.0, 3));
        }
}

TYPED_TEST(CodecRoundTrip, extremeValuesRoundTrip) {
    using T = TypeParam;
    constexpr T lo = std::numeric_limits<T>::min(), hi = std::numeric_limits<T>::max();
    for (CodecId codec : kCodecs)
        for (int k : {2, 4, 8})
            for (const NodeShape& shape : {detailShape(k), averageShape(k)}) {
                const size_t n = countOf(shape);
                std::vector<T> values(n);
                // Alternating extremes: the average block's prediction wraps around.
                for (size_t i = 0; i < n; ++i) values[i] = (i & 1) ? hi : lo;
                expectRoundTrip(codec, shape, values);
                std::fill(values.begin(), values.end(), lo);
                expectRoundTrip(codec, shape, values);
                std::fill(values.begin(), values.end(), hi);
                expectRoundTrip(codec, shape, values);
                std::mt19937 rng(5);
                const T pick[] = {lo,
                                  hi,
                                  0,
                                  1,
                                  -1,
                                  static_cast<T>(lo + 1),
                                  static_cast<T>(hi - 1),
                                  static_cast<T>(hi / 2)};
                for (T& v : values) v = pick[rng() % 8];
                expectRoundTrip(codec, shape, values);
            }
}

TYPED_TEST(CodecRoundTrip, aSingleNonzeroRoundTripsAnywhere) {
    using T = TypeParam;
    for (CodecId codec : kCodecs)
        for (int k : {2, 4, 8, 16}) {
            const NodeShape shape = detailShape(k);
            const size_t n = countOf(shape);
            for (size_t at : {size_t{0}, n / 2 + 3, n - 1})
                for (T value : {T{1}, T{-1}, T{77}, std::numeric_limits<T>::min(),
                                std::numeric_limits<T>::max()}) {
                    std::vector<T> values(n, 0);
                    values[at] = value;
                    expectRoundTrip(codec, shape, values);
                }
        }
}

TYPED_TEST(CodecRoundTrip, encodingIsDeterministicAcrossInterleavedShapes) {
    using T = TypeParam;
    const auto a = laplacian<T>(countOf(detailShape(8)), 3.0, 11);
    const auto b = laplacian<T>(countOf(detailShape(4)), 3.0, 12);
    for (CodecId codec : kCodecs) {
        const auto first = encode(codec, detailShape(8), a);
        encode(codec, detailShape(4), b); // other shapes in between reuse the codec's state
        encode(codec, averageShape(16), smooth<T>(16, T{9}, 3));
        EXPECT_EQ(encode(codec, detailShape(8), a), first) << codecName(codec);
    }
}

TEST(Codec, int64CodesOfValuesThatFitDecodeAsInt32AndOthersAreRefused) {
    const NodeShape shape = detailShape(4);
    for (CodecId codec : kCodecs) {
        const auto values = laplacian<int64_t>(countOf(shape), 5.0, 21);
        const auto code = encode(codec, shape, values);
        EXPECT_EQ(decode<int32_t>(codec, shape, code), narrow<int32_t>(values));
        for (int64_t big : {int64_t{1} << 31, -(int64_t{1} << 31) - 1, int64_t{1} << 40,
                            std::numeric_limits<int64_t>::min()}) {
            std::vector<int64_t> wide(countOf(shape), 0);
            wide[17] = big;
            const auto wideCode = encode(codec, shape, wide);
            EXPECT_THROW(decode<int32_t>(codec, shape, wideCode), Error)
                << codecName(codec) << " " << big;
        }
    }
}

TEST(Codec, rleCodesTheThesisExampleAsValueLengthPairs) {
    // §3.2.1: "1,1,1,1,0,0,5,0,0,0,0,0,0,0,0" -> (1,4) (0,2) (5,1) (0,8).
    const std::vector<int32_t> values = {1, 1, 1, 1, 0, 0, 5, 0, 0, 0, 0, 0, 0, 0, 0};
    std::vector<uint8_t> code;
    encodeNode(CodecId::Rle, NodeShape{}, std::span<const int32_t>(values), code);
    const std::vector<uint8_t> expected = {0x02, 0x03, 0x00, 0x01, 0x0a, 0x00, 0x00, 0x07};
    EXPECT_EQ(code, expected);
    std::vector<int32_t> back(values.size());
    decodeNode(CodecId::Rle, NodeShape{}, code, std::span<int32_t>(back));
    EXPECT_EQ(back, values);
}

TEST(Codec, rleRefusesRunsBeyondTheNodeAndMalformedVarints) {
    std::vector<int32_t> out(8);
    const auto refuses = [&](std::vector<uint8_t> code) {
        EXPECT_THROW(decodeNode(CodecId::Rle, NodeShape{}, code, std::span<int32_t>(out)), Error);
    };
    refuses({0x02, 0x08});             // a run of 9 into 8 coefficients
    refuses({0x02, 0x03, 0x02, 0x04}); // 4 + 5
    refuses({0x02, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01}); // 2^64 - 1 run
    refuses({0x02, 0x83});                                                       // truncated varint
    refuses({0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x02, 0x07}); // 65 bits
    refuses({0x02, 0x06});                         // 7 of 8 and the code ends
    refuses({0x02, 0x07, 0x00});                   // a byte after the last run
    refuses({0x80, 0x80, 0x80, 0x80, 0x10, 0x07}); // zigzag 2^32: 2^31 does not fit int32
    std::vector<uint8_t> good = {0x02, 0x03, 0x02, 0x03};
    decodeNode(CodecId::Rle, NodeShape{}, good, std::span<int32_t>(out));
    EXPECT_EQ(out, std::vector<int32_t>(8, 1));
}

TEST(Codec, contextRefusesShapesThatDoNotMatchTheCoefficients) {
    std::vector<int32_t> values(100, 1);
    std::vector<uint8_t> code;
    EXPECT_THROW(
        encodeNode(CodecId::Context, detailShape(4), std::span<const int32_t>(values), code),
        Error);
    EXPECT_THROW(encodeNode(CodecId::Context, NodeShape{4, 7, kAverageLevel},
                            std::span<const int32_t>(values), code),
                 Error);
    EXPECT_THROW(
        encodeNode(CodecId::Context, NodeShape{0, 1, 0}, std::span<const int32_t>(values), code),
        Error);
}

TEST(Codec, emptyTruncatedAndOversizedCodesThrow) {
    for (CodecId codec : kCodecs)
        for (const NodeShape& shape : {detailShape(4), averageShape(8)}) {
            const auto values = laplacian<int32_t>(countOf(shape), 4.0, 31);
            const auto code = encode(codec, shape, values);
            EXPECT_THROW(decode<int32_t>(codec, shape, {}), Error) << describe(codec, shape);
            for (size_t n = 0; n < code.size(); ++n)
                EXPECT_THROW(decode<int32_t>(codec, shape, std::span(code.data(), n)), Error)
                    << describe(codec, shape) << " prefix " << n << " of " << code.size();
            for (uint8_t extra : {uint8_t{0}, uint8_t{1}, uint8_t{0xff}}) {
                auto longer = code;
                longer.push_back(extra);
                EXPECT_THROW(decode<int32_t>(codec, shape, longer), Error)
                    << describe(codec, shape);
            }
            // The code of a node decoded as a node of another size.
            EXPECT_THROW(decode<int32_t>(codec, detailShape(8), code), Error)
                << describe(codec, shape);
        }
    std::vector<int32_t> out(countOf(detailShape(2)));
    const std::vector<uint8_t> unknownMode = {0x02, 0, 0, 0, 0, 0, 0, 0, 0};
    EXPECT_THROW(decodeNode(CodecId::Context, detailShape(2), unknownMode, std::span<int32_t>(out)),
                 Error);
    const std::vector<uint8_t> zeroWithTail = {0x00, 0x00};
    EXPECT_THROW(
        decodeNode(CodecId::Context, detailShape(2), zeroWithTail, std::span<int32_t>(out)), Error);
}

// Thousands of corrupted codes: each decodes or throws Error, never anything else (the
// sanitizer build checks that nothing is read or written out of bounds). The context codec
// notices almost every corruption through its final states; what slips through changed plain
// mantissa bits, which the states do not see (the store's checksums catch those).
TEST(Codec, corruptedCodesThrowOrDecodeButNeverCrash) {
    std::mt19937 rng(2024);
    for (CodecId codec : kCodecs) {
        int mutations = 0, detected = 0;
        for (int round = 0; round < 12; ++round) {
            const int k = 2 << (round % 3);
            const bool average = round % 4 == 3;
            const NodeShape shape = average ? averageShape(k) : detailShape(k, round % 5);
            const auto seed = static_cast<uint32_t>(round);
            const auto values = average ? smooth<int64_t>(k, int64_t{1} << (round * 5), seed)
                                        : laplacian<int64_t>(countOf(shape), 2.0 + round, seed);
            const auto code = encode(codec, shape, values);
            std::vector<int64_t> out64(countOf(shape));
            std::vector<int32_t> out32(countOf(shape));
            for (int m = 0; m < 400; ++m) {
                auto bad = code;
                switch (m % 4) {
                case 0:
                    bad[rng() % bad.size()] ^= static_cast<uint8_t>(1u << (rng() % 8));
                    break;
                case 1:
                    bad[rng() % bad.size()] = static_cast<uint8_t>(rng());
                    break;
                case 2:
                    bad.insert(bad.begin() + static_cast<ptrdiff_t>(rng() % bad.size()),
                               static_cast<uint8_t>(rng()));
                    break;
                default:
                    bad.resize(rng() % (bad.size() + 16));
                    for (auto& b : bad) b = static_cast<uint8_t>(rng());
                }
                if (bad == code) continue;
                ++mutations;
                bool threw = false;
                try {
                    decodeNode(codec, shape, bad, std::span<int64_t>(out64));
                } catch (const Error&) {
                    threw = true;
                }
                try {
                    decodeNode(codec, shape, bad, std::span<int32_t>(out32));
                } catch (const Error&) {
                }
                detected += threw;
            }
        }
        if (codec == CodecId::Context) {
            EXPECT_GE(detected, mutations * 95 / 100);
        }
        EXPECT_GT(mutations, 4000);
    }
}

TEST(Codec, realMriNodesRoundTripAndContextHalvesRle) {
    const auto nodes = mriNodes(Transform::Lifting);
    if (nodes.empty()) GTEST_SKIP() << "mricron-data (ch2.nii.gz) not installed";
    size_t bytes[2] = {0, 0};
    for (const MriNode& node : nodes) {
        const auto values = narrow<int32_t>(node.values);
        for (int c = 0; c < 2; ++c) {
            const auto code = encode(kCodecs[c], node.shape, values);
            bytes[c] += code.size();
            ASSERT_EQ(decode<int32_t>(kCodecs[c], node.shape, code), values)
                << describe(kCodecs[c], node.shape);
        }
    }
    // Measured: about 0.30 (2.39 MB against 8.03 MB); half of rle is the target.
    EXPECT_LE(bytes[1] * 2, bytes[0]) << "rle " << bytes[0] << " B, context " << bytes[1] << " B";
}

TEST(Codec, realMriThesisNodesRoundTripInBothWidths) {
    const auto nodes = mriNodes(Transform::Thesis);
    if (nodes.empty()) GTEST_SKIP() << "mricron-data (ch2.nii.gz) not installed";
    size_t bytes[2] = {0, 0};
    for (const MriNode& node : nodes)
        for (int c = 0; c < 2; ++c) {
            const auto code = expectRoundTrip(kCodecs[c], node.shape, node.values);
            bytes[c] += code.size();
            EXPECT_EQ(decode<int32_t>(kCodecs[c], node.shape, code), narrow<int32_t>(node.values));
        }
    EXPECT_LT(bytes[1], bytes[0]);
}
