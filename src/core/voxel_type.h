#pragma once

#include <cstdint>
#include <optional>
#include <string_view>

namespace fovea {

// Voxel types as found in files. Stored volumes hold integers only: f32 is quantized on read.
enum class VoxelType : uint8_t { U8 = 1, I16 = 2, U16 = 3, I32 = 4, F32 = 5 };

std::string_view voxelTypeName(VoxelType type);
std::optional<VoxelType> voxelTypeFromName(std::string_view name);
int voxelTypeBytes(VoxelType type);
bool isInteger(VoxelType type);
// The inclusive value range of an integer type (f32 reports the range it is quantized to: u16).
int64_t voxelTypeMin(VoxelType type);
int64_t voxelTypeMax(VoxelType type);

} // namespace fovea
