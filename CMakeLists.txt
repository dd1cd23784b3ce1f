cmake_minimum_required(VERSION 3.18)
project(psmnet_cl VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(PSMNET_BUILD_TESTS "Build the Catch2 tests" ON)
option(PSMNET_BUILD_FUZZERS "Build the libFuzzer targets in fuzz/ (needs clang)" OFF)
option(PSMNET_SANITIZE "Build everything with -fsanitize=address,undefined (scripts/sanitize.sh)" OFF)

# The psmnet_cl Python module (python/): `pip install .` turns it on (pyproject.toml); off in the plain
# build, which it would slow by a pybind11 compile. PSMNET_PYTHON_PREBUILT=PREFIX builds only the module,
# against the psmnet_cl package installed there (scripts/test-python.sh reuses the tested build this way).
option(PSMNET_BUILD_PYTHON "Build the psmnet_cl Python module (needs pybind11-dev, python3-dev)" OFF)
set(PSMNET_PYTHON_PREBUILT "" CACHE PATH "Build only the Python module, against psmnet_cl installed under this prefix")
if(PSMNET_PYTHON_PREBUILT)
  find_package(psmnet_cl REQUIRED CONFIG PATHS "${PSMNET_PYTHON_PREBUILT}" NO_DEFAULT_PATH)
  add_subdirectory(python)
  return()
endif()

if(PSMNET_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(OpenCL REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)

# Kernels are embedded into the library so the binary works from any directory.
file(GLOB PSMNET_KERNELS CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/kernels/*.cl")
set(PSMNET_KERNEL_CPP "${CMAKE_CURRENT_BINARY_DIR}/generated/kernel_sources.cpp")
add_custom_command(
  OUTPUT "${PSMNET_KERNEL_CPP}"
  COMMAND ${CMAKE_COMMAND} -DKERNEL_DIR=${CMAKE_CURRENT_SOURCE_DIR}/kernels -DOUTPUT=${PSMNET_KERNEL_CPP}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_kernels.cmake
  DEPENDS ${PSMNET_KERNELS} ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_kernels.cmake
  COMMENT "Embedding OpenCL kernels")

# The shipped tile database (tiles/database.json), embedded the same way.
set(PSMNET_TILE_DB_CPP "${CMAKE_CURRENT_BINARY_DIR}/generated/tile_database.cpp")
add_custom_command(
  OUTPUT "${PSMNET_TILE_DB_CPP}"
  COMMAND ${CMAKE_COMMAND} -DINPUT=${CMAKE_CURRENT_SOURCE_DIR}/tiles/database.json -DOUTPUT=${PSMNET_TILE_DB_CPP}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_tile_database.cmake
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tiles/database.json ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_tile_database.cmake
  COMMENT "Embedding the tile database")

file(GLOB_RECURSE PSMNET_LIB_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp")
list(FILTER PSMNET_LIB_SOURCES EXCLUDE REGEX "/src/cli/")
add_library(psmnet ${PSMNET_LIB_SOURCES} ${PSMNET_KERNEL_CPP} ${PSMNET_TILE_DB_CPP})
add_library(psmnet_cl::psmnet ALIAS psmnet)
target_include_directories(psmnet
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(psmnet PUBLIC opencv_core opencv_imgproc opencv_imgcodecs opencv_calib3d
                             PRIVATE OpenCL::OpenCL PkgConfig::LIBZIP nlohmann_json::nlohmann_json)
target_compile_options(psmnet PRIVATE -Wall -Wextra)
set_target_properties(psmnet PROPERTIES POSITION_INDEPENDENT_CODE ON)

file(GLOB PSMNET_CLI_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/cli/*.cpp")
add_executable(psmnet-cl ${PSMNET_CLI_SOURCES})
target_include_directories(psmnet-cl PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(psmnet-cl PRIVATE psmnet OpenCL::OpenCL CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_options(psmnet-cl PRIVATE -Wall -Wextra)
target_compile_definitions(psmnet-cl PRIVATE PSMNET_VERSION="${PROJECT_VERSION}")

if(PSMNET_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

if(PSMNET_BUILD_PYTHON)
  add_subdirectory(python)
endif()

if(PSMNET_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()

# benchmarks/: the kernel microbenchmarks (when Google Benchmark, libbenchmark-dev, is installed and
# PSMNET_BUILD_BENCHMARKS is on) and, with the tests, the Python harness's tests.
option(PSMNET_BUILD_BENCHMARKS "Build the Google Benchmark kernel microbenchmarks (benchmarks/) if found" ON)
add_subdirectory(benchmarks)

# Install: headers, libpsmnet, psmnet-cl, and a CMake package (find_package(psmnet_cl) ->
# psmnet_cl::psmnet, psmnet_cl::psmnet-cl). The static library's private dependencies (OpenCL, libzip,
# nlohmann_json) appear in its link interface, so the package config finds them again.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
set_target_properties(psmnet-cl PROPERTIES INSTALL_RPATH_USE_LINK_PATH ON)
install(TARGETS psmnet psmnet-cl EXPORT psmnet_clTargets
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/psmnet DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.hpp")
set(PSMNET_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/psmnet_cl)
install(EXPORT psmnet_clTargets NAMESPACE psmnet_cl:: DESTINATION ${PSMNET_CMAKE_DIR})
configure_package_config_file(cmake/psmnet_clConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/psmnet_clConfig.cmake
                              INSTALL_DESTINATION ${PSMNET_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/psmnet_clConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/psmnet_clConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/psmnet_clConfigVersion.cmake
        DESTINATION ${PSMNET_CMAKE_DIR})
