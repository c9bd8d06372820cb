#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string_view>
#include <vector>

namespace fovea {

// How one node's coefficients are coded in the store. Every node is coded alone, so any node can
// be sent and decoded without its neighbours (random access).
enum class CodecId : uint8_t {
    Rle = 1,     // the thesis's (value, length) pairs: the baseline
    Context = 2, // context-modelled entropy coding of the coefficients: the default
};

std::string_view codecName(CodecId codec);
std::optional<CodecId> codecFromName(std::string_view name);

// What a codec may know of a node besides its bytes.
struct NodeShape {
    int k = 8;      // block side
    int blocks = 7; // 1 for an average block, 7 for a detail node
    int level = 0;  // detail level j, or -1 for an average block
};

// Appends the code of `coefficients` (blocks · k³ values, block-major, x fastest) to `out`.
void encodeNode(CodecId codec, const NodeShape& shape, std::span<const int32_t> coefficients,
                std::vector<uint8_t>& out);
void encodeNode(CodecId codec, const NodeShape& shape, std::span<const int64_t> coefficients,
                std::vector<uint8_t>& out);

// Decodes exactly coefficients.size() values from `code`. Throws Error on a malformed or
// truncated code; never reads or writes outside the spans. The context codec keeps its models
// and scratch per thread: once a thread has coded a node of block side k, decoding more such
// nodes allocates nothing.
void decodeNode(CodecId codec, const NodeShape& shape, std::span<const uint8_t> code,
                std::span<int32_t> coefficients);
void decodeNode(CodecId codec, const NodeShape& shape, std::span<const uint8_t> code,
                std::span<int64_t> coefficients);

} // namespace fovea
