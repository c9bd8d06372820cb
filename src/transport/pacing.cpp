#include "pacing.h"

#include "error.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <string>

namespace fovea::transport {

namespace {

bool equalsNoCase(std::string_view a, std::string_view b) {
    return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
               return std::tolower(static_cast<unsigned char>(x)) ==
                      std::tolower(static_cast<unsigned char>(y));
           });
}

} // namespace

uint64_t parseRate(std::string_view text) {
    const auto bad = [&]() -> uint64_t {
        fail("rate '{}': expected a number and a unit such as 50KB/s, 1MB/s or 30Mbit/s (0: "
             "unlimited)",
             text);
    };
    std::string_view rest = text;
    if (rest.size() >= 2 && (rest.ends_with("/s") || rest.ends_with("/S"))) rest.remove_suffix(2);
    size_t digits = 0;
    while (digits < rest.size() &&
           (std::isdigit(static_cast<unsigned char>(rest[digits])) || rest[digits] == '.'))
        ++digits;
    if (digits == 0) return bad();
    double value = 0;
    const auto [end, ec] = std::from_chars(rest.data(), rest.data() + digits, value);
    if (ec != std::errc() || end != rest.data() + digits || !std::isfinite(value)) return bad();
    std::string_view unit = rest.substr(digits);
    while (!unit.empty() && unit.front() == ' ') unit.remove_prefix(1);

    double scale = 1;
    bool bits = false;
    if (unit.size() >= 3 && unit.ends_with("bit")) {
        bits = true;
        unit.remove_suffix(3);
    } else if (!unit.empty() && (unit.back() == 'B' || unit.back() == 'b')) {
        unit.remove_suffix(1);
    } else if (!unit.empty()) {
        return bad();
    }
    struct Prefix {
        std::string_view name;
        double scale;
    };
    static constexpr Prefix prefixes[] = {{"", 1},
                                          {"k", 1e3},
                                          {"m", 1e6},
                                          {"g", 1e9},
                                          {"ki", 1024.0},
                                          {"mi", 1024.0 * 1024},
                                          {"gi", 1073741824.0}};
    bool known = false;
    for (const Prefix& p : prefixes)
        if (equalsNoCase(unit, p.name)) {
            scale = p.scale;
            known = true;
        }
    if (!known) return bad();
    const double bytes = value * scale / (bits ? 8 : 1);
    if (bytes > 1e15) return bad();
    // A positive rate below a byte per second would read as unlimited.
    return value > 0 ? std::max<uint64_t>(1, static_cast<uint64_t>(std::llround(bytes))) : 0;
}

TokenBucket::TokenBucket(uint64_t bytesPerSecond, uint64_t burstBytes)
    : rate_(static_cast<double>(bytesPerSecond)),
      // 20 ms worth by default: smooth enough that a test's lower bound on time holds.
      burst_(burstBytes ? static_cast<double>(burstBytes)
                        : std::max(1.0, static_cast<double>(bytesPerSecond) / 50)),
      tokens_(burst_), last_(Clock::now()) {}

void TokenBucket::refill(Clock::time_point now) {
    if (now <= last_) return;
    tokens_ =
        std::min(burst_, tokens_ + rate_ * std::chrono::duration<double>(now - last_).count());
    last_ = now;
}

bool TokenBucket::ready(Clock::time_point now) {
    if (unlimited()) return true;
    refill(now);
    return tokens_ > 0;
}

std::chrono::microseconds TokenBucket::wait(Clock::time_point now) {
    if (ready(now)) return std::chrono::microseconds(0);
    return std::chrono::microseconds(static_cast<int64_t>(std::ceil((1 - tokens_) / rate_ * 1e6)));
}

} // namespace fovea::transport
