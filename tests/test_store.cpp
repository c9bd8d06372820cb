#include "error.h"
#include "prep.h"
#include "readers.h"
#include "reconstruct.h"
#include "store.h"
#include "store_summary.h"
#include "test_util.h"

#include <array>
#include <cstring>
#include <fstream>
#include <gtest/gtest.h>

using namespace fovea;
using fovea::testing::errorOf;
using fovea::testing::TempDir;

namespace {

Volume prepareAndReconstruct(const Volume& volume, const PrepOptions& options,
                             const std::string& path, int layer = -1) {
    MemorySource source(volume);
    prepareStore(source, path, options);
    const Store store = Store::open(path);
    return reconstructLayer(store, layer < 0 ? store.layout().maxLayer() : layer);
}

void flipByte(const std::string& path, uint64_t offset) {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(static_cast<std::streamoff>(offset));
    char c = 0;
    f.read(&c, 1);
    c = static_cast<char>(c ^ 0x10);
    f.seekp(static_cast<std::streamoff>(offset));
    f.write(&c, 1);
}

} // namespace

TEST(Store, roundTripIsExactForBothTransformsEveryTypeAndOddSizes) {
    TempDir dir;
    for (const Dims dims : {Dims{1, 1, 1}, Dims{17, 3, 250}, Dims{33, 20, 9}})
        for (VoxelType type : {VoxelType::U8, VoxelType::I16, VoxelType::U16, VoxelType::I32})
            for (Transform transform : {Transform::Lifting, Transform::Thesis})
                for (CodecId codec : {CodecId::Context, CodecId::Rle}) {
                    if (type == VoxelType::I32 && transform == Transform::Thesis)
                        continue; // refused
                    const Volume volume = fovea::testing::seededVolume(dims, type, 5);
                    PrepOptions options;
                    options.transform = transform;
                    options.codec = codec;
                    const Volume back = prepareAndReconstruct(volume, options, dir.file("v.fvs"));
                    ASSERT_EQ(back.info.dims, dims);
                    ASSERT_EQ(back.voxels, volume.voxels)
                        << voxelTypeName(type) << " " << transformName(transform) << " "
                        << codecName(codec) << " " << dims[0] << "x" << dims[1] << "x" << dims[2];
                }
}

TEST(Store, thesisTransformOfI32IsRefusedWithTheReason) {
    TempDir dir;
    // i32 sums of 8^11 voxels need 32 + 33 + 1 bits: refused before anything is allocated.
    const Volume volume = fovea::testing::seededVolume({20, 20, 20}, VoxelType::I32, 1);
    MemorySource source(volume);
    PrepOptions options;
    options.transform = Transform::Thesis;
    options.layout = LayoutParams{8, 16, 11};
    const std::string message = errorOf([&] { prepareStore(source, dir.file("v.fvs"), options); });
    EXPECT_NE(message.find("more than 64"), std::string::npos) << message;
    EXPECT_FALSE(std::filesystem::exists(dir.file("v.fvs")));
}

TEST(Store, edgePaddingRoundTripsAndIsRecorded) {
    TempDir dir;
    const Volume volume = fovea::testing::seededVolume({40, 30, 20}, VoxelType::U16, 2);
    PrepOptions options;
    options.pad = PadMode::Edge;
    EXPECT_EQ(prepareAndReconstruct(volume, options, dir.file("e.fvs")).voxels, volume.voxels);
    EXPECT_EQ(Store::open(dir.file("e.fvs")).header().pad, PadMode::Edge);
}

TEST(Store, lossyModeKeepsEveryVoxelWithinTheStatedError) {
    TempDir dir;
    const Volume volume = fovea::testing::seededVolume({48, 40, 36}, VoxelType::U16, 3);
    uint64_t previous = 0;
    // Bounds of 1 or 2 come out lossless here: the lifting's floors alone move voxels by up to 2.
    for (int32_t e : {0, 2, 4, 16, 64}) {
        PrepOptions options;
        options.maxError = e;
        const Volume back = prepareAndReconstruct(volume, options, dir.file("l.fvs"));
        int64_t worst = 0;
        for (size_t i = 0; i < volume.voxels.size(); ++i)
            worst = std::max<int64_t>(worst, std::abs(int64_t{back.voxels[i]} - volume.voxels[i]));
        EXPECT_LE(worst, e);
        if (e >= 4) {
            EXPECT_GT(worst, 0);
        }
        const Store store = Store::open(dir.file("l.fvs"));
        EXPECT_EQ(store.header().maxError, e);
        EXPECT_EQ(store.header().measuredError, worst); // the header states what was measured
        EXPECT_TRUE(validateStore(store, true).ok());
        const uint64_t bytes = store.fileSize();
        if (previous && e >= 4) {
            EXPECT_LT(bytes, previous) << "a larger error bound should cost fewer bytes";
        }
        previous = bytes;
    }
}

