#include "error.h"
#include "phantoms.h"
#include "reader_util.h"
#include "readers.h"
#include "test_util.h"
#include "volume_writer.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <functional>
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <unistd.h>

namespace fovea {
namespace {

using testing::readFile;
using testing::seededVolume;
using testing::TempDir;
using testing::writeFile;

const VoxelType kAllTypes[] = {VoxelType::U8, VoxelType::I16, VoxelType::U16, VoxelType::I32,
                               VoxelType::F32};
const VoxelType kIntegerTypes[] = {VoxelType::U8, VoxelType::I16, VoxelType::U16, VoxelType::I32};
const Dims kOddSizes[] = {{1, 1, 1}, {17, 3, 250}, {9, 8, 7}};

// The float a seeded f32 volume stands for: exact in f32, and its u16 quantization recovers the
// stored value whenever both extremes are present.
float floatOf(int32_t stored) {
    return static_cast<float>(stored) * 0.5f - 100.0f;
}

// Samples of `volume` as `type` in `endian` order (f32 through floatOf).
std::string encode(const Volume& volume, VoxelType type, Endian endian) {
    const int bpv = voxelTypeBytes(type);
    std::string out(volume.voxels.size() * static_cast<size_t>(bpv), '\0');
    for (size_t i = 0; i < volume.voxels.size(); ++i) {
        uint32_t bits = 0;
        const int32_t v = volume.voxels[i];
        switch (type) {
        case VoxelType::U8:
        case VoxelType::I16:
        case VoxelType::U16:
        case VoxelType::I32:
            bits = static_cast<uint32_t>(v);
            break;
        case VoxelType::F32:
            bits = std::bit_cast<uint32_t>(floatOf(v));
            break;
        }
        for (int b = 0; b < bpv; ++b) {
            const int shift = endian == Endian::Little ? 8 * b : 8 * (bpv - 1 - b);
            out[i * bpv + static_cast<size_t>(b)] = static_cast<char>((bits >> shift) & 0xff);
        }
    }
    return out;
}

// Checks that `source` serves `expected` (a seeded volume of `type`) as physical values.
void expectVolume(VolumeSource& source, const Volume& expected, VoxelType type, double slope = 1.0,
                  double intercept = 0.0) {
    const VolumeInfo& info = source.info();
    ASSERT_EQ(info.dims, expected.info.dims);
    EXPECT_EQ(info.sourceType, type);
    const Volume got = readAll(source);
    ASSERT_EQ(got.voxels.size(), expected.voxels.size());
    if (type != VoxelType::F32) {
        EXPECT_EQ(info.storedType, type);
        EXPECT_DOUBLE_EQ(info.scale, slope);
        EXPECT_DOUBLE_EQ(info.offset, intercept);
        EXPECT_EQ(got.voxels, expected.voxels);
        return;
    }
    EXPECT_EQ(info.storedType, VoxelType::U16);
    int32_t lo = expected.voxels[0], hi = expected.voxels[0];
    for (const int32_t v : expected.voxels) lo = std::min(lo, v), hi = std::max(hi, v);
    const double tolerance = (floatOf(hi) - floatOf(lo)) / 65535.0 * std::fabs(slope) / 2 + 1e-6;
    for (size_t i = 0; i < got.voxels.size(); ++i) {
        const double physical = got.voxels[i] * info.scale + info.offset;
        const double want = floatOf(expected.voxels[i]) * slope + intercept;
        ASSERT_NEAR(physical, want, tolerance) << "voxel " << i;
    }
}

void expectErrorContaining(const std::function<void()>& action, const std::string& text) {
    try {
        action();
        ADD_FAILURE() << "expected an Error containing '" << text << "'";
    } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find(text), std::string::npos)
            << "message: " << e.what() << "\nexpected to contain: " << text;
    }
}

// ---- NIfTI

struct NiftiFields {
    Dims dims{4, 3, 2};
    int16_t rank = 3;
    int16_t dim4 = 1;
    int16_t datatype = 2;
    std::array<float, 3> pixdim{1, 1, 1};
    float voxOffset = 352;
    float slope = 0, intercept = 0;
    const char* magic = "n+1";
    Endian endian = Endian::Little;
};

template <typename T> void put(std::string& h, size_t at, T value, Endian endian) {
    const auto bits = std::bit_cast<std::conditional_t<sizeof(T) == 2, uint16_t, uint32_t>>(value);
    for (size_t b = 0; b < sizeof(T); ++b) {
        const size_t shift = endian == Endian::Little ? 8 * b : 8 * (sizeof(T) - 1 - b);
        h[at + b] = static_cast<char>((bits >> shift) & 0xff);
    }
}

std::string niftiHeader(const NiftiFields& f) {
    std::string h(352, '\0');
    put<int32_t>(h, 0, 348, f.endian);
    const int16_t dim[8] = {f.rank,
                            static_cast<int16_t>(f.dims[0]),
                            static_cast<int16_t>(f.dims[1]),
                            static_cast<int16_t>(f.dims[2]),
                            f.dim4,
                            1,
                            1,
                            1};
    for (int i = 0; i < 8; ++i) put(h, 40 + 2 * i, dim[i], f.endian);
    put(h, 70, f.datatype, f.endian);
    for (int i = 0; i < 3; ++i) put(h, 80 + 4 * i, f.pixdim[i], f.endian);
    put(h, 108, f.voxOffset, f.endian);
    put(h, 112, f.slope, f.endian);
    put(h, 116, f.intercept, f.endian);
    std::memcpy(h.data() + 344, f.magic, std::strlen(f.magic));
    return h;
}

int16_t niftiCode(VoxelType type) {
    switch (type) {
    case VoxelType::U8:
        return 2;
    case VoxelType::I16:
        return 4;
    case VoxelType::I32:
        return 8;
    case VoxelType::F32:
        return 16;
    case VoxelType::U16:
        return 512;
    }
    return 0;
}

