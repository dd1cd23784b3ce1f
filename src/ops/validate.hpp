// Shape and view checks shared by the ops' host code. Every failure is psmnet::Error(InvalidArgument)
// with the op's label in the message.
#pragma once
#include <string>

#include "ops/tensor.hpp"

namespace psmnet::ops {

[[noreturn]] void invalid(const std::string& msg);

// A view must name a buffer, have positive dims and lie inside its buffer with int-addressable elements.
void check_view(const TensorView& v, const std::string& what, const std::string& label);

// Whether two views share any element of the same buffer.
bool overlap(const TensorView& a, const TensorView& b);

}  // namespace psmnet::ops
