#pragma once

#include <cstddef>
#include <new>
#include <span>
#include <sys/mman.h>
#include <utility>

namespace fovea {

// A zero-filled array for the big, long-lived work buffers (a root cube: 64 MiB to 1 GiB).
// First touches of fresh memory are slow on these machines (a page fault per 4 KiB page); asking
// for transparent huge pages takes one fault per 2 MiB instead, measured here at 2.5x faster for
// a 64 MiB buffer. Memory comes from mmap, so it is zero without being written.
template <typename T> class LargeBuffer {
public:
    LargeBuffer() = default;
    explicit LargeBuffer(size_t count) : count_(count) {
        if (count_ == 0) return;
        void* p =
            ::mmap(nullptr, bytes(), PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
        if (p == MAP_FAILED) throw std::bad_alloc();
        ::madvise(p, bytes(), MADV_HUGEPAGE); // a hint: without THP it changes nothing
        data_ = static_cast<T*>(p);
    }
    LargeBuffer(LargeBuffer&& other) noexcept
        : data_(std::exchange(other.data_, nullptr)), count_(std::exchange(other.count_, 0)) {}
    LargeBuffer& operator=(LargeBuffer&& other) noexcept {
        std::swap(data_, other.data_);
        std::swap(count_, other.count_);
        return *this;
    }
    LargeBuffer(const LargeBuffer&) = delete;
    LargeBuffer& operator=(const LargeBuffer&) = delete;
    ~LargeBuffer() {
        if (data_) ::munmap(data_, bytes());
    }

    T* data() { return data_; }
    const T* data() const { return data_; }
    size_t size() const { return count_; }
    T& operator[](size_t i) { return data_[i]; }
    const T& operator[](size_t i) const { return data_[i]; }
    T* begin() { return data_; }
    T* end() { return data_ + count_; }
    std::span<T> span() { return {data_, count_}; }
    std::span<const T> span() const { return {data_, count_}; }
    operator std::span<T>() { return span(); }
    operator std::span<const T>() const { return span(); }

private:
    size_t bytes() const { return count_ * sizeof(T); }
    T* data_ = nullptr;
    size_t count_ = 0;
};

} // namespace fovea
