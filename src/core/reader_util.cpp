#include "reader_util.h"

#include "error.h"

#include <algorithm>
#include <bit>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <limits>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

namespace fovea {

Endian hostEndian() {
    return std::endian::native == std::endian::little ? Endian::Little : Endian::Big;
}

void swapBytes(std::span<uint8_t> data, int width) {
    if (width <= 1) return;
    const size_t w = static_cast<size_t>(width);
    for (size_t i = 0; i + w <= data.size(); i += w)
        std::reverse(data.begin() + i, data.begin() + i + w);
}

// ---- files

InputFile::InputFile(const std::string& path) : path_(path) {
    fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd_ < 0) fail("{}: cannot open: {}", path, std::strerror(errno));
    struct stat st {};
    if (::fstat(fd_, &st) != 0) {
        const int e = errno;
        ::close(fd_);
        fail("{}: cannot stat: {}", path, std::strerror(e));
    }
    if (!S_ISREG(st.st_mode)) {
        ::close(fd_);
        fail("{}: not a regular file", path);
    }
    size_ = static_cast<uint64_t>(st.st_size);
}

InputFile::~InputFile() {
    if (fd_ >= 0) ::close(fd_);
}

size_t InputFile::readAt(uint64_t offset, std::span<uint8_t> out) const {
    size_t done = 0;
    while (done < out.size()) {
        const ssize_t n =
            ::pread(fd_, out.data() + done, out.size() - done, static_cast<off_t>(offset + done));
        if (n < 0) {
            if (errno == EINTR) continue;
            fail("{}: read failed at byte {}: {}", path_, offset + done, std::strerror(errno));
        }
        if (n == 0) break;
        done += static_cast<size_t>(n);
    }
    return done;
}

std::string InputFile::readPrefix(size_t limit) const {
    std::string text(static_cast<size_t>(std::min<uint64_t>(size_, limit)), '\0');
    const size_t n = readAt(0, std::span(reinterpret_cast<uint8_t*>(text.data()), text.size()));
    text.resize(n);
    return text;
}

ByteInput memoryInput(std::string_view bytes) {
    return [bytes, pos = size_t{0}](std::span<uint8_t> out) mutable {
        const size_t n = std::min(out.size(), bytes.size() - pos);
        std::memcpy(out.data(), bytes.data() + pos, n);
        pos += n;
        return n;
    };
}

ByteInput fileInput(const InputFile& file, uint64_t offset) {
    return [&file, offset](std::span<uint8_t> out) mutable {
        const size_t n = file.readAt(offset, out);
        offset += n;
        return n;
    };
}

// ---- inflate

struct Inflater::State {
    ByteInput input;
    std::string what;
    z_stream zs{};
    std::vector<uint8_t> in = std::vector<uint8_t>(size_t{1} << 16);
    bool inputDone = false;
    bool finished = false;

    // Returns false when the input is exhausted.
    bool refill() {
        if (inputDone) return false;
        const size_t n = input(std::span(in));
        if (n == 0) {
            inputDone = true;
            return false;
        }
        zs.next_in = in.data();
        zs.avail_in = static_cast<uInt>(n);
        return true;
    }
};

Inflater::Inflater(ByteInput input, std::string what) : state_(std::make_unique<State>()) {
    state_->input = std::move(input);
    state_->what = std::move(what);
    // 15 + 32: accept both zlib and gzip wrappers, detected from the header.
    if (inflateInit2(&state_->zs, 15 + 32) != Z_OK) fail("{}: cannot start zlib", state_->what);
}

Inflater::~Inflater() {
    inflateEnd(&state_->zs);
}

size_t Inflater::read(std::span<uint8_t> out) {
    State& s = *state_;
    size_t done = 0;
    while (done < out.size() && !s.finished) {
        if (s.zs.avail_in == 0) s.refill();
        const size_t chunk = std::min<size_t>(out.size() - done, std::numeric_limits<uInt>::max());
        s.zs.next_out = out.data() + done;
        s.zs.avail_out = static_cast<uInt>(chunk);
        const int ret = inflate(&s.zs, Z_NO_FLUSH);
        done += chunk - s.zs.avail_out;
        if (ret == Z_STREAM_END) {
            // Another gzip member may follow (pigz, cat a.gz b.gz); anything else is trailing junk.
            if (s.zs.avail_in == 0) s.refill();
            if (s.zs.avail_in >= 2 && s.zs.next_in[0] == 0x1f && s.zs.next_in[1] == 0x8b) {
                inflateReset(&s.zs);
            } else {
                s.finished = true;
            }
        } else if (ret == Z_BUF_ERROR) {
            // No progress possible: either input is needed or the stream is cut short.
            if (s.zs.avail_in == 0 && !s.refill()) s.finished = true;
        } else if (ret != Z_OK) {
            fail("{}: corrupt compressed data ({})", s.what,
                 s.zs.msg ? s.zs.msg : "zlib error " + std::to_string(ret));
        }
    }
    return done;
}

