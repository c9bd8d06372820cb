#include "error.h"
#include "haar.h"
#include "test_util.h"

#include <gtest/gtest.h>
#include <random>

using namespace fovea;

namespace {

template <typename T>
std::vector<T> randomCube(int64_t side, int64_t lo, int64_t hi, uint32_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_int_distribution<int64_t> value(lo, hi);
    std::vector<T> cube(static_cast<size_t>(side * side * side));
    for (auto& v : cube) v = static_cast<T>(value(rng));
    // Extremes in corners and a constant region, where ranges and runs are tested.
    cube.front() = static_cast<T>(lo);
    cube.back() = static_cast<T>(hi);
    return cube;
}

template <typename T>
void expectRoundTrip(Transform transform, int64_t side, int levels, int64_t lo, int64_t hi) {
    const std::vector<T> original = randomCube<T>(side, lo, hi, 7u + static_cast<uint32_t>(levels));
    std::vector<T> cube = original;
    forwardCube<T>(transform, cube, side, levels);
    EXPECT_NE(cube, original);
    inverseCube<T>(transform, cube, side, levels, levels);
    EXPECT_EQ(cube, original) << transformName(transform) << " side " << side << " levels "
                              << levels;
}

} // namespace

TEST(Haar, bothVariantsRoundTripExactlyForEveryVoxelType) {
    for (Transform t : {Transform::Thesis, Transform::Lifting})
        for (VoxelType type : {VoxelType::U8, VoxelType::I16, VoxelType::U16, VoxelType::I32}) {
            const int levels = 3;
            const int bits = chooseCoefficientBits(t, type, levels);
            if (bits == 32)
                expectRoundTrip<int32_t>(t, 8 << levels, levels, voxelTypeMin(type),
                                         voxelTypeMax(type));
            else
                expectRoundTrip<int64_t>(t, 8 << levels, levels, voxelTypeMin(type),
                                         voxelTypeMax(type));
        }
}

TEST(Haar, widthChoiceFollowsTheRangeGrowth) {
    // Lifting: details within 4x the range at any depth.
    EXPECT_EQ(chooseCoefficientBits(Transform::Lifting, VoxelType::U16, kMaxLayers), 32);
    EXPECT_EQ(chooseCoefficientBits(Transform::Lifting, VoxelType::I32, 1), 64);
    // Thesis: sums of 8^L voxels. u8 at L = 7: 255·2^21 < 2^31; at L = 8 it is not.
    EXPECT_EQ(chooseCoefficientBits(Transform::Thesis, VoxelType::U8, 7), 32);
    EXPECT_EQ(chooseCoefficientBits(Transform::Thesis, VoxelType::U8, 8), 64);
    // u16 at L = 5: 65535·8^5 = 2147450880, just below 2^31 - 1; at L = 6 it needs 64 bits.
    EXPECT_EQ(chooseCoefficientBits(Transform::Thesis, VoxelType::U16, 5), 32);
    EXPECT_EQ(chooseCoefficientBits(Transform::Thesis, VoxelType::U16, 6), 64);
    // 16 + 3·15 bits fit in 64; 32 + 3·11 do not.
    EXPECT_EQ(chooseCoefficientBits(Transform::Thesis, VoxelType::U16, kMaxLayers), 64);
    EXPECT_THROW(chooseCoefficientBits(Transform::Thesis, VoxelType::I32, 11), Error);
}

