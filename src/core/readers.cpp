#include "readers.h"

#include "error.h"
#include "reader_util.h"

namespace fovea {

std::unique_ptr<VolumeSource> openVolume(const std::string& path) {
    const std::string name = toLower(path);
    if (endsWith(name, ".nii") || endsWith(name, ".nii.gz")) return openNifti(path);
    if (endsWith(name, ".nrrd") || endsWith(name, ".nhdr")) return openNrrd(path);
    if (endsWith(name, ".mha") || endsWith(name, ".mhd")) return openMetaImage(path);
    if (endsWith(name, ".json")) return openRawJson(path);
    fail("{}: unknown volume format; expected .nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd or .json "
         "(raw + JSON sidecar)",
         path);
}

} // namespace fovea