TEST(Nifti, roundTripsEveryIntegerTypeThroughWriteNiftiPlainAndGzip) {
    TempDir dir;
    for (const VoxelType type : kIntegerTypes)
        for (const Dims& dims : kOddSizes)
            for (const char* ext : {".nii", ".nii.gz"}) {
                SCOPED_TRACE(std::string(voxelTypeName(type)) + " " + ext + " " +
                             std::to_string(dims[0]) + "x" + std::to_string(dims[1]) + "x" +
                             std::to_string(dims[2]));
                Volume volume = seededVolume(dims, type, 7);
                volume.info.spacing = {0.5, 1.25, 3.0};
                const std::string path = dir.file(std::string("v") + ext);
                writeNifti(path, volume);
                const auto source = openVolume(path);
                expectVolume(*source, volume, type);
                EXPECT_EQ(source->info().spacing, volume.info.spacing);
            }
}

TEST(Nifti, writesGzipWhenTheNameEndsInGz) {
    TempDir dir;
    const Volume volume = seededVolume({8, 8, 8}, VoxelType::U8, 1);
    writeNifti(dir.file("v.nii.gz"), volume);
    const std::string bytes = readFile(dir.file("v.nii.gz"));
    ASSERT_GE(bytes.size(), 2u);
    EXPECT_EQ(static_cast<uint8_t>(bytes[0]), 0x1f);
    EXPECT_EQ(static_cast<uint8_t>(bytes[1]), 0x8b);
}

TEST(Nifti, readsEveryTypeInBothByteOrders) {
    TempDir dir;
    for (const VoxelType type : kAllTypes)
        for (const Endian endian : {Endian::Little, Endian::Big}) {
            SCOPED_TRACE(std::string(voxelTypeName(type)) +
                         (endian == Endian::Big ? " big" : " little"));
            const Volume volume = seededVolume({17, 3, 25}, type, 3);
            NiftiFields f;
            f.dims = volume.info.dims;
            f.datatype = niftiCode(type);
            f.endian = endian;
            const std::string bytes = niftiHeader(f) + encode(volume, type, endian);
            writeFile(dir.file("v.nii"), bytes);
            expectVolume(*openNifti(dir.file("v.nii")), volume, type);
            expectVolume(*parseNiftiBytes(bytes, "v.nii"), volume, type);
            const std::string gz = compressBytes(bytes, Compression::Gzip);
            expectVolume(*parseNiftiBytes(gz, "v.nii.gz"), volume, type);
        }
}

TEST(Nifti, readsScaleSlopeAndInterceptFromHeader) {
    const Volume volume = seededVolume({5, 4, 3}, VoxelType::I16, 2);
    NiftiFields f;
    f.dims = volume.info.dims;
    f.datatype = 4;
    f.slope = 2.5f;
    f.intercept = -1024.0f;
    const auto source =
        parseNiftiBytes(niftiHeader(f) + encode(volume, VoxelType::I16, Endian::Little), "s.nii");
    expectVolume(*source, volume, VoxelType::I16, 2.5, -1024.0);
}

TEST(Nifti, combinesSlopeAndInterceptWithFloatQuantization) {
    const Volume volume = seededVolume({16, 16, 4}, VoxelType::F32, 4);
    NiftiFields f;
    f.dims = volume.info.dims;
    f.datatype = 16;
    f.slope = -3.0f;
    f.intercept = 7.0f;
    const auto source =
        parseNiftiBytes(niftiHeader(f) + encode(volume, VoxelType::F32, Endian::Little), "f.nii");
    expectVolume(*source, volume, VoxelType::F32, -3.0, 7.0);
}

TEST(Nifti, slopeZeroMeansNoScaling) {
    NiftiFields f;
    f.slope = 0.0f;
    f.intercept = 55.0f;
    const auto source = parseNiftiBytes(niftiHeader(f) + std::string(24, '\1'), "z.nii");
    EXPECT_EQ(source->info().scale, 1.0);
    EXPECT_EQ(source->info().offset, 0.0);
}

TEST(Nifti, spacingIsAbsolutePixdimAndZeroOrNanBecomesOneMillimetre) {
    NiftiFields f;
    f.pixdim = {-0.75f, 0.0f, std::nanf("")};
    const auto source = parseNiftiBytes(niftiHeader(f) + std::string(24, '\0'), "p.nii");
    EXPECT_EQ(source->info().spacing, (Spacing{0.75, 1.0, 1.0}));
}

TEST(Nifti, acceptsTwoDimensionsAsOneSliceAndFourWithOneVolume) {
    NiftiFields f;
    f.rank = 2;
    f.dims = {4, 3, 99};
    EXPECT_EQ(parseNiftiBytes(niftiHeader(f) + std::string(12, '\0'), "2d.nii")->info().dims,
              (Dims{4, 3, 1}));
    f.rank = 4;
    f.dims = {4, 3, 2};
    EXPECT_EQ(parseNiftiBytes(niftiHeader(f) + std::string(24, '\0'), "4d.nii")->info().dims,
              (Dims{4, 3, 2}));
    f.dim4 = 5;
    expectErrorContaining(
        [&] { parseNiftiBytes(niftiHeader(f) + std::string(120, '\0'), "t.nii"); }, "dim[4] is 5");
}

TEST(Nifti, describesItselfWithFormatAndFileName) {
    TempDir dir;
    writeNifti(dir.file("head.nii.gz"), seededVolume({2, 2, 2}, VoxelType::U8, 1));
    EXPECT_EQ(openNifti(dir.file("head.nii.gz"))->info().description, "NIfTI-1 head.nii.gz");
}

TEST(Nifti, rejectsTruncatedHeader) {
    NiftiFields f;
    const std::string header = niftiHeader(f);
    expectErrorContaining([&] { parseNiftiBytes(header.substr(0, 200), "t.nii"); },
                          "t.nii: truncated header: 200 of 348 bytes");
    expectErrorContaining(
        [&] {
            parseNiftiBytes(compressBytes(header.substr(0, 100), Compression::Gzip), "t.nii.gz");
        },
        "truncated header");
}

