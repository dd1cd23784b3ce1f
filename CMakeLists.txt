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

if(PSMNET_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(OpenCL REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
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

file(GLOB_RECURSE PSMNET_LIB_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp")
list(FILTER PSMNET_LIB_SOURCES EXCLUDE REGEX "/src/cli/")
add_library(psmnet ${PSMNET_LIB_SOURCES} ${PSMNET_KERNEL_CPP})
add_library(psmnet_cl::psmnet ALIAS psmnet)
target_include_directories(psmnet
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(psmnet PUBLIC opencv_core opencv_imgproc opencv_imgcodecs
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

if(PSMNET_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()

include(GNUInstallDirs)
install(TARGETS psmnet-cl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
