# server: the daemon's parts behind the gRPC edge. The only library that sees protobuf types.
add_library(excaview_server
  config.cc
  daemon.cc
  log.cc
  pipeline.cc
  recording.cc
  render_gate.cc
  replayer.cc
  rig_proto.cc
  sensor_ingest.cc
  stats.cc
  view_request.cc
)
target_include_directories(excaview_server PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(excaview_server
  PUBLIC excaview_scene excaview_proto absl::status absl::statusor
  PRIVATE excaview_warnings absl::strings TBB::tbb yaml-cpp ${OpenCV_LIBS})
