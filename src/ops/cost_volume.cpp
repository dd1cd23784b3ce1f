#include "ops/cost_volume.hpp"

#include <algorithm>
#include <climits>

#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

CostVolume::CostVolume(ocl::Runtime& rt, int chunks) : chunks_(chunks) {
  if (chunks < 0) invalid("CostVolume: chunks per work-item must be >= 0, got " + std::to_string(chunks));
  kernel_ = rt.kernel("cost_volume", "cost_volume");
}

void CostVolume::validate(const TensorView& left, const TensorView& right, const TensorView& out,
                          const std::string& label) const {
  check_view(label, "left features", left);
  check_view(label, "right features", right);
  check_view(label, "cost volume", out);
  check_storage(label, "left features", left, Storage::Float);
  check_storage(label, "right features", right, Storage::Float);
  check_storage(label, "cost volume", out, Storage::Float);
  const std::string shapes = " (left " + left.shape_string() + ", right " + right.shape_string() + ", output " +
                             out.shape_string() + ")";
  if (left.d != 1 || right.d != 1) invalid(label + ": features must be C x 1 x H x W" + shapes);
  if (right.c != left.c || right.h != left.h || right.w != left.w)
    invalid(label + ": left and right features differ in shape" + shapes);
  if (out.c != 2 * left.c || out.h != left.h || out.w != left.w)
    invalid(label + ": cost volume must be " + std::to_string(2 * left.c) + "xDx" + std::to_string(left.h) + "x" +
            std::to_string(left.w) + shapes);
  if (overlap(out, left) || overlap(out, right)) invalid(label + ": cost volume overlaps the features" + shapes);
}

void CostVolume::run(ocl::Runtime& rt, const TensorView& left, const TensorView& right, const TensorView& out,
                     const std::string& label) {
  // Chunks of 16 x per work-item: a whole row on CPUs, one chunk on GPUs (see kernels/cost_volume.cl).
  const int row_chunks = (out.w + 15) / 16;
  const int chunks = std::min(row_chunks, chunks_ > 0 ? chunks_ : rt.info().is_cpu ? row_chunks : 1);
  ocl::set_args(kernel_, "cost_volume " + label, *left.buffer, cl_int(left.offset), *right.buffer, cl_int(right.offset),
                *out.buffer, cl_int(out.offset), cl_int(left.c), cl_int(out.d), cl_int(out.h), cl_int(out.w),
                cl_int(chunks));
  rt.enqueue(kernel_, cl::NDRange((row_chunks + chunks - 1) / chunks, out.h, std::size_t(out.c) * out.d),
             cl::NullRange, label);
}

}  // namespace psmnet::ops