uint64_t Inflater::skip(uint64_t n) {
    std::vector<uint8_t> scratch(static_cast<size_t>(std::min<uint64_t>(n, 1 << 16)));
    uint64_t done = 0;
    while (done < n) {
        const size_t want = static_cast<size_t>(std::min<uint64_t>(n - done, scratch.size()));
        const size_t got = read(std::span(scratch.data(), want));
        done += got;
        if (got < want) break;
    }
    return done;
}

std::vector<uint8_t> inflateUpTo(Inflater& inflater, uint64_t expected) {
    std::vector<uint8_t> out;
    uint64_t total = 0;
    while (total < expected) {
        const uint64_t chunk =
            std::min<uint64_t>(expected - total, std::max<uint64_t>(uint64_t{1} << 20, total));
        // Exact reserves: capacity doubles with the data produced, never past `expected`.
        if (total + chunk > out.capacity()) out.reserve(static_cast<size_t>(total + chunk));
        out.resize(static_cast<size_t>(total + chunk));
        const size_t got = inflater.read(std::span(out.data() + total, static_cast<size_t>(chunk)));
        total += got;
        if (got < chunk) break;
    }
    out.resize(static_cast<size_t>(total));
    return out;
}

std::string compressBytes(std::string_view data, Compression format, int level) {
    z_stream zs{};
    const int windowBits = format == Compression::Gzip ? 15 + 16 : 15;
    if (deflateInit2(&zs, level, Z_DEFLATED, windowBits, 8, Z_DEFAULT_STRATEGY) != Z_OK)
        fail("compress: cannot start zlib");
    std::string out(deflateBound(&zs, static_cast<uLong>(data.size())), '\0');
    zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
    zs.avail_in = static_cast<uInt>(data.size());
    zs.next_out = reinterpret_cast<Bytef*>(out.data());
    zs.avail_out = static_cast<uInt>(out.size());
    const int ret = deflate(&zs, Z_FINISH);
    out.resize(zs.total_out);
    deflateEnd(&zs);
    if (ret != Z_STREAM_END) fail("compress: zlib error {}", ret);
    return out;
}

// ---- samples

void FloatRange::add(float v) {
    if (!std::isfinite(v)) return;
    const double d = v;
    if (!any) {
        min = max = d;
        any = true;
    } else {
        min = std::min(min, d);
        max = std::max(max, d);
    }
}

int32_t Quantization::operator()(float v) const {
    if (std::isnan(v)) return 0;
    if (std::isinf(v)) return v > 0 ? 65535 : 0;
    const double q = (static_cast<double>(v) - min) * inverseStep;
    return static_cast<int32_t>(std::llround(std::clamp(q, 0.0, 65535.0)));
}

Quantization applyFloatMapping(VolumeInfo& info, const FloatRange& range) {
    Quantization q;
    q.min = range.any ? range.min : 0.0;
    const double span = range.any ? range.max - range.min : 0.0;
    q.inverseStep = span > 0 ? 65535.0 / span : 0.0;
    // A single-valued volume stores zeros; step 1 keeps scale nonzero for whoever divides by it.
    const double step = span > 0 ? span / 65535.0 : 1.0;
    const double slope = info.scale, intercept = info.offset;
    info.storedType = VoxelType::U16;
    info.scale = slope * step;
    info.offset = slope * q.min + intercept;
    return q;
}

namespace {

inline uint16_t byteSwap(uint16_t v) {
    return __builtin_bswap16(v);
}
inline uint32_t byteSwap(uint32_t v) {
    return __builtin_bswap32(v);
}

template <typename T> void decodeInts(const uint8_t* src, size_t count, bool swap, int32_t* out) {
    for (size_t i = 0; i < count; ++i) {
        T v;
        std::memcpy(&v, src + i * sizeof(T), sizeof(T));
        if (swap) v = std::bit_cast<T>(byteSwap(std::bit_cast<std::make_unsigned_t<T>>(v)));
        out[i] = static_cast<int32_t>(v);
    }
}

} // namespace

