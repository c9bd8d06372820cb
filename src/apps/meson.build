fovea_exe = executable('fovea',
  'main.cpp',
  dependencies : [core_dep, cli11_dep],
  install : true)
