#pragma once

#include "codec.h"
#include "haar.h"
#include "layout.h"
#include "volume.h"

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace fovea {

// The store file, version 1 (all little-endian):
//   header  kHeaderSize bytes: the fields of StoreHeader, then an xxh3-64 of the bytes before it
//   data    the nodes' codes, each at its entry's offset from dataOffset (every code >= 1 byte)
//   index   one zstd frame, to the end of the file, of nodeCount entries of kIndexEntrySize
//           bytes in Layout index order
// A reader checks the magic, the major version, both checksums and every bound before it trusts
// an offset; each node's own checksum is checked when it is read or validated.
inline constexpr char kStoreMagic[8] = {'F', 'O', 'V', 'E', 'A', 'S', 'T', 'O'};
inline constexpr uint16_t kStoreVersionMajor = 1; // readers refuse other majors
inline constexpr uint16_t kStoreVersionMinor = 0; // minors only append fields
inline constexpr size_t kHeaderSize = 512;
inline constexpr size_t kIndexEntrySize = 32;
// Byte offsets of a few header fields, for tools that repair or inspect files (the fuzzer).
inline constexpr size_t kNodeCountOffset = 144;
inline constexpr size_t kIndexOffsetOffset = 152;
inline constexpr size_t kDataOffsetOffset = 160;
inline constexpr size_t kFileSizeOffset = 176;
inline constexpr size_t kIndexChecksumOffset = 184;
inline constexpr size_t kHeaderChecksumOffset = kHeaderSize - 8;
inline constexpr size_t kEntryChecksumOffset = 16; // within an index entry

enum class PadMode : uint8_t { Zero = 0, Edge = 1 };

struct StoreHeader {
    uint16_t versionMajor = kStoreVersionMajor;
    uint16_t versionMinor = kStoreVersionMinor;
    Dims dims{0, 0, 0};   // original extent, voxels
    Dims padded{0, 0, 0}; // padded to the root grid
    Spacing spacing{1.0, 1.0, 1.0};
    PadMode pad = PadMode::Zero;
    VoxelType sourceType = VoxelType::U8;
    VoxelType storedType = VoxelType::U8;
    Transform transform = Transform::Lifting;
    uint8_t coefficientBits = 32;     // 32 or 64
    CodecId codec = CodecId::Context; // the codec most nodes use
    uint8_t k = 8;
    uint8_t maxLayer = 0;
    uint16_t m = 16;
    double scale = 1.0; // physical = voxel * scale + offset
    double offset = 0.0;
    int32_t measuredError = 0; // largest |voxel - original| found while preparing
    int32_t maxError = 0;      // stated bound on |voxel - original| (0: lossless)
    int32_t valueMin = 0;      // voxel range of the original extent
    int32_t valueMax = 0;
    int64_t nodeCount = 0;
    uint64_t indexOffset = 0;
    uint64_t dataOffset = 0;
    uint64_t dataSize = 0;
    uint64_t fileSize = 0;
    uint64_t indexChecksum = 0;
    std::string description; // at most 127 bytes are kept
};

enum class NodeFlag : uint8_t {
    AllZero = 1,   // every coefficient is zero
    Outside = 2,   // the footprint holds no voxel of the original extent
    Quantized = 4, // lossy mode: the code is a u16 step (little-endian), then the indices' code
};

struct IndexEntry {
    uint64_t offset = 0; // from the header's dataOffset
    uint32_t size = 0;   // bytes of code
    CodecId codec = CodecId::Context;
    uint8_t flags = 0;
    uint64_t checksum = 0; // xxh3-64 of the code
    int32_t valueMin = 0;  // range of the full-resolution voxels in the node's footprint
    int32_t valueMax = 0;  // (original extent only), for culling by transfer function
    bool has(NodeFlag flag) const { return (flags & static_cast<uint8_t>(flag)) != 0; }
};

void encodeHeader(const StoreHeader& header, std::span<uint8_t, kHeaderSize> out);
// Throws Error (prefixed with `name`) on a wrong magic, version, checksum or inconsistent field.
StoreHeader decodeHeader(std::span<const uint8_t> bytes, const std::string& name);
void encodeIndexEntry(const IndexEntry& entry, std::span<uint8_t, kIndexEntrySize> out);
IndexEntry decodeIndexEntry(std::span<const uint8_t, kIndexEntrySize> in);

uint64_t checksum(std::span<const uint8_t> bytes);

// The index on disk: entries compressed as one zstd frame.
std::vector<uint8_t> compressIndex(std::span<const uint8_t> entries);
// Throws Error (prefixed with `name`) unless `packed` is one frame of exactly `entriesBytes`.
std::vector<uint8_t> decompressIndex(std::span<const uint8_t> packed, uint64_t entriesBytes,
                                     const std::string& name);

// The layout a header describes; throws Error when it contradicts the header's own fields.
Layout layoutOf(const StoreHeader& header, const std::string& name);

} // namespace fovea
