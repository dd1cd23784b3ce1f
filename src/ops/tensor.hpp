// A tensor that lives inside a device buffer (usually the planned arena): an element offset and its
// dimensions. A planned view (buffer nullptr, capacity set) is one whose arena is not allocated yet: ops
// validate it on its shape, offset and the arena's capacity alone (model/plan_cache checks a plan so,
// before allocating anything big for it). Layout is dense C x D x H x W (NCDHW with N = 1); 2D tensors have d = 1. Elements are float32,
// or IEEE half with fp16 storage (kernels/storage.cl: the kernels read and write them as half and compute
// in float).
#pragma once
#include <cstddef>
#include <string>

#include "cl/opencl.hpp"
#include "ops/storage.hpp"

namespace psmnet {

struct TensorView {
  const cl::Buffer* buffer = nullptr;
  int offset = 0;  // in elements (of `storage`) from the start of buffer
  int c = 1, d = 1, h = 1, w = 1;
  Storage storage = Storage::Float;
  std::size_t capacity = 0;  // a planned view: elements (of `storage`) its future buffer holds

  std::size_t elements() const { return std::size_t(c) * d * h * w; }
  std::size_t bytes() const { return elements() * element_bytes(storage); }
  std::string shape_string() const {
    return std::to_string(c) + "x" + std::to_string(d) + "x" + std::to_string(h) + "x" + std::to_string(w);
  }
};

}  // namespace psmnet
