// The context codec: every coefficient becomes a token (zero, or its magnitude to within a
// factor of about 1.5) coded with an adaptive 16-symbol distribution, then a sign and the
// remaining magnitude bits coded as adaptive binary decisions or plain bits. Which model codes a
// decision depends on a context: the subband, and the magnitudes and signs of neighbours already
// coded. Models start from trained initial states (codec_context_init.h) at every node, so that
// any node decodes alone.
//
// Byte format of a node (blocks · k³ coefficients, block-major, x fastest):
//   byte 0      0x00: every coefficient is zero, and the code is this one byte;
//               0x01: an rANS code follows, to the end of the code:
//   bytes 1-8   the final states of two interleaved rANS coders ("lanes"), big-endian;
//   then        16-bit big-endian words, read in order by whichever lane renormalizes.
//   A lane's state x lies in [2^16, 2^32); a decision takes the slots [start, start + freq) of
//   2^bits, decoded as slot = x mod 2^bits, x = freq · (x >> bits) + slot - start, then
//   x = x · 2^16 + next word whenever x < 2^16. Decoding ends with both states at 2^16 and no
//   word left: a truncated, padded or corrupted code is caught there with near certainty, and
//   values that do not fit the coefficient width are refused as they decode.
//   Decisions:
//     binary, P(1) = p / 2^16:  a 1 takes [0, p), a 0 [p, 2^16), bits = 16;
//     n plain bits (n <= 15):   the value itself, freq 1, bits = n;
//     16-symbol, cumulative f:  symbol s takes [G(s), G(s + 1)), G(i) = f[i] + i, bits = 15,
//                               f[0] = 0 <= f[1] <= ... <= f[15] <= f[16] = 32752.
//   In order, for each block b of class c (c = b + 1 for detail subband b + 1, 0 for the average
//   block; lane 0):
//     nonzero flag of the block, binary [block c]; an all-zero block codes nothing more.
//     Then for every coefficient v, x fastest, on lane x mod 2 (in the average block v is the
//     residual of a clamped 3D Lorenzo prediction, in wrapping 64-bit arithmetic):
//       token t: 0 for v = 0, 1 for |v| = 1, 2e + (the bit of |v| below its leading one) for
//                e = ⌊log2 |v|⌋ in 1..6, 14 for e = 7, 15 for e >= 8       16-symbol [token c, a]
//       t != 0:  v < 0                                                   binary [sign c, s]
//       t = 15:  e - 8 in unary, ones then a zero (no zero at e = 63)    binary [escape c, i]
//       t >= 14: the bit below the leading one                           binary [top c]
//       e >= 2:  the next bit                              binary [mantissa c, a / 2, min(e, 12)]
//       e >= 3:  the e - 2 remaining bits, high to low, in chunks of up to 15 plain bits.
//     a = activity class, from (wy·|v(y-1)| + wz·|v(z-1)| + Σ|v at the six diagonal causal
//     neighbours| + 12·Σ_{earlier subbands} |v here|) / 4 in 16 classes about x1.5 apart, w = 8
//     along the subband's low-pass axes and 2 along its high-pass ones (the average block:
//     6·(|x-1| + |y-1| + |z-1|) + the diagonals of its residuals); the row's own x-1 is left out
//     so that no coefficient's context waits for the one before. s = sign and strength of a
//     linear prediction of v from 12 causal neighbours. Values enter contexts clamped to ±2^20;
//     neighbours outside the block count as 0.
//   Adaptation, after each decision: binary p is the mean of two estimates moving toward the bit
//   at rates max(1/(n+2), 1/16) and max(1/(n+2), 1/128); a distribution's f moves toward the
//   step at the coded symbol by (target - f) >> shift(n), applied one symbol late (see
//   LaggedUpdate); n counts the decisions seen.
#include "codec_context_init.h"
#include "codec_impl.h"
#include "error.h"
#include "layout.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <limits>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace fovea {

