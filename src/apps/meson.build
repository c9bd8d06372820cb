# The apps are thin: argument parsing and printing over the core and transport libraries. The
# viewer's session logic and its SDL window form a small library of their own, so the tests run
# them (the window through SDL's dummy driver); SDL stays inside src/apps.
sdl2_dep = dependency('sdl2')
sdl2_ttf_dep = dependency('SDL2_ttf')

viewer_lib = static_library('fovea_viewer',
  'cli_util.cpp',
  'view_script.cpp',
  'view_session.cpp',
  'sdl_window.cpp',
  dependencies : [core_dep, transport_dep, json_dep, fmt_dep, sdl2_dep, sdl2_ttf_dep])
viewer_dep = declare_dependency(link_with : viewer_lib,
  include_directories : include_directories('.'),
  dependencies : [core_dep, transport_dep, json_dep, sdl2_dep, sdl2_ttf_dep])

fovea_exe = executable('fovea',
  'main.cpp',
  'progress_bar.cpp',
  'cmd_prep.cpp',
  'cmd_info.cpp',
  'cmd_plan.cpp',
  'cmd_export.cpp',
  'cmd_validate.cpp',
  'cmd_phantom.cpp',
  'cmd_render.cpp',
  'cmd_bench.cpp',
  'cmd_bench_thesis.cpp',
  'thesis_bench.cpp',
  'cmd_serve.cpp',
  'cmd_view.cpp',
  'cmd_record.cpp',
  'cmd_replay.cpp',
  dependencies : [viewer_dep, cli11_dep],
  install : true)
