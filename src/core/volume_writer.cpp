#include "volume_writer.h"

#include "error.h"
#include "reader_util.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <unistd.h>
#include <vector>
#include <zlib.h>

namespace fovea {

namespace {

// Writes to "<path>.tmp-<pid>" and renames onto `path` at commit().
class OutputFile {
public:
    explicit OutputFile(std::string path)
        : path_(std::move(path)), temp_(path_ + ".tmp-" + std::to_string(::getpid())) {
        file_ = std::fopen(temp_.c_str(), "wb");
        if (!file_) fail("{}: cannot create: {}", path_, std::strerror(errno));
    }
    ~OutputFile() {
        if (file_) {
            std::fclose(file_);
            std::remove(temp_.c_str());
        }
    }
    OutputFile(const OutputFile&) = delete;
    OutputFile& operator=(const OutputFile&) = delete;

    void write(const void* data, size_t size) {
        if (size > 0 && std::fwrite(data, 1, size, file_) != size)
            fail("{}: write failed: {}", path_, std::strerror(errno));
    }
    void commit() {
        const bool ok = std::fflush(file_) == 0;
        const int e = errno;
        const bool closed = std::fclose(file_) == 0;
        file_ = nullptr;
        if (!ok || !closed) {
            std::remove(temp_.c_str());
            fail("{}: write failed: {}", path_, std::strerror(e));
        }
        if (std::rename(temp_.c_str(), path_.c_str()) != 0) {
            const int re = errno;
            std::remove(temp_.c_str());
            fail("{}: cannot rename into place: {}", path_, std::strerror(re));
        }
    }

private:
    std::string path_, temp_;
    std::FILE* file_ = nullptr;
};

// Bytes to a file, plain or through gzip.
class Sink {
public:
    Sink(OutputFile& file, bool gzip) : file_(file), gzip_(gzip) {
        if (gzip_ && deflateInit2(&zs_, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) != Z_OK)
            fail("gzip: cannot start zlib");
    }
    ~Sink() {
        if (gzip_) deflateEnd(&zs_);
    }
    Sink(const Sink&) = delete;
    Sink& operator=(const Sink&) = delete;

    void write(const void* data, size_t size) {
        if (!gzip_) return file_.write(data, size);
        zs_.next_in = static_cast<Bytef*>(const_cast<void*>(data));
        zs_.avail_in = static_cast<uInt>(size);
        pump(Z_NO_FLUSH);
    }
    void finish() {
        if (gzip_) pump(Z_FINISH);
    }

private:
    void pump(int flush) {
        std::array<uint8_t, 1 << 16> out;
        int ret;
        do {
            zs_.next_out = out.data();
            zs_.avail_out = static_cast<uInt>(out.size());
            ret = deflate(&zs_, flush);
            if (ret == Z_STREAM_ERROR) fail("gzip: zlib stream error");
            file_.write(out.data(), out.size() - zs_.avail_out);
        } while (zs_.avail_out == 0 || (flush == Z_FINISH && ret != Z_STREAM_END));
    }