namespace {

// ---- adaptive models ----------------------------------------------------------------------

// A binary decision: P(bit = 1) · 2^16 at two adaptation rates, coded with their mean.
struct Bin {
    uint16_t fast;
    uint16_t slow;
    uint16_t count;
};

constexpr int kBinCountCap = 127;
constexpr int kProbLow = 16, kProbHigh = 65536 - 16;

constexpr std::array<int32_t, kBinCountCap + 1> makeRates(int shift) {
    std::array<int32_t, kBinCountCap + 1> rates{};
    for (int n = 0; n <= kBinCountCap; ++n) rates[n] = std::max(32768 / (n + 2), 32768 >> shift);
    return rates;
}
constexpr auto kFastRate = makeRates(4);
constexpr auto kSlowRate = makeRates(7);

inline uint32_t probability(const Bin& b) {
    return (uint32_t{b.fast} + b.slow) >> 1;
}

inline void update(Bin& b, int bit) {
    const int32_t target = bit ? kProbHigh : kProbLow;
    b.fast = static_cast<uint16_t>(b.fast + (((target - b.fast) * kFastRate[b.count]) >> 15));
    b.slow = static_cast<uint16_t>(b.slow + (((target - b.slow) * kSlowRate[b.count]) >> 15));
    b.count = static_cast<uint16_t>(b.count + (b.count < kBinCountCap));
}

// A 16-symbol distribution: f[i] = P(symbol < i) · 32752 for i = 1..15 (f[0] = 0), kept
// non-decreasing by the update; coding uses G(i) = f[i] + i so every symbol keeps some range.
constexpr int kSymbols = 16;
constexpr int32_t kCdfTop = 32768 - kSymbols;
struct Cdf {
    int16_t f[kSymbols + 1]; // f[16] = kCdfTop, never updated, so that G(16) = 32768
    uint16_t count;
};

constexpr int kCdfCountCap = 31;
constexpr std::array<int, kCdfCountCap + 1> kCdfShift = {
    1, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 4, 4, 4, 4, 4, 5, 5, 5, 5, 5, 5, 5, 5, 5, 5, 5, 5, 5, 5, 5, 5};

#if defined(__SSE2__)
inline __m128i lanes(int first) {
    return _mm_setr_epi16(static_cast<int16_t>(first), static_cast<int16_t>(first + 1),
                          static_cast<int16_t>(first + 2), static_cast<int16_t>(first + 3),
                          static_cast<int16_t>(first + 4), static_cast<int16_t>(first + 5),
                          static_cast<int16_t>(first + 6), static_cast<int16_t>(first + 7));
}
#endif

// f moves toward the step at `symbol` (0 up to it, kCdfTop above) by (target - f) >> shift.
inline void update(Cdf& d, int symbol) {
    const int shift = kCdfShift[d.count];
    d.count = static_cast<uint16_t>(d.count + (d.count < kCdfCountCap));
#if defined(__SSE2__)
    const __m128i s = _mm_set1_epi16(static_cast<int16_t>(symbol));
    const __m128i top = _mm_set1_epi16(kCdfTop);
    const __m128i count = _mm_cvtsi32_si128(shift);
    auto* f = reinterpret_cast<__m128i*>(d.f);
    for (int half = 0; half < 2; ++half) {
        const __m128i v = _mm_loadu_si128(f + half);
        const __m128i target = _mm_and_si128(_mm_cmpgt_epi16(lanes(8 * half), s), top);
        _mm_storeu_si128(f + half,
                         _mm_add_epi16(v, _mm_sra_epi16(_mm_sub_epi16(target, v), count)));
    }
#else
    for (int i = 1; i < kSymbols; ++i) {
        const int32_t target = i > symbol ? kCdfTop : 0;
        d.f[i] = static_cast<int16_t>(d.f[i] + ((target - d.f[i]) >> shift));
    }
#endif
}

// The symbol s with G(s) <= q < G(s + 1), and G(s), G(s + 1).
struct Found {
    int symbol;
    uint32_t lo, hi;
};
inline Found findSymbol(const Cdf& d, int32_t q) {
#if defined(__SSE2__)
    const __m128i qv = _mm_set1_epi16(static_cast<int16_t>(q));
    const auto* f = reinterpret_cast<const __m128i*>(d.f);
    const __m128i g0 = _mm_add_epi16(_mm_loadu_si128(f), lanes(0));
    const __m128i g1 = _mm_add_epi16(_mm_loadu_si128(f + 1), lanes(8));
    const __m128i above0 = _mm_cmpgt_epi16(g0, qv), above1 = _mm_cmpgt_epi16(g1, qv);
    const auto mask = static_cast<unsigned>(_mm_movemask_epi8(_mm_packs_epi16(above0, above1)));
    const int symbol = std::countr_zero(mask | 0x10000u) - 1;
#else
    int symbol = 0;
    for (int i = 1; i < kSymbols; ++i) symbol += d.f[i] + i <= q;
#endif
    return {symbol, static_cast<uint32_t>(d.f[symbol] + symbol),
            static_cast<uint32_t>(d.f[symbol + 1] + symbol + 1)};
}

// Distribution updates lag one symbol behind: the update after a symbol is applied only once
// the next symbol has been found, so that finding a symbol does not wait for the previous update
// to be stored when consecutive symbols share a distribution (encoder and decoder alike).
struct LaggedUpdate {
    Cdf* cdf = nullptr;
    int symbol = 0;
    void push(Cdf& d, int s) {
        if (cdf) update(*cdf, symbol);
        cdf = &d;
        symbol = s;
    }
};

// ---- context layout -----------------------------------------------------------------------

constexpr int kMaxSide = 64;           // largest block side k
constexpr int kClasses = 8;            // 0 = average block, 1..7 = detail subband
constexpr int kActivity = 16;          // activity classes
constexpr int kSigns = 16;             // sign contexts
constexpr int kEscapeBins = 4;         // escape unary bins with their own context; later ones share
constexpr int kMantissaExponents = 13; // mantissa contexts by exponent 2..12, later ones share
constexpr int kBypassChunk = 15;       // bypass bits go in chunks of at most this many

constexpr int kBlockBase = 0;
constexpr int kSignBase = kBlockBase + kClasses;
constexpr int kEscapeBase = kSignBase + kClasses * kSigns;
constexpr int kTopBase = kEscapeBase + kClasses * kEscapeBins;
constexpr int kMantissaBase = kTopBase + kClasses;
constexpr int kBins = kMantissaBase + kClasses * (kActivity / 2) * kMantissaExponents;
constexpr int kCdfs = kClasses * kActivity;
static_assert(kBins == kContextInitBins && kCdfs == kContextInitCdfs,
              "codec_context_init.h does not match the context layout: regenerate it");

constexpr uint16_t kTrainedBinCount = 8; // count a trained binary context starts with
constexpr uint16_t kTrainedCdfCount = 8; // count a trained distribution starts with
constexpr uint64_t kTrainedMinimum = 32; // decisions a context needs in training to be trained

// Activity thresholds: class q holds activities from kThreshold[q] up.
constexpr std::array<uint32_t, kActivity> kThreshold = {0,  1,  2,  3,  4,   6,   10,  15,
                                                        22, 34, 51, 76, 115, 173, 259, 389};
constexpr int kActivityTable = 512;
constexpr std::array<uint8_t, kActivityTable> makeActivityTable() {
    std::array<uint8_t, kActivityTable> table{};
    int q = 0;
    for (int a = 0; a < kActivityTable; ++a) {
        while (q + 1 < kActivity && static_cast<uint32_t>(a) >= kThreshold[q + 1]) ++q;
        table[a] = static_cast<uint8_t>(q);
    }
    return table;
}
constexpr auto kActivityClass = makeActivityTable();
inline int activityClass(uint32_t a) {
    return a < kActivityTable ? kActivityClass[a] : kActivity - 1;
}

// Sign prediction: least-squares weights (x32) of the causal neighbours
// x-1, y-1, z-1, (x-1,y-1), (x+1,y-1), (x-1,z-1), (x+1,z-1), (y-1,z-1), (y+1,z-1), x-2, y-2, z-2
// per detail subband, fitted on the lifting details of ch2better (interior positions).
constexpr int kPredictors = 12;
constexpr int kSignWeight[kClasses][kPredictors] = {
    {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0},        // average block: unused
    {11, 12, -5, 0, 5, 3, 1, 2, 3, -1, -2, -2},  // LLH
    {11, -4, 12, 3, 2, -1, 4, 3, 3, -1, -2, -2}, // LHL
    {4, -4, -3, 1, 0, 0, 0, 0, 2, 0, -2, -2},    // LHH
    {-4, 14, 11, 3, 1, 3, 1, -2, 5, -1, -1, -2}, // HLL
    {-4, 6, -4, 1, 0, 1, 1, 1, 0, -1, 0, -2},    // HLH
    {-3, -4, 5, 1, 2, 0, 0, 0, 0, -1, -2, 0},    // HHL
    {-1, -2, -2, 1, 1, 1, 1, 0, 1, 0, 0, 0},     // HHH
};

inline uint32_t magnitude32(int32_t v) {
    return static_cast<uint32_t>(v < 0 ? -v : v);
}

inline int signContext(int32_t prediction, uint32_t activity) {
    if (prediction == 0) return 0;
    // strength = min(6, 4·|prediction| / (activity + 2)), without a division.
    const uint64_t scaled = uint64_t{magnitude32(prediction)} * 4;
    const uint64_t unit = uint64_t{activity} + 2;
    int strength = 0;
    for (uint64_t t = 1; t <= 6; ++t) strength += scaled >= t * unit;
    return (prediction > 0 ? 1 : 8) + strength;
}

constexpr int32_t kClampLimit = 1 << 20;
inline int32_t clampForContext(int64_t v) {
    return static_cast<int32_t>(std::clamp<int64_t>(v, -kClampLimit, kClampLimit));
}

// ---- rANS coder ---------------------------------------------------------------------------

// Two interleaved rANS states ("lanes": coefficients at even x use lane 0, odd x lane 1, so that
// the two decoding chains overlap in the CPU), each 32-bit in [2^16, 2^32), renormalized by
// 16-bit words of one shared stream. A decision is a slot range [start, start + freq) out of
// 2^bits; decoding is division-free:
//   slot = x mod 2^bits, x = freq · (x >> bits) + slot - start, then x = x·2^16 + word if x < 2^16.
constexpr uint32_t kRansLow = 1u << 16;
constexpr int kLanes = 2;

struct RansDecision {
    uint16_t start;
    uint16_t freq;
    uint8_t bits; // 15 (distributions), 16 (binary) or 1..15 (bypass bits, freq 1)
    uint8_t lane;
};

// rANS codes last in, first out: the models run forward and leave their decisions in a buffer,
// and finish() codes them backward, so that the decoder meets them forward.
class RansEncoder {
public:
    static constexpr bool kDecodes = false;
    RansEncoder(std::vector<uint8_t>& out, std::vector<RansDecision>& decisions,
                std::vector<uint16_t>& words)
        : out_(&out), decisions_(&decisions), words_(&words) {
        decisions_->clear();
    }

