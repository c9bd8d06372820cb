#pragma once

#include "foveation.h"
#include "metrics.h"
#include "view.h"

#include <array>
#include <atomic>
#include <cstdint>
#include <string>
#include <string_view>
#include <utility>

namespace fovea::apps {

// "100,105,75" -> {100, 105, 75}; throws Error naming `what` on anything else.
std::array<int64_t, 3> parseTriple(std::string_view text, std::string_view what);
// "30,20" -> {30, 20} (a view's yaw and pitch in degrees); throws Error naming `what` otherwise.
std::pair<double, double> parseAngles(std::string_view text, std::string_view what);
// "512x384" -> {512, 384} (an --image option); throws Error otherwise.
std::pair<int, int> parseImageSize(const std::string& text);
// The data endpoint of a server whose control endpoint is tcp://HOST:PORT, as `fovea serve`
// binds them by default and with --bind: tcp://HOST:PORT+1. Throws Error for any other form (give
// --data).
std::string dataEndpointFor(const std::string& control);
// A view from --view YAW,PITCH, --image WxH and --zoom, validated; throws Error otherwise.
View parseViewOptions(const std::string& angles, const std::string& image, double zoom);
// --rays: "layer" (each part of a progressive render at the resolution it is held at:
// RenderOptions::coarseRays) -> true, "full" (one ray per intermediate pixel) -> false; throws
// Error otherwise.
bool parseRays(const std::string& text);
inline constexpr const char* kRaysHelp =
    "Progressive rays: layer (each region at its own resolution, the thesis's rule) or full "
    "(one per pixel, the held volume's exact image)";
// The benches' --rays: full by default there, so that schedules are compared on their data.
inline constexpr const char* kBenchRaysHelp =
    "Progressive rays: full (default here: the held volume's exact image, so schedules compare "
    "on their data) or layer (the viewer's)";
// Installs SIGINT and SIGTERM handlers that set the returned flag (lock-free, so a handler may),
// for the long-running commands' loops to poll.
const std::atomic<bool>& stopOnSignals();
// The benches' foveal weighting: around the fovea centre's projection, falling over half the
// larger side of the fovea's projected window.
FovealWeighting fovealWeightingFor(const Camera& cam, const FoveaRequest& request,
                                   const PixelWindow& window);
// 1536 -> "1.50 KiB"
std::string humanBytes(uint64_t bytes);
// Peak resident memory of this process so far, in bytes (getrusage).
uint64_t peakRssBytes();

} // namespace fovea::apps
