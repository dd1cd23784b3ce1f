#include "ops/upsample_bilinear.hpp"
#include "ops/op_kind.hpp"

#include <climits>

#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

float linear_scale(int in, int out, bool align_corners) {
  if (align_corners) return out > 1 ? float(in - 1) / float(out - 1) : 0.0f;
  return float(in) / float(out);
}

UpsampleBilinear::UpsampleBilinear(ocl::Runtime& rt, bool align_corners) : align_corners_(align_corners) {
  kernel_ = rt.kernel("upsample", "upsample_bilinear");
}

void UpsampleBilinear::validate(const TensorView& in, const TensorView& out, const std::string& label) const {
  check_view(label, "input", in);
  check_view(label, "output", out);
  check_storage(label, "input", in, Storage::Float);
  check_storage(label, "output", out, Storage::Float);
  const std::string shapes = " (input " + in.shape_string() + ", output " + out.shape_string() + ")";
  if (in.d != 1 || out.d != 1) invalid(label + ": bilinear upsample needs 2D tensors (d == 1)" + shapes);
  if (out.c != in.c) invalid(label + ": input and output channel counts differ" + shapes);
  if (overlap(in, out)) invalid(label + ": output overlaps the input" + shapes);
}

void UpsampleBilinear::run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const std::string& label) {
  ocl::set_args(kernel_, "upsample_bilinear " + label, *in.buffer, cl_int(in.offset), cl_int(in.h), cl_int(in.w),
                *out.buffer, cl_int(out.offset), cl_int(out.h), cl_int(out.w),
                cl_float(linear_scale(in.h, out.h, align_corners_)), cl_float(linear_scale(in.w, out.w, align_corners_)),
                cl_int(align_corners_ ? 1 : 0));
  rt.enqueue_fixed(kernel_, cl::NDRange(out.w, out.h, out.c), label);
}

// --- its op kind ---------------------------------------------------------------------------------------

namespace {

struct UpsampleOp : LayerOp {
  UpsampleBilinear op;
  UpsampleOp(ocl::Runtime& rt, bool align_corners) : op(rt, align_corners) {}
  void validate(const NodeIo& io) const override { op.validate(io.in(0), io.out(), io.node.label); }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override { op.run(rt, io.in(0), io.out(), io.node.label); }
};

struct UpsampleKind : OpKind {
  UpsampleKind() : OpKind(graph::OpType::Upsample) {}
  std::string instance_key(const graph::Graph& g, const graph::Node&) const override {
    return std::to_string(int(g.align_corners));
  }
  std::unique_ptr<LayerOp> make_node(ocl::Runtime& rt, const graph::Graph& g, const graph::Node&,
                                     const nlohmann::json&) const override {
    return std::make_unique<UpsampleOp>(rt, g.align_corners);
  }
};

}  // namespace

const OpKind& upsample_kind() {
  static const UpsampleKind k;
  return k;
}

}  // namespace psmnet::ops
