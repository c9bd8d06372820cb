#include "store_writer.h"

#include "error.h"

#include <array>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fcntl.h>
#include <unistd.h>

namespace fovea {

namespace {

constexpr size_t kFlushBytes = size_t{4} << 20;

void writeAll(int fd, const uint8_t* data, size_t size, uint64_t offset, const std::string& path) {
    while (size > 0) {
        const ssize_t n = ::pwrite(fd, data, size, static_cast<off_t>(offset));
        if (n < 0) {
            if (errno == EINTR) continue;
            fail("{}: write failed: {}", path, std::strerror(errno));
        }
        data += n;
        size -= static_cast<size_t>(n);
        offset += static_cast<uint64_t>(n);
    }
}

} // namespace

StoreWriter::StoreWriter(const std::string& path, const StoreHeader& header, const Layout& layout)
    : path_(path), tempPath_(path + ".partial"), header_(header) {
    header_.nodeCount = layout.nodeCount();
    header_.dims = layout.dims();
    header_.padded = layout.padded();
    header_.k = static_cast<uint8_t>(layout.k());
    header_.m = static_cast<uint16_t>(layout.m());
    header_.maxLayer = static_cast<uint8_t>(layout.maxLayer());
    header_.dataOffset = kHeaderSize; // the index follows the data, once its size is known
    index_.resize(static_cast<size_t>(header_.nodeCount));
    added_.assign(static_cast<size_t>(header_.nodeCount), false);
    fd_ = ::open(tempPath_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd_ < 0) fail("{}: cannot create: {}", tempPath_, std::strerror(errno));
    buffer_.reserve(kFlushBytes + (size_t{1} << 16));
}

StoreWriter::~StoreWriter() {
    if (fd_ >= 0) ::close(fd_);
    if (!finished_) std::remove(tempPath_.c_str());
}

void StoreWriter::flush() {
    writeAll(fd_, buffer_.data(), buffer_.size(), header_.dataOffset + dataSize_ - buffer_.size(),
             tempPath_);
    buffer_.clear();
}

void StoreWriter::addNode(int64_t index, CodecId codec, std::span<const uint8_t> code,
                          uint8_t flags, int32_t valueMin, int32_t valueMax) {
    IndexEntry& e = index_[static_cast<size_t>(index)];
    e.offset = dataSize_;
    e.size = static_cast<uint32_t>(code.size());
    e.codec = codec;
    e.flags = flags;
    e.checksum = checksum(code);
    e.valueMin = valueMin;
    e.valueMax = valueMax;
    added_[static_cast<size_t>(index)] = true;
    buffer_.insert(buffer_.end(), code.begin(), code.end());
    dataSize_ += code.size();
    if (buffer_.size() >= kFlushBytes) flush();
}

void StoreWriter::finish(int32_t valueMin, int32_t valueMax, int32_t measuredError) {
    flush();
    for (size_t i = 0; i < added_.size(); ++i)
        if (!added_[i]) fail("{}: node {} was never written", path_, i);
    std::vector<uint8_t> index(index_.size() * kIndexEntrySize);
    for (size_t i = 0; i < index_.size(); ++i) {
        if (index_[i].size == 0) fail("{}: node {} has an empty code", path_, i);
        encodeIndexEntry(index_[i], std::span<uint8_t, kIndexEntrySize>(
                                        index.data() + i * kIndexEntrySize, kIndexEntrySize));
    }
    // Most entries are alike (all-zero nodes), so the index compresses to a few percent.
    const std::vector<uint8_t> packed = compressIndex(index);
    header_.valueMin = valueMin;
    header_.measuredError = measuredError;
    header_.valueMax = valueMax;
    header_.dataSize = dataSize_;
    header_.indexOffset = header_.dataOffset + dataSize_;
    header_.fileSize = header_.indexOffset + packed.size();
    header_.indexChecksum = checksum(packed);
    std::array<uint8_t, kHeaderSize> head{};
    encodeHeader(header_, head);
    writeAll(fd_, packed.data(), packed.size(), header_.indexOffset, tempPath_);
    writeAll(fd_, head.data(), head.size(), 0, tempPath_);
    if (::fsync(fd_) != 0) fail("{}: fsync failed: {}", tempPath_, std::strerror(errno));
    ::close(fd_);
    fd_ = -1;
    if (std::rename(tempPath_.c_str(), path_.c_str()) != 0)
        fail("{}: cannot rename into place: {}", path_, std::strerror(errno));
    finished_ = true;
}

} // namespace fovea
