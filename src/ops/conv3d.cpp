#include "ops/conv3d.hpp"

#include <climits>

#include "psmnet/error.hpp"

namespace psmnet::ops {

namespace detail {

int default_tile_co(int cout) {
  int t = 1;
  while (t < cout && t < 16) t *= 2;
  return t;
}

std::vector<float> relayout_weights(const std::vector<float>& w, int cin, int cout, int tco, std::size_t co_stride,
                                    std::size_t ci_stride) {
  const int groups = (cout + tco - 1) / tco;
  std::vector<float> out(std::size_t(groups) * cin * 27 * tco, 0.f);
  for (int co = 0; co < cout; ++co) {
    const int g = co / tco, l = co % tco;
    for (int ci = 0; ci < cin; ++ci)
      for (int kzy = 0; kzy < 9; ++kzy)
        for (int kx = 0; kx < 3; ++kx)
          out[(((std::size_t(g) * 9 + kzy) * cin + ci) * 3 + kx) * tco + l] = w[co * co_stride + ci * ci_stride + kzy * 3 + kx];
  }
  return out;
}

std::vector<float> pad_bias(const std::vector<float>& b, int cout, int tco) {
  std::vector<float> out(std::size_t((cout + tco - 1) / tco) * tco, 0.f);
  std::copy(b.begin(), b.begin() + cout, out.begin());
  return out;
}

namespace {
std::string dims(int c, int d, int h, int w) {
  return std::to_string(c) + "x" + std::to_string(d) + "x" + std::to_string(h) + "x" + std::to_string(w);
}
}  // namespace

void check_view(const std::string& label, const char* what, const TensorView& v, int c, int d, int h, int w) {
  if (v.c != c || v.d != d || v.h != h || v.w != w)
    throw Error(ErrorCode::InvalidArgument,
                label + ": " + what + " is " + v.shape_string() + ", expected " + dims(c, d, h, w));
  if (!v.buffer || !(*v.buffer)())
    throw Error(ErrorCode::InvalidArgument, label + ": " + what + " (" + v.shape_string() + ") has no buffer");
  const std::size_t size = v.buffer->getInfo<CL_MEM_SIZE>() / sizeof(float);
  if (v.offset < 0 || std::size_t(v.offset) + v.elements() > size)
    throw Error(ErrorCode::InvalidArgument, label + ": " + what + " (" + v.shape_string() + " at offset " +
                                                std::to_string(v.offset) + ") does not fit in its buffer of " +
                                                std::to_string(size) + " floats");
  check_int_range(label, double(v.offset) + double(v.elements()));
}

void check_disjoint(const std::string& label, const char* what_a, const TensorView& a, const char* what_b,
                    const TensorView& b) {
  if ((*a.buffer)() != (*b.buffer)()) return;
  const std::size_t a0 = a.offset, a1 = a0 + a.elements(), b0 = b.offset, b1 = b0 + b.elements();
  if (a0 < b1 && b0 < a1)
    throw Error(ErrorCode::InvalidArgument, label + ": " + what_a + " (" + a.shape_string() + ") and " + what_b +
                                                " (" + b.shape_string() + ") overlap in the same buffer");
}

void check_int_range(const std::string& label, double n) {
  if (n > double(INT_MAX))
    throw Error(ErrorCode::InvalidArgument, label + ": a tensor of " + std::to_string(n) +
                                                " floats exceeds the int indexing of the kernels");
}

}  // namespace detail

using detail::check_view;

Conv3d::Conv3d(ocl::Runtime& rt, const Conv3dSpec& spec, const std::vector<float>& weights,
               const std::vector<float>& bias)
    : spec_(spec), weights_(weights), bias_(bias) {
  if (spec.cin <= 0 || spec.cout <= 0 || (spec.stride != 1 && spec.stride != 2))
    throw Error(ErrorCode::InvalidArgument, "Conv3d: bad spec cin " + std::to_string(spec.cin) + ", cout " +
                                                std::to_string(spec.cout) + ", stride " + std::to_string(spec.stride) +
                                                " (need cin, cout > 0 and stride 1 or 2)");
  const std::size_t nw = std::size_t(spec.cout) * spec.cin * 27;
  if (weights.size() != nw || bias.size() != std::size_t(spec.cout))
    throw Error(ErrorCode::InvalidArgument, "Conv3d " + std::to_string(spec.cin) + "->" + std::to_string(spec.cout) +
                                                ": got " + std::to_string(weights.size()) + " weights and " +
                                                std::to_string(bias.size()) + " biases, expected " +
                                                std::to_string(nw) + " and " + std::to_string(spec.cout));
  // Defaults, measured on PoCL's AVX-512 CPU device (tests "[tune]"): 2 float16 of output channels x 8
  // voxels along W = 16 accumulator registers; each broadcast input feeds 6 FMAs, each weight vector 8.
  // Wider tiles (20+ accumulators) spill and halve the speed. cout <= 16 uses one vector of the
  // narrowest width that covers it.
  const int tco = detail::default_tile_co(spec.cout);
  set_tiles(rt, tco, 8, spec.cout > 16 ? 2 : 1);
}

void Conv3d::set_tiles(ocl::Runtime& rt, int tile_co, int tile_w, int vectors) {
  if ((tile_co != 1 && tile_co != 2 && tile_co != 4 && tile_co != 8 && tile_co != 16) || tile_w < 1 || tile_w > 16 ||
      vectors < 1 || vectors > 4)
    throw Error(ErrorCode::InvalidArgument, "Conv3d: bad tiles " + std::to_string(tile_co) + " x " +
                                                std::to_string(tile_w) + " x " + std::to_string(vectors) +
                                                " (tile_co 1/2/4/8/16, tile_w 1..16, vectors 1..4)");
  tco_ = tile_co;
  tw_ = tile_w;
  nv_ = vectors;
  wt_buf_ = rt.upload(detail::relayout_weights(weights_, spec_.cin, spec_.cout, tco_ * nv_, std::size_t(spec_.cin) * 27, 27));
  bias_buf_ = rt.upload(detail::pad_bias(bias_, spec_.cout, tco_ * nv_));
  kernels_.clear();
}

std::size_t Conv3d::weight_bytes() const {
  const std::size_t g = std::size_t(tco_) * nv_;
  const std::size_t padded = (spec_.cout + g - 1) / g * g;
  return (padded * spec_.cin * 27 + padded) * sizeof(float);
}

cl::Kernel& Conv3d::kernel(ocl::Runtime& rt, bool residual, bool cost_volume) {
  const std::string opts = "-DTCO=" + std::to_string(tco_) + " -DTW=" + std::to_string(tw_) + " -DNV=" + std::to_string(nv_) +
                           " -DSTRIDE=" + std::to_string(spec_.stride) + " -DRELU=" + (spec_.relu ? "1" : "0") +
                           " -DRESIDUAL=" + (residual ? "1" : "0") + " -DCOST_VOLUME=" + (cost_volume ? "1" : "0");
  auto it = kernels_.find(opts);
  if (it == kernels_.end()) it = kernels_.emplace(opts, rt.kernel("conv3d", "conv3d", opts)).first;
  return it->second;
}

namespace {

// Arguments after (in, in_off, in2, in2_off) are shared by both entry points.
void enqueue_conv(ocl::Runtime& rt, cl::Kernel& k, const cl::Buffer& wt, const cl::Buffer& bias,
                  const TensorView* residual, const TensorView& out, int cin, int cout, int id, int ih, int iw,
                  int tco, int tw, const std::string& label) {
  k.setArg(4, wt);
  k.setArg(5, bias);
  k.setArg(6, residual ? *residual->buffer : *out.buffer);
  k.setArg(7, residual ? residual->offset : 0);
  k.setArg(8, *out.buffer);
  k.setArg(9, out.offset);
  const int args[] = {cin, cout, id, ih, iw, out.d, out.h, out.w};
  for (int i = 0; i < 8; ++i) k.setArg(10 + i, args[i]);
  const int groups = (cout + tco - 1) / tco;
  // NullRange: PoCL picks large work-groups; explicit row-shaped ones measured no faster (within 3%).
  rt.enqueue(k, cl::NDRange((out.w + tw - 1) / tw, out.h, std::size_t(out.d) * groups), cl::NullRange, label);
}

}  // namespace

void Conv3d::run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
                 const std::string& label) {
  const int od = out_size(in.d), oh = out_size(in.h), ow = out_size(in.w);
  if (in.d < 1 || in.h < 1 || in.w < 1)
    throw Error(ErrorCode::InvalidArgument, label + ": input is " + in.shape_string() + ", expected non-empty");
  check_view(label, "input", in, spec_.cin, in.d, in.h, in.w);
  check_view(label, "output", out, spec_.cout, od, oh, ow);
  if (residual) check_view(label, "residual", *residual, spec_.cout, od, oh, ow);
  detail::check_disjoint(label, "input", in, "output", out);
  cl::Kernel& k = kernel(rt, residual != nullptr, false);
  k.setArg(0, *in.buffer);
  k.setArg(1, in.offset);
  k.setArg(2, *in.buffer);
  k.setArg(3, in.offset);
  enqueue_conv(rt, k, wt_buf_, bias_buf_, residual, out, spec_.cin, spec_.cout, in.d, in.h, in.w, tco_ * nv_, tw_, label);
}

