# Kernel microbenchmarks (Google Benchmark): every op at PSMNet's real shapes, timed by OpenCL profiling
# events. Built against the library's private headers (src/), as the tests are; bench_util.hpp gives
# the shared-machine CPU accounting.
if(PSMNET_BUILD_BENCHMARKS)
  find_package(benchmark QUIET)
endif()
if(PSMNET_BUILD_BENCHMARKS AND NOT benchmark_FOUND)
  message(STATUS "Google Benchmark not found (libbenchmark-dev): the kernel microbenchmarks are not built")
endif()
if(benchmark_FOUND)
add_executable(psmnet-kernel-bench kernel_bench.cpp)
target_include_directories(psmnet-kernel-bench PRIVATE ${PROJECT_SOURCE_DIR}/src ${PROJECT_SOURCE_DIR}/tests)
target_link_libraries(psmnet-kernel-bench PRIVATE psmnet OpenCL::OpenCL benchmark::benchmark)
target_compile_options(psmnet-kernel-bench PRIVATE -Wall -Wextra)

# Smoke test: one small case with a tiny min_time, so a broken or renamed benchmark fails CTest instead of
# rotting. The binary exits 1 when the filter matches nothing or a benchmark reports an error.
if(PSMNET_BUILD_TESTS)
  add_test(NAME bench.kernels_smoke
           COMMAND psmnet-kernel-bench "--benchmark_filter=^conv3d/64x64/s1/12x16x32/" --benchmark_min_time=0.01)
  set_tests_properties(bench.kernels_smoke PROPERTIES LABELS bench TIMEOUT 60)
endif()
endif()

if(NOT PSMNET_BUILD_TESTS)
  return()
endif()

# The Python half of the benchmark harness: the PyTorch reference against the golden fixtures, and
# report.py against a hand-written bench JSON. Debian's /usr/bin/python3 is the one with python3-torch,
# so it is preferred over whatever python3 comes first on PATH (-DPython3_EXECUTABLE=... overrides).
# Both scripts exit 77 (skipped) when what they need is not importable.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python 3 interpreter for the bench.* tests")
endif()
find_package(Python3 COMPONENTS Interpreter)

if(Python3_Interpreter_FOUND)
  add_test(NAME bench.torch_reference
           COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_torch_psmnet.py ${PROJECT_SOURCE_DIR}/tests/data)
  set_tests_properties(bench.torch_reference PROPERTIES LABELS bench SKIP_RETURN_CODE 77 TIMEOUT 600)
  add_test(NAME bench.report COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_report.py)
else()
  add_test(NAME bench.report COMMAND sh -c "echo 'SKIPPED: no python3 interpreter'; exit 77")
endif()
set_tests_properties(bench.report PROPERTIES LABELS bench SKIP_RETURN_CODE 77 TIMEOUT 300)
