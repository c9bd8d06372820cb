#pragma once

#include "image.h"

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace fovea::apps {

// What the user did since the last poll, as the viewer understands it.
struct WindowInput {
    bool quit = false;
    bool exposed = false; // the window must be drawn again (uncovered, resized)
    bool mouseMoved = false;
    double mouseX = 0, mouseY = 0; // in image pixels
    int wheel = 0;                 // clicks, up positive
    bool toggleScheme = false;     // s: the next scheme, round
    bool nextTransferFunction = false;
    bool toggleFollowMouse = false;
    bool toggleOverlay = false;
    double yawStep = 0, pitchStep = 0; // degrees
};

// The SDL2 window of `fovea view`: the progressive image scaled to the window, a text overlay
// (SDL_ttf, DejaVu Sans Mono), and the keyboard and mouse. Headless runs use the same window
// through SDL's dummy video driver, so the path is exercised without a display.
class SdlWindow {
public:
    // `driver` empty: SDL's choice (x11, wayland); "dummy" or "offscreen" for no display.
    // Throws Error when SDL cannot start or open the window.
    SdlWindow(const std::string& title, int width, int height, const std::string& driver = "");
    ~SdlWindow();
    SdlWindow(const SdlWindow&) = delete;
    SdlWindow& operator=(const SdlWindow&) = delete;

    WindowInput poll();
    // Shows `image` (over black) with the overlay's lines in the top-left corner.
    void present(const Image& image, const std::vector<std::string>& overlay);
    // The window's pixels as last presented, RGB8 rows top-down: what a screenshot would show.
    std::vector<uint8_t> readPixels() const;
    int width() const;
    int height() const;
    bool hasFont() const;
    std::string driver() const;

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

} // namespace fovea::apps
