#include "progress_bar.h"

#include <fmt/core.h>
#include <unistd.h>

namespace fovea::apps {

ProgressBar::ProgressBar(std::string label, std::FILE* out)
    : label_(std::move(label)), out_(out), terminal_(::isatty(::fileno(out)) == 1) {}

void ProgressBar::update(int64_t done, int64_t total, const std::string& detail) {
    const double fraction =
        total > 0 ? static_cast<double>(done) / static_cast<double>(total) : 1.0;
    if (terminal_) {
        constexpr int kWidth = 30;
        const int filled = static_cast<int>(fraction * kWidth);
        fmt::print(out_, "\r{} [{}{}] {:3.0f}%  {}   ", label_,
                   std::string(static_cast<size_t>(filled), '#'),
                   std::string(static_cast<size_t>(kWidth - filled), '.'), fraction * 100.0,
                   detail);
        drawn_ = true;
    } else {
        const int tenth = static_cast<int>(fraction * 10.0);
        if (tenth == lastTenth_) return;
        lastTenth_ = tenth;
        fmt::print(out_, "{} {:3.0f}%  {}\n", label_, fraction * 100.0, detail);
    }
    std::fflush(out_);
}

void ProgressBar::finish() {
    if (terminal_ && drawn_) fmt::print(out_, "\n");
    std::fflush(out_);
}

} // namespace fovea::apps
