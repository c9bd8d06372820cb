#pragma once

#include "voxel_type.h"

#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace fovea {

using Dims = std::array<int64_t, 3>;   // x, y, z in voxels
using Spacing = std::array<double, 3>; // x, y, z in mm

// Largest accepted extent per axis and in all; larger requests are refused as absurd, not tried.
inline constexpr int64_t kMaxAxis = int64_t{1} << 20;
inline constexpr int64_t kMaxVoxels = int64_t{1} << 40;

// Throws Error naming `what` when a dimension is zero, negative, beyond kMaxAxis, or when the
// voxel count times bytesPerVoxel overflows; returns the voxel count.
int64_t validateDims(const Dims& dims, int bytesPerVoxel, std::string_view what);

inline int64_t voxelCount(const Dims& dims) {
    return dims[0] * dims[1] * dims[2];
}

// An axis-aligned box of voxels: origin and size, both in voxels.
struct Box {
    Dims origin{0, 0, 0};
    Dims size{0, 0, 0};
};

struct VolumeInfo {
    Dims dims{0, 0, 0};
    Spacing spacing{1.0, 1.0, 1.0};
    VoxelType sourceType = VoxelType::U8; // as found in the file
    VoxelType storedType = VoxelType::U8; // integer type of the values we hold (f32 -> u16)
    double scale = 1.0;                   // physical value = stored * scale + offset
    double offset = 0.0;                  // (NIfTI scl_slope / scl_inter, float quantization)
    std::string description;              // where it came from, for `fovea info`
};

// Where voxels come from: a file, a generated phantom, memory. Boxes are read on demand so that
// preprocessing can walk a volume larger than memory root by root.
class VolumeSource {
public:
    virtual ~VolumeSource() = default;
    virtual const VolumeInfo& info() const = 0;
    // Reads `box` (inside dims) into `out`, x fastest, then y, then z; out.size() == box voxels.
    // Throws Error when the underlying data cannot be read (truncated file, I/O error).
    virtual void readBox(const Box& box, std::span<int32_t> out) = 0;
};

// A whole volume in memory, x fastest.
struct Volume {
    VolumeInfo info;
    std::vector<int32_t> voxels;

    int64_t index(int64_t x, int64_t y, int64_t z) const {
        return (z * info.dims[1] + y) * info.dims[0] + x;
    }
    int32_t at(int64_t x, int64_t y, int64_t z) const { return voxels[index(x, y, z)]; }
};

Volume readAll(VolumeSource& source);

class MemorySource final : public VolumeSource {
public:
    explicit MemorySource(Volume volume);
    const VolumeInfo& info() const override { return volume_.info; }
    void readBox(const Box& box, std::span<int32_t> out) override;
    const Volume& volume() const { return volume_; }

private:
    Volume volume_;
};

} // namespace fovea
