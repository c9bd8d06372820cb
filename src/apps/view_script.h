#pragma once

#include "foveation.h"
#include "schedule.h"

#include <array>
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace fovea::apps {

// A viewer script (`fovea view --script FILE`): timed steps, one per line, times in ms from the
// start of the session, in order; `#` starts a comment. Each step changes what the user would:
//   0     fovea 100,105,75          the centre (the size and scheme stay)
//   0     size 50
//   0     scheme region-based       or coarse-to-fine
//   2000  view 30,20                yaw,pitch in degrees
//   3000  tf mri-skin               a preset or a JSON file
// A fovea, size or scheme step sends one SetFovea for all the steps at the same time.
struct ScriptStep {
    std::chrono::milliseconds at{0};
    std::optional<std::array<int64_t, 3>> centre;
    std::optional<int64_t> size;
    std::optional<Scheme> scheme;
    std::optional<std::pair<double, double>> view; // yaw, pitch
    std::optional<std::string> tf;
};

// Throws Error naming the file and line for anything it does not understand.
std::vector<ScriptStep> parseScript(const std::string& text, const std::string& name);
std::vector<ScriptStep> loadScript(const std::string& path);

} // namespace fovea::apps
