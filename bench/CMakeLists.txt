# Micro-benchmarks (Google Benchmark). Not part of the test suite: run them by hand, e.g.
#   build/bench/excaview_bench --benchmark_counters_tabular=true
add_executable(excaview_bench core_bench.cc)
target_link_libraries(excaview_bench PRIVATE excaview_sim benchmark::benchmark excaview_warnings)
target_compile_definitions(excaview_bench PRIVATE EXCAVIEW_ASSETS_DIR="${PROJECT_SOURCE_DIR}/assets")
