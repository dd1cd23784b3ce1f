# libFuzzer targets for the parsers that read untrusted bytes (checkpoint reader, restricted unpickler,
# .npy / .pfm readers, Middlebury calib.txt). They compile those sources on their own, so no OpenCL or
# OpenCV is involved.
# Configure with clang: cmake -S . -B build-fuzz -DCMAKE_CXX_COMPILER=clang++-14 -DPSMNET_BUILD_FUZZERS=ON
# (scripts/fuzz.sh does this and runs them).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "PSMNET_BUILD_FUZZERS needs clang (libFuzzer); got ${CMAKE_CXX_COMPILER_ID}. "
                      "Use -DCMAKE_CXX_COMPILER=clang++-14.")
endif()

set(PSMNET_FUZZ_SANITIZERS "address,undefined")
set(PSMNET_FUZZ_FLAGS -g -O1 -fno-omit-frame-pointer -fno-sanitize-recover=all)

add_library(psmnet_fuzz_core STATIC
  ${PROJECT_SOURCE_DIR}/src/checkpoint/checkpoint.cpp
  ${PROJECT_SOURCE_DIR}/src/checkpoint/unpickler.cpp
  ${PROJECT_SOURCE_DIR}/src/checkpoint/pickle_names.cpp
  ${PROJECT_SOURCE_DIR}/src/checkpoint/zip_reader.cpp
  ${PROJECT_SOURCE_DIR}/src/io/array_io.cpp
  ${PROJECT_SOURCE_DIR}/src/io/calib.cpp
  ${PROJECT_SOURCE_DIR}/src/io/files.cpp)
target_include_directories(psmnet_fuzz_core
  PUBLIC ${PROJECT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/src)
target_compile_options(psmnet_fuzz_core PUBLIC ${PSMNET_FUZZ_FLAGS}
                       -fsanitize=fuzzer-no-link,${PSMNET_FUZZ_SANITIZERS})
target_link_options(psmnet_fuzz_core PUBLIC -fsanitize=${PSMNET_FUZZ_SANITIZERS})
target_link_libraries(psmnet_fuzz_core PUBLIC PkgConfig::LIBZIP)

foreach(target checkpoint_zip checkpoint_legacy unpickler npy pfm calib)
  add_executable(fuzz_${target} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_${target}.cpp)
  target_link_libraries(fuzz_${target} PRIVATE psmnet_fuzz_core)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()