TEST(Nifti, rejectsTruncatedDataAtOpenTime) {
    TempDir dir;
    NiftiFields f; // 4x3x2 u8: 24 bytes of voxels
    writeFile(dir.file("t.nii"), niftiHeader(f) + std::string(20, '\0'));
    expectErrorContaining([&] { openNifti(dir.file("t.nii")); },
                          "truncated: expected 24 bytes of voxel data, found 20");
    writeFile(dir.file("t.nii.gz"),
              compressBytes(niftiHeader(f) + std::string(10, '\0'), Compression::Gzip));
    expectErrorContaining([&] { openNifti(dir.file("t.nii.gz")); },
                          "truncated: expected 24 bytes of voxel data, found 10");
}

TEST(Nifti, rejectsWrongMagicAndHdrImgPairs) {
    NiftiFields f;
    f.magic = "xyz";
    expectErrorContaining([&] { parseNiftiBytes(niftiHeader(f) + std::string(24, '\0'), "m.nii"); },
                          "wrong magic");
    f.magic = "ni1";
    expectErrorContaining([&] { parseNiftiBytes(niftiHeader(f) + std::string(24, '\0'), "m.hdr"); },
                          ".hdr/.img pair");
    expectErrorContaining([&] { parseNiftiBytes(std::string(400, 'x'), "junk.nii"); },
                          "not a NIfTI-1 file: sizeof_hdr");
}

TEST(Nifti, rejectsZeroAndNegativeDims) {
    NiftiFields f;
    f.dims = {181, 217, 0};
    expectErrorContaining([&] { parseNiftiBytes(niftiHeader(f), "head.nii"); },
                          "head.nii: dims 181x217x0: a dimension is zero");
    f.dims = {181, -2, 5};
    expectErrorContaining([&] { parseNiftiBytes(niftiHeader(f), "head.nii"); }, "negative");
}

TEST(Nifti, rejectsDimsBeyondWhatTheBuildSupportsWithoutAllocating) {
    NiftiFields f;
    f.dims = {32767, 32767, 32767};
    f.datatype = 8;
    expectErrorContaining([&] { parseNiftiBytes(niftiHeader(f), "big.nii"); },
                          "more than this build supports");
    f.dims = {32767, 32767, 1000}; // accepted dims, but the data is not there
    expectErrorContaining([&] { parseNiftiBytes(niftiHeader(f), "big.nii"); }, "truncated");
    expectErrorContaining(
        [&] { parseNiftiBytes(compressBytes(niftiHeader(f), Compression::Gzip), "big.nii.gz"); },
        "truncated");
}

TEST(Nifti, rejectsUnsupportedDatatypesByCodeAndName) {
    NiftiFields f;
    for (const auto& [code, name] : {std::pair<int16_t, const char*>{64, "float64"},
                                     {32, "complex64"},
                                     {128, "rgb24"},
                                     {256, "int8"},
                                     {3, "unknown"}}) {
        f.datatype = code;
        expectErrorContaining(
            [&] { parseNiftiBytes(niftiHeader(f) + std::string(400, '\0'), "d.nii"); },
            fmt::format("unsupported datatype {} ({})", code, name));
    }
}

TEST(Nifti, rejectsVoxOffsetInsideTheHeader) {
    NiftiFields f;
    f.voxOffset = 100;
    expectErrorContaining([&] { parseNiftiBytes(niftiHeader(f) + std::string(24, '\0'), "o.nii"); },
                          "vox_offset");
}

TEST(Nifti, rejectsCorruptGzip) {
    TempDir dir;
    NiftiFields f;
    std::string gz = compressBytes(niftiHeader(f) + std::string(24, '\0'), Compression::Gzip);
    for (size_t i = 12; i < gz.size() - 8; ++i) gz[i] = static_cast<char>(0xff);
    writeFile(dir.file("c.nii.gz"), gz);
    EXPECT_THROW(openNifti(dir.file("c.nii.gz")), Error);
}

TEST(Nifti, opensTheMriHeadCh2) {
    const auto path = testing::mriPath("ch2.nii.gz");
    if (!path) GTEST_SKIP() << "mricron-data not installed";
    const auto source = openVolume(*path);
    const VolumeInfo& info = source->info();
    EXPECT_EQ(info.dims, (Dims{181, 217, 181}));
    EXPECT_EQ(info.sourceType, VoxelType::U8);
    EXPECT_EQ(info.storedType, VoxelType::U8);
    EXPECT_EQ(info.spacing, (Spacing{1.0, 1.0, 1.0}));
    EXPECT_EQ(info.scale, 1.0);
    EXPECT_EQ(info.offset, 0.0);
    EXPECT_EQ(info.description, "NIfTI-1 ch2.nii.gz");
    const Volume volume = readAll(*source);
    int64_t sum = 0;
    int32_t hi = 0;
    for (const int32_t v : volume.voxels) sum += v, hi = std::max(hi, v);
    EXPECT_EQ(sum, 317151210); // checked against an independent decode of the file
    EXPECT_EQ(hi, 254);
    EXPECT_EQ(volume.at(90, 108, 90), 33);
    // A sub-box equals the same region of the whole read.
    const Box box{{50, 60, 70}, {31, 17, 9}};
    std::vector<int32_t> part(31 * 17 * 9);
    source->readBox(box, part);
    size_t i = 0;
    for (int64_t z = 0; z < 9; ++z)
        for (int64_t y = 0; y < 17; ++y)
            for (int64_t x = 0; x < 31; ++x)
                ASSERT_EQ(part[i++], volume.at(50 + x, 60 + y, 70 + z));
}

TEST(Nifti, opensTheMriHeadCh2Better) {
    const auto path = testing::mriPath("ch2better.nii.gz");
    if (!path) GTEST_SKIP() << "mricron-data not installed";
    const auto source = openVolume(*path);
    const VolumeInfo& info = source->info();
    EXPECT_EQ(info.dims, (Dims{301, 370, 316}));
    EXPECT_EQ(info.sourceType, VoxelType::U8);
    EXPECT_EQ(info.spacing, (Spacing{0.5, 0.5, 0.5}));
    const Volume volume = readAll(*source);
    int64_t sum = 0;
    for (const int32_t v : volume.voxels) sum += v;
    EXPECT_EQ(sum, 1222013263);
}

// ---- NRRD

