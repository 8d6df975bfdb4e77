include(GoogleTest)

# Where the tests find their data: tests/data and assets/ in this checkout.
set(EXCAVIEW_TEST_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/data")
set(EXCAVIEW_ASSETS_DIR "${PROJECT_SOURCE_DIR}/assets")

function(excaview_test_suite name)
  cmake_parse_arguments(ARG "" "" "LIBS" ${ARGN})
  file(GLOB sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/${name}/*.cc")
  if(NOT sources)
    return()
  endif()
  add_executable(${name}_tests ${sources})
  target_link_libraries(${name}_tests PRIVATE ${ARG_LIBS} excaview_warnings GTest::gtest_main GTest::gmock)
  target_compile_definitions(${name}_tests PRIVATE
    EXCAVIEW_TEST_DATA_DIR="${EXCAVIEW_TEST_DATA_DIR}"
    EXCAVIEW_ASSETS_DIR="${EXCAVIEW_ASSETS_DIR}")
  target_include_directories(${name}_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  gtest_discover_tests(${name}_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${name})
endfunction()

excaview_test_suite(calib LIBS excaview_calib ${OpenCV_LIBS})
excaview_test_suite(machine LIBS excaview_scene)
excaview_test_suite(scene LIBS excaview_scene assimp::assimp)
excaview_test_suite(sim LIBS excaview_sim)
# The simulator tests that run the calibration program end to end find it where the build puts
# it (they skip when it is not built, as in a build of the test suites alone).
target_compile_definitions(sim_tests PRIVATE EXCAVIEW_CALIB_PROGRAM="$<TARGET_FILE:excaview-calib>")
excaview_test_suite(server LIBS excaview_server excaview_sim)
excaview_test_suite(tools LIBS excaview_view_orbit excaview_calib)  # calib: its CPU check

add_test(NAME RenderCli.BadInputIsAClearError
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/render_cli_test.sh
                 $<TARGET_FILE:excaview-render> $<TARGET_FILE:excaview-sim> ${EXCAVIEW_ASSETS_DIR})
set_tests_properties(RenderCli.BadInputIsAClearError PROPERTIES LABELS cli TIMEOUT 300)

add_test(NAME CalibCli.SubcommandsAndBadInput
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/calib_cli_test.sh $<TARGET_FILE:excaview-calib>)
set_tests_properties(CalibCli.SubcommandsAndBadInput PROPERTIES LABELS cli TIMEOUT 180)

add_test(NAME SimCli.RecordBadInputAndSmallRecording
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/sim_record_cli_test.sh
                 $<TARGET_FILE:excaview-sim> ${EXCAVIEW_ASSETS_DIR})
set_tests_properties(SimCli.RecordBadInputAndSmallRecording PROPERTIES LABELS cli TIMEOUT 120)

add_test(NAME SimCli.ReplayFeedsADaemonOverTheNetwork
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/sim_replay_cli_test.sh
                 $<TARGET_FILE:excaview-sim> $<TARGET_FILE:excaview-server> $<TARGET_FILE:excaview-view> ${EXCAVIEW_ASSETS_DIR})
set_tests_properties(SimCli.ReplayFeedsADaemonOverTheNetwork PROPERTIES LABELS cli TIMEOUT 300)

add_test(NAME ServerCli.BadInputAndALiveDaemon
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/server_cli_test.sh
                 $<TARGET_FILE:excaview-server> $<TARGET_FILE:excaview-view> $<TARGET_FILE:excaview-sim> ${EXCAVIEW_ASSETS_DIR}
                 ${EXCAVIEW_TARGET_LEVEL})
set_tests_properties(ServerCli.BadInputAndALiveDaemon PROPERTIES LABELS cli TIMEOUT 300)

# The interactive window under Xvfb against a real daemon; skipped (77) when no X server can
# start here.
add_test(NAME ViewCli.WindowUnderXvfbAndHealth
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/view_window_test.sh
                 $<TARGET_FILE:excaview-server> $<TARGET_FILE:excaview-view> $<TARGET_FILE:excaview-sim> ${EXCAVIEW_ASSETS_DIR})
set_tests_properties(ViewCli.WindowUnderXvfbAndHealth PROPERTIES LABELS cli TIMEOUT 300 SKIP_RETURN_CODE 77)
