#include "png_io.h"

#include "error.h"

#include <array>
#include <cerrno>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <fcntl.h>
#include <png.h>
#include <sys/stat.h>
#include <unistd.h>

namespace fovea {

namespace {

// A few hundred bytes of hostile header must not buy gigabytes of memory.
constexpr uint64_t kMaxPixels = uint64_t{1} << 26;
constexpr png_uint_32 kMaxSide = png_uint_32{1} << 16;

// Everything the setjmp helpers touch. Plain C data only: longjmp skips destructors, and locals
// changed after setjmp are indeterminate once it returns a second time, so the helpers keep their
// state here, behind a pointer.
struct PngState {
    std::FILE* file = nullptr;
    png_structp png = nullptr;
    png_infop info = nullptr;
    char message[256] = {};
};

// libpng must not get control back from its error callback, and a C++ exception must not unwind
// through its C frames: jump to the setjmp of the helper that made the failing call.
void onError(png_structp png, png_const_charp message) {
    auto* state = static_cast<PngState*>(png_get_error_ptr(png));
    std::snprintf(state->message, sizeof state->message, "%s", message);
    png_longjmp(png, 1);
}

// Warnings concern data we ignore anyway (ancillary chunks, gamma), so they stay quiet.
void onWarning(png_structp, png_const_charp) {}

// Each helper holds the setjmp for one stretch of libpng calls and returns false when libpng
// reported an error, its message in the state.

bool readHeader(PngState* s) {
    if (setjmp(png_jmpbuf(s->png))) return false;
    png_init_io(s->png, s->file);
    png_set_sig_bytes(s->png, 8); // readPng checked them
    png_set_user_limits(s->png, kMaxSide, kMaxSide);
    png_read_info(s->png, s->info);
    // Everything to 8-bit RGBA without gamma correction; readPng composites the alpha itself.
    png_set_expand(s->png); // palette to RGB, grey below 8 bits to 8, tRNS to alpha
    png_set_scale_16(s->png);
    png_set_gray_to_rgb(s->png);
    png_set_add_alpha(s->png, 0xff, PNG_FILLER_AFTER);
    png_set_interlace_handling(s->png);
    png_read_update_info(s->png, s->info);
    return true;
}

bool readRow(PngState* s, png_bytep row) {
    if (setjmp(png_jmpbuf(s->png))) return false;
    png_read_row(s->png, row, nullptr);
    return true;
}

bool readImage(PngState* s, png_bytepp rows) {
    if (setjmp(png_jmpbuf(s->png))) return false;
    png_read_image(s->png, rows);
    return true;
}

// Reads the chunks after the image data, so that a file cut short anywhere is refused.
bool readEnd(PngState* s) {
    if (setjmp(png_jmpbuf(s->png))) return false;
    png_read_end(s->png, nullptr);
    return true;
}

bool writeImage(PngState* s, png_uint_32 width, png_uint_32 height, png_bytepp rows) {
    if (setjmp(png_jmpbuf(s->png))) return false;
    png_init_io(s->png, s->file);
    png_set_IHDR(s->png, s->info, width, height, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(s->png, s->info);
    png_write_image(s->png, rows);
    png_write_end(s->png, nullptr);
    return true;
}

// Owns the file and the libpng structures of one read or write, whichever way it ends.
class PngSession {
public:
    PngSession(std::FILE* file, bool writing) : writing_(writing) {
        state.file = file;
        state.png = writing
                        ? png_create_write_struct(PNG_LIBPNG_VER_STRING, &state, onError, onWarning)
                        : png_create_read_struct(PNG_LIBPNG_VER_STRING, &state, onError, onWarning);
        if (state.png) state.info = png_create_info_struct(state.png);
    }
    ~PngSession() {
        if (writing_)
            png_destroy_write_struct(&state.png, &state.info);
        else
            png_destroy_read_struct(&state.png, &state.info, nullptr);
        if (state.file) std::fclose(state.file);
    }
    PngSession(const PngSession&) = delete;
    PngSession& operator=(const PngSession&) = delete;

    bool started() const { return state.png && state.info; }
    // Whether everything buffered reached the file.
    bool closeFile() {
        const bool flushed = std::fflush(state.file) == 0;
        const bool closed = std::fclose(state.file) == 0;
        state.file = nullptr;
        return flushed && closed;
    }

    PngState state; // libpng holds its address
private:
    bool writing_;
};

// Removes a temporary file unless it was renamed into place.
struct TemporaryFile {
    std::string path;
    bool kept = false;
    ~TemporaryFile() {
        if (!kept) std::remove(path.c_str());
    }
};

std::FILE* openRegularFile(const std::string& path) {
    // Non-blocking, so that a FIFO cannot hang us before fstat tells it apart.
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
    if (fd < 0) fail("{}: cannot open: {}", path, std::strerror(errno));
    struct stat st {};
    if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        ::close(fd);
        fail("{}: not a regular file", path);
    }
    std::FILE* file = ::fdopen(fd, "rb");
    if (!file) {
        const int e = errno;
        ::close(fd);
        fail("{}: cannot open: {}", path, std::strerror(e));
    }
    return file;
}

} // namespace

void writePng(const std::string& path, const Image& image, Rgba background) {
    writePngRgb8(path, {image.width(), image.height(), toRgb8(image, background)});
}

void writePngRgb8(const std::string& path, const Rgb8Image& image) {
    if (image.width <= 0 || image.height <= 0)
        fail("{}: cannot write a {}x{} PNG", path, image.width, image.height);
    const size_t stride = static_cast<size_t>(image.width) * 3;
    if (image.rgb.size() != stride * static_cast<size_t>(image.height))
        fail("{}: {} bytes of RGB for a {}x{} image", path, image.rgb.size(), image.width,
             image.height);
    std::vector<png_bytep> rows(static_cast<size_t>(image.height));
    for (size_t y = 0; y < rows.size(); ++y)
        // libpng's row type is not const, but writing without transforms only reads the rows.
        rows[y] = const_cast<png_bytep>(image.rgb.data() + y * stride);

    TemporaryFile temporary{path + ".partial"};
    std::FILE* file = std::fopen(temporary.path.c_str(), "wb");
    if (!file) fail("{}: cannot create {}: {}", path, temporary.path, std::strerror(errno));
    {
        PngSession session(file, true);
        if (!session.started()) fail("{}: cannot start libpng", path);
        errno = 0; // libpng's own message ("Write Error") does not say why
        if (!writeImage(&session.state, static_cast<png_uint_32>(image.width),
                        static_cast<png_uint_32>(image.height), rows.data())) {
            const int e = errno;
            fail("{}: cannot write PNG: {}{}", path, std::string(session.state.message),
                 e ? std::string(": ") + std::strerror(e) : std::string());
        }
        if (!session.closeFile()) fail("{}: write failed: {}", path, std::strerror(errno));
    }
    if (std::rename(temporary.path.c_str(), path.c_str()) != 0)
        fail("{}: cannot rename into place: {}", path, std::strerror(errno));
    temporary.kept = true;
}

Rgb8Image readPng(const std::string& path) {
    PngSession session(openRegularFile(path), false);
    if (!session.started()) fail("{}: cannot start libpng", path);
    PngState* s = &session.state;

    std::array<png_byte, 8> signature{};
    if (std::fread(signature.data(), 1, signature.size(), s->file) != signature.size() ||
        png_sig_cmp(signature.data(), 0, signature.size()) != 0)
        fail("{}: not a PNG file", path);

    const auto refuse = [&] {
        const std::string message(s->message);
        if (std::feof(s->file)) fail("{}: truncated PNG ({})", path, message);
        fail("{}: corrupt PNG: {}", path, message);
    };
    if (!readHeader(s)) refuse();
    const png_uint_32 width = png_get_image_width(s->png, s->info);
    const png_uint_32 height = png_get_image_height(s->png, s->info);
    if (uint64_t{width} * height > kMaxPixels)
        fail("{}: {}x{} pixels is more than the {} this reader accepts", path, width, height,
             kMaxPixels);
    const size_t rowBytes = size_t{width} * 4;
    if (png_get_rowbytes(s->png, s->info) != rowBytes)
        fail("{}: libpng did not convert the pixels to 8-bit RGBA", path);

    Rgb8Image out;
    out.width = static_cast<int>(width);
    out.height = static_cast<int>(height);
    // Straight alpha over black is c·a/255, rounded.
    const auto appendRow = [&](const png_byte* rgba) {
        const size_t start = out.rgb.size();
        out.rgb.resize(start + size_t{width} * 3);
        uint8_t* dst = out.rgb.data() + start;
        for (size_t x = 0; x < width; ++x) {
            const unsigned alpha = rgba[4 * x + 3];
            for (size_t c = 0; c < 3; ++c)
                dst[3 * x + c] = static_cast<uint8_t>((rgba[4 * x + c] * alpha + 127) / 255);
        }
    };
    if (png_get_interlace_type(s->png, s->info) == PNG_INTERLACE_NONE) {
        // Row by row: memory grows with the rows the file really holds, not with its header.
        std::vector<png_byte> row(rowBytes);
        for (png_uint_32 y = 0; y < height; ++y) {
            if (!readRow(s, row.data())) refuse();
            appendRow(row.data());
        }
    } else {
        // Every pass revisits every row, so the whole image is held (at most kMaxPixels).
        std::vector<png_byte> rgba(rowBytes * height);
        std::vector<png_bytep> rows(height);
        for (size_t y = 0; y < rows.size(); ++y) rows[y] = rgba.data() + y * rowBytes;
        if (!readImage(s, rows.data())) refuse();
        out.rgb.reserve(size_t{width} * height * 3);
        for (const png_bytep row : rows) appendRow(row);
    }
    if (!readEnd(s)) refuse();
    return out;
}

} // namespace fovea