    template <int Lane> int bit(Bin& b, int bit) {
        const auto p = static_cast<uint16_t>(probability(b));
        decisions_->push_back(bit ? RansDecision{0, p, 16, Lane}
                                  : RansDecision{p, static_cast<uint16_t>(65536 - p), 16, Lane});
        update(b, bit);
        return bit;
    }
    template <int Lane> uint32_t bypass(int bits, uint32_t value) {
        decisions_->push_back(
            RansDecision{static_cast<uint16_t>(value), 1, static_cast<uint8_t>(bits), Lane});
        return value;
    }
    template <int Lane> int symbol(Cdf& d, int symbol) {
        const auto lo = static_cast<uint32_t>(d.f[symbol] + symbol);
        const auto hi = static_cast<uint32_t>(d.f[symbol + 1] + symbol + 1);
        decisions_->push_back(
            RansDecision{static_cast<uint16_t>(lo), static_cast<uint16_t>(hi - lo), 15, Lane});
        lag_.push(d, symbol);
        return symbol;
    }
    // Appends the two final states (4 bytes each, big-endian), then the words in the order the
    // decoder reads them (the reverse of their making).
    void finish() {
        words_->clear();
        uint32_t x[kLanes] = {kRansLow, kRansLow};
        for (auto it = decisions_->rbegin(); it != decisions_->rend(); ++it) {
            uint32_t& state = x[it->lane];
            const uint32_t freq = it->freq;
            if (state >= (freq << (32 - it->bits))) {
                words_->push_back(static_cast<uint16_t>(state));
                state >>= 16;
            }
            state = ((state / freq) << it->bits) + state % freq + it->start;
        }
        for (const uint32_t state : x)
            for (int shift = 24; shift >= 0; shift -= 8)
                out_->push_back(static_cast<uint8_t>(state >> shift));
        for (auto it = words_->rbegin(); it != words_->rend(); ++it) {
            out_->push_back(static_cast<uint8_t>(*it >> 8));
            out_->push_back(static_cast<uint8_t>(*it));
        }
    }

private:
    std::vector<uint8_t>* out_;
    std::vector<RansDecision>* decisions_;
    std::vector<uint16_t>* words_;
    LaggedUpdate lag_;
};

class RansDecoder {
public:
    static constexpr bool kDecodes = true;
    explicit RansDecoder(std::span<const uint8_t> code) : data_(code.data()), size_(code.size()) {
        if (size_ < 4 * kLanes) fail("context code: truncated ({} bytes)", size_ + 1);
        for (int lane = 0; lane < kLanes; ++lane) {
            const uint8_t* b = data_ + 4 * lane;
            x_[lane] = uint32_t{b[0]} << 24 | uint32_t{b[1]} << 16 | uint32_t{b[2]} << 8 | b[3];
            if (x_[lane] < kRansLow) fail("context code: invalid start state");
        }
        pos_ = 4 * kLanes;
    }

