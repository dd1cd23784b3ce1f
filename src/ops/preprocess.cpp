#include "ops/preprocess.hpp"
#include "ops/op_kind.hpp"

#include <climits>
#include <vector>

#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

Preprocess::Preprocess(ocl::Runtime& rt) {
  // PyTorch: ToTensor gives float(v).div(255) and Normalize sub_(mean).div_(std) with float32 mean/std.
  std::vector<float> lut(3 * 256);
  for (int c = 0; c < 3; ++c)
    for (int v = 0; v < 256; ++v) {
      const float x = float(v) / 255.0f;
      lut[c * 256 + v] = (x - kMean[c]) / kStd[c];
    }
  lut_ = rt.upload(lut);
  kernel_ = rt.kernel("preprocess", "preprocess");
}

PaddedSize Preprocess::padded_size(int h, int w) {
  if (h < 1 || w < 1 || h > INT_MAX - 15 || w > INT_MAX - 15)
    invalid("preprocess: image size " + std::to_string(h) + "x" + std::to_string(w) + " must be positive");
  PaddedSize p;
  p.hp = (h + 15) / 16 * 16;
  p.wp = (w + 15) / 16 * 16;
  p.top_pad = p.hp - h;
  p.right_pad = p.wp - w;
  return p;
}

void Preprocess::validate(const cl::Buffer& bgr8, int h, int w, const TensorView& out, const std::string& label) const {
  const std::string img = std::to_string(h) + "x" + std::to_string(w) + "x3";
  if (h < 1 || w < 1) invalid(label + ": image size " + img + " must be positive");
  const PaddedSize p = padded_size(h, w);
  check_view(label, "output", out);
  check_storage(label, "output", out, Storage::Float);
  const std::string shapes = " (image " + img + ", output " + out.shape_string() + ")";
  if (bgr8() == nullptr) invalid(label + ": the image has no buffer" + shapes);
  const std::size_t need = std::size_t(h) * w * 3;
  const std::size_t have = bgr8.getInfo<CL_MEM_SIZE>();
  if (have < need || need > std::size_t(INT_MAX))
    invalid(label + ": the image buffer holds " + std::to_string(have) + " bytes, " + img + " needs " +
            std::to_string(need) + shapes);
  if (out.c != 3 || out.d != 1 || out.h != p.hp || out.w != p.wp)
    invalid(label + ": output must be 3x1x" + std::to_string(p.hp) + "x" + std::to_string(p.wp) +
            " (padded to multiples of 16)" + shapes);
  if (out.buffer && bgr8() == (*out.buffer)()) invalid(label + ": output overlaps the image" + shapes);
}

void Preprocess::run(ocl::Runtime& rt, const cl::Buffer& bgr8, int h, int w, const TensorView& out,
                     const std::string& label) {
  const PaddedSize p = padded_size(h, w);
  ocl::set_args(kernel_, "preprocess " + label, bgr8, cl_int(h), cl_int(w), lut_, *out.buffer, cl_int(out.offset),
                cl_int(p.hp), cl_int(p.wp), cl_int(p.top_pad));
  rt.enqueue_fixed(kernel_, cl::NDRange(p.wp, p.hp), label);
}

void Preprocess::upload_float_rgb(ocl::Runtime& rt, const float* rgb, std::size_t row_stride, int h, int w,
                                  const TensorView& out) {
  const PaddedSize p = padded_size(h, w);
  std::vector<float> t(std::size_t(3) * p.hp * p.wp, 0.0f);
  for (int y = 0; y < h; ++y) {
    const float* row = rgb + std::size_t(y) * row_stride;
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c)
        t[(std::size_t(c) * p.hp + y + p.top_pad) * p.wp + x] = (row[3 * x + c] - kMean[c]) / kStd[c];
  }
  rt.write(*out.buffer, std::size_t(out.offset) * sizeof(float), t.size() * sizeof(float), t.data());
}

// --- its op kind ---------------------------------------------------------------------------------------

namespace {

struct PreprocessOp : LayerOp {
  Preprocess op;
  explicit PreprocessOp(ocl::Runtime& rt) : op(rt) {}
  void validate(const NodeIo& io) const override {
    op.validate(io.images[io.node.param], io.graph.height, io.graph.width, io.out(), io.node.label);
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    const graph::Graph& g = io.graph;
    const int side = io.node.param;
    if (io.float_images)
      Preprocess::upload_float_rgb(rt, io.float_images[side], io.float_row_stride, g.height, g.width, io.out());
    else
      op.run(rt, io.images[side], g.height, g.width, io.out(), io.node.label);
  }
};

struct PreprocessKind : OpKind {
  PreprocessKind() : OpKind(graph::OpType::Preprocess) {}
  std::unique_ptr<LayerOp> make_node(ocl::Runtime& rt, const graph::Graph&, const graph::Node&,
                                     const nlohmann::json&) const override {
    return std::make_unique<PreprocessOp>(rt);
  }
};

}  // namespace

const OpKind& preprocess_kind() {
  static const PreprocessKind k;
  return k;
}

}  // namespace psmnet::ops
