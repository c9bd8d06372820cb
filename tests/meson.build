gtest_dep = dependency('gtest', main : true, fallback : ['gtest', 'gtest_main_dep'])
benchmark_dep = dependency('benchmark', required : false, fallback : ['google-benchmark', 'google_benchmark_dep'])

test_env = environment()
test_env.set('FOVEA_MRI_DIR', get_option('mri_dir'))
test_env.set('FOVEA_SOURCE_DIR', meson.project_source_root())
test_env.set('FOVEA_BIN', fovea_exe.full_path())

# One GoogleTest suite per module; each states behaviour that can fail.
test_suites = {
  'volume' : 'test_volume.cpp',
  'readers' : 'test_readers.cpp',
  'phantoms' : 'test_phantoms.cpp',
  'layout' : 'test_layout.cpp',
  'haar' : 'test_haar.cpp',
  'codec' : 'test_codec.cpp',
  'store' : 'test_store.cpp',
  'foveation' : 'test_foveation.cpp',
  'schedule' : 'test_schedule.cpp',
  'foveal_priority' : 'test_foveal_priority.cpp',
  'image' : 'test_image.cpp',
  'metrics' : 'test_metrics.cpp',
  'transfer_function' : 'test_transfer_function.cpp',
  'raycast' : 'test_raycast.cpp',
  'render' : 'test_render.cpp',
  'coarse_rays' : 'test_coarse_rays.cpp',
  'shading' : 'test_shading.cpp',
  'node_cache' : 'test_node_cache.cpp',
  'bricks' : 'test_bricks.cpp',
  'view_culling' : 'test_view_culling.cpp',
  'warp' : 'test_warp.cpp',
  'cli' : 'test_cli.cpp',
}
foreach name, source : test_suites
  exe = executable('test_' + name, source, 'test_util.cpp',
    dependencies : [core_dep, gtest_dep, json_dep])
  test(name, exe, env : test_env, timeout : 600, protocol : 'gtest', depends : fovea_exe)
endforeach

# The wire layer: its suite links transport, which core's suites above must not need.
test_wire = executable('test_wire', 'test_wire.cpp', 'test_util.cpp',
  dependencies : [transport_dep, gtest_dep, json_dep])
test('wire', test_wire, env : test_env, timeout : 600, protocol : 'gtest')

# Server and client over real sockets (tcp on 127.0.0.1 with wildcard ports, ipc in temp dirs).
test_transport = executable('test_transport', 'test_transport.cpp', 'test_util.cpp',
  dependencies : [transport_dep, gtest_dep])
test('transport', test_transport, env : test_env, timeout : 600, protocol : 'gtest',
  suite : 'transport')

# The viewer's session and SDL window (SDL's dummy video driver: no display needed).
test_viewer = executable('test_viewer', 'test_viewer.cpp', 'test_util.cpp',
  dependencies : [viewer_dep, gtest_dep])
test('viewer', test_viewer, env : test_env, timeout : 600, protocol : 'gtest', suite : 'transport')

subdir('fuzz')

if benchmark_dep.found()
  bench_store = executable('bench_store', 'bench_store.cpp', 'test_util.cpp',
    dependencies : [core_dep, benchmark_dep, gtest_dep])
  benchmark('store', bench_store, env : test_env, timeout : 1800)
  bench_codec = executable('bench_codec', 'bench_codec.cpp', 'test_util.cpp',
    dependencies : [core_dep, benchmark_dep])
  benchmark('codec', bench_codec, env : test_env, timeout : 600)
  bench_progressive = executable('bench_progressive', 'bench_progressive.cpp', 'test_util.cpp',
    dependencies : [core_dep, benchmark_dep])
  benchmark('progressive', bench_progressive, env : test_env, timeout : 600)
  # The 2D warp beside its plain reference (warp_reference.h), alternately in one run.
  bench_warp = executable('bench_warp', 'bench_warp.cpp', 'test_util.cpp',
    dependencies : [core_dep, benchmark_dep])
  benchmark('warp', bench_warp, env : test_env, timeout : 600)
  # The server and clients over loopback tcp, beside plain ZeroMQ PUB/SUB of the same messages.
  bench_transport = executable('bench_transport', 'bench_transport.cpp', 'test_util.cpp',
    dependencies : [transport_dep, benchmark_dep])
  benchmark('transport', bench_transport, env : test_env, timeout : 900)
endif

# Culling by transfer function (over loopback) and sub-pixel deferral on ch2: bytes saved and the final image's
# PSNR per preset (a table and bench_culling.csv; no timing, so no Google Benchmark).
bench_culling = executable('bench_culling', 'bench_culling.cpp', 'test_util.cpp',
  dependencies : [transport_dep])
benchmark('culling', bench_culling, env : test_env, timeout : 1800)

# Our renderers beside VolPack (Debian libvolpack1-dev; a C library, static only): linked by this
# benchmark alone, never by the product.
volpack_dep = cxx.find_library('volpack', required : false, has_headers : ['volpack.h'])
if benchmark_dep.found() and volpack_dep.found()
  bench_render = executable('bench_render', 'bench_render.cpp', 'test_util.cpp',
    dependencies : [core_dep, benchmark_dep, volpack_dep])
  benchmark('render', bench_render, env : test_env, timeout : 1800)
endif

# Our lossy store beside zfp (Debian libzfp-dev): linked by this benchmark alone, never by the
# product. Debian ships no zfp.pc, and its CMake package needs OpenMP for C, which meson's CMake
# probe of a C++ project cannot satisfy: the library and header are found directly.
zfp_dep = dependency('zfp', required : false, method : 'pkg-config')
if not zfp_dep.found()
  zfp_dep = cxx.find_library('zfp', required : false, has_headers : ['zfp.h'])
endif
if zfp_dep.found()
  bench_lossy = executable('bench_lossy', 'bench_lossy.cpp', 'test_util.cpp',
    dependencies : [core_dep, zfp_dep])
  benchmark('lossy', bench_lossy, env : test_env, timeout : 1800)
endif
