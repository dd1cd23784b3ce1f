find_package(Catch2 2 REQUIRED)
include(Catch)

file(GLOB PSMNET_TEST_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.cpp")
# PSMNET_TEST_TAGS (a list of Catch tags, e.g. "oclgrind;planner"): only the test files holding one of them
# (and main.cpp) are built. scripts/sanitize.sh runs only those tags, and its sanitized build of every test
# file was half of its time in CI.
set(PSMNET_TEST_TAGS "" CACHE STRING "Build only the test files with one of these Catch tags (empty: all)")
if(PSMNET_TEST_TAGS)
  string(JOIN "|" tag_alternatives ${PSMNET_TEST_TAGS})
  set(kept_sources "")
  foreach(source ${PSMNET_TEST_SOURCES})
    file(STRINGS "${source}" tagged REGEX "\\[(${tag_alternatives})\\]")
    get_filename_component(source_name "${source}" NAME)
    if(tagged OR source_name STREQUAL "main.cpp")
      list(APPEND kept_sources "${source}")
    endif()
  endforeach()
  set(PSMNET_TEST_SOURCES ${kept_sources})
  list(LENGTH PSMNET_TEST_SOURCES kept_count)
  message(STATUS "psmnet_tests: ${kept_count} test files hold the tags ${PSMNET_TEST_TAGS}")
endif()
# path_guard and build_helper are CLI code (not in the library) with unit tests of their own.
add_executable(psmnet_tests ${PSMNET_TEST_SOURCES} ${PROJECT_SOURCE_DIR}/src/cli/path_guard.cpp
               ${PROJECT_SOURCE_DIR}/src/cli/build_helper.cpp ${PROJECT_SOURCE_DIR}/src/cli/claim_table.cpp)
target_include_directories(psmnet_tests PRIVATE ${PROJECT_SOURCE_DIR}/src ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(psmnet_tests PRIVATE psmnet OpenCL::OpenCL Catch2::Catch2 nlohmann_json::nlohmann_json)
target_compile_definitions(psmnet_tests PRIVATE
  PSMNET_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
  PSMNET_SHARED_FIXTURES="${PROJECT_SOURCE_DIR}/../shared/fixtures"
  PSMNET_CLI_PATH="$<TARGET_FILE:psmnet-cl>")
if(NOT PSMNET_TEST_TAGS)  # the tagged subsets (scripts/sanitize.sh) run no CLI: not built there
  add_dependencies(psmnet_tests psmnet-cl)
endif()

# A rename() that waits for ever once a temporary is written (LD_PRELOAD, tests/test_files.cpp): psmnet-cl
# can be signalled while a write is in flight.
add_library(psmnet_hold_rename MODULE shim/hold_rename.cpp)
target_link_libraries(psmnet_hold_rename PRIVATE ${CMAKE_DL_LIBS})
if(PSMNET_SANITIZE)  # a preloaded library must not bring its own sanitizer runtime
  target_compile_options(psmnet_hold_rename PRIVATE -fno-sanitize=all)
  target_link_options(psmnet_hold_rename PRIVATE -fno-sanitize=all)
endif()
add_dependencies(psmnet_tests psmnet_hold_rename)
target_compile_definitions(psmnet_tests PRIVATE PSMNET_HOLD_RENAME_SHIM="$<TARGET_FILE:psmnet_hold_rename>")

# "~[.]": a spec made only of exclusions also matches Catch2's hidden tests (the error study of
# test_conv3d_winograd.cpp; timings live in benchmarks/, tile sweeps in `psmnet-cl tune`).
catch_discover_tests(psmnet_tests TEST_SPEC "~[long]~[.]" PROPERTIES TIMEOUT 900)

# [long] tests (the whole Middlebury pair) read ../shared/fixtures: label "long", skipped (not passed)
# when that folder is absent.
set(PSMNET_FIXTURES_DIR "${PROJECT_SOURCE_DIR}/../shared/fixtures")
add_test(NAME long.golden_sh_full
         COMMAND sh -c "test -f '${PSMNET_FIXTURES_DIR}/sh_full_disp.npy' || { echo 'SKIPPED: ${PSMNET_FIXTURES_DIR} not found'; exit 77; }; exec \"$1\" '[long]'" sh $<TARGET_FILE:psmnet_tests>)
set_tests_properties(long.golden_sh_full PROPERTIES LABELS long TIMEOUT 1800 SKIP_RETURN_CODE 77)

# The [kernel] and [golden] tests again on Intel's CPU OpenCL runtime (scripts/install-deps.sh installs it
# into build-deps/ with a vendors folder for the ICD loader), label "intel"; skipped (not passed) where that
# runtime lists no device. One process per label: that runtime keeps no kernel cache of its own, so its
# builds go to the program binary cache, here in the build tree.
set(PSMNET_INTEL_VENDORS "${PROJECT_SOURCE_DIR}/build-deps/ocl-vendors")
foreach(tag kernel golden)
  add_test(NAME intel.${tag}
           COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/device/run_on_device.sh ${PSMNET_INTEL_VENDORS}
                   ${PROJECT_SOURCE_DIR}/build-deps/ocl-libs "Intel(R) OpenCL"
                   $<TARGET_FILE:psmnet-cl> $<TARGET_FILE:psmnet_tests> "[${tag}]" --durations no)
  set_tests_properties(intel.${tag} PROPERTIES LABELS intel TIMEOUT 1200 SKIP_RETURN_CODE 77
                       ENVIRONMENT "PSMNET_PROGRAM_CACHE=${PROJECT_BINARY_DIR}/program-cache")
endforeach()

# Oclgrind on every kernel (the [oclgrind] cases: each op's kernel test at small sizes, kernels/peak.cl
# and the Oclgrind splat case), in one process, host code under ASan+UBSan: only in the sanitized build,
# run by scripts/sanitize.sh.
if(PSMNET_SANITIZE)
  add_test(NAME oclgrind.kernels
           COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/oclgrind/run.sh $<TARGET_FILE:psmnet_tests> "[oclgrind]")
  set_tests_properties(oclgrind.kernels PROPERTIES LABELS oclgrind TIMEOUT 1200 SKIP_RETURN_CODE 77)
  # The same with the GPU class forced and a GPU's limits in Oclgrind: the GPU tiles and work-group shapes
  # under its race, bounds and API checks.
  add_test(NAME oclgrind.kernels_gpu_class
           COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/oclgrind/run.sh $<TARGET_FILE:psmnet_tests> "[oclgrind]")
  set_tests_properties(oclgrind.kernels_gpu_class PROPERTIES LABELS oclgrind TIMEOUT 1200 SKIP_RETURN_CODE 77
                       ENVIRONMENT "PSMNET_DEVICE_CLASS=gpu;OCLGRIND_MAX_WGSIZE=256;OCLGRIND_LOCAL_MEM_SIZE=49152;OCLGRIND_COMPUTE_UNITS=16")
endif()

# The GPU class on the default device (PoCL here): PSMNET_DEVICE_CLASS=gpu gives every op its GPU tiles,
# work-group shapes and algorithm choices, and a GPU's limits; the golden cases at their usual tolerances
# and selftest must pass that way too, so the GPU paths run before a GPU does; and every form and tile of
# each op that the GPU class runs (its GPU forms, e.g. the 2D Winograd's per-tile transforms), against the
# reference.
add_test(NAME gpu_class.golden COMMAND $<TARGET_FILE:psmnet_tests> "[golden],[selftest]" --durations no)
set_tests_properties(gpu_class.golden PROPERTIES LABELS gpu_class TIMEOUT 1200 ENVIRONMENT "PSMNET_DEVICE_CLASS=gpu")
add_test(NAME gpu_class.conformance COMMAND $<TARGET_FILE:psmnet_tests> "[conformance]" --durations no)
set_tests_properties(gpu_class.conformance PROPERTIES LABELS gpu_class TIMEOUT 1200 ENVIRONMENT "PSMNET_DEVICE_CLASS=gpu")

# install: cmake --install into a temporary prefix, build examples/consumer against it with
# find_package(psmnet_cl) and check its mean disparity on the crop pair against the reference.
add_executable(psmnet_npy_mean install/npy_mean.cpp)
target_include_directories(psmnet_npy_mean PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(psmnet_npy_mean PRIVATE psmnet)
add_test(NAME install.consumer
         COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/install/check_install.sh ${CMAKE_COMMAND} ${PROJECT_BINARY_DIR}
                 ${PROJECT_SOURCE_DIR} $<TARGET_FILE:psmnet_npy_mean> ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(install.consumer PROPERTIES LABELS install TIMEOUT 900)

# docs/API.md's example is examples/consumer/main.cpp, the program install.consumer builds and runs.
add_test(NAME docs.api_example
         COMMAND ${CMAKE_COMMAND} -DAPI_MD=${PROJECT_SOURCE_DIR}/docs/API.md
                 -DEXAMPLE=${PROJECT_SOURCE_DIR}/examples/consumer/main.cpp
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/docs/check_api_example.cmake)
set_tests_properties(docs.api_example PROPERTIES LABELS docs)

# CTest's test list is a CMake list: a '[' or ']' in a Catch test name would merge several tests into
# one entry, a ';' splits one into two that match nothing (and Catch passes a run that matched no test):
# either way they would silently not run. Refuse such names at configure time.
foreach(src IN LISTS PSMNET_TEST_SOURCES)
  file(STRINGS "${src}" bad_names REGEX "TEST_CASE\\(\"[^\"]*[][;]")
  if(bad_names)
    message(FATAL_ERROR "Catch test names must not contain '[', ']' or ';' (${src}): ${bad_names}")
  endif()
  # A name that starts with '-' reaches the test binary as an option ("Unrecognised token") and fails.
  file(STRINGS "${src}" dash_names REGEX "TEST_CASE\\(\"-")
  if(dash_names)
    message(FATAL_ERROR "Catch test names must not start with '-' (${src}): ${dash_names}")
  endif()
endforeach()

# Strict OpenCL C: every program variant the network, selftest and tune build (both device classes),
# compiled by Debian's stock clang for spir64, nvptx64, amdgcn (-O0, -O2) and x86_64 haswell and
# skylake-avx512: fails on any warning or undefined non-builtin function; prints the GPU-class variants'
# nvptx private memory per work-item. Skipped where clang-14 is absent.
add_test(NAME stock_clang.kernels
         COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/stock_clang/run.sh $<TARGET_FILE:psmnet-cl>
                 ${PROJECT_SOURCE_DIR}/kernels ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(stock_clang.kernels PROPERTIES LABELS stock_clang TIMEOUT 1200 SKIP_RETURN_CODE 77)

# COST (seconds of a cold run on a 2-core CI machine, measured): a fresh clone has no CTest cost data, so
# without it `ctest -j2` would start these long single tests last, after the ~280 short ones, and leave one
# core idle at the end; with it they start first and the short tests fill in around them.
set_tests_properties(stock_clang.kernels intel.kernel gpu_class.conformance PROPERTIES COST 150)
set_tests_properties(gpu_class.golden intel.golden PROPERTIES COST 40)
