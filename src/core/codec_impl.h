#pragma once

// The codecs behind codec.h's dispatch. Internal to core: other code goes through codec.h.

#include "codec.h"

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace fovea {

// The thesis's run-length code (codec_rle.cpp).
template <typename T> void encodeRle(std::span<const T> coefficients, std::vector<uint8_t>& out);
template <typename T> void decodeRle(std::span<const uint8_t> code, std::span<T> coefficients);

// The context-modelled binary arithmetic code (codec_context.cpp).
template <typename T>
void encodeContext(const NodeShape& shape, std::span<const T> coefficients,
                   std::vector<uint8_t>& out);
template <typename T>
void decodeContext(const NodeShape& shape, std::span<const uint8_t> code,
                   std::span<T> coefficients);

// Per-context bit statistics of the context codec, from which its initial probabilities (the
// table in codec_context_init.h) are derived: ones[c] of total[c] decisions of binary context c
// were 1, and distribution d coded symbol s symbols[16 d + s] times.
struct ContextTrainingCounts {
    std::vector<uint64_t> ones;
    std::vector<uint64_t> total;
    std::vector<uint64_t> symbols;
};
// Codes `coefficients` as encodeContext does and adds the bins seen to `counts`.
template <typename T>
void trainContext(const NodeShape& shape, std::span<const T> coefficients,
                  ContextTrainingCounts& counts);
// The C++ text of codec_context_init.h for these counts.
std::string contextInitTable(const ContextTrainingCounts& counts);

} // namespace fovea
