// Fuzzes the NRRD reader (attached data, raw or gzip) on untrusted bytes.
// Property: any bytes either parse or throw fovea::Error; a parsed source serves boxes without
// crashing or reading out of bounds, and memory stays bounded by the input (no header-sized
// allocations: the data must be present before anything is allocated for it).
#include "error.h"
#include "read_some_boxes.h"
#include "readers.h"

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const std::string_view bytes(reinterpret_cast<const char*>(data), size);
    try {
        const auto source = fovea::parseNrrdBytes(bytes, "fuzz.nrrd");
        fovea::fuzzing::readSomeBoxes(*source);
    } catch (const fovea::Error&) {
        // Refusing bad input with a message is the expected outcome.
    }
    return 0;
}