// The lifting's low band is the floor of a pair's mean; the half it drops comes back from the
// detail's parity. Under an even step every rebuilt detail is even, so every pair lost that half
// (here a mean error of -0.22 at E = 4, -0.47 at 8), and a ray integrates it through the volume.
// Odd steps keep the parity of every detail that quantizes to a nonzero index. (At large bounds
// most indices are zero, which is even: there the bias remains, -0.56 at E = 32.)
TEST(Store, lossyStepsAreOddSoSmallBoundsKeepTheVolumesMean) {
    TempDir dir;
    const Volume volume = fovea::testing::seededVolume({48, 40, 36}, VoxelType::U8, 5);
    for (int32_t e : {4, 6, 8, 12}) {
        PrepOptions options;
        options.maxError = e;
        const Volume back = prepareAndReconstruct(volume, options, dir.file("m.fvs"));
        double sum = 0;
        for (size_t i = 0; i < volume.voxels.size(); ++i) sum += back.voxels[i] - volume.voxels[i];
        EXPECT_LT(std::fabs(sum / static_cast<double>(volume.voxels.size())), 0.1) << "E = " << e;
    }
}

TEST(Store, lossyModeHoldsItsBoundForTheThesisTransformAndEdgePadding) {
    TempDir dir;
    const Volume volume = fovea::testing::seededVolume({40, 33, 17}, VoxelType::I16, 13);
    PrepOptions options;
    options.transform = Transform::Thesis;
    options.pad = PadMode::Edge;
    options.maxError = 24;
    const Volume back = prepareAndReconstruct(volume, options, dir.file("t.fvs"));
    int64_t worst = 0;
    for (size_t i = 0; i < volume.voxels.size(); ++i)
        worst = std::max<int64_t>(worst, std::abs(int64_t{back.voxels[i]} - volume.voxels[i]));
    EXPECT_LE(worst, 24);
    EXPECT_GT(worst, 0);
}

TEST(Store, coarserLayersAreMeansOfTheFinerLayer) {
    TempDir dir;
    const Volume volume = fovea::testing::seededVolume({64, 64, 64}, VoxelType::U8, 4);
    for (Transform transform : {Transform::Lifting, Transform::Thesis}) {
        PrepOptions options;
        options.transform = transform;
        options.layout = LayoutParams{8, 16, 2};
        const Volume layer1 = prepareAndReconstruct(volume, options, dir.file("c.fvs"), 1);
        ASSERT_EQ(layer1.info.dims, (Dims{32, 32, 32}));
        EXPECT_EQ(layer1.info.spacing[0], 2.0);
        // Each layer-1 voxel lies within the range of the 2x2x2 voxels it summarises.
        for (int64_t z = 0; z < 32; ++z)
            for (int64_t y = 0; y < 32; ++y)
                for (int64_t x = 0; x < 32; ++x) {
                    int lo = 1 << 30, hi = -(1 << 30);
                    for (int c = 0; c < 8; ++c) {
                        const int v =
                            volume.at(2 * x + (c & 1), 2 * y + ((c >> 1) & 1), 2 * z + (c >> 2));
                        lo = std::min(lo, v);
                        hi = std::max(hi, v);
                    }
                    const int v = layer1.at(x, y, z);
                    ASSERT_GE(v, lo);
                    ASSERT_LE(v, hi);
                }
    }
}

