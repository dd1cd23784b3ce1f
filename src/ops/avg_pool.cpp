#include "ops/avg_pool.hpp"
#include "ops/op_kind.hpp"

#include <climits>

#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

AvgPool2d::AvgPool2d(ocl::Runtime& rt, int k) : k_(k) {
  if (k < 1 || k > 1024) invalid("AvgPool2d: window size must be 1..1024, got " + std::to_string(k));
  kernel_ = rt.kernel("pool", "avg_pool2d");
}

void AvgPool2d::validate(const TensorView& in, const TensorView& out, const std::string& label) const {
  check_view(label, "input", in);
  check_view(label, "output", out);
  check_storage(label, "input", in, Storage::Float);  // the feature net stays float with fp16 storage
  check_storage(label, "output", out, Storage::Float);
  const std::string shapes = " (input " + in.shape_string() + ", output " + out.shape_string() + ", k " +
                             std::to_string(k_) + ")";
  if (in.d != 1 || out.d != 1) invalid(label + ": avg pool needs 2D tensors (d == 1)" + shapes);
  if (in.h < k_ || in.w < k_) invalid(label + ": input is smaller than one window" + shapes);
  if (out.c != in.c || out.h != out_size(in.h) || out.w != out_size(in.w))
    invalid(label + ": output must be " + std::to_string(in.c) + "x1x" + std::to_string(out_size(in.h)) + "x" +
            std::to_string(out_size(in.w)) + shapes);
  if (overlap(in, out)) invalid(label + ": output overlaps the input" + shapes);
}

void AvgPool2d::run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const std::string& label) {
  ocl::set_args(kernel_, "avg_pool2d " + label, *in.buffer, cl_int(in.offset), cl_int(in.h), cl_int(in.w), *out.buffer,
                cl_int(out.offset), cl_int(out.h), cl_int(out.w), cl_int(k_));
  rt.enqueue_fixed(kernel_, cl::NDRange(out.w, out.h, out.c), label);
}

// --- its op kind ---------------------------------------------------------------------------------------

namespace {

struct AvgPoolOp : LayerOp {
  AvgPool2d op;
  AvgPoolOp(ocl::Runtime& rt, int k) : op(rt, k) {}
  void validate(const NodeIo& io) const override { op.validate(io.in(0), io.out(), io.node.label); }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override { op.run(rt, io.in(0), io.out(), io.node.label); }
};

struct AvgPoolKind : OpKind {
  AvgPoolKind() : OpKind(graph::OpType::AvgPool) {}
  std::string instance_key(const graph::Graph&, const graph::Node& n) const override { return std::to_string(n.param); }
  std::unique_ptr<LayerOp> make_node(ocl::Runtime& rt, const graph::Graph&, const graph::Node& n,
                                     const nlohmann::json&) const override {
    return std::make_unique<AvgPoolOp>(rt, n.param);
  }
  double flops(const graph::Graph& g, const graph::Node& n) const override {  // one add per input pixel
    const graph::TensorInfo& i = g.tensors[n.inputs[0]];
    return double(i.c) * i.h * i.w;
  }
};

}  // namespace

const OpKind& avg_pool_kind() {
  static const AvgPoolKind k;
  return k;
}

}  // namespace psmnet::ops
