// Any bytes as a control message and as a node envelope: decoding must refuse with a reason or
// succeed, never crash or read outside the buffer. A message that decodes must be valid and
// survive a round trip: encoding it gives bytes that decode to the same message (else abort).
// Both alignments are tried, since a socket's frame need not start 8-aligned.
// Seeds: tests/fuzz/corpus/decode_untrusted_message, written by tests/test_wire.cpp
// (FOVEA_WRITE_WIRE_CORPUS=1).
#include "wire.h"

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <span>
#include <string>
#include <vector>

namespace {

void decodeAndCheck(std::span<const uint8_t> bytes) {
    std::string why;
    if (const auto message = fovea::wire::decodeControl(bytes, &why)) {
        if (!fovea::wire::validate(*message)) std::abort();
        if (fovea::wire::decodeControl(fovea::wire::encode(*message)) != message) std::abort();
    } else if (why.empty()) {
        std::abort();
    }
    why.clear();
    if (const auto envelope = fovea::wire::decodeEnvelope(bytes, &why)) {
        if (!fovea::wire::validate(*envelope)) std::abort();
        if (fovea::wire::decodeEnvelope(fovea::wire::encode(*envelope)) != envelope) std::abort();
    } else if (why.empty()) {
        std::abort();
    }
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    decodeAndCheck(std::span<const uint8_t>(data, size));
    static std::vector<uint8_t> shifted;
    shifted.assign(size + 1, 0);
    if (size > 0) std::memcpy(shifted.data() + 1, data, size);
    decodeAndCheck(std::span<const uint8_t>(shifted.data() + 1, size));
    return 0;
}
