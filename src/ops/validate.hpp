// The one vocabulary of shape and view checks of the ops' host code: the label of the layer first, then
// what the view is, then the view(s). Every failure is psmnet::Error(InvalidArgument) naming the label.
// The ops' validate() functions use these; the plan cache calls validate() once per node when it makes a
// plan, so an op's run() only sets arguments and enqueues.
#pragma once
#include <cstddef>
#include <string>

#include "ops/tensor.hpp"

namespace psmnet::ops {

[[noreturn]] void invalid(const std::string& msg);

// A view must name a buffer (or be a planned view, TensorView::capacity), have positive dims and lie inside
// its buffer with int-addressable elements.
void check_view(const std::string& label, const char* what, const TensorView& v);
// check_view, and the view must be exactly c x d x h x w ("<label>: <what> is <shape>, expected <want>").
void check_shape(const std::string& label, const char* what, const TensorView& v, int c, int d, int h, int w);

// A view must hold its elements as `storage` ("<label>: <what> is stored as half, expected float").
void check_storage(const std::string& label, const char* what, const TensorView& v, Storage storage);

// Whether two views share any element of the same buffer (planned views: of the one arena).
bool overlap(const TensorView& a, const TensorView& b);
// Throws "<label>: <what_a> (<shape>) overlaps <what_b> (<shape>)" when a and b overlap.
void check_disjoint(const std::string& label, const char* what_a, const TensorView& a, const char* what_b,
                    const TensorView& b);
// The residual may be the output itself (in place: each element is read before the same work-item writes
// it), but not overlap it otherwise.
void check_residual(const std::string& label, const TensorView& residual, const TensorView& out);
// Throws when n (elements of something the kernels index) exceeds the int range.
void check_int_range(const std::string& label, double n);
// An op's scratch: check_view, at least `needed` floats, int-addressable, and 64-byte aligned (the kernels
// store whole float16 vectors). Disjointness from the op's tensors is the op's check_disjoint calls.
void check_workspace(const std::string& label, const TensorView& workspace, std::size_t needed);

}  // namespace psmnet::ops
