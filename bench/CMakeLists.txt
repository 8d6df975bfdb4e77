# bench/: how fast excaview is. Not part of the test suite (CI runs only a smoke run of the
# harness): run them by hand.
#  - excaview-microbench (Google Benchmark): each stage on one simulated frame, e.g.
#      build/bench/excaview-microbench --benchmark_counters_tabular=true
#  - excaview-bench: a daemon under load from N moving viewers over gRPC (docs/PERFORMANCE.md).
add_executable(excaview-microbench core_bench.cc)
target_link_libraries(excaview-microbench PRIVATE excaview_sim benchmark::benchmark excaview_warnings)
target_compile_definitions(excaview-microbench PRIVATE EXCAVIEW_ASSETS_DIR="${PROJECT_SOURCE_DIR}/assets")

add_executable(excaview-bench harness_main.cc)
# excaview_calib for its CPU check alone (calib/cpu_check.cc).
target_link_libraries(excaview-bench PRIVATE excaview_proto excaview_cli_args excaview_calib absl::strings
                      absl::str_format excaview_warnings)

# The harness's smoke run (a few seconds at 320 x 180): CI checks that it works, not how fast.
if(EXCAVIEW_BUILD_TESTS)
  add_test(NAME BenchCli.SmokeRunWritesItsJson
           COMMAND bash ${PROJECT_SOURCE_DIR}/tests/cli/bench_cli_test.sh $<TARGET_FILE:excaview-bench>
                   $<TARGET_FILE:excaview-server> $<TARGET_FILE:excaview-sim> ${PROJECT_SOURCE_DIR}/assets)
  set_tests_properties(BenchCli.SmokeRunWritesItsJson PROPERTIES LABELS cli TIMEOUT 180)
endif()

# The RGB-D depth frame -> mesh -> Embree update, refit against rebuild (docs/RGBD.md):
#   build/bench/excaview-depth-mesh-bench --benchmark_counters_tabular=true
add_executable(excaview-depth-mesh-bench depth_mesh_bench.cc)
target_link_libraries(excaview-depth-mesh-bench PRIVATE excaview_sim benchmark::benchmark excaview_warnings)
target_compile_definitions(excaview-depth-mesh-bench PRIVATE EXCAVIEW_ASSETS_DIR="${PROJECT_SOURCE_DIR}/assets")
