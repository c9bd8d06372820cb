#pragma once

#include <fmt/format.h>
#include <stdexcept>
#include <string>

namespace fovea {

// A real failure at the edge (file, socket, user input), carrying a message a user can act on.
// Library code throws it; the apps catch it once, print it on one line and exit nonzero.
class Error : public std::runtime_error {
public:
    explicit Error(const std::string& message) : std::runtime_error(message) {}
};

template <typename... Args>
[[noreturn]] void fail(fmt::format_string<Args...> format, Args&&... args) {
    throw Error(fmt::format(format, std::forward<Args>(args)...));
}

} // namespace fovea