void SampleDecoder::decode(const uint8_t* src, size_t count, int32_t* out) const {
    switch (type) {
    case VoxelType::U8:
        std::copy(src, src + count, out);
        return;
    case VoxelType::I16:
        decodeInts<int16_t>(src, count, swap, out);
        return;
    case VoxelType::U16:
        decodeInts<uint16_t>(src, count, swap, out);
        return;
    case VoxelType::I32:
        decodeInts<int32_t>(src, count, swap, out);
        return;
    case VoxelType::F32:
        for (size_t i = 0; i < count; ++i) {
            uint32_t bits;
            std::memcpy(&bits, src + i * 4, 4);
            if (swap) bits = byteSwap(bits);
            out[i] = quantization(std::bit_cast<float>(bits));
        }
        return;
    }
}

void checkBox(const Box& box, const Dims& dims, size_t outSize, std::string_view what) {
    int64_t count = 1;
    for (int a = 0; a < 3; ++a) {
        if (box.origin[a] < 0 || box.size[a] < 0 || box.size[a] > dims[a] ||
            box.origin[a] > dims[a] - box.size[a])
            fail("{}: box at {},{},{} of {}x{}x{} is outside dims {}x{}x{}", what, box.origin[0],
                 box.origin[1], box.origin[2], box.size[0], box.size[1], box.size[2], dims[0],
                 dims[1], dims[2]);
        count *= box.size[a];
    }
    if (static_cast<uint64_t>(count) != outSize)
        fail("{}: box of {} voxels given an output of {}", what, count, outSize);
}

namespace {

SampleDecoder decoderFor(VolumeInfo& info, Endian endian) {
    SampleDecoder d;
    d.type = info.sourceType;
    d.swap = endian != hostEndian() && voxelTypeBytes(info.sourceType) > 1;
    if (info.sourceType != VoxelType::F32) info.storedType = info.sourceType;
    return d;
}

void addFloats(FloatRange& range, const uint8_t* src, size_t count, bool swap) {
    for (size_t i = 0; i < count; ++i) {
        uint32_t bits;
        std::memcpy(&bits, src + i * 4, 4);
        if (swap) bits = byteSwap(bits);
        range.add(std::bit_cast<float>(bits));
    }
}

constexpr size_t kRunBytes = size_t{8} << 20; // largest single pread in readBox

} // namespace

// ---- sources

RawFileSource::RawFileSource(const std::string& path, uint64_t offset, VolumeInfo info,
                             Endian endian)
    : file_(path), offset_(offset), info_(std::move(info)) {
    const int bpv = voxelTypeBytes(info_.sourceType);
    const uint64_t bytes = static_cast<uint64_t>(validateDims(info_.dims, bpv, path)) * bpv;
    const uint64_t have = file_.size() > offset_ ? file_.size() - offset_ : 0;
    if (have < bytes)
        fail("{}: truncated: expected {} bytes of voxel data, found {}", path, bytes, have);
    decoder_ = decoderFor(info_, endian);
    if (info_.sourceType == VoxelType::F32) {
        // One bounded pass for min/max; the quantizer needs the range before any box is served.
        FloatRange range;
        std::vector<uint8_t> chunk(static_cast<size_t>(std::min<uint64_t>(bytes, kRunBytes)));
        for (uint64_t pos = 0; pos < bytes; pos += chunk.size()) {
            const size_t n = static_cast<size_t>(std::min<uint64_t>(chunk.size(), bytes - pos));
            if (file_.readAt(offset_ + pos, std::span(chunk.data(), n)) != n)
                fail("{}: file shrank while reading", path);
            addFloats(range, chunk.data(), n / 4, decoder_.swap);
        }
        decoder_.quantization = applyFloatMapping(info_, range);
    }
}

