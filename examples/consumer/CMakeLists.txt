# A program outside the psmnet-cl tree that uses the installed package:
#   cmake -S examples/consumer -B build-consumer -DCMAKE_PREFIX_PATH=/where/psmnet-cl/is/installed
cmake_minimum_required(VERSION 3.18)
project(psmnet_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(psmnet_cl REQUIRED)
add_executable(psmnet_consumer main.cpp)
target_link_libraries(psmnet_consumer PRIVATE psmnet_cl::psmnet)
