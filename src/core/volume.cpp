#include "volume.h"

#include "error.h"

#include <algorithm>
#include <limits>

namespace fovea {

int64_t validateDims(const Dims& dims, int bytesPerVoxel, std::string_view what) {
    for (int a = 0; a < 3; ++a) {
        if (dims[a] <= 0)
            fail("{}: dims {}x{}x{}: a dimension is {}", what, dims[0], dims[1], dims[2],
                 dims[a] == 0 ? "zero" : "negative");
        if (dims[a] > kMaxAxis)
            fail("{}: dims {}x{}x{}: an axis exceeds the supported {}", what, dims[0], dims[1],
                 dims[2], kMaxAxis);
    }
    const int64_t count = dims[0] * dims[1] * dims[2]; // each <= 2^20: no overflow in int64
    if (count > kMaxVoxels ||
        static_cast<uint64_t>(count) > std::numeric_limits<size_t>::max() / 4 / bytesPerVoxel)
        fail("{}: dims {}x{}x{}: {} voxels is more than this build supports", what, dims[0],
             dims[1], dims[2], count);
    return count;
}

Volume readAll(VolumeSource& source) {
    Volume volume;
    volume.info = source.info();
    volume.voxels.resize(static_cast<size_t>(voxelCount(volume.info.dims)));
    // Slab by slab keeps each read small enough for sources that stream.
    const Dims& d = volume.info.dims;
    const int64_t slice = d[0] * d[1];
    const int64_t slab = std::max<int64_t>(1, (int64_t{16} << 20) / std::max<int64_t>(1, slice));
    for (int64_t z = 0; z < d[2]; z += slab) {
        const int64_t nz = std::min(slab, d[2] - z);
        source.readBox(
            Box{{0, 0, z}, {d[0], d[1], nz}},
            std::span<int32_t>(volume.voxels.data() + z * slice, static_cast<size_t>(nz * slice)));
    }
    return volume;
}

MemorySource::MemorySource(Volume volume) : volume_(std::move(volume)) {}

void MemorySource::readBox(const Box& box, std::span<int32_t> out) {
    size_t i = 0;
    for (int64_t z = 0; z < box.size[2]; ++z)
        for (int64_t y = 0; y < box.size[1]; ++y) {
            const int32_t* row = volume_.voxels.data() +
                                 volume_.index(box.origin[0], box.origin[1] + y, box.origin[2] + z);
            std::copy(row, row + box.size[0], out.data() + i);
            i += static_cast<size_t>(box.size[0]);
        }
}

} // namespace fovea