void RawFileSource::readBox(const Box& box, std::span<int32_t> out) {
    checkBox(box, info_.dims, out.size(), file_.path());
    if (out.empty()) return;
    const Dims& d = info_.dims;
    const uint64_t bpv = static_cast<uint64_t>(voxelTypeBytes(info_.sourceType));
    const uint64_t rowBytes = static_cast<uint64_t>(box.size[0]) * bpv;
    const size_t rowVoxels = static_cast<size_t>(box.size[0]);
    // Rows close together in the file share one pread, gaps included: a syscall per short row
    // costs more than copying a few skipped bytes from the page cache.
    const uint64_t maxGap = std::max<uint64_t>(3 * rowBytes, 4096);
    std::vector<uint8_t> buffer;
    std::vector<uint64_t> rowStarts; // offsets of the run's rows, relative to runStart
    uint64_t runStart = 0, runEnd = 0;
    size_t runOut = 0, nextOut = 0;
    auto flush = [&] {
        if (rowStarts.empty()) return;
        const uint64_t bytes = runEnd - runStart;
        buffer.resize(static_cast<size_t>(bytes));
        if (file_.readAt(runStart, std::span(buffer)) != bytes)
            fail("{}: file shrank: cannot read {} bytes at {}", file_.path(), bytes, runStart);
        for (size_t r = 0; r < rowStarts.size(); ++r)
            decoder_.decode(buffer.data() + rowStarts[r], rowVoxels,
                            out.data() + runOut + r * rowVoxels);
        rowStarts.clear();
    };
    for (int64_t z = 0; z < box.size[2]; ++z)
        for (int64_t y = 0; y < box.size[1]; ++y) {
            const uint64_t voxel = static_cast<uint64_t>(
                ((box.origin[2] + z) * d[1] + box.origin[1] + y) * d[0] + box.origin[0]);
            const uint64_t at = offset_ + voxel * bpv;
            const bool extend = !rowStarts.empty() && at >= runEnd && at - runEnd <= maxGap &&
                                at + rowBytes - runStart <= kRunBytes;
            if (!extend) {
                flush();
                runStart = at;
                runOut = nextOut;
            }
            rowStarts.push_back(at - runStart);
            runEnd = at + rowBytes;
            nextOut += rowVoxels;
        }
    flush();
}

BufferSource::BufferSource(std::vector<uint8_t> data, VolumeInfo info, Endian endian)
    : data_(std::move(data)), info_(std::move(info)) {
    const int bpv = voxelTypeBytes(info_.sourceType);
    const uint64_t bytes =
        static_cast<uint64_t>(validateDims(info_.dims, bpv, info_.description)) * bpv;
    if (data_.size() != bytes)
        fail("{}: expected {} bytes of voxel data, given {}", info_.description, bytes,
             data_.size());
    // Swap once here rather than on every read.
    if (endian != hostEndian()) swapBytes(std::span(data_), bpv);
    decoder_ = decoderFor(info_, hostEndian());
    if (info_.sourceType == VoxelType::F32) {
        FloatRange range;
        addFloats(range, data_.data(), data_.size() / 4, false);
        decoder_.quantization = applyFloatMapping(info_, range);
    }
}

void BufferSource::readBox(const Box& box, std::span<int32_t> out) {
    checkBox(box, info_.dims, out.size(), info_.description);
    const Dims& d = info_.dims;
    const size_t bpv = static_cast<size_t>(voxelTypeBytes(info_.sourceType));
    size_t i = 0;
    for (int64_t z = 0; z < box.size[2]; ++z)
        for (int64_t y = 0; y < box.size[1]; ++y) {
            const size_t voxel = static_cast<size_t>(
                ((box.origin[2] + z) * d[1] + box.origin[1] + y) * d[0] + box.origin[0]);
            decoder_.decode(data_.data() + voxel * bpv, static_cast<size_t>(box.size[0]),
                            out.data() + i);
            i += static_cast<size_t>(box.size[0]);
        }
}

// ---- opening data

namespace {

uint64_t dataBytes(const DataSpec& spec, const std::string& what) {
    const int bpv = voxelTypeBytes(spec.info.sourceType);
    return static_cast<uint64_t>(validateDims(spec.info.dims, bpv, what)) * bpv;
}

[[noreturn]] void truncated(const std::string& what, uint64_t expected, uint64_t found) {
    fail("{}: truncated: expected {} bytes of voxel data, found {}", what, expected, found);
}

std::unique_ptr<VolumeSource> inflateToSource(Inflater& inflater, const DataSpec& spec,
                                              uint64_t bytes, const std::string& what) {
    if (inflater.skip(spec.skip) < spec.skip) truncated(what, bytes, 0);
    std::vector<uint8_t> data = inflateUpTo(inflater, bytes);
    if (data.size() < bytes) truncated(what, bytes, data.size());
    return std::make_unique<BufferSource>(std::move(data), spec.info, spec.endian);
}

} // namespace

