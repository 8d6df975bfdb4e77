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

# The x86-64 level every file is built for. `auto` (the default) takes x86-64-v3 (AVX2, FMA,
# BMI2: Intel since 2013, AMD since 2015) when the compiler offers it and the machine that
# builds runs it, and the compiler's own default otherwise; the renderer's SSE4.1 paths are
# there either way (scene/CMakeLists.txt). A binary for a level refuses to start on a CPU
# without it (calib/cpu_check.cc). One level for the whole build: Eigen aligns its fixed-size
# types by the instruction set, so files built for two levels would disagree on the layout of
# the structs they pass each other. (Floating-point results then differ between the levels in
# the last bits, as GCC contracts a * b + c into FMA: the tests hold either to the same bounds.)
# A -march in CMAKE_CXX_FLAGS wins over all of this.
option(EXCAVIEW_PORTABLE "Plain C++ instead of the SSSE3/SSE4.1 paths (to test the fallbacks)" OFF)
set(EXCAVIEW_ARCH "auto" CACHE STRING "x86-64 level of the build: auto, x86-64-v3, x86-64-v2 or default")
set_property(CACHE EXCAVIEW_ARCH PROPERTY STRINGS auto x86-64-v3 x86-64-v2 default)
if(NOT EXCAVIEW_ARCH MATCHES "^(auto|x86-64-v3|x86-64-v2|default)$")
  message(FATAL_ERROR "EXCAVIEW_ARCH must be auto, x86-64-v3, x86-64-v2 or default, not '${EXCAVIEW_ARCH}'")
endif()
set(excaview_arch "${EXCAVIEW_ARCH}")
if(CMAKE_CXX_FLAGS MATCHES "-march=" OR EXCAVIEW_PORTABLE OR NOT CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  set(excaview_arch default)
elseif(excaview_arch STREQUAL "auto")
  set(excaview_arch default)
  if(NOT CMAKE_CROSSCOMPILING)
    include(CheckCXXSourceRuns)
    include(CMakePushCheckState)
    cmake_push_check_state(RESET)
    set(CMAKE_REQUIRED_FLAGS -march=x86-64-v3)
    check_cxx_source_runs("int main() { __builtin_cpu_init(); return __builtin_cpu_supports(\"x86-64-v3\") ? 0 : 1; }"
                          EXCAVIEW_BUILD_HOST_HAS_X86_64_V3)
    cmake_pop_check_state()
    if(EXCAVIEW_BUILD_HOST_HAS_X86_64_V3)
      set(excaview_arch x86-64-v3)
    endif()
  endif()
endif()
if(NOT excaview_arch STREQUAL "default")
  string(APPEND CMAKE_CXX_FLAGS " -march=${excaview_arch}")
endif()
# Cached as well, so that scripts (scripts/test) can read the level a build folder has.
set(EXCAVIEW_TARGET_LEVEL "${excaview_arch}" CACHE INTERNAL "x86-64 level this build folder compiles for")
message(STATUS "excaview: building for ${excaview_arch} (EXCAVIEW_ARCH=${EXCAVIEW_ARCH})")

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
