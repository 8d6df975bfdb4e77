cmake_minimum_required(VERSION 3.22)
project(excaview VERSION 0.1.0 LANGUAGES CXX)

# One library per folder; arrows point one way: tools/sim -> scene -> calib; proto/ (the wire
# API) is used only at the edge.
option(EXCAVIEW_BUILD_TESTS "Build the test suite" ON)
option(EXCAVIEW_BUILD_BENCH "Build the micro-benchmarks" ON)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

# Warnings live on an interface target so that third-party headers stay quiet.
add_library(excaview_warnings INTERFACE)
target_compile_options(excaview_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow
                       -Wnon-virtual-dtor -Wno-missing-field-initializers)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d aruco)
find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(assimp REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(tinyxml2 REQUIRED)
find_package(absl REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(TURBOJPEG REQUIRED IMPORTED_TARGET libturbojpeg)
# gRPC and protobuf. Debian 12 ships a CMake package for gRPC (gRPC::grpc++, the
# grpc_cpp_plugin executable) but none for protobuf, which CMake's FindProtobuf module finds
# instead (protobuf::libprotobuf, protobuf::protoc). The health and reflection services come
# with gRPC (libgrpc++, libgrpc++_reflection); Debian ships no .proto files for them.
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)

add_subdirectory(proto)
add_subdirectory(calib)
add_subdirectory(scene)
add_subdirectory(sim)
add_subdirectory(server)
add_subdirectory(tools)

if(EXCAVIEW_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(EXCAVIEW_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