std::unique_ptr<VolumeSource> openData(const std::string& path, uint64_t fileOffset,
                                       const DataSpec& spec) {
    const uint64_t bytes = dataBytes(spec, path);
    if (spec.compressed) {
        InputFile file(path);
        if (fileOffset > file.size()) truncated(path, bytes, 0);
        Inflater inflater(fileInput(file, fileOffset), path);
        return inflateToSource(inflater, spec, bytes, path);
    }
    uint64_t offset = fileOffset + spec.skip;
    if (spec.atEnd) {
        const uint64_t size = InputFile(path).size();
        if (size < bytes + fileOffset)
            truncated(path, bytes, size > fileOffset ? size - fileOffset : 0);
        offset = size - bytes;
    }
    return std::make_unique<RawFileSource>(path, offset, spec.info, spec.endian);
}

std::unique_ptr<VolumeSource> openData(std::string_view bytes, const DataSpec& spec,
                                       const std::string& what) {
    const uint64_t want = dataBytes(spec, what);
    if (spec.compressed) {
        Inflater inflater(memoryInput(bytes), what);
        return inflateToSource(inflater, spec, want, what);
    }
    uint64_t offset = spec.skip;
    if (spec.atEnd) {
        if (bytes.size() < want) truncated(what, want, bytes.size());
        offset = bytes.size() - want;
    }
    const uint64_t have = bytes.size() > offset ? bytes.size() - offset : 0;
    if (have < want) truncated(what, want, have);
    const auto* begin = reinterpret_cast<const uint8_t*>(bytes.data()) + offset;
    return std::make_unique<BufferSource>(std::vector<uint8_t>(begin, begin + want), spec.info,
                                          spec.endian);
}

// ---- text

std::string_view trim(std::string_view text) {
    const auto space = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; };
    while (!text.empty() && space(text.front())) text.remove_prefix(1);
    while (!text.empty() && space(text.back())) text.remove_suffix(1);
    return text;
}

std::string toLower(std::string_view text) {
    std::string out(text);
    for (char& c : out)
        if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
    return out;
}

std::vector<std::string_view> splitWords(std::string_view text) {
    std::vector<std::string_view> words;
    size_t i = 0;
    while (i < text.size()) {
        while (i < text.size() && (text[i] == ' ' || text[i] == '\t' || text[i] == '\r')) ++i;
        const size_t start = i;
        while (i < text.size() && text[i] != ' ' && text[i] != '\t' && text[i] != '\r') ++i;
        if (i > start) words.push_back(text.substr(start, i - start));
    }
    return words;
}

std::optional<int64_t> parseInt(std::string_view text) {
    text = trim(text);
    if (!text.empty() && text.front() == '+') text.remove_prefix(1);
    int64_t value = 0;
    const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
    if (ec != std::errc() || end != text.data() + text.size() || text.empty()) return std::nullopt;
    return value;
}

std::optional<double> parseDouble(std::string_view text) {
    text = trim(text);
    if (!text.empty() && text.front() == '+') text.remove_prefix(1);
    double value = 0;
    const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
    if (ec != std::errc() || end != text.data() + text.size() || text.empty()) return std::nullopt;
    return value;
}

bool endsWith(std::string_view text, std::string_view suffix) {
    return text.size() >= suffix.size() && text.substr(text.size() - suffix.size()) == suffix;
}

std::string baseName(const std::string& path) {
    return std::filesystem::path(path).filename().string();
}

std::string resolveBeside(const std::string& headerPath, const std::string& name) {
    const std::filesystem::path p(name);
    if (p.is_absolute()) return name;
    return (std::filesystem::path(headerPath).parent_path() / p).string();
}

double sanitizeSpacing(double value) {
    if (!std::isfinite(value) || value == 0.0) return 1.0;
    return std::fabs(value);
}

void setGeometry(VolumeInfo& info, const std::vector<int64_t>& sizes, int64_t axes,
                 std::string_view axesKey, const std::vector<double>& lengths,
                 std::string_view lengthsKey, std::string_view what) {
    info.dims = {sizes[0], sizes[1], axes == 3 ? sizes[2] : 1};
    validateDims(info.dims, voxelTypeBytes(info.sourceType), what);
    if (!lengths.empty() && static_cast<int64_t>(lengths.size()) != axes)
        fail("{}: {} has {} values for {} {}", what, lengthsKey, lengths.size(), axesKey, axes);
    for (size_t a = 0; a < lengths.size(); ++a) info.spacing[a] = sanitizeSpacing(lengths[a]);
}

} // namespace fovea
