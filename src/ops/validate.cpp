#include "ops/validate.hpp"

#include <climits>

#include "psmnet/error.hpp"

namespace psmnet::ops {

void invalid(const std::string& msg) { throw Error(ErrorCode::InvalidArgument, msg); }

void check_view(const std::string& label, const char* what, const TensorView& v) {
  const bool planned = v.buffer == nullptr && v.capacity > 0;
  if (!planned && (v.buffer == nullptr || (*v.buffer)() == nullptr)) invalid(label + ": " + what + " has no buffer");
  if (v.c < 1 || v.d < 1 || v.h < 1 || v.w < 1 || v.offset < 0)
    invalid(label + ": " + what + " " + v.shape_string() + " (offset " + std::to_string(v.offset) +
            ") needs positive dims and a non-negative offset");
  const std::size_t end = std::size_t(v.offset) + v.elements();
  const std::size_t cap = planned ? v.capacity : v.buffer->getInfo<CL_MEM_SIZE>() / element_bytes(v.storage);
  if (end > cap || end > std::size_t(INT_MAX))
    invalid(label + ": " + what + " " + v.shape_string() + " at offset " + std::to_string(v.offset) +
            " does not fit its buffer of " + std::to_string(cap) + " floats");
}

void check_shape(const std::string& label, const char* what, const TensorView& v, int c, int d, int h, int w) {
  if (v.c != c || v.d != d || v.h != h || v.w != w)
    invalid(label + ": " + what + " is " + v.shape_string() + ", expected " + TensorView{nullptr, 0, c, d, h, w}.shape_string());
  check_view(label, what, v);
}

void check_storage(const std::string& label, const char* what, const TensorView& v, Storage storage) {
  if (v.storage != storage)
    invalid(label + ": " + what + " is stored as " + (v.storage == Storage::Half ? "half" : "float") + ", expected " +
            (storage == Storage::Half ? "half" : "float"));
}

namespace {
// One buffer (planned views: the one arena they will be bound to).
bool same_buffer(const TensorView& a, const TensorView& b) {
  return a.buffer == b.buffer || (a.buffer && b.buffer && (*a.buffer)() == (*b.buffer)());
}
}  // namespace

bool overlap(const TensorView& a, const TensorView& b) {
  // In bytes: the two may hold different element types (a half cost, a float disparity).
  const std::size_t a0 = std::size_t(a.offset) * element_bytes(a.storage), b0 = std::size_t(b.offset) * element_bytes(b.storage);
  return same_buffer(a, b) && a0 < b0 + b.bytes() && b0 < a0 + a.bytes();
}

void check_disjoint(const std::string& label, const char* what_a, const TensorView& a, const char* what_b,
                    const TensorView& b) {
  if (overlap(a, b))
    invalid(label + ": " + what_a + " (" + a.shape_string() + ") overlaps " + what_b + " (" + b.shape_string() +
            ") in the same buffer");
}

void check_residual(const std::string& label, const TensorView& residual, const TensorView& out) {
  if (same_buffer(residual, out) && residual.offset == out.offset) return;  // in place: fine
  check_disjoint(label, "residual", residual, "output", out);
}

void check_int_range(const std::string& label, double n) {
  if (n > double(INT_MAX))
    invalid(label + ": a tensor of " + std::to_string(n) + " floats exceeds the int indexing of the kernels");
}

void check_workspace(const std::string& label, const TensorView& workspace, std::size_t needed) {
  check_view(label, "workspace", workspace);
  if (workspace.elements() < needed)
    invalid(label + ": workspace has " + std::to_string(workspace.elements()) + " floats, needs " +
            std::to_string(needed));
  check_int_range(label, double(workspace.offset) + double(needed));
  if (workspace.offset % 16 != 0) invalid(label + ": workspace offset must be a multiple of 16 floats (64 bytes)");
}

}  // namespace psmnet::ops
