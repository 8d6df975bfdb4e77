# sim: the ground-truth simulator (true 3D dig site, machine, fisheye sensors) and its rig.
add_library(excaview_sim
  site.cc
  simulator.cc
  sim_rig.cc
  fidelity.cc
  planar_texture.cc
  calib_scene.cc
  checkerboard_render.cc
)
target_include_directories(excaview_sim PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(excaview_sim PRIVATE
  EXCAVIEW_DEFAULT_ASSETS_DIR="${PROJECT_SOURCE_DIR}/assets")
target_link_libraries(excaview_sim
  PUBLIC excaview_scene
  PRIVATE excaview_warnings absl::strings)