struct NrrdOptions {
    VoxelType type = VoxelType::U16;
    Endian endian = Endian::Little;
    bool gzip = false;
    bool detached = false;
    std::string typeName; // overrides the default spelling
    std::string extra;    // more header lines
};

std::string nrrdTypeName(VoxelType type) {
    switch (type) {
    case VoxelType::U8:
        return "uchar";
    case VoxelType::I16:
        return "short";
    case VoxelType::U16:
        return "ushort";
    case VoxelType::I32:
        return "int";
    case VoxelType::F32:
        return "float";
    }
    return "";
}

// Writes header (and data, attached or in "<name>.raw[.gz]"), returns the header's path.
std::string writeNrrd(const TempDir& dir, const std::string& name, const Volume& volume,
                      const NrrdOptions& o) {
    const Dims& d = volume.info.dims;
    std::string data = encode(volume, o.type, o.endian);
    if (o.gzip) data = compressBytes(data, Compression::Gzip);
    std::string header = "NRRD0004\n# written by test_readers\n";
    header += "type: " + (o.typeName.empty() ? nrrdTypeName(o.type) : o.typeName) + "\n";
    header += "dimension: 3\n";
    header += fmt::format("sizes: {} {} {}\n", d[0], d[1], d[2]);
    header += fmt::format("spacings: {} {} {}\n", volume.info.spacing[0], volume.info.spacing[1],
                          volume.info.spacing[2]);
    header += std::string("endian: ") + (o.endian == Endian::Big ? "big" : "little") + "\n";
    header += std::string("encoding: ") + (o.gzip ? "gzip" : "raw") + "\n";
    header += o.extra;
    if (o.detached) {
        const std::string dataName = name + (o.gzip ? ".raw.gz" : ".raw");
        header += "data file: " + dataName + "\n";
        writeFile(dir.file(dataName), data);
        writeFile(dir.file(name + ".nhdr"), header);
        return dir.file(name + ".nhdr");
    }
    writeFile(dir.file(name + ".nrrd"), header + "\n" + data);
    return dir.file(name + ".nrrd");
}

TEST(Nrrd, roundTripsEveryTypeEndianEncodingAndAttachment) {
    TempDir dir;
    for (const VoxelType type : kAllTypes)
        for (const Endian endian : {Endian::Little, Endian::Big})
            for (const bool gzip : {false, true})
                for (const bool detached : {false, true})
                    for (const Dims& dims : kOddSizes) {
                        SCOPED_TRACE(fmt::format(
                            "{} {} {} {} {}x{}x{}", voxelTypeName(type),
                            endian == Endian::Big ? "big" : "little", gzip ? "gzip" : "raw",
                            detached ? "detached" : "attached", dims[0], dims[1], dims[2]));
                        Volume volume = seededVolume(dims, type, 11);
                        volume.info.spacing = {0.5, 2.0, 1.5};
                        NrrdOptions o;
                        o.type = type;
                        o.endian = endian;
                        o.gzip = gzip;
                        o.detached = detached;
                        const std::string path = writeNrrd(dir, "v", volume, o);
                        const auto source = openVolume(path);
                        expectVolume(*source, volume, type);
                        EXPECT_EQ(source->info().spacing, volume.info.spacing);
                        if (!detached)
                            expectVolume(*parseNrrdBytes(readFile(path), "v.nrrd"), volume, type);
                    }
}

TEST(Nrrd, acceptsEveryUsualTypeSpelling) {
    TempDir dir;
    const std::pair<VoxelType, std::vector<std::string>> spellings[] = {
        {VoxelType::U8, {"uchar", "unsigned char", "uint8", "uint8_t"}},
        {VoxelType::I16,
         {"short", "short int", "signed short", "signed short int", "int16", "int16_t"}},
        {VoxelType::U16, {"ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"}},
        {VoxelType::I32, {"int", "signed int", "int32", "int32_t"}},
        {VoxelType::F32, {"float"}},
    };
    for (const auto& [type, names] : spellings)
        for (const std::string& name : names) {
            SCOPED_TRACE(name);
            const Volume volume = seededVolume({3, 4, 5}, type, 5);
            NrrdOptions o;
            o.type = type;
            o.typeName = name;
            expectVolume(*openNrrd(writeNrrd(dir, "t", volume, o)), volume, type);
        }
}

TEST(Nrrd, spacingIsTheLengthOfEachSpaceDirection) {
    const std::string header = "NRRD0005\ntype: uint8\ndimension: 3\nsizes: 2 2 2\n"
                               "space: left-posterior-superior\n"
                               "space directions: (0,0.8,0) (0.6,0,0.8) (0, 0, -2.5)\n"
                               "encoding: raw\n\n";
    const auto source = parseNrrdBytes(header + std::string(8, '\0'), "d.nrrd");
    const Spacing& s = source->info().spacing;
    EXPECT_NEAR(s[0], 0.8, 1e-12);
    EXPECT_NEAR(s[1], 1.0, 1e-12);
    EXPECT_NEAR(s[2], 2.5, 1e-12);
}

TEST(Nrrd, readsTwoDimensionsAsOneSlice) {
    const std::string header = "NRRD0004\ntype: uchar\ndimension: 2\nsizes: 3 2\nencoding: raw\n\n";
    EXPECT_EQ(parseNrrdBytes(header + "abcdef", "s.nrrd")->info().dims, (Dims{3, 2, 1}));
}

TEST(Nrrd, honoursByteSkipAndLineSkipOfDetachedData) {
    TempDir dir;
    const Volume volume = seededVolume({5, 4, 3}, VoxelType::U16, 9);
    const std::string data = encode(volume, VoxelType::U16, Endian::Little);
    writeFile(dir.file("d.raw"), "first line\nsecond\n" + std::string(7, 'x') + data);
    writeFile(dir.file("a.nhdr"), "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 5 4 3\n"
                                  "endian: little\nencoding: raw\nline skip: 2\nbyte skip: 7\n"
                                  "data file: d.raw\n");
    expectVolume(*openNrrd(dir.file("a.nhdr")), volume, VoxelType::U16);
    writeFile(dir.file("b.nhdr"), "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 5 4 3\n"
                                  "endian: little\nencoding: raw\nbyte skip: -1\n"
                                  "data file: d.raw\n");
    expectVolume(*openNrrd(dir.file("b.nhdr")), volume, VoxelType::U16);
}

