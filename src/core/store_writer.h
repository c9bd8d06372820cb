#pragma once

#include "store_format.h"

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace fovea {

// Writes a store: nodes in any order, then the index and the header. The file is written under a
// temporary name and renamed into place by finish(), so a failed or interrupted preparation
// never replaces a store that was already there.
class StoreWriter {
public:
    // `header` gives everything but the offsets, sizes and checksums, which the writer fills in.
    StoreWriter(const std::string& path, const StoreHeader& header, const Layout& layout);
    StoreWriter(const StoreWriter&) = delete;
    StoreWriter& operator=(const StoreWriter&) = delete;
    ~StoreWriter(); // removes the temporary file unless finish() succeeded

    void addNode(int64_t index, CodecId codec, std::span<const uint8_t> code, uint8_t flags,
                 int32_t valueMin, int32_t valueMax);
    // Writes the index and header, checks every node was added, and renames into place.
    void finish(int32_t valueMin, int32_t valueMax, int32_t measuredError);
    uint64_t fileBytes() const { return header_.fileSize; } // after finish()

private:
    void flush();

    std::string path_;
    std::string tempPath_;
    int fd_ = -1;
    StoreHeader header_;
    std::vector<IndexEntry> index_;
    std::vector<bool> added_;
    std::vector<uint8_t> buffer_; // reused: node codes are small, writes are not
    uint64_t dataSize_ = 0;
    bool finished_ = false;
};

} // namespace fovea
