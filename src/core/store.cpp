#include "store.h"

#include "error.h"

#include <cerrno>
#include <cstring>
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <type_traits>
#include <unistd.h>
#include <utility>

namespace fovea {

Store Store::open(const std::string& path) {
    Store store;
    store.path_ = path;
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) fail("{}: cannot open: {}", path, std::strerror(errno));
    struct stat st {};
    if (::fstat(fd, &st) != 0) {
        const int err = errno;
        ::close(fd);
        fail("{}: cannot stat: {}", path, std::strerror(err));
    }
    store.size_ = static_cast<uint64_t>(st.st_size);
    if (store.size_ < kHeaderSize) { // also keeps mmap from being asked for 0 bytes
        ::close(fd);
        fail("{}: truncated: {} bytes, shorter than the {}-byte store header", path, store.size_,
             kHeaderSize);
    }
    void* map = ::mmap(nullptr, store.size_, PROT_READ, MAP_SHARED, fd, 0);
    ::close(fd);
    if (map == MAP_FAILED) fail("{}: cannot map: {}", path, std::strerror(errno));
    store.map_ = static_cast<const uint8_t*>(map);
    store.mapped_ = true;
    store.parse();
    return store;
}

Store Store::view(std::span<const uint8_t> bytes, const std::string& name) {
    Store store;
    store.path_ = name;
    store.map_ = bytes.data();
    store.size_ = bytes.size();
    store.parse();
    return store;
}

void Store::parse() {
    const std::string& path = path_;
    if (size_ < kHeaderSize)
        fail("{}: truncated: {} bytes, shorter than the {}-byte store header", path, size_,
             kHeaderSize);
    StoreHeader& h = header_;
    h = decodeHeader(std::span<const uint8_t>(map_, kHeaderSize), path);
    if (h.fileSize != size_)
        fail("{}: truncated or extended: the header says {} bytes, the file has {}", path,
             h.fileSize, size_);
    layout_ = layoutOf(h, path);
    if (h.dataOffset < kHeaderSize || h.dataOffset > size_ || h.dataSize > size_ - h.dataOffset)
        fail("{}: node data lies outside the file", path);
    if (h.indexOffset != h.dataOffset + h.dataSize)
        fail("{}: index does not follow the node data", path);
    // Every code is at least a byte: this bounds the index a hostile header can make us inflate
    // to 32 bytes per byte of data.
    if (static_cast<uint64_t>(h.nodeCount) > h.dataSize)
        fail("{}: {} nodes in {} bytes of node data: the store is corrupt", path, h.nodeCount,
             h.dataSize);
    const std::span<const uint8_t> packed(map_ + h.indexOffset, size_ - h.indexOffset);
    if (checksum(packed) != h.indexChecksum)
        fail("{}: index checksum mismatch: the store is corrupt", path);
    const std::vector<uint8_t> entries =
        decompressIndex(packed, static_cast<uint64_t>(h.nodeCount) * kIndexEntrySize, path);
    const std::span<const uint8_t> index(entries);
    index_.resize(static_cast<size_t>(h.nodeCount));
    for (int64_t i = 0; i < h.nodeCount; ++i) {
        IndexEntry& e = index_[static_cast<size_t>(i)];
        e = decodeIndexEntry(
            index.subspan(static_cast<size_t>(i) * kIndexEntrySize).first<kIndexEntrySize>());
        if (e.size == 0 || e.offset > h.dataSize || e.size > h.dataSize - e.offset)
            fail("{}: node {} lies outside the node data", path, i);
        if (!codecFromName(codecName(e.codec))) fail("{}: node {} has unknown codec", path, i);
    }
}

Store::Store(Store&& other) noexcept {
    *this = std::move(other);
}

Store& Store::operator=(Store&& other) noexcept {
    if (this != &other) {
        if (mapped_) ::munmap(const_cast<uint8_t*>(map_), size_);
        path_ = std::move(other.path_);
        mapped_ = std::exchange(other.mapped_, false);
        map_ = std::exchange(other.map_, nullptr);
        size_ = std::exchange(other.size_, 0);
        header_ = std::move(other.header_);
        layout_ = other.layout_;
        index_ = std::move(other.index_);
    }
    return *this;
}

Store::~Store() {
    if (mapped_) ::munmap(const_cast<uint8_t*>(map_), size_);
}