void Conv3d::run_cost_volume(ocl::Runtime& rt, const TensorView& left, const TensorView& right, int disparities,
                             const TensorView& out, const std::string& label) {
  if (spec_.stride != 1 || spec_.cin % 2 != 0)
    throw Error(ErrorCode::InvalidArgument, label + ": the cost-volume conv needs stride 1 and an even cin, got stride " +
                                                std::to_string(spec_.stride) + ", cin " + std::to_string(spec_.cin));
  if (disparities < 1 || left.h < 1 || left.w < 1)
    throw Error(ErrorCode::InvalidArgument, label + ": cost volume of " + std::to_string(disparities) +
                                                " disparities over " + left.shape_string() + " features is empty");
  const int c = spec_.cin / 2;
  check_view(label, "left features", left, c, 1, left.h, left.w);
  check_view(label, "right features", right, c, 1, left.h, left.w);
  check_view(label, "output", out, spec_.cout, disparities, left.h, left.w);
  detail::check_int_range(label, double(spec_.cin) * disparities * left.h * left.w);
  detail::check_disjoint(label, "left features", left, "output", out);
  detail::check_disjoint(label, "right features", right, "output", out);
  cl::Kernel& k = kernel(rt, false, true);
  k.setArg(0, *left.buffer);
  k.setArg(1, left.offset);
  k.setArg(2, *right.buffer);
  k.setArg(3, right.offset);
  enqueue_conv(rt, k, wt_buf_, bias_buf_, nullptr, out, spec_.cin, spec_.cout, disparities, left.h, left.w, tco_ * nv_, tw_,
               label);
}

}  // namespace psmnet::ops
