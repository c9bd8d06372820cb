// Writes the seed inputs of the decode_untrusted_codec fuzz target (see its header for the input
// layout): small valid codes of both codecs and widths, and a few broken ones.
// Build and run from the source root after `ninja -C build`:
//   c++ -std=c++20 -Isrc/core tools/make_codec_corpus.cpp build/src/core/libfovea_core.a -lfmt
//       -o /tmp/make_codec_corpus
//   /tmp/make_codec_corpus tests/fuzz/corpus/decode_untrusted_codec
#include "codec.h"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <vector>

namespace {

using namespace fovea;

std::string g_dir;

void write(const std::string& name, uint8_t selector, uint8_t level,
           const std::vector<uint8_t>& code) {
    std::ofstream out(g_dir + "/" + name, std::ios::binary | std::ios::trunc);
    out.put(static_cast<char>(selector));
    out.put(static_cast<char>(level));
    out.write(reinterpret_cast<const char*>(code.data()),
              static_cast<std::streamsize>(code.size()));
}

// selector bits: codec, k index (k = 2 << index), average, 64-bit.
uint8_t selector(CodecId codec, int kIndex, bool average, bool wide) {
    return static_cast<uint8_t>((codec == CodecId::Context ? 1 : 0) | (kIndex << 1) |
                                (average ? 8 : 0) | (wide ? 16 : 0));
}

template <typename T>
void seed(const std::string& name, CodecId codec, int kIndex, bool average, int level,
          const std::vector<T>& values) {
    const int k = 2 << kIndex;
    std::vector<uint8_t> code;
    encodeNode(codec, NodeShape{k, average ? 1 : 7, average ? -1 : level},
               std::span<const T>(values), code);
    write(std::string(codecName(codec)) + "_" + name,
          selector(codec, kIndex, average, sizeof(T) == 8), static_cast<uint8_t>(level), code);
    if (code.size() > 4) { // broken copies: truncated, and one byte flipped
        write(std::string(codecName(codec)) + "_bad_truncated_" + name,
              selector(codec, kIndex, average, sizeof(T) == 8), static_cast<uint8_t>(level),
              std::vector<uint8_t>(code.begin(), code.end() - 1));
        code[code.size() / 2] ^= 0x10;
        write(std::string(codecName(codec)) + "_bad_flipped_" + name,
              selector(codec, kIndex, average, sizeof(T) == 8), static_cast<uint8_t>(level), code);
    }
}

template <typename T> std::vector<T> laplacian(size_t n, double scale, uint32_t seedValue) {
    std::mt19937 rng(seedValue);
    std::exponential_distribution<double> magnitude(1.0 / scale);
    std::vector<T> values(n);
    for (T& v : values) {
        const auto m = static_cast<T>(std::floor(magnitude(rng)));
        v = (rng() & 1) ? static_cast<T>(-m) : m;
    }
    return values;
}

} // namespace

int main(int argc, char** argv) {
    if (argc != 2) {
        std::fprintf(stderr, "usage: make_codec_corpus <folder>\n");
        return 2;
    }
    g_dir = argv[1];
    for (const CodecId codec : {CodecId::Rle, CodecId::Context}) {
        seed("zero_k2", codec, 0, false, 1, std::vector<int32_t>(7 * 8, 0));
        seed("laplacian_k2", codec, 0, false, 2, laplacian<int32_t>(7 * 8, 2.0, 1));
        seed("laplacian_k4", codec, 1, false, 4, laplacian<int32_t>(7 * 64, 1.0, 2));
        std::vector<int32_t> average(64);
        for (size_t i = 0; i < average.size(); ++i)
            average[i] = static_cast<int32_t>(100 + 20 * std::sin(0.4 * static_cast<double>(i)));
        seed("average_k4", codec, 1, true, 0, average);
        std::vector<int64_t> extremes(7 * 8);
        for (size_t i = 0; i < extremes.size(); ++i)
            extremes[i] = (i % 3 == 0)   ? std::numeric_limits<int64_t>::min()
                          : (i % 3 == 1) ? std::numeric_limits<int64_t>::max()
                                         : static_cast<int64_t>(i);
        seed("extremes_k2_i64", codec, 0, false, 0, extremes);
        seed("average_extremes_k2_i64", codec, 0, true, 0,
             std::vector<int64_t>(extremes.begin(), extremes.begin() + 8));
    }
    write("context_bad_empty", selector(CodecId::Context, 0, false, false), 0, {});
    write("rle_bad_overrun", selector(CodecId::Rle, 0, false, false), 0, {0x02, 0x7f});
    return 0;
}
