# Fuzz targets always build. With -Dfuzzing=true (clang) they link libFuzzer; otherwise a small
# main replays every file of the target's corpus, so `meson test` runs them on each change.
fuzz_targets = [
  'decode_untrusted_nifti',
  'decode_untrusted_nrrd',
  'decode_untrusted_metaimage',
  'decode_untrusted_raw_json',
  'decode_untrusted_codec',
  'decode_untrusted_store',
]
foreach name : fuzz_targets
  if get_option('fuzzing')
    exe = executable(name, name + '.cpp', dependencies : core_dep,
      cpp_args : ['-fsanitize=fuzzer'], link_args : ['-fsanitize=fuzzer'])
  else
    exe = executable(name, name + '.cpp', 'corpus_replay_main.cpp', dependencies : core_dep)
  endif
  test('fuzz_' + name, exe, args : [meson.current_source_dir() / 'corpus' / name],
    suite : 'fuzz', timeout : 300)
endforeach
