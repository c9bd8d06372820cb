# The wire schemas. Their generated headers are included by src/transport/wire.cpp alone (DESIGN:
# wire is the only user of generated headers), so nothing else sees FlatBuffers.

# Generated code static_asserts the exact FlatBuffers version it came from: refuse a flatc that
# does not match the headers here, with a message, rather than a wall of template errors.
flatc = find_program('flatc', version : flatbuffers_dep.version())

schema_headers = custom_target('fovea_schemas',
  input : files('fovea.fbs', 'node_envelope.fbs'),
  output : ['fovea_generated.h', 'node_envelope_generated.h'],
  command : [flatc, '--cpp', '--scoped-enums', '-o', '@OUTDIR@', '@INPUT@'])

# System include: generated code is not ours to keep warning-free under -Wshadow -Wpedantic.
schema_inc = include_directories('.', is_system : true)
