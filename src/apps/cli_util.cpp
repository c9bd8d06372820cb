#include "cli_util.h"

#include "error.h"

#include <charconv>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <fmt/core.h>
#include <string>
#include <sys/resource.h>

namespace fovea::apps {

std::pair<double, double> parseAngles(std::string_view text, std::string_view what) {
    const std::string copy(text); // strtod needs a terminated string
    double a = 0, b = 0;
    char comma = 0, extra = 0;
    if (std::sscanf(copy.c_str(), "%lf %c %lf %c", &a, &comma, &b, &extra) != 3 || comma != ',' ||
        !std::isfinite(a) || !std::isfinite(b))
        fail("{} {}: expected two numbers, as in 30,20", what, text);
    return {a, b};
}

std::array<int64_t, 3> parseTriple(std::string_view text, std::string_view what) {
    std::array<int64_t, 3> out{};
    size_t pos = 0;
    for (int a = 0; a < 3; ++a) {
        const size_t end = a < 2 ? text.find(',', pos) : text.size();
        if (end == std::string_view::npos)
            fail("{} '{}': expected three integers X,Y,Z", what, text);
        const std::string_view part = text.substr(pos, end - pos);
        const auto [ptr, ec] = std::from_chars(part.data(), part.data() + part.size(), out[a]);
        if (ec != std::errc{} || ptr != part.data() + part.size() || part.empty())
            fail("{} '{}': expected three integers X,Y,Z", what, text);
        pos = end + 1;
    }
    return out;
}

std::pair<int, int> parseImageSize(const std::string& text) {
    int w = 0, h = 0;
    char x = 0, extra = 0;
    if (std::sscanf(text.c_str(), "%d %c %d %c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X'))
        fail("--image {}: expected WIDTHxHEIGHT, as in 512x512", text);
    return {w, h};
}

std::string dataEndpointFor(const std::string& control) {
    const size_t colon = control.rfind(':');
    if (control.rfind("tcp://", 0) != 0 || colon == std::string::npos || colon < 6)
        fail("{}: give the data endpoint with --data (only a tcp://HOST:PORT control endpoint "
             "implies one, at PORT + 1)",
             control);
    int port = 0;
    try {
        port = std::stoi(control.substr(colon + 1));
    } catch (const std::logic_error&) {
        fail("{}: no port number after the host", control);
    }
    if (port < 1 || port >= 65535) fail("{}: port {} out of range", control, port);
    return fmt::format("{}:{}", control.substr(0, colon), port + 1);
}

bool parseRays(const std::string& text) {
    if (text == "layer") return true;
    if (text == "full") return false;
    fail("--rays {}: expected layer or full", text);
}

View parseViewOptions(const std::string& angles, const std::string& image, double zoom) {
    View view;
    std::tie(view.yawDegrees, view.pitchDegrees) = parseAngles(angles, "--view");
    std::tie(view.width, view.height) = parseImageSize(image);
    view.zoom = zoom;
    validateView(view);
    return view;
}

namespace {
std::atomic<bool> stopRequested{false};
static_assert(std::atomic<bool>::is_always_lock_free);
void requestStop(int) {
    stopRequested = true;
}
} // namespace

const std::atomic<bool>& stopOnSignals() {
    struct sigaction action {};
    action.sa_handler = requestStop;
    sigemptyset(&action.sa_mask);
    sigaction(SIGINT, &action, nullptr);
    sigaction(SIGTERM, &action, nullptr);
    return stopRequested;
}

std::string humanBytes(uint64_t bytes) {
    const char* units[] = {"B", "KiB", "MiB", "GiB", "TiB"};
    double value = static_cast<double>(bytes);
    int unit = 0;
    while (value >= 1024.0 && unit < 4) {
        value /= 1024.0;
        ++unit;
    }
    return unit == 0 ? fmt::format("{} B", bytes) : fmt::format("{:.2f} {}", value, units[unit]);
}

uint64_t peakRssBytes() {
    struct rusage usage {};
    ::getrusage(RUSAGE_SELF, &usage);
    return static_cast<uint64_t>(usage.ru_maxrss) * 1024; // Linux reports KiB
}

FovealWeighting fovealWeightingFor(const Camera& cam, const FoveaRequest& request,
                                   const PixelWindow& window) {
    const auto centre = projectToImage(cam, {static_cast<double>(request.centre[0]),
                                             static_cast<double>(request.centre[1]),
                                             static_cast<double>(request.centre[2])});
    return {centre[0], centre[1],
            std::max(1.0, 0.5 * std::max(window.x1 - window.x0, window.y1 - window.y0))};
}

} // namespace fovea::apps
