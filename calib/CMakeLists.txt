# calib: camera models behind one interface, calibration file I/O and procedures (DLT, camera
# pose from points, extrinsics from ArUco markers on the ground, hand-eye calibration, fisheye
# intrinsics from checkerboards).
add_library(excaview_calib
  camera_model.cc
  calib_io.cc
  dlt.cc
  ground_pose.cc
  kannala_brandt_model.cc
  ocam_model.cc
  pinhole_model.cc
  rigid.cc
  aruco_detect.cc
  ground_markers.cc
  hand_eye.cc
  intrinsics.cc
  cpu_check.cc
)
target_include_directories(excaview_calib PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(excaview_calib
  PUBLIC Eigen3::Eigen absl::status absl::statusor ${OpenCV_LIBS}
  PRIVATE excaview_warnings absl::strings absl::str_format yaml-cpp)

# The CPU check (cpu_check.cc) must run on any x86-64: the baseline level for it alone (the
# last -march wins). It touches no Eigen type, so its level does not matter to any layout.
if(NOT EXCAVIEW_TARGET_LEVEL STREQUAL "default")
  set_source_files_properties(cpu_check.cc PROPERTIES COMPILE_OPTIONS "-march=x86-64;-mtune=generic"
                              COMPILE_DEFINITIONS "EXCAVIEW_BUILT_FOR_LEVEL=\"${EXCAVIEW_TARGET_LEVEL}\"")
endif()
target_link_options(excaview_calib INTERFACE "LINKER:--undefined=excaview_cpu_check_anchor")
