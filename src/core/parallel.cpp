#include "parallel.h"

#include <condition_variable>
#include <mutex>

namespace fovea::detail {

namespace {

// Worker threads that sleep between jobs; one job at a time (a second caller meanwhile starts
// threads of its own). Never destroyed: the threads sleep until the process ends.
class KeptThreads {
public:
    bool run(int n, const std::function<void(int)>& body, const std::function<void()>& own) {
        std::unique_lock lock(mutex_);
        if (busy_) return false;
        try {
            while (static_cast<int>(workers_.size()) < n - 1) {
                const int index = static_cast<int>(workers_.size()) + 1;
                // It starts from the generation before this job's, so that it takes this job.
                workers_.emplace_back([this, index, seen = generation_] { work(index, seen); });
                workers_.back().detach();
            }
        } catch (const std::system_error&) {
            return false;
        }
        busy_ = true;
        body_ = &body;
        n_ = n;
        remaining_ = n - 1;
        ++generation_;
        lock.unlock();
        wake_.notify_all();
        // The workers read `body` until they are done, even if the caller's part throws.
        auto finish = [&] {
            lock.lock();
            done_.wait(lock, [this] { return remaining_ == 0; });
            busy_ = false;
            body_ = nullptr;
        };
        try {
            own();
        } catch (...) {
            finish();
            throw;
        }
        finish();
        return true;
    }

private:
    void work(int index, uint64_t seen) {
        std::unique_lock lock(mutex_);
        for (;;) {
            wake_.wait(lock, [&] { return generation_ != seen; });
            seen = generation_;
            if (index >= n_) continue;
            const std::function<void(int)>* body = body_;
            lock.unlock();
            (*body)(index);
            lock.lock();
            if (--remaining_ == 0) done_.notify_one();
        }
    }

    std::mutex mutex_;
    std::condition_variable wake_, done_;
    std::vector<std::thread> workers_;
    bool busy_ = false;
    const std::function<void(int)>* body_ = nullptr;
    int n_ = 0, remaining_ = 0;
    uint64_t generation_ = 0;
};

} // namespace

bool runOnKeptThreads(int n, const std::function<void(int)>& body,
                      const std::function<void()>& own) {
    static KeptThreads* kept = new KeptThreads;
    return kept->run(n, body, own);
}

} // namespace fovea::detail