TEST(Nrrd, resolvesDetachedDataRelativeToTheHeadersFolder) {
    TempDir dir;
    std::filesystem::create_directories(dir.path() / "headers");
    const Volume volume = seededVolume({4, 4, 4}, VoxelType::U8, 1);
    writeFile(dir.file("data.raw"), encode(volume, VoxelType::U8, Endian::Little));
    writeFile(dir.file("headers/h.nhdr"), "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\n"
                                          "encoding: raw\ndata file: ../data.raw\n");
    expectVolume(*openVolume(dir.file("headers/h.nhdr")), volume, VoxelType::U8);
}

TEST(Nrrd, rejectsBadInputsWithTheReason) {
    TempDir dir;
    const std::string base = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\n";
    const auto parse = [](const std::string& text) { parseNrrdBytes(text, "bad.nrrd"); };
    expectErrorContaining(
        [&] { parse("NRRDXXXX\n" + base.substr(9) + "encoding: raw\n\n12345678"); }, "wrong magic");
    for (const char* encoding : {"ascii", "hex", "bzip2", "text"})
        expectErrorContaining([&] { parse(base + "encoding: " + encoding + "\n\n12345678"); },
                              fmt::format("unsupported encoding '{}'", encoding));
    expectErrorContaining([&] { parse(base + "encoding: zebra\n\n12345678"); },
                          "unsupported encoding 'zebra'");
    expectErrorContaining([&] { parse(base + "encoding: raw\n\n1234"); },
                          "truncated: expected 8 bytes of voxel data, found 4");
    expectErrorContaining(
        [&] {
            parse("NRRD0004\ntype: double\ndimension: 3\nsizes: 2 2 2\n"
                  "encoding: raw\n\n");
        },
        "unsupported type 'double'");
    expectErrorContaining(
        [&] {
            parse("NRRD0004\ntype: uchar\ndimension: 4\nsizes: 3 2 2 2\n"
                  "encoding: raw\n\n");
        },
        "dimension 4");
    expectErrorContaining(
        [&] {
            parse("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2\n"
                  "encoding: raw\n\n");
        },
        "sizes has 2 values for dimension 3");
    expectErrorContaining(
        [&] {
            parse("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 0 2\n"
                  "encoding: raw\n\n");
        },
        "a dimension is zero");
    expectErrorContaining(
        [&] {
            parse("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 -3 2\n"
                  "encoding: raw\n\n");
        },
        "a dimension is negative");
    // Each axis 2^22: the voxel count would overflow 64 bits; refused before any arithmetic.
    expectErrorContaining(
        [&] {
            parse("NRRD0004\ntype: int\ndimension: 3\n"
                  "sizes: 4194304 4194304 4194304\nencoding: raw\n\n");
        },
        "an axis exceeds the supported");
    expectErrorContaining(
        [&] {
            parse("NRRD0004\ntype: int\ndimension: 3\n"
                  "sizes: 1048576 1048576 1048576\nencoding: raw\n\n");
        },
        "more than this build supports");
    expectErrorContaining([&] { parse("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\n\n"); },
                          "missing field 'encoding'");
    expectErrorContaining([&] { parse(base + "encoding: raw\ndata file: x.raw\n\n"); },
                          "not read when parsing from memory");
    writeFile(dir.file("m.nhdr"), base + "encoding: raw\ndata file: missing.raw\n");
    expectErrorContaining([&] { openNrrd(dir.file("m.nhdr")); }, "missing.raw not found");
    writeFile(dir.file("g.nrrd"),
              base + "encoding: gzip\n\n" + compressBytes("1234", Compression::Gzip));
    expectErrorContaining([&] { openNrrd(dir.file("g.nrrd")); },
                          "truncated: expected 8 bytes of voxel data, found 4");
}

// ---- MetaImage

struct MetaOptions {
    VoxelType type = VoxelType::U16;
    bool msb = false;
    bool compressed = false;
    bool detached = false;
    std::string sizeKey = "ElementSpacing";
};

std::string metaTypeName(VoxelType type) {
    switch (type) {
    case VoxelType::U8:
        return "MET_UCHAR";
    case VoxelType::I16:
        return "MET_SHORT";
    case VoxelType::U16:
        return "MET_USHORT";
    case VoxelType::I32:
        return "MET_INT";
    case VoxelType::F32:
        return "MET_FLOAT";
    }
    return "";
}

std::string writeMeta(const TempDir& dir, const std::string& name, const Volume& volume,
                      const MetaOptions& o) {
    const Dims& d = volume.info.dims;
    std::string data = encode(volume, o.type, o.msb ? Endian::Big : Endian::Little);
    std::string header = "ObjectType = Image\nNDims = 3\n";
    header += fmt::format("DimSize = {} {} {}\n", d[0], d[1], d[2]);
    header += fmt::format("{} = {} {} {}\n", o.sizeKey, volume.info.spacing[0],
                          volume.info.spacing[1], volume.info.spacing[2]);
    header += std::string("BinaryData = True\nBinaryDataByteOrderMSB = ") +
              (o.msb ? "True" : "False") + "\n";
    if (o.compressed) {
        data = compressBytes(data, Compression::Zlib);
        header += fmt::format("CompressedData = True\nCompressedDataSize = {}\n", data.size());
    }
    header += "ElementType = " + metaTypeName(o.type) + "\n";
    if (o.detached) {
        const std::string dataName = name + (o.compressed ? ".zraw" : ".raw");
        writeFile(dir.file(dataName), data);
        writeFile(dir.file(name + ".mhd"), header + "ElementDataFile = " + dataName + "\n");
        return dir.file(name + ".mhd");
    }
    writeFile(dir.file(name + ".mha"), header + "ElementDataFile = LOCAL\n" + data);
    return dir.file(name + ".mha");
}