    template <int Lane> int bit(Bin& b, int /*unused*/ = 0) {
        uint32_t& x = x_[Lane];
        const uint32_t p = probability(b);
        const uint32_t slot = x & 0xFFFF;
        const int bit = slot < p;
        const uint32_t freq = bit ? p : 65536 - p;
        const uint32_t start = bit ? 0 : p;
        x = freq * (x >> 16) + slot - start;
        normalize(x);
        update(b, bit);
        return bit;
    }
    template <int Lane> uint32_t bypass(int bits, uint32_t /*unused*/ = 0) {
        uint32_t& x = x_[Lane];
        const uint32_t value = x & ((1u << bits) - 1);
        x >>= bits;
        normalize(x);
        return value;
    }
    template <int Lane> int symbol(Cdf& d, int /*unused*/ = 0) {
        uint32_t& x = x_[Lane];
        const auto slot = static_cast<int32_t>(x & 0x7FFF);
        const Found found = findSymbol(d, slot);
        x = (found.hi - found.lo) * (x >> 15) + static_cast<uint32_t>(slot) - found.lo;
        normalize(x);
        lag_.push(d, found.symbol);
        return found.symbol;
    }
    // A code that decoded in full returns to the encoder's initial states with no byte left.
    void finish() const {
        if (overrun_) fail("context code: truncated ({} bytes)", size_ + 1);
        if (pos_ != size_) fail("context code: {} bytes follow the code", size_ - pos_);
        for (const uint32_t x : x_)
            if (x != kRansLow) fail("context code: corrupt (final state {:#x})", x);
    }

private:
    void normalize(uint32_t& x) {
        if (x < kRansLow) {
            uint32_t word = 0;
            if (pos_ + 2 <= size_) {
                word = uint32_t{data_[pos_]} << 8 | data_[pos_ + 1];
                pos_ += 2;
            } else {
                overrun_ = true;
            }
            x = (x << 16) | word;
        }
    }

    const uint8_t* data_;
    size_t size_;
    size_t pos_ = 0;
    uint32_t x_[kLanes] = {};
    bool overrun_ = false;
    LaggedUpdate lag_;
};

// Counts decisions for the initial-state table; codes nothing.
class Trainer {
public:
    static constexpr bool kDecodes = false;
    Trainer(ContextTrainingCounts& counts, const Bin* bins, const Cdf* cdfs)
        : counts_(&counts), bins_(bins), cdfs_(cdfs) {}
    template <int Lane> int bit(Bin& b, int bit) {
        const auto index = static_cast<size_t>(&b - bins_);
        counts_->ones[index] += static_cast<uint64_t>(bit);
        counts_->total[index] += 1;
        update(b, bit);
        return bit;
    }
    template <int Lane> uint32_t bypass(int /*bits*/, uint32_t value) { return value; }
    template <int Lane> int symbol(Cdf& d, int symbol) {
        const auto index = static_cast<size_t>(&d - cdfs_);
        counts_->symbols[index * kSymbols + static_cast<size_t>(symbol)] += 1;
        lag_.push(d, symbol);
        return symbol;
    }
    void finish() {}

private:
    ContextTrainingCounts* counts_;
    const Bin* bins_;
    const Cdf* cdfs_;
    LaggedUpdate lag_;
};

// ---- per-thread state, reused from node to node -------------------------------------------

struct Scratch {
    int k = 0;
    int pitch = 0;                  // k + 3: two border planes below, one above, all zero
    size_t blockStride = 0;         // pitch³
    std::vector<int32_t> values;    // kSubbands padded blocks of context values (clamped)
    std::vector<int64_t> averages;  // the average block's values, padded, for its prediction
    std::vector<uint32_t> siblings; // k³: Σ |context value| of the subbands coded so far
    std::array<Bin, kBins> bins{};
    std::array<Cdf, kCdfs> cdfs{};
    std::array<Bin, kBins> initialBins{};
    std::array<Cdf, kCdfs> initialCdfs{};
    std::vector<RansDecision> decisions; // the encoder's, of one node
    std::vector<uint16_t> words;         // the encoder's output words, of one node

