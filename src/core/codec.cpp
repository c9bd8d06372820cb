#include "codec.h"

#include "codec_impl.h"
#include "error.h"

namespace fovea {

std::string_view codecName(CodecId codec) {
    switch (codec) {
    case CodecId::Rle:
        return "rle";
    case CodecId::Context:
        return "context";
    }
    return "unknown";
}

std::optional<CodecId> codecFromName(std::string_view name) {
    if (name == "rle") return CodecId::Rle;
    if (name == "context") return CodecId::Context;
    return std::nullopt;
}

namespace {

template <typename T>
void encodeAs(CodecId codec, const NodeShape& shape, std::span<const T> coefficients,
              std::vector<uint8_t>& out) {
    switch (codec) {
    case CodecId::Rle:
        return encodeRle(coefficients, out);
    case CodecId::Context:
        return encodeContext(shape, coefficients, out);
    }
    fail("codec {}: unknown", static_cast<int>(codec));
}

template <typename T>
void decodeAs(CodecId codec, const NodeShape& shape, std::span<const uint8_t> code,
              std::span<T> coefficients) {
    switch (codec) {
    case CodecId::Rle:
        return decodeRle(code, coefficients);
    case CodecId::Context:
        return decodeContext(shape, code, coefficients);
    }
    fail("codec {}: unknown", static_cast<int>(codec));
}

} // namespace

void encodeNode(CodecId codec, const NodeShape& shape, std::span<const int32_t> coefficients,
                std::vector<uint8_t>& out) {
    encodeAs(codec, shape, coefficients, out);
}
void encodeNode(CodecId codec, const NodeShape& shape, std::span<const int64_t> coefficients,
                std::vector<uint8_t>& out) {
    encodeAs(codec, shape, coefficients, out);
}
void decodeNode(CodecId codec, const NodeShape& shape, std::span<const uint8_t> code,
                std::span<int32_t> coefficients) {
    decodeAs(codec, shape, code, coefficients);
}
void decodeNode(CodecId codec, const NodeShape& shape, std::span<const uint8_t> code,
                std::span<int64_t> coefficients) {
    decodeAs(codec, shape, code, coefficients);
}

} // namespace fovea
