// Fuzzes the NIfTI-1 reader (plain and gzip, detected by content) on untrusted bytes.
// Property: any bytes either parse or throw fovea::Error; a parsed source serves boxes without
// crashing or reading out of bounds, and memory stays bounded by the input (no header-sized
// allocations: the data must be present before anything is allocated for it).
#include "error.h"
#include "readers.h"

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

namespace {

// Reads the whole volume when small, else boxes of up to 16^3 at the corners and the middle.
void readSomeBoxes(fovea::VolumeSource& source) {
    const fovea::Dims d = source.info().dims;
    std::vector<int32_t> out;
    const auto read = [&](const fovea::Box& box) {
        out.resize(static_cast<size_t>(box.size[0] * box.size[1] * box.size[2]));
        source.readBox(box, out);
    };
    if (fovea::voxelCount(d) <= (int64_t{1} << 18)) return read(fovea::Box{{0, 0, 0}, d});
    fovea::Dims size{};
    for (int a = 0; a < 3; ++a) size[a] = std::min<int64_t>(d[a], 16);
    read(fovea::Box{{0, 0, 0}, size});
    read(fovea::Box{{d[0] - size[0], d[1] - size[1], d[2] - size[2]}, size});
    read(fovea::Box{{(d[0] - size[0]) / 2, (d[1] - size[1]) / 2, (d[2] - size[2]) / 2}, size});
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const std::string_view bytes(reinterpret_cast<const char*>(data), size);
    try {
        const auto source = fovea::parseNiftiBytes(bytes, "fuzz.nii");
        readSomeBoxes(*source);
    } catch (const fovea::Error&) {
        // Refusing bad input with a message is the expected outcome.
    }
    return 0;
}
