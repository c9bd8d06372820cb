#include "sdl_window.h"

#include "error.h"

#include <SDL.h>
#include <SDL_ttf.h>
#include <algorithm>
#include <array>

namespace fovea::apps {

namespace {

// Debian's fonts-dejavu-core; without it the overlay goes to the window title instead.
constexpr std::array kFontPaths = {
    "/usr/share/fonts/truetype/dejavu/DejaVuSansMono.ttf",
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
};

} // namespace

struct SdlWindow::Impl {
    SDL_Window* window = nullptr;
    SDL_Renderer* renderer = nullptr;
    SDL_Texture* texture = nullptr;
    TTF_Font* font = nullptr;
    int width = 0, height = 0;
    std::vector<uint8_t> rgb; // reused for every frame
    bool ttf = false;

    ~Impl() {
        if (font) TTF_CloseFont(font);
        if (ttf) TTF_Quit();
        if (texture) SDL_DestroyTexture(texture);
        if (renderer) SDL_DestroyRenderer(renderer);
        if (window) SDL_DestroyWindow(window);
        SDL_QuitSubSystem(SDL_INIT_VIDEO);
    }
};

SdlWindow::SdlWindow(const std::string& title, int width, int height, const std::string& driver)
    : impl_(std::make_unique<Impl>()) {
    if (!driver.empty()) SDL_SetHint(SDL_HINT_VIDEODRIVER, driver.c_str());
    if (SDL_InitSubSystem(SDL_INIT_VIDEO) != 0)
        fail("SDL: cannot start video{}: {} (no display? use --headless)",
             driver.empty() ? "" : " driver " + driver, SDL_GetError());
    Impl& p = *impl_;
    p.width = width;
    p.height = height;
    p.window = SDL_CreateWindow(title.c_str(), SDL_WINDOWPOS_UNDEFINED, SDL_WINDOWPOS_UNDEFINED,
                                width, height, SDL_WINDOW_RESIZABLE);
    if (!p.window) fail("SDL: cannot open a {}x{} window: {}", width, height, SDL_GetError());
    // Software rendering: the frame is made on the CPU anyway, and it works on every driver.
    p.renderer = SDL_CreateRenderer(p.window, -1, SDL_RENDERER_SOFTWARE);
    if (!p.renderer) fail("SDL: cannot create a renderer: {}", SDL_GetError());
    // The image keeps its pixels whatever the window's size; the mouse comes in image pixels.
    SDL_RenderSetLogicalSize(p.renderer, width, height);
    p.texture = SDL_CreateTexture(p.renderer, SDL_PIXELFORMAT_RGB24, SDL_TEXTUREACCESS_STREAMING,
                                  width, height);
    if (!p.texture) fail("SDL: cannot create a {}x{} texture: {}", width, height, SDL_GetError());
    if (TTF_Init() == 0) {
        p.ttf = true;
        const int points = std::clamp(height / 40, 9, 16);
        for (const char* path : kFontPaths)
            if ((p.font = TTF_OpenFont(path, points))) break;
    }
}

SdlWindow::~SdlWindow() = default;

int SdlWindow::width() const {
    return impl_->width;
}
int SdlWindow::height() const {
    return impl_->height;
}
bool SdlWindow::hasFont() const {
    return impl_->font != nullptr;
}
std::string SdlWindow::driver() const {
    const char* name = SDL_GetCurrentVideoDriver();
    return name ? name : "";
}

WindowInput SdlWindow::poll() {
    WindowInput in;
    SDL_Event e;
    while (SDL_PollEvent(&e)) {
        switch (e.type) {
        case SDL_QUIT:
            in.quit = true;
            break;
        case SDL_WINDOWEVENT:
            if (e.window.event == SDL_WINDOWEVENT_EXPOSED ||
                e.window.event == SDL_WINDOWEVENT_SIZE_CHANGED)
                in.exposed = true;
            break;
        case SDL_MOUSEMOTION:
            // Only a pointer over the window moves the fovea (X sends one on mapping, too).
            if (SDL_GetMouseFocus() != impl_->window) break;
            in.mouseMoved = true;
            in.mouseX = e.motion.x + 0.5;
            in.mouseY = e.motion.y + 0.5;
            break;
        case SDL_MOUSEWHEEL:
            in.wheel += e.wheel.direction == SDL_MOUSEWHEEL_FLIPPED ? -e.wheel.y : e.wheel.y;
            break;
        case SDL_KEYDOWN:
            switch (e.key.keysym.sym) {
            case SDLK_ESCAPE:
            case SDLK_q:
                in.quit = true;
                break;
            case SDLK_s:
                in.toggleScheme = true;
                break;
            case SDLK_t:
                in.nextTransferFunction = true;
                break;
            case SDLK_f:
                in.toggleFollowMouse = true;
                break;
            case SDLK_o:
                in.toggleOverlay = true;
                break;
            case SDLK_LEFT:
                in.yawStep -= 5;
                break;
            case SDLK_RIGHT:
                in.yawStep += 5;
                break;
            case SDLK_UP:
                in.pitchStep -= 5;
                break;
            case SDLK_DOWN:
                in.pitchStep += 5;
                break;
            default:
                break;
            }
            break;
        default:
            break;
        }
    }
    return in;
}

void SdlWindow::present(const Image& image, const std::vector<std::string>& overlay) {
    Impl& p = *impl_;
    if (image.width() != p.width || image.height() != p.height) {
        SDL_DestroyTexture(p.texture);
        p.width = image.width();
        p.height = image.height();
        p.texture = SDL_CreateTexture(p.renderer, SDL_PIXELFORMAT_RGB24,
                                      SDL_TEXTUREACCESS_STREAMING, p.width, p.height);
        if (!p.texture) fail("SDL: cannot create a texture: {}", SDL_GetError());
        SDL_RenderSetLogicalSize(p.renderer, p.width, p.height);
    }
    p.rgb = toRgb8(image);
    SDL_UpdateTexture(p.texture, nullptr, p.rgb.data(), p.width * 3);
    SDL_SetRenderDrawColor(p.renderer, 0, 0, 0, 255);
    SDL_RenderClear(p.renderer);
    SDL_RenderCopy(p.renderer, p.texture, nullptr, nullptr);
    if (!overlay.empty() && p.font) {
        int y = 4;
        for (const std::string& line : overlay) {
            SDL_Surface* text =
                TTF_RenderUTF8_Blended(p.font, line.c_str(), SDL_Color{255, 255, 160, 255});
            if (!text) continue;
            SDL_Texture* t = SDL_CreateTextureFromSurface(p.renderer, text);
            const SDL_Rect box{2, y - 1, text->w + 6, text->h + 2};
            SDL_SetRenderDrawBlendMode(p.renderer, SDL_BLENDMODE_BLEND);
            SDL_SetRenderDrawColor(p.renderer, 0, 0, 0, 150);
            SDL_RenderFillRect(p.renderer, &box);
            const SDL_Rect at{5, y, text->w, text->h};
            if (t) SDL_RenderCopy(p.renderer, t, nullptr, &at);
            y += text->h + 2;
            if (t) SDL_DestroyTexture(t);
            SDL_FreeSurface(text);
        }
    } else if (!overlay.empty()) {
        SDL_SetWindowTitle(p.window, overlay.front().c_str());
    }
    SDL_RenderPresent(p.renderer);
}

std::vector<uint8_t> SdlWindow::readPixels() const {
    const Impl& p = *impl_;
    int w = 0, h = 0;
    SDL_GetRendererOutputSize(p.renderer, &w, &h);
    std::vector<uint8_t> out(static_cast<size_t>(w) * h * 3);
    if (SDL_RenderReadPixels(p.renderer, nullptr, SDL_PIXELFORMAT_RGB24, out.data(), w * 3) != 0)
        fail("SDL: cannot read the window's pixels: {}", SDL_GetError());
    return out;
}

} // namespace fovea::apps
