#pragma once

#include "store_format.h"
#include "volume.h"

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace fovea {

// A store opened read-only with mmap. Node codes are served as spans into the mapping, so a
// server can send them without a copy. Opening checks the header, the index checksum and every
// entry's bounds; node checksums are checked by verifyNode / validate and before decoding.
class Store {
public:
    // Throws Error naming the file and the problem (missing, truncated, corrupt, wrong version).
    static Store open(const std::string& path);
    // The same checks over bytes already in memory, which must outlive the Store (fuzzing,
    // tests); `name` prefixes errors.
    static Store view(std::span<const uint8_t> bytes, const std::string& name);
    Store(Store&& other) noexcept;
    Store& operator=(Store&& other) noexcept;
    Store(const Store&) = delete;
    Store& operator=(const Store&) = delete;
    ~Store();

    const std::string& path() const { return path_; }
    const StoreHeader& header() const { return header_; }
    const Layout& layout() const { return layout_; }
    const IndexEntry& entry(int64_t index) const { return index_[static_cast<size_t>(index)]; }
    const IndexEntry& entry(const NodeKey& key) const { return entry(layout_.indexOf(key)); }
    uint64_t fileSize() const { return size_; }

    // The node's code, straight from the mapping.
    std::span<const uint8_t> code(int64_t index) const;
    bool verifyNode(int64_t index) const;

    // Decodes a node into coefficients (coefficientsIn(key) values) of the store's width, after
    // checking its checksum; throws Error on a mismatch or a malformed code.
    void decode(int64_t index, std::span<int32_t> out) const;
    void decode(int64_t index, std::span<int64_t> out) const;

private:
    Store() = default;
    void parse(); // checks header, index and bounds of map_[0, size_)
    template <typename T> void decodeAs(int64_t index, std::span<T> out) const;

    std::string path_;
    const uint8_t* map_ = nullptr;
    uint64_t size_ = 0;
    bool mapped_ = false; // map_ is our mmap, to unmap
    StoreHeader header_;
    Layout layout_;
    std::vector<IndexEntry> index_;
};

// Decodes one node's code as a store holds it, given the fields of its index entry (codec, flags,
// checksum): checks the checksum, undoes the Quantized flag's step, and throws Error (prefixed
// with `name` and the node's index) on a mismatch or a malformed code. Store::decode is this over
// the mapping; a viewer calls it on a received payload so both decode a node identically.
void decodeNodeCode(const Layout& layout, const NodeKey& key, const IndexEntry& entry,
                    std::span<const uint8_t> code, std::span<int32_t> out, const std::string& name);
void decodeNodeCode(const Layout& layout, const NodeKey& key, const IndexEntry& entry,
                    std::span<const uint8_t> code, std::span<int64_t> out, const std::string& name);

// The volume a store holds, as a reader would describe it (original extent, spacing, types,
// scale and offset, description).
VolumeInfo volumeInfoOf(const StoreHeader& header);

// What the validator found: every node's checksum (and, when asked, its decoding).
struct ValidationReport {
    int64_t nodes = 0;
    int64_t badChecksums = 0;
    int64_t badCodes = 0;
    std::vector<int64_t> badNodes; // the first few
    bool ok() const { return badChecksums == 0 && badCodes == 0; }
};
ValidationReport validateStore(const Store& store, bool decodeEveryNode);

} // namespace fovea
