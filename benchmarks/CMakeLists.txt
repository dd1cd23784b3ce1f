# Kernel microbenchmarks (Google Benchmark): every op at PSMNet's real shapes, timed by OpenCL profiling
# events. Built against the library's private headers (src/), as the tests are; tests/bench_util.hpp gives
# the shared-machine CPU accounting.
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
