# The psmnet_cl Python module (pybind11 from Debian's pybind11-dev). Built by `pip install .`
# (pyproject.toml, scikit-build-core) or by a plain build with -DPSMNET_BUILD_PYTHON=ON.
set(PYBIND11_FINDPYTHON ON)
find_package(Python 3.8 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 2.6 CONFIG REQUIRED)
pybind11_add_module(psmnet_cl_python psmnet_cl.cpp)
set_target_properties(psmnet_cl_python PROPERTIES OUTPUT_NAME psmnet_cl)
target_link_libraries(psmnet_cl_python PRIVATE psmnet_cl::psmnet)
target_compile_definitions(psmnet_cl_python PRIVATE PSMNET_VERSION="${PROJECT_VERSION}")
target_compile_options(psmnet_cl_python PRIVATE -Wall -Wextra)
# The wheel holds only the module (component "python"); the system's OpenCV/OpenCL/libzip stay shared.
install(TARGETS psmnet_cl_python LIBRARY DESTINATION . COMPONENT python)
