# The transport library: wire (the messages), the server and the client over ZeroMQ, later
# recording. It uses core, never SDL; the FlatBuffers headers stay inside it (transport_dep does
# not carry them), the ZeroMQ ones do not (client.h and server.h hold sockets).
zmq_dep = dependency('libzmq')
cppzmq_dep = dependency('cppzmq', required : false)
if not cppzmq_dep.found()
  # cppzmq is header-only; some distributions ship zmq.hpp without a pkg-config file.
  if not cxx.has_header('zmq.hpp', dependencies : zmq_dep)
    error('cppzmq (zmq.hpp) not found: install cppzmq-dev')
  endif
  cppzmq_dep = zmq_dep
endif

transport_sources = files(
  'wire.cpp',
  'pacing.cpp',
  'server.cpp',
  'node_ingest.cpp',
  'client.cpp',
  'recording.cpp',
  'replay.cpp',
)

transport_lib = static_library('fovea_transport', transport_sources, schema_headers,
  include_directories : schema_inc,
  dependencies : [core_dep, zmq_dep, cppzmq_dep,
                  flatbuffers_dep.partial_dependency(compile_args : true, includes : true)])
transport_dep = declare_dependency(link_with : transport_lib,
  include_directories : include_directories('.'),
  dependencies : [core_dep, zmq_dep, cppzmq_dep])
