// A float32 tensor that lives inside a device buffer (usually the planned arena): an element offset and
// its dimensions. Layout is dense C x D x H x W (NCDHW with N = 1); 2D tensors have d = 1.
#pragma once
#include <cstddef>
#include <string>

#include "cl/opencl.hpp"

namespace psmnet {

struct TensorView {
  const cl::Buffer* buffer = nullptr;
  int offset = 0;  // in floats from the start of buffer
  int c = 1, d = 1, h = 1, w = 1;

  std::size_t elements() const { return std::size_t(c) * d * h * w; }
  std::size_t bytes() const { return elements() * sizeof(float); }
  std::string shape_string() const {
    return std::to_string(c) + "x" + std::to_string(d) + "x" + std::to_string(h) + "x" + std::to_string(w);
  }
};

}  // namespace psmnet
