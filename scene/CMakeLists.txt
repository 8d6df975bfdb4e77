# scene: machine model, dome, Embree scenes, occlusion pass and the renderer.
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
  renderer.cc
)
target_include_directories(excaview_scene PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(excaview_scene
  PUBLIC excaview_calib embree TBB::tbb ${OpenCV_LIBS} absl::status absl::statusor
  PRIVATE excaview_warnings assimp::assimp tinyxml2::tinyxml2 yaml-cpp PkgConfig::TURBOJPEG
          absl::strings)
