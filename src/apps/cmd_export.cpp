#include "commands.h"
#include "reconstruct.h"
#include "store.h"
#include "volume_writer.h"

#include <fmt/core.h>

namespace fovea::apps {

namespace {

int runExport(const std::string& storePath, const std::string& out, int layer) {
    checkVolumeName(out); // before the reconstruction, which can be large
    const Store store = Store::open(storePath);
    const int chosen = layer < 0 ? store.layout().maxLayer() : layer;
    const Volume volume = reconstructLayer(store, chosen);
    writeVolume(out, volume);
    fmt::print("{}: layer {} of {}, {}x{}x{} {}\n", out, chosen, storePath, volume.info.dims[0],
               volume.info.dims[1], volume.info.dims[2], voxelTypeName(volume.info.storedType));
    return 0;
}

} // namespace

Command addExportCommand(CLI::App& fovea) {
    auto store = std::make_shared<std::string>();
    auto out = std::make_shared<std::string>();
    auto layer = std::make_shared<int>(-1);
    CLI::App* app =
        fovea.add_subcommand("export", "Reconstruct a store (or one layer) to NIfTI or raw + JSON");
    app->add_option("store", *store, "Store file")->required();
    app->add_option("output", *out, "Output: .nii, .nii.gz or .json (raw + JSON)")->required();
    app->add_option("--layer", *layer, "Layer to export (default: full resolution)");
    return {app, [store, out, layer] { return runExport(*store, *out, *layer); }};
}

} // namespace fovea::apps
