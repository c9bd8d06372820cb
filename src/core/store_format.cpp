#include "store_format.h"

#include "error.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <xxhash.h>
#include <zstd.h>

namespace fovea {

static_assert(std::endian::native == std::endian::little, "the store format is little-endian");

namespace {

class Writer {
public:
    explicit Writer(std::span<uint8_t> out) : out_(out) {}
    template <typename T> void put(T value) {
        std::memcpy(out_.data() + pos_, &value, sizeof(T));
        pos_ += sizeof(T);
    }
    void putBytes(const void* data, size_t size) {
        std::memcpy(out_.data() + pos_, data, size);
        pos_ += size;
    }
    size_t pos() const { return pos_; }

private:
    std::span<uint8_t> out_;
    size_t pos_ = 0;
};

class Reader {
public:
    explicit Reader(std::span<const uint8_t> in) : in_(in) {}
    template <typename T> T get() {
        T value;
        std::memcpy(&value, in_.data() + pos_, sizeof(T));
        pos_ += sizeof(T);
        return value;
    }
    void getBytes(void* data, size_t size) {
        std::memcpy(data, in_.data() + pos_, size);
        pos_ += size;
    }

private:
    std::span<const uint8_t> in_;
    size_t pos_ = 0;
};

constexpr size_t kDescriptionSize = 128;
constexpr size_t kChecksumOffset = kHeaderChecksumOffset;

} // namespace

uint64_t checksum(std::span<const uint8_t> bytes) {
    return XXH3_64bits(bytes.data(), bytes.size());
}

std::vector<uint8_t> compressIndex(std::span<const uint8_t> entries) {
    std::vector<uint8_t> out(ZSTD_compressBound(entries.size()));
    const size_t size = ZSTD_compress(out.data(), out.size(), entries.data(), entries.size(), 9);
    if (ZSTD_isError(size)) fail("index compression failed: {}", ZSTD_getErrorName(size));
    out.resize(size);
    return out;
}

std::vector<uint8_t> decompressIndex(std::span<const uint8_t> packed, uint64_t entriesBytes,
                                     const std::string& name) {
    const unsigned long long content = ZSTD_getFrameContentSize(packed.data(), packed.size());
    if (content == ZSTD_CONTENTSIZE_ERROR || content == ZSTD_CONTENTSIZE_UNKNOWN ||
        content != entriesBytes)
        fail("{}: index is not a frame of {} entries: the store is corrupt", name,
             entriesBytes / kIndexEntrySize);
    std::vector<uint8_t> out(static_cast<size_t>(entriesBytes));
    const size_t size = ZSTD_decompress(out.data(), out.size(), packed.data(), packed.size());
    if (ZSTD_isError(size) || size != entriesBytes)
        fail("{}: index does not decompress: the store is corrupt", name);
    return out;
}

void encodeHeader(const StoreHeader& h, std::span<uint8_t, kHeaderSize> out) {
    std::fill(out.begin(), out.end(), uint8_t{0});
    Writer w(out);
    w.putBytes(kStoreMagic, sizeof(kStoreMagic));
    w.put(h.versionMajor);
    w.put(h.versionMinor);
    w.put(static_cast<uint32_t>(kHeaderSize));
    for (int64_t d : h.dims) w.put(d);
    for (int64_t d : h.padded) w.put(d);
    for (double s : h.spacing) w.put(s);
    w.put(static_cast<uint8_t>(h.pad));
    w.put(static_cast<uint8_t>(h.sourceType));
    w.put(static_cast<uint8_t>(h.storedType));
    w.put(static_cast<uint8_t>(h.transform));
    w.put(h.coefficientBits);
    w.put(static_cast<uint8_t>(h.codec));
    w.put(h.k);
    w.put(h.maxLayer);
    w.put(h.m);
    w.put(uint16_t{0});
    w.put(uint32_t{0});
    w.put(h.scale);
    w.put(h.offset);
    w.put(h.measuredError);
    w.put(int32_t{0});
    w.put(h.maxError);
    w.put(h.valueMin);
    w.put(h.valueMax);
    w.put(uint32_t{0});
    w.put(h.nodeCount);
    w.put(h.indexOffset);
    w.put(h.dataOffset);
    w.put(h.dataSize);
    w.put(h.fileSize);
    w.put(h.indexChecksum);
    char description[kDescriptionSize] = {};
    std::memcpy(description, h.description.data(),
                std::min(h.description.size(), kDescriptionSize - 1));
    w.putBytes(description, kDescriptionSize);
    const uint64_t sum = XXH3_64bits(out.data(), kChecksumOffset);
    std::memcpy(out.data() + kChecksumOffset, &sum, sizeof(sum));
}

StoreHeader decodeHeader(std::span<const uint8_t> bytes, const std::string& name) {
    if (bytes.size() < kHeaderSize)
        fail("{}: truncated: {} bytes, shorter than the {}-byte store header", name, bytes.size(),
             kHeaderSize);
    if (std::memcmp(bytes.data(), kStoreMagic, sizeof(kStoreMagic)) != 0)
        fail("{}: not a Fovea store (wrong magic)", name);
    Reader r(bytes);
    char magic[8];
    r.getBytes(magic, sizeof(magic));
    StoreHeader h;
    h.versionMajor = r.get<uint16_t>();
    h.versionMinor = r.get<uint16_t>();
    if (h.versionMajor != kStoreVersionMajor)
        fail("{}: store format version {}.{}: this build reads version {}", name, h.versionMajor,
             h.versionMinor, kStoreVersionMajor);
    uint64_t stored = 0;
    std::memcpy(&stored, bytes.data() + kChecksumOffset, sizeof(stored));
    if (stored != XXH3_64bits(bytes.data(), kChecksumOffset))
        fail("{}: header checksum mismatch: the store is corrupt", name);
    if (r.get<uint32_t>() != kHeaderSize) fail("{}: unexpected header size", name);
    for (auto& d : h.dims) d = r.get<int64_t>();
    for (auto& d : h.padded) d = r.get<int64_t>();
    for (auto& s : h.spacing) s = r.get<double>();
    const auto pad = r.get<uint8_t>();
    const auto sourceType = r.get<uint8_t>();
    const auto storedType = r.get<uint8_t>();
    const auto transform = r.get<uint8_t>();
    h.coefficientBits = r.get<uint8_t>();
    const auto codec = r.get<uint8_t>();
    h.k = r.get<uint8_t>();
    h.maxLayer = r.get<uint8_t>();
    h.m = r.get<uint16_t>();
    r.get<uint16_t>();
    r.get<uint32_t>();
    h.scale = r.get<double>();
    h.offset = r.get<double>();
    h.measuredError = r.get<int32_t>();
    r.get<int32_t>();
    h.maxError = r.get<int32_t>();
    h.valueMin = r.get<int32_t>();
    h.valueMax = r.get<int32_t>();
    r.get<uint32_t>();
    h.nodeCount = r.get<int64_t>();
    h.indexOffset = r.get<uint64_t>();
    h.dataOffset = r.get<uint64_t>();
    h.dataSize = r.get<uint64_t>();
    h.fileSize = r.get<uint64_t>();
    h.indexChecksum = r.get<uint64_t>();
    char description[kDescriptionSize];
    r.getBytes(description, kDescriptionSize);
    description[kDescriptionSize - 1] = '\0';
    h.description = description;

    // A checksummed header can still be hostile: check every field before it is used.
    if (pad > 1) fail("{}: unknown pad mode {}", name, pad);
    h.pad = static_cast<PadMode>(pad);
    auto type = [&](uint8_t v, const char* what) {
        if (v < 1 || v > 5) fail("{}: unknown {} voxel type {}", name, what, v);
        return static_cast<VoxelType>(v);
    };
    h.sourceType = type(sourceType, "source");
    h.storedType = type(storedType, "stored");
    if (!isInteger(h.storedType)) fail("{}: stored voxel type must be an integer type", name);
    if (transform < 1 || transform > 2) fail("{}: unknown transform {}", name, transform);
    h.transform = static_cast<Transform>(transform);
    if (h.coefficientBits != 32 && h.coefficientBits != 64)
        fail("{}: coefficient width {} bits: must be 32 or 64", name, h.coefficientBits);
    if (!codecFromName(codecName(static_cast<CodecId>(codec))))
        fail("{}: unknown codec {}", name, codec);
    h.codec = static_cast<CodecId>(codec);
    for (double s : h.spacing)
        if (!(s > 0.0) || !std::isfinite(s)) fail("{}: spacing must be positive", name);
    if (!std::isfinite(h.scale) || !std::isfinite(h.offset))
        fail("{}: scale/offset not finite", name);
    if (h.maxError < 0 || h.measuredError < 0 || h.measuredError > h.maxError)
        fail("{}: error bound {} (measured {}) is inconsistent", name, h.maxError, h.measuredError);
    if (h.valueMin > h.valueMax)
        fail("{}: value range {}..{} is empty", name, h.valueMin, h.valueMax);
    return h;
}

void encodeIndexEntry(const IndexEntry& e, std::span<uint8_t, kIndexEntrySize> out) {
    Writer w(out);
    w.put(e.offset);
    w.put(e.size);
    w.put(static_cast<uint8_t>(e.codec));
    w.put(e.flags);
    w.put(uint16_t{0});
    w.put(e.checksum);
    w.put(e.valueMin);
    w.put(e.valueMax);
}

IndexEntry decodeIndexEntry(std::span<const uint8_t, kIndexEntrySize> in) {
    Reader r(in);
    IndexEntry e;
    e.offset = r.get<uint64_t>();
    e.size = r.get<uint32_t>();
    e.codec = static_cast<CodecId>(r.get<uint8_t>());
    e.flags = r.get<uint8_t>();
    r.get<uint16_t>();
    e.checksum = r.get<uint64_t>();
    e.valueMin = r.get<int32_t>();
    e.valueMax = r.get<int32_t>();
    return e;
}

Layout layoutOf(const StoreHeader& h, const std::string& name) {
    Layout layout;
    try {
        layout = Layout(h.dims, LayoutParams{h.k, h.m, h.maxLayer});
    } catch (const Error& e) {
        fail("{}: inconsistent header: {}", name, e.what());
    }
    if (layout.padded() != h.padded) fail("{}: inconsistent header: padded dims", name);
    if (layout.nodeCount() != h.nodeCount)
        fail("{}: inconsistent header: {} nodes where the layout has {}", name, h.nodeCount,
             layout.nodeCount());
    return layout;
}

} // namespace fovea
