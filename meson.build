project('fovea', 'cpp',
  version : '0.1.0',
  license : 'MIT',
  meson_version : '>=1.0.1',
  default_options : [
    'cpp_std=c++20',
    'warning_level=3',
    'werror=true',
    'buildtype=release',
    'b_ndebug=if-release',
  ])

cxx = meson.get_compiler('cpp')
add_project_arguments(cxx.get_supported_arguments(['-Wshadow', '-Wnon-virtual-dtor', '-Wvla']),
  language : 'cpp')

# With libFuzzer every library is instrumented for coverage, not just the fuzz targets.
if get_option('fuzzing')
  add_project_arguments('-fsanitize=fuzzer-no-link', language : 'cpp')
endif

# Debian packages first; the wraps in subprojects/ are fallbacks for machines without them.
zlib_dep = dependency('zlib', fallback : ['zlib', 'zlib_dep'])
zstd_dep = dependency('libzstd', fallback : ['zstd', 'libzstd_dep'])
xxhash_dep = dependency('libxxhash', fallback : ['xxhash', 'xxhash_dep'])
fmt_dep = dependency('fmt', fallback : ['fmt', 'fmt_dep'])
json_dep = dependency('nlohmann_json', fallback : ['nlohmann_json', 'nlohmann_json_dep'])
cli11_dep = dependency('CLI11', fallback : ['cli11', 'CLI11_dep'])
png_dep = dependency('libpng', fallback : ['libpng', 'libpng_dep'])
threads_dep = dependency('threads')
# Header-only use: flatc's generated code and the builder/verifier templates.
flatbuffers_dep = dependency('flatbuffers', include_type : 'system')

subdir('src/core')
subdir('schemas')
subdir('src/transport')
subdir('src/apps')
subdir('tests')

summary({
  'buildtype' : get_option('buildtype'),
  'fuzzing engine' : get_option('fuzzing') ? 'libFuzzer' : 'corpus replay',
  'benchmarks' : benchmark_dep.found(),
  'zfp (bench_lossy)' : zfp_dep.found(),
}, section : 'Configuration')
summary({
  'zlib' : zlib_dep.version(),
  'zstd' : zstd_dep.version(),
  'xxhash' : xxhash_dep.version(),
  'fmt' : fmt_dep.version(),
  'nlohmann_json' : json_dep.version(),
  'CLI11' : cli11_dep.version(),
  'libpng' : png_dep.version(),
  'flatbuffers' : flatbuffers_dep.version(),
  'gtest' : gtest_dep.version(),
}, section : 'Dependencies')