    Scratch() {
        for (int i = 0; i < kBins; ++i) {
            const uint16_t p = kContextInitBin[i];
            initialBins[static_cast<size_t>(i)] =
                p == 0 ? Bin{32768, 32768, 0} : Bin{p, p, kTrainedBinCount};
        }
        for (int c = 0; c < kCdfs; ++c) {
            Cdf& d = initialCdfs[static_cast<size_t>(c)];
            const uint16_t* f = kContextInitCdf[c];
            d.f[0] = 0;
            d.count = f[kSymbols - 2] == 0 ? 0 : kTrainedCdfCount;
            for (int i = 1; i < kSymbols; ++i)
                d.f[i] = static_cast<int16_t>(d.count == 0 ? (kCdfTop * i) / kSymbols : f[i - 1]);
            d.f[kSymbols] = kCdfTop;
        }
    }
    void prepare(int side) {
        if (side == k) return;
        k = side;
        pitch = k + 3;
        blockStride = static_cast<size_t>(pitch) * pitch * pitch;
        values.assign(blockStride * kSubbands, 0);
        averages.assign(blockStride, 0);
        siblings.assign(static_cast<size_t>(k) * k * k, 0);
    }
    void resetModels() {
        bins = initialBins;
        cdfs = initialCdfs;
    }
    size_t padded(int x, int y, int z) const {
        return (static_cast<size_t>(z + 2) * pitch + static_cast<size_t>(y + 2)) * pitch +
               static_cast<size_t>(x + 2);
    }
};

Scratch& threadScratch() {
    thread_local Scratch scratch;
    return scratch;
}

void checkShape(const NodeShape& shape, size_t count) {
    if (shape.k < 1 || shape.k > kMaxSide)
        fail("context codec: block side k = {} unsupported", shape.k);
    const bool average = shape.level == kAverageLevel;
    if (average ? shape.blocks != 1 : (shape.blocks < 1 || shape.blocks > kSubbands))
        fail("context codec: {} blocks at level {}", shape.blocks, shape.level);
    const size_t expected = static_cast<size_t>(shape.blocks) * shape.k * shape.k * shape.k;
    if (count != expected)
        fail("context codec: {} coefficients for {} blocks of {}³", count, shape.blocks, shape.k);
}

// ---- the model, shared by encoder, decoder and trainer ------------------------------------

template <typename T> constexpr int kMaxExponent = sizeof(T) * 8 - 1;

// The token of v: 0 for zero, 1 for |v| = 1, 2e + (the bit below the leading one) for
// e = ⌊log2 |v|⌋ in 1..6, 14 for e = 7, 15 for e >= 8.
constexpr int kTokenExponent7 = 14, kTokenEscape = 15;
inline int tokenOf(int64_t v) {
    if (v == 0) return 0;
    const uint64_t m = v < 0 ? 0 - static_cast<uint64_t>(v) : static_cast<uint64_t>(v);
    const int e = static_cast<int>(std::bit_width(m)) - 1;
    if (e == 0) return 1;
    if (e <= 6) return 2 * e + static_cast<int>((m >> (e - 1)) & 1);
    return e == 7 ? kTokenExponent7 : kTokenEscape;
}

// Codes what follows a nonzero token: the sign, the escaped exponent, and the bits below the
// leading one that the token leaves out. Returns v when encoding, the decoded value when
// decoding (refused when it does not fit T).
template <int Lane, class Coder, typename T>
int64_t codeNonzero(Coder& rc, Bin* bins, int cls, int act, int token, int sign, int64_t v) {
    uint64_t m = 0;
    if constexpr (!Coder::kDecodes)
        m = v < 0 ? 0 - static_cast<uint64_t>(v) : static_cast<uint64_t>(v);
    const int negative = rc.template bit<Lane>(bins[kSignBase + cls * kSigns + sign], v < 0);
    uint64_t mag = 1;
    int e = 0;    // ⌊log2 m⌋
    int rest = 0; // bits below the leading one still to code
    if (token < kTokenExponent7) {
        e = token >> 1;
        if (e > 0) {
            mag = 2 | static_cast<uint64_t>(token & 1);
            rest = e - 1;
        }
    } else {
        e = 7;
        if (token == kTokenEscape) {
            if constexpr (!Coder::kDecodes) e = static_cast<int>(std::bit_width(m)) - 1;
            Bin* escape = bins + kEscapeBase + cls * kEscapeBins;
            int i = 8;
            while (i < 63 &&
                   rc.template bit<Lane>(escape[std::min(i - 8, kEscapeBins - 1)], i < e)) {
                ++i;
                if constexpr (Coder::kDecodes) {
                    if (i > kMaxExponent<T>)
                        fail("context code: a value of 2^{} or more does not fit {}-bit "
                             "coefficients",
                             i, sizeof(T) * 8);
                }
            }
            e = i;
        }
        if constexpr (Coder::kDecodes) {
            if (e > kMaxExponent<T>)
                fail("context code: a value of 2^{} or more does not fit {}-bit coefficients", e,
                     sizeof(T) * 8);
        }
        mag = 2 | static_cast<uint64_t>(
                      rc.template bit<Lane>(bins[kTopBase + cls], (m >> (e - 1)) & 1));
        rest = e - 1;
    }
    if (rest > 0) {
        // The next bit with a context, the others bypass, high to low.
        Bin& next = bins[kMantissaBase + (cls * (kActivity / 2) + act / 2) * kMantissaExponents +
                         std::min(e, kMantissaExponents - 1)];
        --rest;
        mag = (mag << 1) | static_cast<uint64_t>(rc.template bit<Lane>(next, (m >> rest) & 1));
        while (rest > 0) {
            const int n = std::min(rest, kBypassChunk);
            rest -= n;
            const auto chunk = static_cast<uint32_t>((m >> rest) & ((uint64_t{1} << n) - 1));
            mag = (mag << n) | rc.template bypass<Lane>(n, chunk);
        }
    }
    if constexpr (Coder::kDecodes) {
        const auto limit = static_cast<uint64_t>(std::numeric_limits<T>::max());
        if (negative ? mag > limit + 1 : mag > limit)
            fail("context code: value {}{} does not fit {}-bit coefficients", negative ? "-" : "",
                 mag, sizeof(T) * 8);
    }
    return negative ? static_cast<int64_t>(0 - mag) : static_cast<int64_t>(mag);
}

// One average-block value, at padded index i and output index j.
template <int Lane, class Coder, typename T>
void codeAverage(Coder& rc, Scratch& s, size_t i, bool interior, const T* in, T* out, size_t j) {
    const auto P = static_cast<ptrdiff_t>(s.pitch), PP = P * P;
    int32_t* c = s.values.data();
    int64_t* avg = s.averages.data();
    // Lorenzo: the trilinear extrapolation from the 7 causal cube corners, clamped to the 3 face
    // neighbours inside the block (the zero border makes it a 2D or 1D predictor there).
    const int64_t a = avg[i - 1], b = avg[i - P], d = avg[i - PP];
    const uint64_t sum =
        static_cast<uint64_t>(a) + static_cast<uint64_t>(b) + static_cast<uint64_t>(d) -
        static_cast<uint64_t>(avg[i - P - 1]) - static_cast<uint64_t>(avg[i - PP - 1]) -
        static_cast<uint64_t>(avg[i - PP - P]) + static_cast<uint64_t>(avg[i - PP - P - 1]);
    int64_t prediction = static_cast<int64_t>(sum);
    if (interior) prediction = std::clamp(prediction, std::min({a, b, d}), std::max({a, b, d}));
    const uint32_t activity =
        (6 * (magnitude32(c[i - 1]) + magnitude32(c[i - P]) + magnitude32(c[i - PP])) +
         magnitude32(c[i - P - 1]) + magnitude32(c[i - P + 1]) + magnitude32(c[i - PP - 1]) +
         magnitude32(c[i - PP + 1]) + magnitude32(c[i - PP - P]) + magnitude32(c[i - PP + P])) >>
        2;
    const int act = activityClass(activity);
    int64_t residual = 0;
    if constexpr (!Coder::kDecodes)
        residual =
            static_cast<int64_t>(static_cast<uint64_t>(in[j]) - static_cast<uint64_t>(prediction));
    const int token = rc.template symbol<Lane>(s.cdfs[static_cast<size_t>(act)], tokenOf(residual));
    if (token != 0) {
        const int32_t guess = c[i - 1] + c[i - P] + c[i - PP];
        residual = codeNonzero<Lane, Coder, int64_t>(rc, s.bins.data(), 0, act, token,
                                                     signContext(guess, activity), residual);
    } else {
        residual = 0;
    }
    const auto v =
        static_cast<int64_t>(static_cast<uint64_t>(prediction) + static_cast<uint64_t>(residual));
    if constexpr (Coder::kDecodes) {
        if (v < std::numeric_limits<T>::min() || v > std::numeric_limits<T>::max())
            fail("context code: average {} does not fit {}-bit coefficients", v, sizeof(T) * 8);
        out[j] = static_cast<T>(v);
    }
    avg[i] = v;
    c[i] = clampForContext(residual);
}

template <class Coder, typename T>
void codeAverageBlock(Coder& coder, Scratch& s, const T* in, T* out) {
    Coder rc = coder; // a local copy, so that the coder's state can stay in registers
    const int k = s.k;
    for (int z = 0; z < k; ++z)
        for (int y = 0; y < k; ++y) {
            const size_t row = s.padded(0, y, z);
            const size_t j0 = (static_cast<size_t>(z) * k + y) * k;
            for (int x = 0; x < k; ++x) {
                const bool interior = x > 0 && y > 0 && z > 0;
                const size_t i = row + static_cast<size_t>(x), j = j0 + static_cast<size_t>(x);
                if (x & 1)
                    codeAverage<1, Coder, T>(rc, s, i, interior, in, out, j);
                else
                    codeAverage<0, Coder, T>(rc, s, i, interior, in, out, j);
            }
        }
    coder = rc;
}

// One detail coefficient; `left` and `left2` are the row's context values at x-1 and x-2.
// Returns its context value.
template <int Lane, class Coder, typename T>
int32_t codeDetail(Coder& rc, Bin* bins, Cdf* cdfs, int cls, uint32_t rowActivity,
                   int32_t rowPrediction, int32_t left, int32_t left2, const T* in, T* out,
                   size_t j) {
    const uint32_t activity = rowActivity >> 2;
    const int act = activityClass(activity);
    int64_t v = 0;
    if constexpr (!Coder::kDecodes) v = static_cast<int64_t>(in[j]);
    const int token = rc.template symbol<Lane>(cdfs[act], tokenOf(v));
    if (token != 0) {
        const int* w = kSignWeight[cls];
        const int32_t prediction = (rowPrediction + w[0] * left + w[9] * left2) / 8;
        v = codeNonzero<Lane, Coder, T>(rc, bins, cls, act, token,
                                        signContext(prediction, activity), v);
    } else {
        v = 0;
    }
    if constexpr (Coder::kDecodes) out[j] = static_cast<T>(v);
    return clampForContext(v);
}

template <class Coder, typename T>
void codeDetailBlock(Coder& coder, Scratch& s, int block, const T* in, T* out) {
    Coder rc = coder; // a local copy, so that the coder's state can stay in registers
    const int k = s.k;
    const int cls = block + 1;
    const auto P = static_cast<ptrdiff_t>(s.pitch), PP = P * P;
    int32_t* c = s.values.data() + s.blockStride * static_cast<size_t>(block);
    Bin* bins = s.bins.data();
    Cdf* cdfs = s.cdfs.data() + cls * kActivity;
    const uint32_t wy = (cls & 2) ? 2 : 8, wz = (cls & 1) ? 2 : 8;
    const int* w = kSignWeight[cls];
    // Activity and most of the prediction come from earlier rows, planes and subbands: they are
    // summed for a whole row first (a loop the compiler vectorizes), and the activity leaves out
    // the row's own x-1 neighbour, so that no coefficient's context waits for the one before.
    uint32_t rowActivity[kMaxSide];
    int32_t rowPrediction[kMaxSide];
    for (int z = 0; z < k; ++z)
        for (int y = 0; y < k; ++y) {
            int32_t* r = c + s.padded(0, y, z);
            const size_t j0 = (static_cast<size_t>(z) * k + y) * k;
            uint32_t* sr = s.siblings.data() + j0;
            if (block == 0) std::fill_n(sr, k, 0u);
            for (int x = 0; x < k; ++x) {
                rowActivity[x] = wy * magnitude32(r[x - P]) + wz * magnitude32(r[x - PP]) +
                                 magnitude32(r[x - P - 1]) + magnitude32(r[x - P + 1]) +
                                 magnitude32(r[x - PP - 1]) + magnitude32(r[x - PP + 1]) +
                                 magnitude32(r[x - PP - P]) + magnitude32(r[x - PP + P]) +
                                 12 * sr[x];
                rowPrediction[x] =
                    w[1] * r[x - P] + w[2] * r[x - PP] + w[3] * r[x - P - 1] + w[4] * r[x - P + 1] +
                    w[5] * r[x - PP - 1] + w[6] * r[x - PP + 1] + w[7] * r[x - PP - P] +
                    w[8] * r[x - PP + P] + w[10] * r[x - 2 * P] + w[11] * r[x - 2 * PP];
            }
            int32_t left = 0, left2 = 0;
            for (int x = 0; x < k; x += 2) {
                const size_t j = j0 + static_cast<size_t>(x);
                const int32_t v0 = codeDetail<0, Coder, T>(
                    rc, bins, cdfs, cls, rowActivity[x], rowPrediction[x], left, left2, in, out, j);
                r[x] = v0;
                left2 = left;
                left = v0;
                if (x + 1 < k) {
                    const int32_t v1 =
                        codeDetail<1, Coder, T>(rc, bins, cdfs, cls, rowActivity[x + 1],
                                                rowPrediction[x + 1], left, left2, in, out, j + 1);
                    r[x + 1] = v1;
                    left2 = left;
                    left = v1;
                }
            }
            for (int x = 0; x < k; ++x) sr[x] += magnitude32(r[x]);
        }
    coder = rc;
}

template <class Coder, typename T>
void codeBlocks(Coder& rc, Scratch& s, const NodeShape& shape, const T* in, T* out) {
    const size_t blockSize = static_cast<size_t>(s.k) * s.k * s.k;
    Bin* bins = s.bins.data();
    for (int block = 0; block < shape.blocks; ++block) {
        const int cls = shape.level == kAverageLevel ? 0 : block + 1;
        const size_t first = blockSize * static_cast<size_t>(block);
        int nonzero = 0;
        if constexpr (!Coder::kDecodes)
            nonzero = std::any_of(in + first, in + first + blockSize, [](T v) { return v != 0; });
        if (!rc.template bit<0>(bins[kBlockBase + cls], nonzero)) {
            // Nothing coded: the block's context values are zero, its siblings unchanged.
            if constexpr (Coder::kDecodes) std::fill(out + first, out + first + blockSize, T{0});
            int32_t* c = s.values.data() + s.blockStride * static_cast<size_t>(block);
            for (int z = 0; z < s.k; ++z)
                for (int y = 0; y < s.k; ++y) std::fill_n(c + s.padded(0, y, z), s.k, 0);
            if (cls == 0) {
                for (int z = 0; z < s.k; ++z)
                    for (int y = 0; y < s.k; ++y)
                        std::fill_n(s.averages.data() + s.padded(0, y, z), s.k, int64_t{0});
            } else if (block == 0) {
                std::fill(s.siblings.begin(), s.siblings.end(), 0u);
            }
            continue;
        }
        const T* blockIn = in ? in + first : nullptr;
        T* blockOut = out ? out + first : nullptr;
        if (cls == 0)
            codeAverageBlock<Coder, T>(rc, s, blockIn, blockOut);
        else
            codeDetailBlock<Coder, T>(rc, s, block, blockIn, blockOut);
    }
}

template <typename T> bool allZero(std::span<const T> coefficients) {
    return std::all_of(coefficients.begin(), coefficients.end(), [](T v) { return v == 0; });
}

} // namespace

