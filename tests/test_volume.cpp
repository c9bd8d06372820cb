#include "error.h"
#include "test_util.h"
#include "volume.h"

#include <gtest/gtest.h>

using namespace fovea;

TEST(Volume, validateDimsRefusesZeroNegativeAbsurdAndOverflowingDims) {
    EXPECT_EQ(validateDims({181, 217, 181}, 1, "ch2"), 181 * 217 * 181);
    auto message = [](const Dims& d) {
        try {
            validateDims(d, 2, "head.nii");
        } catch (const Error& e) {
            return std::string(e.what());
        }
        return std::string();
    };
    EXPECT_EQ(message({181, 217, 0}), "head.nii: dims 181x217x0: a dimension is zero");
    EXPECT_NE(message({-5, 2, 2}).find("negative"), std::string::npos);
    EXPECT_NE(message({kMaxAxis + 1, 1, 1}).find("exceeds"), std::string::npos);
    EXPECT_NE(message({kMaxAxis, kMaxAxis, kMaxAxis}).find("more than"), std::string::npos);
}

TEST(Volume, memorySourceServesSubBoxesOfTheWholeVolume) {
    const Volume volume = fovea::testing::seededVolume({13, 7, 5}, VoxelType::I16, 1);
    MemorySource source(volume);
    std::vector<int32_t> box(static_cast<size_t>(4 * 3 * 2));
    source.readBox(Box{{9, 4, 3}, {4, 3, 2}}, box);
    size_t i = 0;
    for (int64_t z = 3; z < 5; ++z)
        for (int64_t y = 4; y < 7; ++y)
            for (int64_t x = 9; x < 13; ++x) EXPECT_EQ(box[i++], volume.at(x, y, z));
    EXPECT_EQ(readAll(source).voxels, volume.voxels);
}
