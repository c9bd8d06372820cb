#pragma once

// Opening volume files. Every reader validates what the header claims before allocating, checks
// that the file holds the voxel data it promises (a "truncated" Error at open time), and serves
// uncompressed data from disk box by box; gzip/zlib data is inflated once into memory in the
// file's type. f32 data is quantized to u16 (see reader_util.h for the mapping and NaN policy).

#include "volume.h"

#include <memory>
#include <string>
#include <string_view>

namespace fovea {

// Dispatches by name: .nii, .nii.gz (NIfTI-1), .nrrd, .nhdr (NRRD), .mha, .mhd (MetaImage),
// .json (raw + JSON sidecar). Throws Error for other names and for anything the readers refuse.
std::unique_ptr<VolumeSource> openVolume(const std::string& path);

// NIfTI-1 single file (.nii, or gzip: detected by content, not name); either byte order;
// datatypes u8, i16, u16, i32, f32; scl_slope/scl_inter go to VolumeInfo::scale/offset.
std::unique_ptr<VolumeSource> openNifti(const std::string& path);
// NRRD with attached or detached ("data file") data, raw or gzip encoding.
std::unique_ptr<VolumeSource> openNrrd(const std::string& path);
// MetaImage .mha (ElementDataFile = LOCAL) or .mhd with a separate data file; zlib supported.
std::unique_ptr<VolumeSource> openMetaImage(const std::string& path);
// A raw file described by a JSON sidecar:
//   {"dims":[x,y,z], "type":"u16", "spacing":[sx,sy,sz], "endian":"little"|"big",
//    "data":"file.raw", "offset":bytes, "slope":s, "intercept":i}
// dims and type are required; spacing defaults to 1, endian to little, data to the JSON's name
// with .raw, offset to 0, slope/intercept to 1/0 (physical = stored * slope + intercept).
// Unknown keys are ignored.
std::unique_ptr<VolumeSource> openRawJson(const std::string& jsonPath);

// The same parsers on bytes in memory, for fuzz targets and tests: no file is touched, so
// detached data (NRRD "data file", MetaImage ElementDataFile other than LOCAL) is refused.
// `name` prefixes error messages and the description.
std::unique_ptr<VolumeSource> parseNiftiBytes(std::string_view bytes, const std::string& name);
std::unique_ptr<VolumeSource> parseNrrdBytes(std::string_view bytes, const std::string& name);
std::unique_ptr<VolumeSource> parseMetaImageBytes(std::string_view bytes, const std::string& name);
// `raw` is the data file's content; the sidecar's "data" key is ignored, "offset" applies to raw.
std::unique_ptr<VolumeSource> parseRawJsonBytes(std::string_view json, std::string_view raw,
                                                const std::string& name);

} // namespace fovea
