#pragma once

#include "layout.h"
#include "voxel_type.h"

#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

namespace fovea {

// Two exactly invertible integer 3D Haar transforms over each 2x2x2 cell (a = the cell's voxel at
// offset 0, and the 7 others in subband order, see layout.h):
//   thesis  (§3.2.1)  A = a + b + ... + h,  D_s = a - v_s;   inverse a = (A + Σ D_s) / 8,
//                      v_s = a - D_s.  A is a sum, so the range grows 8x per level.
//   lifting (S-transform along x, then y, then z)  h = p0 - p1,  l = p1 + ⌊h / 2⌋;
//                      inverse p1 = l - ⌊h / 2⌋, p0 = p1 + h.  l stays within the voxel range and
//                      a detail within 4x the voxel range, at every level.
enum class Transform : uint8_t { Thesis = 1, Lifting = 2 };

std::string_view transformName(Transform transform);
std::optional<Transform> transformFromName(std::string_view name);

// Signed bits that provably hold every coefficient and intermediate of `levels` levels of the
// transform over values in [lo, hi]; 65 or more means no 64-bit integer holds them.
int coefficientBitsNeeded(Transform transform, int64_t lo, int64_t hi, int levels);
// The coefficient width to store with (32 or 64) for voxels of `type`; throws Error when even
// 64 bits cannot hold the transform at that depth.
int chooseCoefficientBits(Transform transform, VoxelType type, int levels);

// In-place multi-level transform of one root cube of side k·2^levels, x fastest. After the
// forward transform, detail level j's subband s of cell c sits at c·2^(L-j) + s·2^(L-j-1) (s as
// an x, y, z offset of 0 or 1) and the average block's coefficient u at u·2^L.
template <typename T>
void forwardCube(Transform transform, std::span<T> cube, int64_t side, int levels);
// The same when every value outside [0, extent) is zero (zero padding): only cells holding some
// of the extent are computed, the rest stay zero, as the full transform would leave them.
template <typename T>
void forwardCube(Transform transform, std::span<T> cube, int64_t side, int levels,
                 const Dims& extent);
// Inverts detail levels 0 .. toLayer-1 only, so that the cube holds layer `toLayer` at the
// voxels whose coordinates are multiples of 2^(levels - toLayer); toLayer = levels inverts all.
template <typename T>
void inverseCube(Transform transform, std::span<T> cube, int64_t side, int levels, int toLayer);

// Copies one node's blocks (level, x, y, z local to this root) between an in-place transformed
// root cube and its packed form: k³ for an average block, else 7 subband blocks of k³, x fastest.
template <typename T>
void gatherNode(std::span<const T> cube, int64_t side, int levels, int k, const NodeKey& local,
                std::span<T> out);
template <typename T>
void scatterNode(std::span<T> cube, int64_t side, int levels, int k, const NodeKey& local,
                 std::span<const T> in);

} // namespace fovea
