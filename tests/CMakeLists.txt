find_package(Catch2 2 REQUIRED)
include(Catch)

file(GLOB PSMNET_TEST_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.cpp")
add_executable(psmnet_tests ${PSMNET_TEST_SOURCES})
target_include_directories(psmnet_tests PRIVATE ${PROJECT_SOURCE_DIR}/src ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(psmnet_tests PRIVATE psmnet OpenCL::OpenCL Catch2::Catch2 nlohmann_json::nlohmann_json)
target_compile_definitions(psmnet_tests PRIVATE
  PSMNET_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
  PSMNET_SHARED_FIXTURES="${PROJECT_SOURCE_DIR}/../shared/fixtures"
  PSMNET_CLI_PATH="$<TARGET_FILE:psmnet-cl>")
add_dependencies(psmnet_tests psmnet-cl)

# Everything except [long] runs by default; [long] tests (whole Middlebury pair) carry the label "long".
catch_discover_tests(psmnet_tests TEST_SPEC "~[long]" PROPERTIES TIMEOUT 900)
catch_discover_tests(psmnet_tests TEST_SPEC "[long]" TEST_PREFIX "long: " PROPERTIES LABELS long TIMEOUT 1800)