TEST(Store, indexRecordsFootprintRangesAndPadding) {
    TempDir dir;
    Volume volume = fovea::testing::seededVolume({20, 20, 20}, VoxelType::U8, 6);
    MemorySource source(volume);
    PrepOptions options;
    options.layout = LayoutParams{4, 8, 2};
    prepareStore(source, dir.file("r.fvs"), options);
    const Store store = Store::open(dir.file("r.fvs"));
    const Layout& layout = store.layout();
    for (int64_t i = 0; i < layout.nodeCount(); ++i) {
        const NodeKey key = layout.keyOf(i);
        const IndexEntry& e = store.entry(i);
        EXPECT_EQ(e.has(NodeFlag::Outside), !layout.touchesVolume(key));
        if (e.has(NodeFlag::Outside)) continue;
        const Box box = layout.footprint(key);
        int lo = 1 << 30, hi = -(1 << 30);
        for (int64_t z = box.origin[2]; z < std::min<int64_t>(20, box.origin[2] + box.size[2]); ++z)
            for (int64_t y = box.origin[1]; y < std::min<int64_t>(20, box.origin[1] + box.size[1]);
                 ++y)
                for (int64_t x = box.origin[0];
                     x < std::min<int64_t>(20, box.origin[0] + box.size[0]); ++x) {
                    lo = std::min(lo, volume.at(x, y, z));
                    hi = std::max(hi, volume.at(x, y, z));
                }
        EXPECT_EQ(e.valueMin, lo);
        EXPECT_EQ(e.valueMax, hi);
    }
}

TEST(Store, mriHeadRoundTripsExactlyAndCompresses) {
    const auto path = fovea::testing::mriPath("ch2.nii.gz");
    if (!path) GTEST_SKIP() << "mricron-data not installed";
    TempDir dir;
    auto source = openVolume(*path);
    const Volume volume = readAll(*source);
    for (Transform transform : {Transform::Lifting, Transform::Thesis}) {
        PrepOptions options;
        options.transform = transform;
        const Volume back = prepareAndReconstruct(volume, options, dir.file("ch2.fvs"));
        EXPECT_EQ(back.voxels, volume.voxels) << transformName(transform);
        const Store store = Store::open(dir.file("ch2.fvs"));
        EXPECT_EQ(store.layout().maxLayer(), 4);
        EXPECT_EQ(store.layout().padded(), (Dims{256, 256, 256}));
        EXPECT_GT(summarizeStore(store).compressionRatio, 2.0);
    }
}

TEST(Store, validatorFindsAFlippedByteInANode) {
    TempDir dir;
    const Volume volume = fovea::testing::seededVolume({32, 32, 32}, VoxelType::U8, 7);
    MemorySource source(volume);
    prepareStore(source, dir.file("s.fvs"), {});
    EXPECT_TRUE(validateStore(Store::open(dir.file("s.fvs")), true).ok());
    const Store clean = Store::open(dir.file("s.fvs"));
    int64_t victim = -1;
    for (int64_t i = 0; i < clean.header().nodeCount && victim < 0; ++i)
        if (clean.entry(i).size > 0) victim = i;
    ASSERT_GE(victim, 0);
    const uint64_t offset = clean.header().dataOffset + clean.entry(victim).offset;
    flipByte(dir.file("s.fvs"), offset);
    const Store store = Store::open(dir.file("s.fvs"));
    const ValidationReport report = validateStore(store, true);
    EXPECT_FALSE(report.ok());
    EXPECT_EQ(report.badChecksums, 1);
    ASSERT_EQ(report.badNodes.size(), 1u);
    EXPECT_EQ(report.badNodes[0], victim);
    std::vector<int32_t> out(
        static_cast<size_t>(store.layout().coefficientsIn(store.layout().keyOf(victim))));
    EXPECT_NE(errorOf([&] { store.decode(victim, out); }).find("checksum"), std::string::npos);
}

TEST(Store, flippedHeaderOrIndexByteIsRefusedAtOpen) {
    TempDir dir;
    const Volume volume = fovea::testing::seededVolume({32, 32, 32}, VoxelType::U8, 8);
    MemorySource source(volume);
    prepareStore(source, dir.file("h.fvs"), {});
    const std::string original = fovea::testing::readFile(dir.file("h.fvs"));
    flipByte(dir.file("h.fvs"), 40);
    EXPECT_NE(errorOf([&] { Store::open(dir.file("h.fvs")); }).find("header checksum"),
              std::string::npos);
    fovea::testing::writeFile(dir.file("h.fvs"), original);
    flipByte(dir.file("h.fvs"), original.size() - 3); // the index ends the file
    EXPECT_NE(errorOf([&] { Store::open(dir.file("h.fvs")); }).find("index checksum"),
              std::string::npos);
}

