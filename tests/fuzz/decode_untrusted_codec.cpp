// Any bytes as a node code: decoding must end in a fovea::Error or succeed, never crash or touch
// memory outside the buffers. An input is
//   byte 0  bit 0: codec (0 rle, 1 context); bits 1-2: k = 2, 4, 8 or 16; bit 3: an average
//           block (1 block, level -1) rather than a detail node (7 blocks); bit 4: 64-bit
//           coefficients rather than 32-bit
//   byte 1  the detail level (mod 16)
//   rest    the code.
// A code that decodes must also survive a round trip: encoding what it decoded to, with the same
// codec, gives a code that decodes to the same values (anything else aborts).
// Seeds: tests/fuzz/corpus/decode_untrusted_codec, written by tools/make_codec_corpus.cpp.
#include "codec.h"
#include "error.h"

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>
#include <vector>

namespace {

constexpr size_t kMaxCoefficients = 7 * 16 * 16 * 16;

template <typename T>
void decodeAndCheck(fovea::CodecId codec, const fovea::NodeShape& shape,
                    std::span<const uint8_t> code) {
    static T buffer[kMaxCoefficients];
    static T again[kMaxCoefficients];
    const size_t count = static_cast<size_t>(shape.blocks) * shape.k * shape.k * shape.k;
    const std::span<T> values(buffer, count);
    try {
        fovea::decodeNode(codec, shape, code, values);
    } catch (const fovea::Error&) {
        return;
    }
    static std::vector<uint8_t> recoded;
    recoded.clear();
    fovea::encodeNode(codec, shape, std::span<const T>(values), recoded);
    fovea::decodeNode(codec, shape, recoded, std::span<T>(again, count));
    for (size_t i = 0; i < count; ++i)
        if (again[i] != buffer[i]) std::abort();
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    if (size < 2) return 0;
    const uint8_t selector = data[0];
    const fovea::CodecId codec = (selector & 1) ? fovea::CodecId::Context : fovea::CodecId::Rle;
    const int k = 2 << ((selector >> 1) & 3);
    const bool average = (selector >> 3) & 1;
    const fovea::NodeShape shape{k, average ? 1 : 7, average ? -1 : data[1] % 16};
    const std::span<const uint8_t> code(data + 2, size - 2);
    if ((selector >> 4) & 1)
        decodeAndCheck<int64_t>(codec, shape, code);
    else
        decodeAndCheck<int32_t>(codec, shape, code);
    return 0;
}
