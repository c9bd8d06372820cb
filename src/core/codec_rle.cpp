// The thesis's baseline (§3.2.1): a node's coefficients as (value, length) pairs of maximal runs,
// "1,1,1,1,0,0,5,0,0,0,0,0,0,0,0" -> (1,4) (0,2) (5,1) (0,8).
//
// Byte format: for each run, in order,
//     varint(zigzag(value))  varint(length - 1)
// varint: LEB128, 7 bits a byte, least significant group first, the high bit set on every byte
// but the last; at most 10 bytes (64 bits). zigzag(v) = (v << 1) ^ (v >> 63) as uint64, so small
// magnitudes of either sign take one byte. The lengths sum to the node's coefficient count exactly
// and nothing follows the last pair; a node of no coefficients is the empty code.
// The example above is 02 03  00 01  0a 00  00 07.
#include "codec_impl.h"
#include "error.h"

#include <limits>

namespace fovea {

namespace {

void putVarint(uint64_t value, std::vector<uint8_t>& out) {
    while (value >= 0x80) {
        out.push_back(static_cast<uint8_t>(value | 0x80));
        value >>= 7;
    }
    out.push_back(static_cast<uint8_t>(value));
}

// Reads one varint at code[pos], advancing pos; throws on a truncated or over-long one.
uint64_t getVarint(std::span<const uint8_t> code, size_t& pos) {
    uint64_t value = 0;
    for (int shift = 0; shift < 64; shift += 7) {
        if (pos >= code.size()) fail("rle code: truncated after {} bytes", code.size());
        const uint8_t byte = code[pos++];
        if (shift == 63 && byte > 1) fail("rle code: varint at byte {} exceeds 64 bits", pos - 1);
        value |= static_cast<uint64_t>(byte & 0x7f) << shift;
        if (!(byte & 0x80)) return value;
    }
    fail("rle code: varint at byte {} exceeds 64 bits", pos - 1);
}

uint64_t zigzag(int64_t v) {
    return (static_cast<uint64_t>(v) << 1) ^ static_cast<uint64_t>(v >> 63);
}
int64_t unzigzag(uint64_t u) {
    return static_cast<int64_t>(u >> 1) ^ -static_cast<int64_t>(u & 1);
}

} // namespace

template <typename T> void encodeRle(std::span<const T> coefficients, std::vector<uint8_t>& out) {
    const size_t n = coefficients.size();
    size_t i = 0;
    while (i < n) {
        const T value = coefficients[i];
        size_t end = i + 1;
        while (end < n && coefficients[end] == value) ++end;
        putVarint(zigzag(value), out);
        putVarint(end - i - 1, out);
        i = end;
    }
}

template <typename T> void decodeRle(std::span<const uint8_t> code, std::span<T> coefficients) {
    const size_t n = coefficients.size();
    size_t pos = 0, filled = 0;
    while (filled < n) {
        const int64_t value = unzigzag(getVarint(code, pos));
        if constexpr (sizeof(T) < sizeof(int64_t)) {
            if (value < std::numeric_limits<T>::min() || value > std::numeric_limits<T>::max())
                fail("rle code: value {} does not fit {}-bit coefficients", value, sizeof(T) * 8);
        }
        const uint64_t lengthMinusOne = getVarint(code, pos);
        if (lengthMinusOne >= n - filled)
            fail("rle code: a run of {} at coefficient {} overruns the node's {}",
                 lengthMinusOne + 1, filled, n);
        const size_t end = filled + static_cast<size_t>(lengthMinusOne) + 1;
        for (; filled < end; ++filled) coefficients[filled] = static_cast<T>(value);
    }
    if (pos != code.size()) fail("rle code: {} bytes follow the last run", code.size() - pos);
}

template void encodeRle<int32_t>(std::span<const int32_t>, std::vector<uint8_t>&);
template void encodeRle<int64_t>(std::span<const int64_t>, std::vector<uint8_t>&);
template void decodeRle<int32_t>(std::span<const uint8_t>, std::span<int32_t>);
template void decodeRle<int64_t>(std::span<const uint8_t>, std::span<int64_t>);

} // namespace fovea
