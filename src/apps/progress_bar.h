#pragma once

#include <cstdint>
#include <cstdio>
#include <string>

namespace fovea::apps {

// A one-line progress bar on a terminal (redrawn in place); elsewhere (logs, CI) a plain line
// at each tenth, so that logs stay short.
class ProgressBar {
public:
    ProgressBar(std::string label, std::FILE* out);
    void update(int64_t done, int64_t total, const std::string& detail);
    void finish();

private:
    std::string label_;
    std::FILE* out_;
    bool terminal_;
    int lastTenth_ = -1;
    bool drawn_ = false;
};

} // namespace fovea::apps