TEST(MetaImage, roundTripsEveryTypeByteOrderCompressionAndAttachment) {
    TempDir dir;
    for (const VoxelType type : kAllTypes)
        for (const bool msb : {false, true})
            for (const bool compressed : {false, true})
                for (const bool detached : {false, true})
                    for (const Dims& dims : kOddSizes) {
                        SCOPED_TRACE(fmt::format("{} msb={} compressed={} detached={} {}x{}x{}",
                                                 voxelTypeName(type), msb, compressed, detached,
                                                 dims[0], dims[1], dims[2]));
                        Volume volume = seededVolume(dims, type, 13);
                        volume.info.spacing = {1.5, 0.25, 4.0};
                        MetaOptions o;
                        o.type = type;
                        o.msb = msb;
                        o.compressed = compressed;
                        o.detached = detached;
                        const std::string path = writeMeta(dir, "v", volume, o);
                        const auto source = openVolume(path);
                        expectVolume(*source, volume, type);
                        EXPECT_EQ(source->info().spacing, volume.info.spacing);
                        if (!detached)
                            expectVolume(*parseMetaImageBytes(readFile(path), "v.mha"), volume,
                                         type);
                    }
}

TEST(MetaImage, takesSpacingFromElementSizeWhenElementSpacingIsAbsent) {
    TempDir dir;
    Volume volume = seededVolume({3, 3, 3}, VoxelType::U8, 1);
    volume.info.spacing = {2.0, 3.0, 4.0};
    MetaOptions o;
    o.type = VoxelType::U8;
    o.sizeKey = "ElementSize";
    EXPECT_EQ(openMetaImage(writeMeta(dir, "e", volume, o))->info().spacing, volume.info.spacing);
}

TEST(MetaImage, skipsHeaderSizeBytesAndFindsDataAtTheEndWithMinusOne) {
    TempDir dir;
    const Volume volume = seededVolume({6, 5, 4}, VoxelType::I16, 3);
    writeFile(dir.file("d.raw"),
              std::string(100, 'h') + encode(volume, VoxelType::I16, Endian::Little));
    const std::string header = "NDims = 3\nDimSize = 6 5 4\nElementType = MET_SHORT\n";
    writeFile(dir.file("a.mhd"), header + "HeaderSize = 100\nElementDataFile = d.raw\n");
    expectVolume(*openMetaImage(dir.file("a.mhd")), volume, VoxelType::I16);
    writeFile(dir.file("b.mhd"), header + "HeaderSize = -1\nElementDataFile = d.raw\n");
    expectVolume(*openMetaImage(dir.file("b.mhd")), volume, VoxelType::I16);
}

TEST(MetaImage, rejectsBadInputsWithTheReason) {
    TempDir dir;
    const auto parse = [](const std::string& text) { parseMetaImageBytes(text, "bad.mha"); };
    const std::string base = "NDims = 3\nDimSize = 2 2 2\n";
    expectErrorContaining(
        [&] { parse(base + "ElementType = MET_DOUBLE\nElementDataFile = LOCAL\n"); },
        "unsupported ElementType 'MET_DOUBLE'");
    expectErrorContaining(
        [&] { parse(base + "ElementType = MET_UCHAR\nElementDataFile = LOCAL\n1234"); },
        "truncated: expected 8 bytes of voxel data, found 4");
    expectErrorContaining(
        [&] {
            parse("NDims = 4\nDimSize = 2 2 2 2\nElementType = MET_UCHAR\n"
                  "ElementDataFile = LOCAL\n");
        },
        "NDims 4");
    expectErrorContaining(
        [&] {
            parse("NDims = 3\nDimSize = 0 2 2\nElementType = MET_UCHAR\n"
                  "ElementDataFile = LOCAL\n");
        },
        "a dimension is zero");
    expectErrorContaining([&] { parse(base + "ElementDataFile = LOCAL\n"); },
                          "missing key ElementType");
    expectErrorContaining([&] { parse(base + "ElementType = MET_UCHAR\n"); },
                          "missing key ElementDataFile");
    expectErrorContaining([&] { parse("\x89PNG\r\n\x1a\n"); }, "expected 'Key = Value'");
    expectErrorContaining(
        [&] {
            parse(base + "ElementType = MET_UCHAR\nCompressedData = True\n"
                         "ElementDataFile = LOCAL\nnot zlib at all");
        },
        "corrupt compressed data");
    expectErrorContaining(
        [&] { parse(base + "ElementType = MET_UCHAR\nElementDataFile = x.raw\n"); },
        "not read when parsing from memory");
    writeFile(dir.file("m.mhd"), base + "ElementType = MET_UCHAR\nElementDataFile = gone.raw\n");
    expectErrorContaining([&] { openMetaImage(dir.file("m.mhd")); }, "gone.raw not found");
}

// ---- raw + JSON

TEST(RawJson, roundTripsEveryIntegerTypeThroughWriteRawJson) {
    TempDir dir;
    for (const VoxelType type : kIntegerTypes)
        for (const Dims& dims : kOddSizes) {
            SCOPED_TRACE(
                fmt::format("{} {}x{}x{}", voxelTypeName(type), dims[0], dims[1], dims[2]));
            Volume volume = seededVolume(dims, type, 17);
            volume.info.spacing = {0.3, 0.6, 0.9};
            volume.info.scale = 0.5;
            volume.info.offset = -12.0;
            writeRawJson(dir.file("v.json"), volume);
            EXPECT_TRUE(std::filesystem::exists(dir.file("v.raw")));
            const auto source = openVolume(dir.file("v.json"));
            expectVolume(*source, volume, type, 0.5, -12.0);
            EXPECT_EQ(source->info().spacing, volume.info.spacing);
        }
}

TEST(RawJson, readsFloatAndBigEndianDataWithOffset) {
    TempDir dir;
    for (const VoxelType type : kAllTypes)
        for (const Endian endian : {Endian::Little, Endian::Big}) {
            SCOPED_TRACE(fmt::format("{} {}", voxelTypeName(type), endian == Endian::Big));
            const Volume volume = seededVolume({7, 6, 5}, type, 19);
            writeFile(dir.file("data.bin"), "HEADER" + encode(volume, type, endian));
            writeFile(dir.file("s.json"),
                      fmt::format(R"({{"dims":[7,6,5],"type":"{}","endian":"{}","data":"data.bin",)"
                                  R"("offset":6,"unknown":{{"nested":[1,2]}}}})",
                                  voxelTypeName(type), endian == Endian::Big ? "big" : "little"));
            expectVolume(*openRawJson(dir.file("s.json")), volume, type);
        }
}