    OutputFile& file_;
    bool gzip_;
    z_stream zs_{};
};

// A Volume seen as a source, without copying it.
class VolumeView final : public VolumeSource {
public:
    explicit VolumeView(const Volume& volume) : volume_(volume) {
        if (volume.voxels.size() != static_cast<size_t>(voxelCount(volume.info.dims)))
            fail("write: volume of {}x{}x{} holds {} voxels", volume.info.dims[0],
                 volume.info.dims[1], volume.info.dims[2], volume.voxels.size());
    }
    const VolumeInfo& info() const override { return volume_.info; }
    void readBox(const Box& box, std::span<int32_t> out) override {
        checkBox(box, volume_.info.dims, out.size(), "write");
        size_t i = 0;
        for (int64_t z = 0; z < box.size[2]; ++z)
            for (int64_t y = 0; y < box.size[1]; ++y) {
                const int32_t* row =
                    volume_.voxels.data() +
                    volume_.index(box.origin[0], box.origin[1] + y, box.origin[2] + z);
                std::copy(row, row + box.size[0], out.data() + i);
                i += static_cast<size_t>(box.size[0]);
            }
    }

private:
    const Volume& volume_;
};

template <typename T> void putLittle(uint8_t* at, T value) {
    auto bits = std::bit_cast<std::conditional_t<sizeof(T) == 2, uint16_t, uint32_t>>(value);
    for (size_t i = 0; i < sizeof(T); ++i) at[i] = static_cast<uint8_t>(bits >> (8 * i));
}

// Streams the source as little-endian storedType samples, a slab of ~16 Mi voxels at a time.
void writeVoxels(VolumeSource& source, Sink& sink) {
    const VolumeInfo& info = source.info();
    const VoxelType type = info.storedType;
    const int bpv = voxelTypeBytes(type);
    const Dims& d = info.dims;
    validateDims(d, bpv, "write");
    const int64_t lo = voxelTypeMin(type), hi = voxelTypeMax(type);
    constexpr int64_t kBudget = int64_t{1} << 24;
    const int64_t slice = d[0] * d[1];
    std::vector<int32_t> values;
    std::vector<uint8_t> bytes;
    auto emit = [&](const Box& box) {
        values.resize(static_cast<size_t>(box.size[0] * box.size[1] * box.size[2]));
        source.readBox(box, std::span(values));
        bytes.resize(values.size() * static_cast<size_t>(bpv));
        uint8_t* out = bytes.data();
        for (const int32_t raw : values) {
            const int32_t v = static_cast<int32_t>(std::clamp<int64_t>(raw, lo, hi));
            switch (type) {
            case VoxelType::U8:
                *out = static_cast<uint8_t>(v);
                break;
            case VoxelType::I16:
                putLittle(out, static_cast<int16_t>(v));
                break;
            case VoxelType::U16:
                putLittle(out, static_cast<uint16_t>(v));
                break;
            case VoxelType::I32:
            case VoxelType::F32:
                putLittle(out, v);
                break;
            }
            out += bpv;
        }
        sink.write(bytes.data(), bytes.size());
    };
    if (slice <= kBudget) {
        const int64_t slab = std::max<int64_t>(1, kBudget / slice);
        for (int64_t z = 0; z < d[2]; z += slab)
            emit(Box{{0, 0, z}, {d[0], d[1], std::min(slab, d[2] - z)}});
    } else {
        const int64_t rows = std::max<int64_t>(1, kBudget / d[0]);
        for (int64_t z = 0; z < d[2]; ++z)
            for (int64_t y = 0; y < d[1]; y += rows)
                emit(Box{{0, y, z}, {d[0], std::min(rows, d[1] - y), 1}});
    }
}

int16_t niftiDatatype(VoxelType type) {
    switch (type) {
    case VoxelType::U8:
        return 2;
    case VoxelType::I16:
        return 4;
    case VoxelType::I32:
        return 8;
    case VoxelType::U16:
        return 512;
    case VoxelType::F32:
        return 16;
    }
    return 0;
}

// nifti1.h layout; 4 bytes of "no extensions" after the 348, so vox_offset is 352.
std::array<uint8_t, 352> niftiHeader(const VolumeInfo& info) {
    std::array<uint8_t, 352> h{};
    const VoxelType type = info.storedType == VoxelType::F32 ? VoxelType::U16 : info.storedType;
    putLittle<int32_t>(&h[0], 348);
    const int16_t dim[8] = {3,
                            static_cast<int16_t>(info.dims[0]),
                            static_cast<int16_t>(info.dims[1]),
                            static_cast<int16_t>(info.dims[2]),
                            1,
                            1,
                            1,
                            1};
    for (int i = 0; i < 8; ++i) putLittle(&h[40 + 2 * i], dim[i]);
    putLittle<int16_t>(&h[70], niftiDatatype(type));
    putLittle<int16_t>(&h[72], static_cast<int16_t>(8 * voxelTypeBytes(type)));
    const float pixdim[4] = {1.0f, static_cast<float>(info.spacing[0]),
                             static_cast<float>(info.spacing[1]),
                             static_cast<float>(info.spacing[2])};
    for (int i = 0; i < 4; ++i) putLittle(&h[76 + 4 * i], pixdim[i]);
    putLittle(&h[108], 352.0f);
    putLittle(&h[112], static_cast<float>(info.scale));
    putLittle(&h[116], static_cast<float>(info.offset));
    h[123] = 2; // xyzt_units: mm
    std::memcpy(&h[148], "fovea", 5);
    putLittle<int16_t>(&h[254], 1); // sform_code: scanner anatomical, a plain scaling
    for (int row = 0; row < 3; ++row)
        putLittle(&h[280 + 16 * row + 4 * row], static_cast<float>(info.spacing[row]));
    std::memcpy(&h[344], "n+1\0", 4);
    return h;
}

std::string rawPathFor(const std::string& jsonPath) {
    return std::filesystem::path(jsonPath).replace_extension(".raw").string();
}

} // namespace

void writeNifti(const std::string& path, VolumeSource& source) {
    const VolumeInfo& info = source.info();
    for (int a = 0; a < 3; ++a)
        if (info.dims[a] > 32767)
            fail("{}: dims {}x{}x{} exceed NIfTI-1's 32767 per axis; write raw+JSON instead", path,
                 info.dims[0], info.dims[1], info.dims[2]);
    validateDims(info.dims, voxelTypeBytes(info.storedType), path);
    OutputFile file(path);
    {
        Sink sink(file, endsWith(toLower(path), ".gz"));
        const auto header = niftiHeader(info);
        sink.write(header.data(), header.size());
        writeVoxels(source, sink);
        sink.finish();
    }
    file.commit();
}

void writeNifti(const std::string& path, const Volume& volume) {
    VolumeView view(volume);
    writeNifti(path, view);
}

void writeRawJson(const std::string& jsonPath, VolumeSource& source) {
    const VolumeInfo& info = source.info();
    const std::string rawPath = rawPathFor(jsonPath);
    if (rawPath == jsonPath) fail("{}: the sidecar must not end in .raw", jsonPath);
    {
        OutputFile raw(rawPath);
        Sink sink(raw, false);
        writeVoxels(source, sink);
        raw.commit();
    }
    nlohmann::ordered_json doc;
    doc["dims"] = {info.dims[0], info.dims[1], info.dims[2]};
    doc["type"] = std::string(voxelTypeName(info.storedType));
    doc["spacing"] = {info.spacing[0], info.spacing[1], info.spacing[2]};
    doc["endian"] = "little";
    doc["data"] = baseName(rawPath);
    doc["slope"] = info.scale;
    doc["intercept"] = info.offset;
    doc["description"] = info.description;
    const std::string text = doc.dump(2) + "\n";
    OutputFile json(jsonPath);
    json.write(text.data(), text.size());
    json.commit();
}

void writeRawJson(const std::string& jsonPath, const Volume& volume) {
    VolumeView view(volume);
    writeRawJson(jsonPath, view);
}

namespace {

bool isNiftiName(const std::string& path) {
    const std::string lower = toLower(path);
    return endsWith(lower, ".nii") || endsWith(lower, ".nii.gz");
}

} // namespace

void checkVolumeName(const std::string& path) {
    if (!isNiftiName(path) && !endsWith(toLower(path), ".json"))
        fail("{}: volumes are written as NIfTI (.nii, .nii.gz) or raw + JSON (.json)", path);
}

void writeVolume(const std::string& path, VolumeSource& source) {
    checkVolumeName(path);
    if (isNiftiName(path))
        writeNifti(path, source);
    else
        writeRawJson(path, source);
}

void writeVolume(const std::string& path, const Volume& volume) {
    VolumeView view(volume);
    writeVolume(path, view);
}

} // namespace fovea