TEST(Store, indexIsCompressedToAFractionOfItsEntries) {
    TempDir dir;
    const Volume volume = fovea::testing::seededVolume({100, 30, 20}, VoxelType::U8, 12);
    MemorySource source(volume);
    prepareStore(source, dir.file("i.fvs"), {});
    const Store store = Store::open(dir.file("i.fvs"));
    const uint64_t packed = store.fileSize() - store.header().indexOffset;
    EXPECT_LT(packed * 4, static_cast<uint64_t>(store.header().nodeCount) * kIndexEntrySize);
    EXPECT_EQ(store.header().dataOffset, kHeaderSize);
}

TEST(Store, truncatedWrongMagicAndMissingFilesGiveClearErrors) {
    TempDir dir;
    const Volume volume = fovea::testing::seededVolume({16, 16, 16}, VoxelType::U8, 9);
    MemorySource source(volume);
    prepareStore(source, dir.file("t.fvs"), {});
    const std::string bytes = fovea::testing::readFile(dir.file("t.fvs"));
    fovea::testing::writeFile(dir.file("short.fvs"), bytes.substr(0, bytes.size() - 1));
    EXPECT_NE(errorOf([&] { Store::open(dir.file("short.fvs")); }).find("truncated"),
              std::string::npos);
    fovea::testing::writeFile(dir.file("tiny.fvs"), bytes.substr(0, 100));
    EXPECT_NE(errorOf([&] { Store::open(dir.file("tiny.fvs")); }).find("truncated"),
              std::string::npos);
    std::string magic = bytes;
    magic[0] = 'X';
    fovea::testing::writeFile(dir.file("magic.fvs"), magic);
    EXPECT_NE(errorOf([&] { Store::open(dir.file("magic.fvs")); }).find("magic"),
              std::string::npos);
    EXPECT_NE(errorOf([&] { Store::open(dir.file("absent.fvs")); }).find("cannot open"),
              std::string::npos);
}

TEST(Store, failedPreparationLeavesAnExistingStoreUntouched) {
    TempDir dir;
    const Volume good = fovea::testing::seededVolume({16, 16, 16}, VoxelType::U8, 10);
    MemorySource source(good);
    prepareStore(source, dir.file("keep.fvs"), {});
    const std::string before = fovea::testing::readFile(dir.file("keep.fvs"));
    PrepOptions bad;
    bad.maxError = -1;
    EXPECT_THROW(prepareStore(source, dir.file("keep.fvs"), bad), Error);
    PrepOptions thesis;
    thesis.transform = Transform::Thesis;
    thesis.layout = LayoutParams{8, 16, 11};
    const Volume wide = fovea::testing::seededVolume({16, 16, 16}, VoxelType::I32, 10);
    MemorySource wideSource(wide);
    EXPECT_THROW(prepareStore(wideSource, dir.file("keep.fvs"), thesis), Error);
    EXPECT_EQ(fovea::testing::readFile(dir.file("keep.fvs")), before);
    EXPECT_FALSE(std::filesystem::exists(dir.file("keep.fvs.partial")));
}

TEST(StoreFormat, headerFieldOffsetsAreWhereTheEncoderPutsThem) {
    StoreHeader h;
    h.nodeCount = 0x1111;
    h.indexOffset = 0x2222;
    h.dataOffset = 0x3333;
    h.fileSize = 0x4444;
    h.indexChecksum = 0x5555;
    std::array<uint8_t, kHeaderSize> bytes{};
    encodeHeader(h, bytes);
    auto at = [&](size_t offset) {
        uint64_t v;
        std::memcpy(&v, bytes.data() + offset, 8);
        return v;
    };
    EXPECT_EQ(at(kNodeCountOffset), 0x1111u);
    EXPECT_EQ(at(kIndexOffsetOffset), 0x2222u);
    EXPECT_EQ(at(kDataOffsetOffset), 0x3333u);
    EXPECT_EQ(at(kFileSizeOffset), 0x4444u);
    EXPECT_EQ(at(kIndexChecksumOffset), 0x5555u);
    IndexEntry e;
    e.checksum = 0x6666;
    std::array<uint8_t, kIndexEntrySize> entry{};
    encodeIndexEntry(e, entry);
    uint64_t v;
    std::memcpy(&v, entry.data() + kEntryChecksumOffset, 8);
    EXPECT_EQ(v, 0x6666u);
}
