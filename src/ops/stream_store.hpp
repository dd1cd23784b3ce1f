// Which outputs an op stores past the caches (kernels/storage.cl, OSTORE16_STREAM: non-temporal stores on
// x86): those larger than the device's last-level cache (CL_DEVICE_GLOBAL_MEM_CACHE_SIZE, PoCL's L3). Their
// lines leave the cache before the next op reads them anyway, and a plain store first reads every line it
// writes. Measured on a Zen 5 (32 MiB L3), 256x512: the 32-channel fused 3D Winograd (50 MB outputs) 0.88x
// the time and deconv3d 64->32 0.91x in kernel_bench; outputs that fit the cache keep plain stores, so that
// the next op finds them there.
#pragma once
#include <cstddef>
#include <cstdint>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"

namespace psmnet::ops {

struct StreamStores {
  std::size_t above_bytes = SIZE_MAX;  // outputs of more bytes stream; SIZE_MAX: none

  // A CPU's cache size; none on a GPU (the kernels stream on x86 only) or where the device reports no cache.
  static StreamStores for_device(const ocl::DeviceInfo& d) {
    return {d.is_cpu && d.global_mem_cache_bytes > 0 ? d.global_mem_cache_bytes : SIZE_MAX};
  }
  bool operator()(const TensorView& out) const { return out.bytes() > above_bytes; }
};

}  // namespace psmnet::ops
