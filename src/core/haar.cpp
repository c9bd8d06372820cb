#include "haar.h"

#include "error.h"

#include <algorithm>
#include <cassert>
#include <type_traits>

namespace fovea {

std::string_view transformName(Transform transform) {
    return transform == Transform::Thesis ? "thesis" : "lifting";
}

std::optional<Transform> transformFromName(std::string_view name) {
    if (name == "thesis") return Transform::Thesis;
    if (name == "lifting") return Transform::Lifting;
    return std::nullopt;
}

namespace {

// Signed bits for the magnitude bound `bound` (>= 0), saturating at 127.
int bitsForMagnitude(long double bound) {
    int bits = 1;
    long double limit = 1.0L; // 2^(bits-1): values in [-limit, limit - 1] fit
    while (bound > limit - 1.0L && bits < 127) {
        limit *= 2.0L;
        ++bits;
    }
    return bits;
}

} // namespace

int coefficientBitsNeeded(Transform transform, int64_t lo, int64_t hi, int levels) {
    const long double range = static_cast<long double>(hi) - static_cast<long double>(lo);
    const long double extreme =
        std::max(std::abs(static_cast<long double>(lo)), std::abs(static_cast<long double>(hi)));
    if (levels == 0) return bitsForMagnitude(extreme);
    if (transform == Transform::Lifting) {
        // Averages stay in [lo, hi]; a detail is at most 4·range (the HHH band), and so is the
        // largest intermediate difference h = p0 - p1.
        return bitsForMagnitude(std::max(extreme, 4.0L * range));
    }
    // Thesis: after l levels an average is a sum of 8^l voxels, and so is every partial sum of
    // the forward and inverse steps; a detail is the difference of two sums of 8^(l-1) voxels.
    long double sum = extreme;
    for (int l = 0; l < levels; ++l) sum *= 8.0L;
    return bitsForMagnitude(std::max(sum, range * sum / 8.0L / std::max(extreme, 1.0L)));
}

int chooseCoefficientBits(Transform transform, VoxelType type, int levels) {
    const int bits =
        coefficientBitsNeeded(transform, voxelTypeMin(type), voxelTypeMax(type), levels);
    if (bits <= 32) return 32;
    if (bits <= 64) return 64;
    fail("the {} transform of {} voxels over {} layers needs {}-bit coefficients, more than 64: "
         "use the lifting transform or fewer layers",
         transformName(transform), voxelTypeName(type), levels, bits);
}

namespace {

// Wrapping arithmetic: a store's coefficients are checked against their checksum, not their
// range, so a hostile or mis-sized store must give garbage values, never undefined behaviour.
template <typename T> T add(T a, T b) {
    using U = std::make_unsigned_t<T>;
    return static_cast<T>(static_cast<U>(a) + static_cast<U>(b));
}
template <typename T> T sub(T a, T b) {
    using U = std::make_unsigned_t<T>;
    return static_cast<T>(static_cast<U>(a) - static_cast<U>(b));
}

// One lifting step along `axis` at stride `st`: pairs (p, p + st) whose coordinate along the
// axis is a multiple of 2·st, over every other coordinate that is a multiple of st.
// Only coordinates below `limit` (multiples of 2·st) are visited: beyond it all is zero.
template <typename T, bool Forward>
void liftAxis(T* cube, int64_t side, int64_t st, int axis, const Dims& limit) {
    const int64_t stride[3] = {1, side, side * side};
    const int64_t pair = st * stride[axis];
    int64_t step[3] = {st, st, st};
    step[axis] = 2 * st;
    for (int64_t z = 0; z < limit[2]; z += step[2])
        for (int64_t y = 0; y < limit[1]; y += step[1]) {
            T* row = cube + z * stride[2] + y * stride[1];
            for (int64_t x = 0; x < limit[0]; x += step[0]) {
                T& p0 = row[x];
                T& p1 = row[x + pair];
                if constexpr (Forward) {
                    const T h = sub(p0, p1);
                    p0 = add(p1, static_cast<T>(h >> 1)); // low at offset 0
                    p1 = h;                               // high at offset st
                } else {
                    const T l = p0, h = p1;
                    p1 = sub(l, static_cast<T>(h >> 1));
                    p0 = add(p1, h);
                }
            }
        }
}

template <typename T, bool Forward>
void thesisCells(T* cube, int64_t side, int64_t st, const Dims& limit) {
    const int64_t sy = side, sz = side * side;
    const int64_t offset[8] = {0,  st * sz,       st * sy,       st * (sy + sz),
                               st, st * (1 + sz), st * (1 + sy), st * (1 + sy + sz)};
    for (int64_t z = 0; z < limit[2]; z += 2 * st)
        for (int64_t y = 0; y < limit[1]; y += 2 * st)
            for (int64_t x = 0; x < limit[0]; x += 2 * st) {
                T* cell = cube + z * sz + y * sy + x;
                if constexpr (Forward) {
                    const T a = cell[0];
                    T sum = a;
                    for (int s = 1; s < 8; ++s) {
                        sum = add(sum, cell[offset[s]]);
                        cell[offset[s]] = sub(a, cell[offset[s]]);
                    }
                    cell[0] = sum;
                } else {
                    T total = cell[0];
                    for (int s = 1; s < 8; ++s) total = add(total, cell[offset[s]]);
                    const T a = total / 8; // exact: total = 8a by construction
                    cell[0] = a;
                    for (int s = 1; s < 8; ++s) cell[offset[s]] = sub(a, cell[offset[s]]);
                }
            }
}

} // namespace

// Subband offsets in thesisCells follow s = 4·hx + 2·hy + hz, matching layout.h; the lifting
// steps put the high half of each axis at offset st, which gives the same placement.

template <typename T>
void forwardCube(Transform transform, std::span<T> cube, int64_t side, int levels) {
    forwardCube<T>(transform, cube, side, levels, Dims{side, side, side});
}

template <typename T>
void forwardCube(Transform transform, std::span<T> cube, int64_t side, int levels,
                 const Dims& extent) {
    assert(static_cast<int64_t>(cube.size()) == side * side * side);
    Dims limit = extent;
    for (int pass = 0; pass < levels; ++pass) {
        const int64_t st = int64_t{1} << pass;
        // Cells holding any nonzero value; both transforms map an all-zero cell to zeros.
        for (auto& l : limit) l = std::min(side, (l + 2 * st - 1) / (2 * st) * (2 * st));
        if (transform == Transform::Thesis) {
            thesisCells<T, true>(cube.data(), side, st, limit);
        } else {
            for (int axis = 0; axis < 3; ++axis)
                liftAxis<T, true>(cube.data(), side, st, axis, limit);
        }
    }
}

template <typename T>
void inverseCube(Transform transform, std::span<T> cube, int64_t side, int levels, int toLayer) {
    assert(static_cast<int64_t>(cube.size()) == side * side * side);
    const Dims all{side, side, side};
    for (int pass = levels - 1; pass >= levels - toLayer; --pass) {
        const int64_t st = int64_t{1} << pass;
        if (transform == Transform::Thesis) {
            thesisCells<T, false>(cube.data(), side, st, all);
        } else {
            for (int axis = 2; axis >= 0; --axis)
                liftAxis<T, false>(cube.data(), side, st, axis, all);
        }
    }
}

namespace {

// Copies a node between the in-place cube and its packed form, row by row.
template <typename T, bool Gather>
void copyNode(T* cube, int64_t side, int levels, int k, const NodeKey& local, T* packed) {
    const int64_t sy = side, sz = side * side;
    const int64_t kk = k;
    // A level's cells are `cell` voxels apart; subband s sits at offset s·st inside its cell.
    const bool average = local.level == kAverageLevel;
    const int64_t cell = int64_t{1} << (average ? levels : levels - local.level);
    const int64_t st = cell / 2;
    const int first = average ? 0 : 1, last = average ? 0 : kSubbands;
    for (int s = first; s <= last; ++s) {
        const int64_t hx = (s >> 2) & 1, hy = (s >> 1) & 1, hz = s & 1;
        T* base = cube + (hz * sz + hy * sy + hx) * st +
                  (local.z * kk * sz + local.y * kk * sy + local.x * kk) * cell;
        for (int64_t w = 0; w < kk; ++w)
            for (int64_t v = 0; v < kk; ++v) {
                T* row = base + (w * sz + v * sy) * cell;
                if constexpr (Gather) {
                    for (int64_t u = 0; u < kk; ++u) packed[u] = row[u * cell];
                } else {
                    for (int64_t u = 0; u < kk; ++u) row[u * cell] = packed[u];
                }
                packed += kk;
            }
    }
}

} // namespace

template <typename T>
void gatherNode(std::span<const T> cube, int64_t side, int levels, int k, const NodeKey& local,
                std::span<T> out) {
    assert(static_cast<int64_t>(out.size()) ==
           (local.level == kAverageLevel ? 1 : kSubbands) * int64_t{k} * k * k);
    copyNode<T, true>(const_cast<T*>(cube.data()), side, levels, k, local, out.data());
}

template <typename T>
void scatterNode(std::span<T> cube, int64_t side, int levels, int k, const NodeKey& local,
                 std::span<const T> in) {
    assert(static_cast<int64_t>(in.size()) ==
           (local.level == kAverageLevel ? 1 : kSubbands) * int64_t{k} * k * k);
    copyNode<T, false>(cube.data(), side, levels, k, local, const_cast<T*>(in.data()));
}

template void forwardCube<int32_t>(Transform, std::span<int32_t>, int64_t, int);
template void forwardCube<int64_t>(Transform, std::span<int64_t>, int64_t, int);
template void forwardCube<int32_t>(Transform, std::span<int32_t>, int64_t, int, const Dims&);
template void forwardCube<int64_t>(Transform, std::span<int64_t>, int64_t, int, const Dims&);
template void inverseCube<int32_t>(Transform, std::span<int32_t>, int64_t, int, int);
template void inverseCube<int64_t>(Transform, std::span<int64_t>, int64_t, int, int);
template void gatherNode<int32_t>(std::span<const int32_t>, int64_t, int, int, const NodeKey&,
                                  std::span<int32_t>);
template void gatherNode<int64_t>(std::span<const int64_t>, int64_t, int, int, const NodeKey&,
                                  std::span<int64_t>);
template void scatterNode<int32_t>(std::span<int32_t>, int64_t, int, int, const NodeKey&,
                                   std::span<const int32_t>);
template void scatterNode<int64_t>(std::span<int64_t>, int64_t, int, int, const NodeKey&,
                                   std::span<const int64_t>);

} // namespace fovea
