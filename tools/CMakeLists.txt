# tools: the command-line programs. excaview_cli_args holds what they share: option parsing
# and the progress line for long work.
add_library(excaview_cli_args STATIC cli_args.cc progress.cc)
target_include_directories(excaview_cli_args PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(excaview_cli_args PUBLIC absl::status absl::statusor PRIVATE absl::strings excaview_warnings)

add_executable(excaview-render render_main.cc)
target_link_libraries(excaview-render PRIVATE excaview_sim excaview_cli_args absl::strings excaview_warnings)

# Simulated sensor recordings (excaview-sim record): the simulator's output in the wire format.
add_library(excaview_sim_record STATIC sim_record.cc)
target_include_directories(excaview_sim_record PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(excaview_sim_record
  PUBLIC excaview_sim excaview_server absl::status absl::statusor
  PRIVATE excaview_cli_args absl::strings absl::str_format excaview_warnings)

add_executable(excaview-sim sim_main.cc)
target_link_libraries(excaview-sim PRIVATE excaview_sim excaview_sim_record excaview_cli_args absl::strings
                      excaview_warnings)

add_executable(excaview-calib calib_main.cc)
target_link_libraries(excaview-calib PRIVATE excaview_calib excaview_scene excaview_cli_args absl::strings absl::str_format
                      excaview_warnings)

add_executable(excaview-server server_main.cc)
target_link_libraries(excaview-server PRIVATE excaview_server excaview_sim_record excaview_cli_args absl::strings
                      excaview_warnings)

# excaview-view, the operator's client. Its orbit camera is a library of its own, so that its
# tests need neither gRPC nor a display. The window is OpenCV's highgui (Qt on Debian); xcb
# only asks the X server beforehand whether a window can open, because Qt aborts if not.
add_library(excaview_view_orbit STATIC view_orbit.cc)
target_include_directories(excaview_view_orbit PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(excaview_view_orbit PRIVATE excaview_warnings)

find_package(OpenCV 4 REQUIRED COMPONENTS highgui imgcodecs imgproc)
pkg_check_modules(XCB REQUIRED IMPORTED_TARGET xcb)
add_executable(excaview-view view_main.cc view_window.cc view_health.cc)
# excaview_calib for its CPU check alone (calib/cpu_check.cc): the client uses nothing else of it.
target_link_libraries(excaview-view PRIVATE excaview_proto excaview_cli_args excaview_view_orbit excaview_calib
                      opencv_highgui opencv_imgcodecs opencv_imgproc PkgConfig::XCB
                      absl::strings absl::str_format excaview_warnings)
