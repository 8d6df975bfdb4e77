# scene: machine model, dome, Embree scenes, occlusion pass, RGB-D depth mesh and the renderer.
add_library(excaview_scene
  mesh.cc
  urdf.cc
  machine_model.cc
  dome.cc
  embree_device.cc
  machine_scene.cc
  dome_camera_map.cc
  occlusion_pass.cc
  rig.cc
  image_io.cc
  virtual_camera.cc
  dome_raster.cc
  dome_texture.cc
  renderer.cc
  rgbd_sensor.cc
  depth_mesh.cc
  rgbd_updater.cc
  depth_layers.cc
  mesh_export.cc
)
target_include_directories(excaview_scene PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(excaview_scene
  PUBLIC excaview_calib embree TBB::tbb ${OpenCV_LIBS} absl::status absl::statusor
  PRIVATE excaview_warnings assimp::assimp tinyxml2::tinyxml2 yaml-cpp PkgConfig::TURBOJPEG
          absl::strings)

# The renderer's texture sampling and the raster's depth test use SSSE3/SSE4.1 (x86-64-v2,
# every x86-64 server CPU since about 2009) when the compiler targets them; elsewhere they fall
# back to plain C++. EXCAVIEW_PORTABLE builds the fallbacks on x86-64 too, so that the tests
# can hold them to what the vector code draws.
# The two files get the v2 instruction sets added, not -march=x86-64-v2: a -march here would
# override one given for the whole build (-march=native in CMAKE_CXX_FLAGS, say), and with
# AVX in the other files and not in these, Eigen's fixed-size types would differ in
# alignment between them: the program then hands structs across files in two layouts.
# (EXCAVIEW_PORTABLE is declared in the top-level CMakeLists.txt, which then builds for the
# compiler's default level.)
include(CheckCXXCompilerFlag)
set(EXCAVIEW_X86_64_V2_FLAGS -mssse3 -msse4.1 -msse4.2 -mpopcnt)
check_cxx_compiler_flag("${EXCAVIEW_X86_64_V2_FLAGS}" EXCAVIEW_HAS_X86_64_V2)
if(EXCAVIEW_HAS_X86_64_V2 AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64" AND NOT EXCAVIEW_PORTABLE)
  set_source_files_properties(renderer.cc dome_raster.cc PROPERTIES COMPILE_OPTIONS "${EXCAVIEW_X86_64_V2_FLAGS}")
endif()
