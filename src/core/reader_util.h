#pragma once

// Pieces the volume readers share: files read by offset, bounded inflate, byte order, conversion
// of file samples to stored int32 values, float quantization, and the two kinds of source (rows
// read from disk on demand, or decompressed bytes held in memory in the file's type).

#include "volume.h"

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace fovea {

enum class Endian : uint8_t { Little, Big };

Endian hostEndian();
// Reverses the bytes of each `width`-byte element of `data` in place.
void swapBytes(std::span<uint8_t> data, int width);

// A regular file read by offset (pread), so that any number of boxes can be served without
// seeking state; closed on destruction.
class InputFile {
public:
    // Throws Error when the file is missing, unreadable or not a regular file (a FIFO would block).
    explicit InputFile(const std::string& path);
    ~InputFile();
    InputFile(const InputFile&) = delete;
    InputFile& operator=(const InputFile&) = delete;

    uint64_t size() const { return size_; }
    const std::string& path() const { return path_; }
    // Reads up to out.size() bytes at `offset`; fewer only at the end of the file.
    size_t readAt(uint64_t offset, std::span<uint8_t> out) const;
    // The first min(size, limit) bytes, for text headers.
    std::string readPrefix(size_t limit) const;

private:
    int fd_ = -1;
    uint64_t size_ = 0;
    std::string path_;
};

// A source of bytes for the inflater: fills the span as far as it can and returns the count;
// 0 means the end.
using ByteInput = std::function<size_t(std::span<uint8_t>)>;
ByteInput memoryInput(std::string_view bytes); // `bytes` must outlive the input
ByteInput fileInput(const InputFile& file, uint64_t offset);

// Streaming inflate of a gzip or zlib stream (told apart by its first bytes); concatenated gzip
// members are followed, trailing bytes that are not a gzip member are ignored.
class Inflater {
public:
    Inflater(ByteInput input, std::string what);
    ~Inflater();
    Inflater(const Inflater&) = delete;
    Inflater& operator=(const Inflater&) = delete;

    // Fills `out` as far as the stream goes; returns the count, fewer only at the end of the
    // stream (or where it is cut short). Throws Error on corrupt data.
    size_t read(std::span<uint8_t> out);
    // Discards up to n bytes; returns how many were there.
    uint64_t skip(uint64_t n);

private:
    struct State;
    std::unique_ptr<State> state_;
};

// Inflates up to `expected` bytes. Memory grows with the bytes actually produced, never with what
// a header claims, so neither a lying header nor a gzip bomb can make us allocate absurd sizes.
std::vector<uint8_t> inflateUpTo(Inflater& inflater, uint64_t expected);

enum class Compression : uint8_t { Gzip, Zlib };
std::string compressBytes(std::string_view data, Compression format, int level = 6);

// f32 samples are mapped to u16: value ~ min + stored * step, step = (max - min) / 65535 over the
// finite samples. Non-finite samples are not an error (masks are often stored as NaN): NaN and
// -Inf map to stored 0 (the minimum), +Inf to 65535 (the maximum).
struct FloatRange {
    double min = 0.0;
    double max = 0.0;
    bool any = false; // a finite sample was seen
    void add(float v);
};

struct Quantization {
    double min = 0.0;
    double inverseStep = 0.0; // 65535 / (max - min), 0 when the range is a single value
    int32_t operator()(float v) const;
};

// Sets storedType, scale and offset of an f32 `info` whose scale/offset hold the file's own
// slope/intercept, so that physical = stored * scale + offset still holds; returns the quantizer.
Quantization applyFloatMapping(VolumeInfo& info, const FloatRange& range);

// Decodes samples of a file's type and byte order into stored int32 values.
struct SampleDecoder {
    VoxelType type = VoxelType::U8;
    bool swap = false;
    Quantization quantization; // f32 only
    void decode(const uint8_t* src, size_t count, int32_t* out) const;
};

// Throws Error unless `box` lies inside `dims` and `outSize` is its voxel count: an out-of-range
// box would otherwise read past the data.
void checkBox(const Box& box, const Dims& dims, size_t outSize, std::string_view what);

// Voxels of an uncompressed file, read row run by row run with pread(): memory stays bounded by
// the box, not the file, so a volume larger than RAM is walked box by box. readBox() keeps no
// shared state (pread, local buffers): several threads may read boxes at once.
class RawFileSource final : public VolumeSource {
public:
    // `info` carries dims, spacing, sourceType, description and the file's slope/intercept in
    // scale/offset; storedType (and for f32 the quantization, after one pass over the file) are
    // filled in here. Throws Error when the file holds fewer than the voxel bytes after `offset`.
    RawFileSource(const std::string& path, uint64_t offset, VolumeInfo info, Endian endian);
    const VolumeInfo& info() const override { return info_; }
    void readBox(const Box& box, std::span<int32_t> out) override;

private:
    InputFile file_;
    uint64_t offset_;
    VolumeInfo info_;
    SampleDecoder decoder_;
};

// Voxels held in memory in the file's type (decompressed data, or bytes given by the caller), so
// memory stays at the file's size rather than four bytes a voxel.
class BufferSource final : public VolumeSource {
public:
    // `data` holds exactly the voxels in `endian` order (Error otherwise); `info` as above.
    BufferSource(std::vector<uint8_t> data, VolumeInfo info, Endian endian);
    const VolumeInfo& info() const override { return info_; }
    void readBox(const Box& box, std::span<int32_t> out) override;

private:
    std::vector<uint8_t> data_;
    VolumeInfo info_;
    SampleDecoder decoder_;
};

// How a reader found the voxel data described, for openData().
struct DataSpec {
    VolumeInfo info; // dims, spacing, sourceType, slope/intercept, description
    Endian endian = Endian::Little;
    bool compressed = false; // a gzip or zlib stream
    uint64_t skip = 0;       // bytes before the voxels; in the inflated stream when compressed
    bool atEnd = false;      // uncompressed only: the voxels are the last bytes of the file
};

// Validates dims, checks that the data is all there (a "truncated" Error at open time, not at the
// first read), and returns a RawFileSource (uncompressed) or a BufferSource (compressed: inflated
// once into memory; bounded memory holds for uncompressed inputs only). `what` prefixes errors.
std::unique_ptr<VolumeSource> openData(const std::string& path, uint64_t fileOffset,
                                       const DataSpec& spec);
std::unique_ptr<VolumeSource> openData(std::string_view bytes, const DataSpec& spec,
                                       const std::string& what);

// Text helpers for the header parsers.
std::string_view trim(std::string_view text);
std::string toLower(std::string_view text);
std::vector<std::string_view> splitWords(std::string_view text);
std::optional<int64_t> parseInt(std::string_view text);
std::optional<double> parseDouble(std::string_view text);
bool endsWith(std::string_view text, std::string_view suffix);
std::string baseName(const std::string& path);
// `name` as written in a header, resolved against the header's folder unless absolute.
std::string resolveBeside(const std::string& headerPath, const std::string& name);
// A spacing as found in a file: absolute value; 0, NaN or Inf become 1 mm.
double sanitizeSpacing(double value);
// Dims (a 2D image is one slice) and spacing from a header's per-axis lists of `axes` entries,
// checked: absurd dims and a spacing list of the wrong length are refused. The keys name the
// header's own fields in errors, e.g. "ElementSpacing has 2 values for NDims 3".
void setGeometry(VolumeInfo& info, const std::vector<int64_t>& sizes, int64_t axes,
                 std::string_view axesKey, const std::vector<double>& lengths,
                 std::string_view lengthsKey, std::string_view what);

} // namespace fovea
