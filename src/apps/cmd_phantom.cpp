#include "commands.h"
#include "phantoms.h"
#include "volume_writer.h"

#include <fmt/core.h>

namespace fovea::apps {

namespace {

int runPhantom(const std::string& spec, const std::string& out) {
    auto source = makePhantom(parsePhantomSpec(spec));
    writeVolume(out, *source);
    const Dims& d = source->info().dims;
    fmt::print("{}: {} {}x{}x{} {}\n", out, spec, d[0], d[1], d[2],
               voxelTypeName(source->info().storedType));
    return 0;
}

} // namespace

Command addPhantomCommand(CLI::App& fovea) {
    auto spec = std::make_shared<std::string>();
    auto out = std::make_shared<std::string>();
    CLI::App* app = fovea.add_subcommand("phantom", "Write a generated phantom volume to a file");
    app->add_option("spec", *spec, "kind:XxYxZ[:type], e.g. shepp-logan:256x256x256:u16")
        ->required();
    app->add_option("output", *out, "Output: .nii, .nii.gz, or .json (raw + JSON, streamed)")
        ->required();
    return {app, [spec, out] { return runPhantom(*spec, *out); }};
}

} // namespace fovea::apps
