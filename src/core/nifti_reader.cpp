// NIfTI-1 single-file reader (.nii, .nii.gz). The 348-byte header layout is that of nifti1.h.

#include "error.h"
#include "reader_util.h"
#include "readers.h"

#include <array>
#include <bit>
#include <cmath>
#include <cstring>

namespace fovea {

namespace {

constexpr size_t kHeaderBytes = 348;

// Byte offsets of the fields we read.
constexpr size_t kSizeofHdr = 0, kDim = 40, kDatatype = 70, kPixdim = 76, kVoxOffset = 108,
                 kSclSlope = 112, kSclInter = 116, kMagic = 344;

class HeaderView {
public:
    HeaderView(const uint8_t* bytes, bool swap) : bytes_(bytes), swap_(swap) {}
    int16_t i16(size_t at) const {
        uint16_t v;
        std::memcpy(&v, bytes_ + at, 2);
        return static_cast<int16_t>(swap_ ? __builtin_bswap16(v) : v);
    }
    int32_t i32(size_t at) const {
        uint32_t v;
        std::memcpy(&v, bytes_ + at, 4);
        return static_cast<int32_t>(swap_ ? __builtin_bswap32(v) : v);
    }
    float f32(size_t at) const { return std::bit_cast<float>(i32(at)); }

private:
    const uint8_t* bytes_;
    bool swap_;
};

std::string_view datatypeName(int code) {
    switch (code) {
    case 1:
        return "binary";
    case 2:
        return "uint8";
    case 4:
        return "int16";
    case 8:
        return "int32";
    case 16:
        return "float32";
    case 32:
        return "complex64";
    case 64:
        return "float64";
    case 128:
        return "rgb24";
    case 256:
        return "int8";
    case 512:
        return "uint16";
    case 768:
        return "uint32";
    case 1024:
        return "int64";
    case 1280:
        return "uint64";
    case 1536:
        return "float128";
    case 1792:
        return "complex128";
    case 2048:
        return "complex256";
    case 2304:
        return "rgba32";
    default:
        return "unknown";
    }
}

// The header's facts as a DataSpec whose skip is vox_offset (counted from the start of the file,
// or of the inflated stream for .nii.gz).
DataSpec parseHeader(const uint8_t* bytes, size_t size, const std::string& what) {
    if (size < kHeaderBytes) fail("{}: truncated header: {} of {} bytes", what, size, kHeaderBytes);
    int32_t sizeofHdr;
    std::memcpy(&sizeofHdr, bytes + kSizeofHdr, 4);
    const int32_t swapped =
        static_cast<int32_t>(__builtin_bswap32(static_cast<uint32_t>(sizeofHdr)));
    bool swap = false;
    if (sizeofHdr == 348) {
        swap = false;
    } else if (swapped == 348) {
        swap = true;
    } else if (sizeofHdr == 540 || swapped == 540) {
        fail("{}: NIfTI-2 is not supported (convert to NIfTI-1)", what);
    } else {
        fail("{}: not a NIfTI-1 file: sizeof_hdr is {}, expected 348", what, sizeofHdr);
    }
    const HeaderView h(bytes, swap);

    const char* magic = reinterpret_cast<const char*>(bytes + kMagic);
    if (std::memcmp(magic, "ni1\0", 4) == 0)
        fail("{}: magic 'ni1' marks a .hdr/.img pair; only single-file .nii is supported", what);
    if (std::memcmp(magic, "n+1\0", 4) != 0)
        fail("{}: wrong magic: expected 'n+1' of a single-file NIfTI-1", what);

    const int rank = h.i16(kDim);
    if (rank < 2 || rank > 7)
        fail("{}: dim[0] is {}: only 3D volumes (or 4D with one volume) are supported", what, rank);
    for (int a = 4; a <= rank; ++a)
        if (h.i16(kDim + 2 * a) != 1)
            fail("{}: dim[{}] is {}: only a single 3D volume is supported", what, a,
                 h.i16(kDim + 2 * a));

    DataSpec spec;
    VolumeInfo& info = spec.info;
    info.dims = {h.i16(kDim + 2), h.i16(kDim + 4), rank == 2 ? 1 : h.i16(kDim + 6)};

    const int datatype = h.i16(kDatatype);
    switch (datatype) {
    case 2:
        info.sourceType = VoxelType::U8;
        break;
    case 4:
        info.sourceType = VoxelType::I16;
        break;
    case 8:
        info.sourceType = VoxelType::I32;
        break;
    case 16:
        info.sourceType = VoxelType::F32;
        break;
    case 512:
        info.sourceType = VoxelType::U16;
        break;
    default:
        fail("{}: unsupported datatype {} ({}); supported: uint8, int16, uint16, int32, float32",
             what, datatype, datatypeName(datatype));
    }
    validateDims(info.dims, voxelTypeBytes(info.sourceType), what);

    for (int a = 0; a < 3; ++a) info.spacing[a] = sanitizeSpacing(h.f32(kPixdim + 4 * (a + 1)));

    const float voxOffset = h.f32(kVoxOffset);
    if (!std::isfinite(voxOffset) || voxOffset < static_cast<float>(kHeaderBytes) ||
        voxOffset > 1e12f || std::floor(voxOffset) != voxOffset)
        fail("{}: vox_offset {} is not a byte offset past the 348-byte header", what, voxOffset);
    spec.skip = static_cast<uint64_t>(voxOffset);

    // scl_slope 0 (or not a number) means the stored values are the physical ones.
    const float slope = h.f32(kSclSlope), intercept = h.f32(kSclInter);
    if (std::isfinite(slope) && slope != 0.0f) {
        info.scale = slope;
        info.offset = std::isfinite(intercept) ? intercept : 0.0;
    }
    info.description = "NIfTI-1 " + baseName(what);
    spec.endian = swap != (hostEndian() == Endian::Big) ? Endian::Big : Endian::Little;
    return spec;
}

bool isGzip(const uint8_t* bytes, size_t size) {
    return size >= 2 && bytes[0] == 0x1f && bytes[1] == 0x8b;
}

} // namespace

std::unique_ptr<VolumeSource> openNifti(const std::string& path) {
    const InputFile file(path);
    std::array<uint8_t, kHeaderBytes> header{};
    size_t got = file.readAt(0, std::span(header));
    const bool compressed = isGzip(header.data(), got);
    if (compressed) {
        Inflater inflater(fileInput(file, 0), path);
        got = inflater.read(std::span(header));
    }
    DataSpec spec = parseHeader(header.data(), got, path);
    spec.compressed = compressed;
    return openData(path, 0, spec);
}

std::unique_ptr<VolumeSource> parseNiftiBytes(std::string_view bytes, const std::string& name) {
    const auto* data = reinterpret_cast<const uint8_t*>(bytes.data());
    const bool compressed = isGzip(data, bytes.size());
    std::array<uint8_t, kHeaderBytes> header{};
    size_t got = std::min(bytes.size(), kHeaderBytes);
    std::memcpy(header.data(), data, got);
    if (compressed) {
        Inflater inflater(memoryInput(bytes), name);
        got = inflater.read(std::span(header));
    }
    DataSpec spec = parseHeader(header.data(), got, name);
    spec.compressed = compressed;
    return openData(bytes, spec, name);
}

} // namespace fovea
