// OpenCL C sources of kernels/*.cl, embedded at build time. PSMNET_KERNEL_DIR, when set, makes the
// library read kernels/<name>.cl from that folder instead (for kernel development without rebuilding).
#pragma once
#include <string>

namespace psmnet::ocl {
// Throws psmnet::Error(ErrorCode::OpenCL) when no kernel file of that name exists.
std::string kernel_source(const std::string& name);
}