template <typename T>
void encodeContext(const NodeShape& shape, std::span<const T> coefficients,
                   std::vector<uint8_t>& out) {
    checkShape(shape, coefficients.size());
    if (allZero(coefficients)) {
        out.push_back(0x00);
        return;
    }
    out.push_back(0x01);
    Scratch& s = threadScratch();
    s.prepare(shape.k);
    s.resetModels();
    RansEncoder rc(out, s.decisions, s.words);
    codeBlocks<RansEncoder, T>(rc, s, shape, coefficients.data(), nullptr);
    rc.finish();
}

template <typename T>
void decodeContext(const NodeShape& shape, std::span<const uint8_t> code,
                   std::span<T> coefficients) {
    checkShape(shape, coefficients.size());
    if (code.empty()) fail("context code: empty");
    if (code[0] == 0x00) {
        if (code.size() != 1)
            fail("context code: {} bytes follow an all-zero node", code.size() - 1);
        std::fill(coefficients.begin(), coefficients.end(), T{0});
        return;
    }
    if (code[0] != 0x01) fail("context code: unknown mode {:#04x}", code[0]);
    Scratch& s = threadScratch();
    s.prepare(shape.k);
    s.resetModels();
    RansDecoder rc(code.subspan(1));
    codeBlocks<RansDecoder, T>(rc, s, shape, nullptr, coefficients.data());
    rc.finish();
}

