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
)
target_include_directories(excaview_calib PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(excaview_calib
  PUBLIC Eigen3::Eigen absl::status absl::statusor ${OpenCV_LIBS}
  PRIVATE excaview_warnings absl::strings absl::str_format yaml-cpp)
