# Fuzz targets always build. With -Dfuzzing=true (clang) they link libFuzzer; otherwise a small
# main replays every file of the target's corpus, so `meson test` runs them on each change.
# Each target with the library it exercises.
fuzz_targets = {
  'decode_untrusted_nifti' : core_dep,
  'decode_untrusted_nrrd' : core_dep,
  'decode_untrusted_metaimage' : core_dep,
  'decode_untrusted_raw_json' : core_dep,
  'decode_untrusted_codec' : core_dep,
  'decode_untrusted_store' : core_dep,
  'decode_untrusted_message' : transport_dep,
}
foreach name, dep : fuzz_targets
  if get_option('fuzzing')
    exe = executable(name, name + '.cpp', dependencies : dep,
      cpp_args : ['-fsanitize=fuzzer'], link_args : ['-fsanitize=fuzzer'])
  else
    exe = executable(name, name + '.cpp', 'corpus_replay_main.cpp', dependencies : dep)
  endif
  test('fuzz_' + name, exe, args : [meson.current_source_dir() / 'corpus' / name],
    suite : 'fuzz', timeout : 300)
endforeach
