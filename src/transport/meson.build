# The transport library: wire (the messages); next the server, the client and recording over
# ZeroMQ. It uses core, never SDL; the FlatBuffers headers stay inside it (transport_dep does not
# carry them).

transport_sources = files(
  'wire.cpp',
)

transport_lib = static_library('fovea_transport', transport_sources, schema_headers,
  include_directories : schema_inc,
  dependencies : [core_dep,
                  flatbuffers_dep.partial_dependency(compile_args : true, includes : true)])
transport_dep = declare_dependency(link_with : transport_lib,
  include_directories : include_directories('.'),
  dependencies : [core_dep])