TEST(RawJson, defaultsDataToTheSidecarNameWithRawAndSpacingToOne) {
    TempDir dir;
    writeFile(dir.file("x.raw"), std::string(8, '\3'));
    writeFile(dir.file("x.json"), R"({"dims":[2,2,2],"type":"u8"})");
    const auto source = openRawJson(dir.file("x.json"));
    EXPECT_EQ(source->info().spacing, (Spacing{1, 1, 1}));
    EXPECT_EQ(source->info().description, "raw+JSON x.json");
}

TEST(RawJson, rejectsBadSidecarsWithTheReason) {
    TempDir dir;
    const std::string raw(64, '\0');
    const auto parse = [&](const std::string& json) { parseRawJsonBytes(json, raw, "s.json"); };
    expectErrorContaining([&] { parse(R"({"type":"u8"})"); }, "missing key \"dims\"");
    expectErrorContaining([&] { parse(R"({"dims":[4,4,4]})"); }, "missing key \"type\"");
    expectErrorContaining([&] { parse(R"({"dims":[4,4,4],"type":"f64"})"); },
                          "unsupported type \"f64\"");
    expectErrorContaining([&] { parse(R"({"dims":[4,4,4.5],"type":"u8"})"); },
                          "must hold integers");
    expectErrorContaining([&] { parse(R"({"dims":[4,0,4],"type":"u8"})"); }, "a dimension is zero");
    expectErrorContaining([&] { parse(R"({"dims":[4,4,-4],"type":"u8"})"); },
                          "a dimension is negative");
    expectErrorContaining([&] { parse(R"({"dims":[18446744073709551615,2,2],"type":"u8"})"); },
                          "too large");
    expectErrorContaining([&] { parse(R"({"dims":[8,8,8],"type":"u8"})"); },
                          "truncated: expected 512 bytes of voxel data, found 64");
    expectErrorContaining([&] { parse(R"({"dims":[4,4,4],"type":"u8","endian":"middle"})"); },
                          "\"endian\"");
    expectErrorContaining([&] { parse(R"({"dims":[4,4,4],"type":"u8","offset":-1})"); },
                          "negative");
    expectErrorContaining([&] { parse("{\"dims\":[4,4"); }, "not valid JSON");
    expectErrorContaining([&] { parse("[1,2,3]"); }, "expected a JSON object");
    writeFile(dir.file("n.json"), R"({"dims":[2,2,2],"type":"u8","data":"nowhere.raw"})");
    expectErrorContaining([&] { openRawJson(dir.file("n.json")); }, "nowhere.raw not found");
}

TEST(RawJson, streamingWriterWritesAPhantomThatReadsBackIdentically) {
    TempDir dir;
    const auto phantom = makePhantom(parsePhantomSpec("shepp-logan:33x20x41:u16"));
    writeRawJson(dir.file("p.json"), *phantom);
    EXPECT_EQ(std::filesystem::file_size(dir.file("p.raw")), 33u * 20 * 41 * 2);
    const Volume expected = readAll(*phantom);
    expectVolume(*openRawJson(dir.file("p.json")), expected, VoxelType::U16);
}

TEST(OpenVolume, rejectsUnknownExtensions) {
    expectErrorContaining([] { openVolume("scan.dcm"); }, "scan.dcm: unknown volume format");
}

// ---- RawFileSource

TEST(RawFileSource, readsFromDiskOnEveryBoxRatherThanACopyInMemory) {
    TempDir dir;
    const Volume volume = seededVolume({10, 9, 8}, VoxelType::U16, 23);
    const std::string path = dir.file("d.raw");
    writeFile(path, encode(volume, VoxelType::U16, Endian::Little));
    VolumeInfo info;
    info.dims = volume.info.dims;
    info.sourceType = VoxelType::U16;
    RawFileSource source(path, 0, info, Endian::Little);
    expectVolume(source, volume, VoxelType::U16);
    // Change one voxel on disk: the next read sees it, so nothing was cached.
    const int fd = ::open(path.c_str(), O_WRONLY);
    ASSERT_GE(fd, 0);
    const uint8_t bytes[2] = {0x34, 0x12};
    ASSERT_EQ(::pwrite(fd, bytes, 2, 2 * volume.index(3, 4, 5)), 2);
    ::close(fd);
    std::vector<int32_t> one(1);
    source.readBox(Box{{3, 4, 5}, {1, 1, 1}}, one);
    EXPECT_EQ(one[0], 0x1234);
}

TEST(RawFileSource, aSubBoxEqualsTheSameRegionOfAWholeRead) {
    TempDir dir;
    for (const VoxelType type : kAllTypes)
        for (const Endian endian : {Endian::Little, Endian::Big}) {
            SCOPED_TRACE(fmt::format("{} {}", voxelTypeName(type), endian == Endian::Big));
            const Volume volume = seededVolume({17, 13, 11}, type, 29);
            const std::string path = dir.file("s.raw");
            writeFile(path, "pad" + encode(volume, type, endian));
            VolumeInfo info;
            info.dims = volume.info.dims;
            info.sourceType = type;
            RawFileSource source(path, 3, info, endian);
            const Volume whole = readAll(source);
            for (const Box& box : {Box{{0, 0, 0}, {17, 13, 11}}, Box{{3, 2, 1}, {5, 7, 9}},
                                   Box{{0, 4, 2}, {17, 3, 4}}, Box{{16, 12, 10}, {1, 1, 1}},
                                   Box{{0, 0, 5}, {17, 13, 2}}, Box{{4, 0, 0}, {13, 13, 1}}}) {
                std::vector<int32_t> part(
                    static_cast<size_t>(box.size[0] * box.size[1] * box.size[2]));
                source.readBox(box, part);
                size_t i = 0;
                for (int64_t z = 0; z < box.size[2]; ++z)
                    for (int64_t y = 0; y < box.size[1]; ++y)
                        for (int64_t x = 0; x < box.size[0]; ++x)
                            ASSERT_EQ(part[i++], whole.at(box.origin[0] + x, box.origin[1] + y,
                                                          box.origin[2] + z));
            }
        }
}

