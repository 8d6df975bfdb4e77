# The wire API (excaview.v1) and its generated C++ code: one static library, excaview_proto.
# Generated files land in the build tree under gen/, laid out as the .proto files are, so that
# code includes "excaview/v1/excaview.grpc.pb.h". Only server/ (and tools or tests that talk
# to the daemon) link this; the core libraries never include generated headers.

set(EXCAVIEW_PROTO_FILES
  excaview/v1/excaview.proto
  excaview/v1/recording.proto
)

set(excaview_proto_gen_dir "${CMAKE_CURRENT_BINARY_DIR}/gen")
file(MAKE_DIRECTORY "${excaview_proto_gen_dir}")

# Every .proto, as absolute paths: each generation step depends on all of them, because a
# file's generated code depends on the files it imports.
set(excaview_proto_sources "")
foreach(proto IN LISTS EXCAVIEW_PROTO_FILES)
  list(APPEND excaview_proto_sources "${CMAKE_CURRENT_SOURCE_DIR}/${proto}")
endforeach()

set(excaview_proto_generated "")
foreach(proto IN LISTS EXCAVIEW_PROTO_FILES)
  string(REGEX REPLACE "\\.proto$" "" stem "${proto}")
  set(outputs
    "${excaview_proto_gen_dir}/${stem}.pb.h"
    "${excaview_proto_gen_dir}/${stem}.pb.cc"
    "${excaview_proto_gen_dir}/${stem}.grpc.pb.h"
    "${excaview_proto_gen_dir}/${stem}.grpc.pb.cc"
  )
  add_custom_command(
    OUTPUT ${outputs}
    COMMAND protobuf::protoc
      "--proto_path=${CMAKE_CURRENT_SOURCE_DIR}"
      "--cpp_out=${excaview_proto_gen_dir}"
      "--grpc_out=${excaview_proto_gen_dir}"
      "--plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
      "${CMAKE_CURRENT_SOURCE_DIR}/${proto}"
    DEPENDS ${excaview_proto_sources} protobuf::protoc gRPC::grpc_cpp_plugin
    COMMENT "protoc ${proto}"
    VERBATIM
  )
  list(APPEND excaview_proto_generated ${outputs})
endforeach()

add_library(excaview_proto STATIC ${excaview_proto_generated})
# Generated code is not ours to warn about: no excaview_warnings here.
target_include_directories(excaview_proto PUBLIC "${excaview_proto_gen_dir}")
# grpc++ carries the default health service (grpc::EnableDefaultHealthCheckService),
# grpc++_reflection the reflection service
# (grpc::reflection::InitProtoReflectionServerBuilderPlugin). Neither needs a .proto here.
target_link_libraries(excaview_proto PUBLIC
  protobuf::libprotobuf
  gRPC::grpc++
  gRPC::grpc++_reflection
)
