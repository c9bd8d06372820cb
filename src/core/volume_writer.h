#pragma once

// Writing volumes for tests, tools and exchange. Files are written under a temporary name and
// renamed when complete, so a failed write never leaves a half file under the real name.

#include "volume.h"

#include <string>

namespace fovea {

// NIfTI-1 single file, gzip when the name ends in .gz. Voxels are written as storedType (values
// outside its range saturate), scl_slope/scl_inter = scale/offset, pixdim = spacing, little
// endian. Each axis must fit NIfTI-1's int16 dims (32767).
void writeNifti(const std::string& path, const Volume& volume);
void writeNifti(const std::string& path, VolumeSource& source);

// A raw little-endian file of storedType next to `jsonPath` (same name, .raw), plus the JSON
// sidecar that openRawJson() reads (scale/offset as slope/intercept).
void writeRawJson(const std::string& jsonPath, const Volume& volume);
// The same, streaming: the source is read slab by slab, so memory stays bounded (~16 MiB of
// voxels) whatever the volume's size; e.g. a 1024^3 u16 phantom to a 2 GiB raw file.
void writeRawJson(const std::string& jsonPath, VolumeSource& source);

// Either of the above, chosen by the name as openVolume() reads it back: .nii / .nii.gz -> NIfTI,
// .json -> raw + JSON. Throws Error for any other name before writing anything.
void writeVolume(const std::string& path, const Volume& volume);
void writeVolume(const std::string& path, VolumeSource& source);
// The name check alone, for callers that have work to do before they write.
void checkVolumeName(const std::string& path);

} // namespace fovea
