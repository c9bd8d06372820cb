#include "voxel_type.h"

#include <limits>

namespace fovea {

std::string_view voxelTypeName(VoxelType type) {
    switch (type) {
    case VoxelType::U8:
        return "u8";
    case VoxelType::I16:
        return "i16";
    case VoxelType::U16:
        return "u16";
    case VoxelType::I32:
        return "i32";
    case VoxelType::F32:
        return "f32";
    }
    return "unknown";
}

std::optional<VoxelType> voxelTypeFromName(std::string_view name) {
    for (auto type :
         {VoxelType::U8, VoxelType::I16, VoxelType::U16, VoxelType::I32, VoxelType::F32})
        if (voxelTypeName(type) == name) return type;
    return std::nullopt;
}

int voxelTypeBytes(VoxelType type) {
    switch (type) {
    case VoxelType::U8:
        return 1;
    case VoxelType::I16:
    case VoxelType::U16:
        return 2;
    case VoxelType::I32:
    case VoxelType::F32:
        return 4;
    }
    return 0;
}

bool isInteger(VoxelType type) {
    return type != VoxelType::F32;
}

int64_t voxelTypeMin(VoxelType type) {
    switch (type) {
    case VoxelType::I16:
        return std::numeric_limits<int16_t>::min();
    case VoxelType::I32:
        return std::numeric_limits<int32_t>::min();
    default:
        return 0;
    }
}

int64_t voxelTypeMax(VoxelType type) {
    switch (type) {
    case VoxelType::U8:
        return std::numeric_limits<uint8_t>::max();
    case VoxelType::I16:
        return std::numeric_limits<int16_t>::max();
    case VoxelType::I32:
        return std::numeric_limits<int32_t>::max();
    case VoxelType::U16:
    case VoxelType::F32:
        return std::numeric_limits<uint16_t>::max();
    }
    return 0;
}

} // namespace fovea