std::span<const uint8_t> Store::code(int64_t index) const {
    const IndexEntry& e = entry(index);
    return {map_ + header_.dataOffset + e.offset, e.size};
}

bool Store::verifyNode(int64_t index) const {
    return checksum(code(index)) == entry(index).checksum;
}

namespace {

template <typename T>
void decodeCodeAs(const Layout& layout, const NodeKey& key, const IndexEntry& entry,
                  std::span<const uint8_t> bytes, std::span<T> out, const std::string& name) {
    const int64_t index = layout.indexOf(key);
    if (static_cast<int64_t>(out.size()) != layout.coefficientsIn(key))
        fail("{}: node {} has {} coefficients, buffer holds {}", name, index,
             layout.coefficientsIn(key), out.size());
    if (bytes.size() != entry.size || checksum(bytes) != entry.checksum)
        fail("{}: node {} checksum mismatch: the store is corrupt", name, index);
    const NodeShape shape{layout.k(), layout.blocksIn(key), key.level};
    if (!entry.has(NodeFlag::Quantized)) {
        decodeNode(entry.codec, shape, bytes, out);
        return;
    }
    // Lossy mode: a u16 step, then the code of the indices; the values are index x step.
    if (key.level == kAverageLevel || bytes.size() < 2)
        fail("{}: node {}: malformed quantized node", name, index);
    const uint32_t step = uint32_t{bytes[0]} | uint32_t{bytes[1]} << 8;
    if (step < 2) fail("{}: node {}: quantizer step {} is not a step", name, index, step);
    decodeNode(entry.codec, shape, bytes.subspan(2), out);
    using U = std::make_unsigned_t<T>;
    for (T& v : out) v = static_cast<T>(static_cast<U>(v) * step); // wraps on hostile data
}

} // namespace

void decodeNodeCode(const Layout& layout, const NodeKey& key, const IndexEntry& entry,
                    std::span<const uint8_t> code, std::span<int32_t> out,
                    const std::string& name) {
    decodeCodeAs(layout, key, entry, code, out, name);
}
void decodeNodeCode(const Layout& layout, const NodeKey& key, const IndexEntry& entry,
                    std::span<const uint8_t> code, std::span<int64_t> out,
                    const std::string& name) {
    decodeCodeAs(layout, key, entry, code, out, name);
}

template <typename T> void Store::decodeAs(int64_t index, std::span<T> out) const {
    if (static_cast<int>(sizeof(T) * 8) != header_.coefficientBits)
        fail("{}: coefficients are {}-bit, asked for {}-bit", path_, header_.coefficientBits,
             sizeof(T) * 8);
    decodeNodeCode(layout_, layout_.keyOf(index), entry(index), code(index), out, path_);
}

void Store::decode(int64_t index, std::span<int32_t> out) const {
    decodeAs(index, out);
}
void Store::decode(int64_t index, std::span<int64_t> out) const {
    decodeAs(index, out);
}

ValidationReport validateStore(const Store& store, bool decodeEveryNode) {
    ValidationReport report;
    report.nodes = store.header().nodeCount;
    std::vector<int32_t> c32;
    std::vector<int64_t> c64;
    for (int64_t i = 0; i < report.nodes; ++i) {
        bool bad = false;
        if (!store.verifyNode(i)) {
            ++report.badChecksums;
            bad = true;
        } else if (decodeEveryNode) {
            const size_t n =
                static_cast<size_t>(store.layout().coefficientsIn(store.layout().keyOf(i)));
            try {
                if (store.header().coefficientBits == 32) {
                    c32.resize(n);
                    store.decode(i, c32);
                } else {
                    c64.resize(n);
                    store.decode(i, c64);
                }
            } catch (const Error&) {
                ++report.badCodes;
                bad = true;
            }
        }
        if (bad && report.badNodes.size() < 16) report.badNodes.push_back(i);
    }
    return report;
}

VolumeInfo volumeInfoOf(const StoreHeader& h) {
    VolumeInfo info;
    info.dims = h.dims;
    info.spacing = h.spacing;
    info.sourceType = h.sourceType;
    info.storedType = h.storedType;
    info.scale = h.scale;
    info.offset = h.offset;
    info.description = h.description;
    return info;
}

} // namespace fovea
