# tools: the command-line programs.
add_library(excaview_cli_args STATIC cli_args.cc)
target_include_directories(excaview_cli_args PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(excaview_cli_args PUBLIC absl::status absl::statusor PRIVATE absl::strings excaview_warnings)

add_executable(excaview-render render_main.cc)
target_link_libraries(excaview-render PRIVATE excaview_sim excaview_cli_args absl::strings excaview_warnings)

add_executable(excaview-sim sim_main.cc)
target_link_libraries(excaview-sim PRIVATE excaview_sim excaview_cli_args absl::strings excaview_warnings)

add_executable(excaview-calib calib_main.cc)
target_link_libraries(excaview-calib PRIVATE excaview_calib excaview_cli_args absl::strings absl::str_format excaview_warnings)
