#pragma once

#include <chrono>
#include <cstdint>
#include <string_view>

namespace fovea::transport {

// "50KB/s", "1MB/s", "1.5MiB/s", "30Mbit/s", "800kbit", "1000" (bytes) -> bytes per second;
// "0" is unlimited. K, M, G are decimal, Ki, Mi, Gi binary; units are case-insensitive except
// that bits are spelled "bit". Throws Error naming the text on anything else.
uint64_t parseRate(std::string_view text);

// A token bucket over bytes: a message goes out while the bucket is not in debt, and its size is
// taken even when that overdraws it, so a message larger than the burst is paced, never stuck.
class TokenBucket {
public:
    using Clock = std::chrono::steady_clock;
    // 0 bytes/s: unlimited. The burst is what may go out at once after an idle spell.
    explicit TokenBucket(uint64_t bytesPerSecond, uint64_t burstBytes = 0);

    bool unlimited() const { return rate_ == 0; }
    // True when a message may go out now; then take() its size.
    bool ready(Clock::time_point now);
    void take(uint64_t bytes) { tokens_ -= static_cast<double>(bytes); }
    // How long until ready() can be true (zero when it is now).
    std::chrono::microseconds wait(Clock::time_point now);

private:
    void refill(Clock::time_point now);

    double rate_;
    double burst_;
    double tokens_;
    Clock::time_point last_;
};

} // namespace fovea::transport