template <typename T>
void trainContext(const NodeShape& shape, std::span<const T> coefficients,
                  ContextTrainingCounts& counts) {
    checkShape(shape, coefficients.size());
    counts.ones.resize(kBins, 0);
    counts.total.resize(kBins, 0);
    counts.symbols.resize(static_cast<size_t>(kCdfs) * kSymbols, 0);
    if (allZero(coefficients)) return;
    Scratch& s = threadScratch();
    s.prepare(shape.k);
    s.resetModels();
    Trainer rc(counts, s.bins.data(), s.cdfs.data());
    codeBlocks<Trainer, T>(rc, s, shape, coefficients.data(), nullptr);
}

std::string contextInitTable(const ContextTrainingCounts& counts) {
    std::string text =
        "#pragma once\n\n"
        "// Generated by `bench_codec --print-context-init`, from the lifting coefficients of the\n"
        "// MRI heads: the initial state of every context of the context codec "
        "(codec_context.cpp).\n"
        "// A binary context holds P(1) · 2^16, a distribution its cumulative P(symbol < i) · "
        "32752\n"
        "// for i = 1..15; 0 (all 0) marks a context too rare to train, which starts at 1/2\n"
        "// (uniform) and adapts fast. Regenerate whenever the context layout changes.\n\n"
        "#include <cstdint>\n\n"
        "namespace fovea {\n\n";
    text += fmt::format("inline constexpr int kContextInitBins = {};\n", kBins);
    text += fmt::format("inline constexpr int kContextInitCdfs = {};\n\n", kCdfs);
    text += "// clang-format off\n";
    text += "inline constexpr uint16_t kContextInitBin[kContextInitBins] = {";
    for (int i = 0; i < kBins; ++i) {
        const auto idx = static_cast<size_t>(i);
        long p = 0;
        if (idx < counts.total.size() && counts.total[idx] >= kTrainedMinimum) {
            const double estimate = (static_cast<double>(counts.ones[idx]) + 0.4) /
                                    (static_cast<double>(counts.total[idx]) + 0.8);
            p = std::clamp<long>(std::lround(estimate * 65536.0), 64, 65472);
        }
        text += fmt::format("{}{},", i % 12 == 0 ? "\n    " : " ", p);
    }
    text += "\n};\n";
    text += fmt::format("inline constexpr uint16_t kContextInitCdf[kContextInitCdfs][{}] = {{\n",
                        kSymbols - 1);
    for (int c = 0; c < kCdfs; ++c) {
        uint64_t total = 0;
        const size_t base = static_cast<size_t>(c) * kSymbols;
        for (int i = 0; i < kSymbols; ++i)
            if (base + static_cast<size_t>(i) < counts.symbols.size())
                total += counts.symbols[base + static_cast<size_t>(i)];
        text += "    {";
        uint64_t below = 0;
        for (int i = 1; i < kSymbols; ++i) {
            below += counts.symbols.empty() ? 0 : counts.symbols[base + static_cast<size_t>(i - 1)];
            long f = 0;
            if (total >= kTrainedMinimum) {
                // Smoothed so that no symbol starts impossible.
                const double cumulative = (static_cast<double>(below) + 0.05 * i) /
                                          (static_cast<double>(total) + 0.05 * kSymbols);
                f = std::clamp<long>(std::lround(cumulative * kCdfTop), 1, kCdfTop);
            }
            text += fmt::format("{}{}", i == 1 ? "" : ", ", f);
        }
        text += "},\n";
    }
    text += "};\n// clang-format on\n\n} // namespace fovea\n";
    return text;
}

template void encodeContext<int32_t>(const NodeShape&, std::span<const int32_t>,
                                     std::vector<uint8_t>&);
template void encodeContext<int64_t>(const NodeShape&, std::span<const int64_t>,
                                     std::vector<uint8_t>&);
template void decodeContext<int32_t>(const NodeShape&, std::span<const uint8_t>,
                                     std::span<int32_t>);
template void decodeContext<int64_t>(const NodeShape&, std::span<const uint8_t>,
                                     std::span<int64_t>);
template void trainContext<int32_t>(const NodeShape&, std::span<const int32_t>,
                                    ContextTrainingCounts&);
template void trainContext<int64_t>(const NodeShape&, std::span<const int64_t>,
                                    ContextTrainingCounts&);

} // namespace fovea
