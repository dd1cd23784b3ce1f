#include "ops/validate.hpp"

#include <climits>

#include "psmnet/error.hpp"

namespace psmnet::ops {

void invalid(const std::string& msg) { throw Error(ErrorCode::InvalidArgument, msg); }

void check_view(const TensorView& v, const std::string& what, const std::string& label) {
  if (v.buffer == nullptr || (*v.buffer)() == nullptr) invalid(label + ": " + what + " has no buffer");
  if (v.c < 1 || v.d < 1 || v.h < 1 || v.w < 1 || v.offset < 0)
    invalid(label + ": " + what + " " + v.shape_string() + " (offset " + std::to_string(v.offset) +
            ") needs positive dims and a non-negative offset");
  const std::size_t end = std::size_t(v.offset) + v.elements();
  const std::size_t cap = v.buffer->getInfo<CL_MEM_SIZE>() / sizeof(float);
  if (end > cap || end > std::size_t(INT_MAX))
    invalid(label + ": " + what + " " + v.shape_string() + " at offset " + std::to_string(v.offset) +
            " does not fit its buffer of " + std::to_string(cap) + " floats");
}

bool overlap(const TensorView& a, const TensorView& b) {
  return (*a.buffer)() == (*b.buffer)() && a.offset < b.offset + int(b.elements()) &&
         b.offset < a.offset + int(a.elements());
}

}  // namespace psmnet::ops