long maxResidentKiB() {
    rusage usage{};
    getrusage(RUSAGE_SELF, &usage);
    return usage.ru_maxrss;
}

TEST(RawFileSource, readsBoxesOfAFourGibibyteFileWithBoundedMemory) {
    TempDir dir;
    const Dims dims{2048, 1024, 1024}; // u16: 4 GiB, sparse on disk
    const std::string raw = dir.file("big.raw");
    {
        const int fd = ::open(raw.c_str(), O_CREAT | O_WRONLY | O_TRUNC, 0644);
        ASSERT_GE(fd, 0);
        ASSERT_EQ(::ftruncate(fd, int64_t{2} * dims[0] * dims[1] * dims[2]), 0);
        // A marker value at a few voxels: value = (x + y + z) & 0xffff.
        for (const Dims p : {Dims{0, 0, 0}, Dims{2047, 1023, 1023}, Dims{1000, 500, 700}}) {
            const uint16_t v = static_cast<uint16_t>((p[0] + p[1] + p[2]) & 0xffff);
            const int64_t at = 2 * ((p[2] * dims[1] + p[1]) * dims[0] + p[0]);
            ASSERT_EQ(::pwrite(fd, &v, 2, at), 2);
        }
        ::close(fd);
    }
    writeFile(dir.file("big.json"), R"({"dims":[2048,1024,1024],"type":"u16"})");
    const long before = maxResidentKiB();
    const auto source = openVolume(dir.file("big.json"));
    for (const Dims p : {Dims{0, 0, 0}, Dims{2047, 1023, 1023}, Dims{1000, 500, 700}}) {
        std::vector<int32_t> box(4 * 4 * 4);
        const Dims origin{std::min<int64_t>(p[0], dims[0] - 4),
                          std::min<int64_t>(p[1], dims[1] - 4),
                          std::min<int64_t>(p[2], dims[2] - 4)};
        source->readBox(Box{origin, {4, 4, 4}}, box);
        const size_t i =
            static_cast<size_t>(((p[2] - origin[2]) * 4 + p[1] - origin[1]) * 4 + p[0] - origin[0]);
        EXPECT_EQ(box[i], (p[0] + p[1] + p[2]) & 0xffff);
    }
    // A slab of 16 whole slices (64 MiB of file) costs the box's int32s and one bounded buffer.
    std::vector<int32_t> slab(static_cast<size_t>(dims[0] * dims[1] * 16));
    source->readBox(Box{{0, 0, 690}, {dims[0], dims[1], 16}}, slab);
    EXPECT_EQ(slab[static_cast<size_t>((10 * dims[1] + 500) * dims[0] + 1000)], 2200);
    EXPECT_LT(maxResidentKiB() - before, 512 * 1024) << "resident memory grew past 512 MiB";
}

TEST(RawFileSource, rejectsBoxesOutsideTheVolume) {
    TempDir dir;
    writeFile(dir.file("s.raw"), std::string(8, '\0'));
    VolumeInfo info;
    info.dims = {2, 2, 2};
    RawFileSource source(dir.file("s.raw"), 0, info, Endian::Little);
    std::vector<int32_t> out(8);
    EXPECT_THROW(source.readBox(Box{{1, 0, 0}, {2, 2, 2}}, out), Error);
    std::vector<int32_t> small(4);
    EXPECT_THROW(source.readBox(Box{{0, 0, 0}, {2, 2, 2}}, small), Error);
}

TEST(FloatMapping, mapsNonFiniteValuesToTheEndsOfTheRange) {
    const float values[] = {1.0f, std::nanf(""), 3.0f, INFINITY, -INFINITY, 2.0f};
    std::string bytes(sizeof(values), '\0');
    std::memcpy(bytes.data(), values, sizeof(values));
    const auto source = parseRawJsonBytes(R"({"dims":[6,1,1],"type":"f32"})", bytes, "n.json");
    const Volume v = readAll(*source);
    EXPECT_EQ(v.voxels, (std::vector<int32_t>{0, 0, 65535, 65535, 0, 32768}));
    EXPECT_DOUBLE_EQ(source->info().offset, 1.0);
    EXPECT_DOUBLE_EQ(source->info().scale, 2.0 / 65535.0);
}

TEST(FloatMapping, aSingleValuedVolumeStoresZerosWithAUsableScale) {
    const float values[] = {4.5f, 4.5f};
    std::string bytes(sizeof(values), '\0');
    std::memcpy(bytes.data(), values, sizeof(values));
    const auto source = parseRawJsonBytes(R"({"dims":[2,1,1],"type":"f32"})", bytes, "c.json");
    EXPECT_EQ(readAll(*source).voxels, (std::vector<int32_t>{0, 0}));
    EXPECT_EQ(source->info().offset, 4.5);
    EXPECT_NE(source->info().scale, 0.0);
}

TEST(Inflate, stopsAtTheExpectedSizeOfABomb) {
    // 64 MiB of zeros compresses to ~64 KiB; asking for 1 MiB inflates only that much.
    const std::string bomb = compressBytes(std::string(size_t{64} << 20, '\0'), Compression::Gzip);
    Inflater inflater(memoryInput(bomb), "bomb.gz");
    const std::vector<uint8_t> out = inflateUpTo(inflater, 1 << 20);
    EXPECT_EQ(out.size(), size_t{1} << 20);
    EXPECT_LE(out.capacity(), size_t{1} << 20);
}

TEST(Inflate, followsConcatenatedGzipMembers) {
    const std::string two =
        compressBytes("hello ", Compression::Gzip) + compressBytes("world", Compression::Gzip);
    Inflater inflater(memoryInput(two), "two.gz");
    const std::vector<uint8_t> out = inflateUpTo(inflater, 100);
    EXPECT_EQ(std::string(out.begin(), out.end()), "hello world");
}

} // namespace
} // namespace fovea
