#pragma once

#include "volume.h"

#include <algorithm>
#include <vector>

namespace fovea::fuzzing {

// What the reader fuzz targets do with a source that parsed: the whole volume when small, else
// boxes of up to 16³ at two corners and the middle, so that every read path is exercised while
// memory stays bounded by the input.
inline void readSomeBoxes(VolumeSource& source) {
    const Dims d = source.info().dims;
    std::vector<int32_t> out;
    const auto read = [&](const Box& box) {
        out.resize(static_cast<size_t>(box.size[0] * box.size[1] * box.size[2]));
        source.readBox(box, out);
    };
    if (voxelCount(d) <= (int64_t{1} << 18)) return read(Box{{0, 0, 0}, d});
    Dims size{};
    for (int a = 0; a < 3; ++a) size[a] = std::min<int64_t>(d[a], 16);
    read(Box{{0, 0, 0}, size});
    read(Box{{d[0] - size[0], d[1] - size[1], d[2] - size[2]}, size});
    read(Box{{(d[0] - size[0]) / 2, (d[1] - size[1]) / 2, (d[2] - size[2]) / 2}, size});
}

} // namespace fovea::fuzzing