TEST(Haar, thesisTransformIsExactAtTheDeepestLevelTheFormatAllows) {
    // A cube of side 8 << 15 cannot be held, but the deepest level's arithmetic can: its inputs
    // are the sums of 8^14 u16 voxels each. Feed a 2x2x2 cell of such sums through one level.
    int64_t sum14 = 65535;
    for (int l = 0; l < kMaxLayers - 1; ++l) sum14 *= 8;
    std::vector<int64_t> cell = {sum14, 0, sum14, 0, sum14, sum14, 0, sum14};
    const std::vector<int64_t> original = cell;
    forwardCube<int64_t>(Transform::Thesis, cell, 2, 1);
    EXPECT_EQ(cell[0], 5 * sum14);
    EXPECT_EQ(cell[1], sum14); // a - b at the largest magnitude a level-15 detail takes
    inverseCube<int64_t>(Transform::Thesis, cell, 2, 1, 1);
    EXPECT_EQ(cell, original);
    // All eight at the maximum: A = 65535·8^15 ≈ 2^61 still fits, as the width bound says.
    std::vector<int64_t> full(8, sum14);
    forwardCube<int64_t>(Transform::Thesis, full, 2, 1);
    EXPECT_EQ(full[0], 8 * sum14);
    inverseCube<int64_t>(Transform::Thesis, full, 2, 1, 1);
    EXPECT_EQ(full, std::vector<int64_t>(8, sum14));
    EXPECT_LE(coefficientBitsNeeded(Transform::Thesis, 0, 65535, kMaxLayers), 64);
    EXPECT_GT(coefficientBitsNeeded(Transform::Thesis, 0, 65535, kMaxLayers), 60);
}

TEST(Haar, liftingAverageIsTheFloorMeanOfAConstantCube) {
    std::vector<int32_t> cube(16 * 16 * 16, 200);
    forwardCube<int32_t>(Transform::Lifting, cube, 16, 4);
    EXPECT_EQ(cube[0], 200);
    for (size_t i = 1; i < cube.size(); ++i) ASSERT_EQ(cube[i], 0) << i;
}

TEST(Haar, thesisAverageIsTheSumOfTheEight) {
    std::vector<int32_t> cube(8, 0);
    for (int i = 0; i < 8; ++i) cube[static_cast<size_t>(i)] = i + 1;
    forwardCube<int32_t>(Transform::Thesis, cube, 2, 1);
    EXPECT_EQ(cube[0], 36);
    // D for the voxel at x = 1 (subband HLL, offset 1): a - b = 1 - 2.
    EXPECT_EQ(cube[1], -1);
}

TEST(Haar, partialInverseYieldsTheCoarserLayer) {
    std::vector<int32_t> cube = randomCube<int32_t>(32, 0, 255, 3);
    std::vector<int32_t> layer1(8 * 8 * 8); // layer 1 of a 2-level transform: side 16, stride 2
    std::vector<int32_t> expected = cube;
    forwardCube<int32_t>(Transform::Lifting, expected, 32, 1); // layer 1 = averages at stride 2
    forwardCube<int32_t>(Transform::Lifting, cube, 32, 2);
    inverseCube<int32_t>(Transform::Lifting, cube, 32, 2, 1);
    for (int64_t z = 0; z < 32; z += 2)
        for (int64_t y = 0; y < 32; y += 2)
            for (int64_t x = 0; x < 32; x += 2) {
                const size_t i = static_cast<size_t>((z * 32 + y) * 32 + x);
                ASSERT_EQ(cube[i], expected[i]);
            }
}

TEST(Haar, gatherAndScatterOfEveryNodeRebuildTheCube) {
    const int k = 4, levels = 2;
    const int64_t side = int64_t{k} << levels;
    std::vector<int32_t> cube = randomCube<int32_t>(side, -100, 100, 9);
    forwardCube<int32_t>(Transform::Lifting, cube, side, levels);
    std::vector<int32_t> rebuilt(cube.size(), 12345);
    std::vector<int32_t> node(7 * 64);
    size_t total = 0;
    for (int level = kAverageLevel; level < levels; ++level) {
        const int32_t n = level == kAverageLevel ? 1 : (1 << level);
        const size_t size = level == kAverageLevel ? 64 : 7 * 64;
        for (int32_t z = 0; z < n; ++z)
            for (int32_t y = 0; y < n; ++y)
                for (int32_t x = 0; x < n; ++x) {
                    std::span<int32_t> out(node.data(), size);
                    gatherNode<int32_t>(cube, side, levels, k, {level, x, y, z}, out);
                    scatterNode<int32_t>(rebuilt, side, levels, k, {level, x, y, z}, out);
                    total += size;
                }
    }
    EXPECT_EQ(total, cube.size()); // the nodes partition the coefficients
    EXPECT_EQ(rebuilt, cube);
}
