# The apps are thin: argument parsing and printing over the core library.
fovea_exe = executable('fovea',
  'main.cpp',
  'cli_util.cpp',
  'progress_bar.cpp',
  'cmd_prep.cpp',
  'cmd_info.cpp',
  'cmd_plan.cpp',
  'cmd_export.cpp',
  'cmd_validate.cpp',
  'cmd_phantom.cpp',
  dependencies : [core_dep, cli11_dep],
  install : true)
