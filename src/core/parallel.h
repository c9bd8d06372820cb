#pragma once

// Work shared over threads (RenderOptions::threads, RaycastOptions::threads), with plain
// std::thread. A progressive update shares about ten phases of 0.1 to a few ms each; starting and
// joining a thread costs 25-70 us here, so the threads are kept between calls and woken for each
// (parallel.cpp), and a phase too small to pay even that stays on the calling thread.
#include <algorithm>
#include <atomic>
#include <cstdint>
#include <functional>
#include <system_error>
#include <thread>
#include <vector>

namespace fovea {

namespace detail {
// Runs own() here and body(t) for t = 1 .. n - 1 on threads kept from one call to the next,
// and returns when all are done; false, running nothing, where they are busy with another
// caller's work (or a call from inside one) or cannot be started. The kept threads inherit the
// first caller's CPU affinity.
bool runOnKeptThreads(int n, const std::function<void(int)>& body,
                      const std::function<void()>& own);
} // namespace detail

// Runs body(t) for t = 0 .. n - 1 (n clamped to [1, 64]): t = 0 on the calling thread, each other
// on a thread of its own (kept ones, or new ones when those are busy), and returns when all are
// done. Work is split by t, never by which thread runs it: a thread that cannot be created
// leaves its t to the caller, with the same result.
template <typename Body> void onThreads(int n, const Body& body) {
    n = std::clamp(n, 1, 64);
    if (n == 1) {
        body(0);
        return;
    }
    if (detail::runOnKeptThreads(
            n, [&body](int t) { body(t); }, [&body] { body(0); }))
        return;
    std::vector<std::thread> pool;
    pool.reserve(static_cast<size_t>(n - 1));
    int started = 1;
    try {
        for (; started < n; ++started) pool.emplace_back([&body, started] { body(started); });
    } catch (const std::system_error&) {
    }
    body(0);
    for (int t = started; t < n; ++t) body(t);
    for (std::thread& th : pool) th.join();
}

// Runs body(i) for i in [0, count) on up to `threads` threads, handing out indices one by one so
// that uneven items (a head's outline) keep every thread busy. For work whose result does not
// depend on which thread does an item.
template <typename Body> void parallelFor(int64_t count, int threads, const Body& body) {
    const int n = static_cast<int>(std::clamp<int64_t>(threads, 1, std::max<int64_t>(count, 1)));
    if (n == 1) {
        for (int64_t i = 0; i < count; ++i) body(i);
        return;
    }
    std::atomic<int64_t> next{0};
    onThreads(n, [&](int) {
        for (int64_t i = next.fetch_add(1); i < count; i = next.fetch_add(1)) body(i);
    });
}

// The rows of an image one of `count` threads takes: bands of kBand rows dealt round, so that
// the loads stay even where the work gathers in one region (a fovea's rays).
struct RowShare {
    static constexpr int kBand = 8;
    int index = 0, count = 1;
    bool whole() const { return count <= 1; }
    // f(lo, hi) for each run [lo, hi) of the rows of [v0, v1) this share takes, in order.
    template <typename F> void forRuns(int64_t v0, int64_t v1, F&& f) const {
        if (v0 >= v1) return;
        if (whole()) {
            f(v0, v1);
            return;
        }
        int64_t band = v0 / kBand;
        band += ((index - band) % count + count) % count; // the first band of this share
        for (; band * kBand < v1; band += count)
            f(std::max(v0, band * kBand), std::min(v1, band * kBand + kBand));
    }
    // f(v) for each row of [v0, v1) this share takes, in order.
    template <typename F> void forRows(int64_t v0, int64_t v1, F&& f) const {
        forRuns(v0, v1, [&](int64_t lo, int64_t hi) {
            for (int64_t v = lo; v < hi; ++v) f(v);
        });
    }
};

} // namespace fovea
