# A StereoSGBM-style program with psmnet::StereoPSMNet, built against the installed package:
#   cmake -S examples/stereo_matcher -B build-sm -DCMAKE_PREFIX_PATH=/where/psmnet-cl/is/installed
cmake_minimum_required(VERSION 3.18)
project(psmnet_stereo_matcher LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(psmnet_cl REQUIRED)
add_executable(psmnet_stereo_matcher main.cpp)
target_link_libraries(psmnet_stereo_matcher PRIVATE psmnet_cl::psmnet)
