# The core library: data, math and rendering. It includes nothing of transport or SDL.
core_sources = files(
  'voxel_type.cpp',
  'volume.cpp',
  # readers and writers
  'reader_util.cpp',
  'nifti_reader.cpp',
  'nrrd_reader.cpp',
  'metaimage_reader.cpp',
  'raw_reader.cpp',
  'readers.cpp',
  'phantoms.cpp',
  'volume_writer.cpp',
  # wavelet store
  'layout.cpp',
  'haar.cpp',
  'codec.cpp',
  'codec_rle.cpp',
  'codec_context.cpp',
  'store_format.cpp',
  'store_writer.cpp',
  'store.cpp',
  'prep.cpp',
  'reconstruct.cpp',
  # foveation
  'foveation.cpp',
  'schedule.cpp',
  'foveal_priority.cpp',
  'store_summary.cpp',
  # rendering
  'image.cpp',
  'view.cpp',
  'transfer_function.cpp',
  'metrics.cpp',
  'png_io.cpp',
  'raycast.cpp',
  'layered_volume.cpp',
  'node_cache.cpp',
  'shear_warp.cpp',
  'ray_lattice.cpp',
  'progressive.cpp',
  'parallel.cpp',
  'foveated_render.cpp',
  'view_culling.cpp',
)

core_deps = [zlib_dep, zstd_dep, xxhash_dep, fmt_dep, json_dep, png_dep, threads_dep]
core_lib = static_library('fovea_core', core_sources,
  dependencies : core_deps)
core_dep = declare_dependency(link_with : core_lib,
  include_directories : include_directories('.'),
  dependencies : core_deps)
