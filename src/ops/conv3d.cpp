#include "ops/conv3d.hpp"

#include <algorithm>
#include <climits>

#include "psmnet/error.hpp"

namespace psmnet::ops {

namespace detail {

int default_tile_co(int cout) {
  int t = 1;
  while (t < cout && t < 16) t *= 2;
  return t;
}

std::vector<float> relayout_weights(const std::vector<float>& w, int cin, int cout, int g, std::size_t co_stride,
                                    std::size_t ci_stride) {
  const int groups = (cout + g - 1) / g;
  std::vector<float> out(std::size_t(groups) * cin * 27 * g, 0.f);
  for (int co = 0; co < cout; ++co) {
    const std::size_t grp = co / g, l = co % g;
    for (int ci = 0; ci < cin; ++ci)
      for (int kzy = 0; kzy < 9; ++kzy)
        for (int kx = 0; kx < 3; ++kx)
          out[(((grp * 9 + kzy) * cin + ci) * 3 + kx) * g + l] = w[co * co_stride + ci * ci_stride + kzy * 3 + kx];
  }
  return out;
}

std::vector<float> pad_bias(const std::vector<float>& b, int cout, int g) {
  std::vector<float> out(std::size_t((cout + g - 1) / g) * g, 0.f);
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

void check_residual(const std::string& label, const TensorView& residual, const TensorView& out) {
  if ((*residual.buffer)() == (*out.buffer)() && residual.offset == out.offset) return;  // in place: fine
  check_disjoint(label, "residual", residual, "output", out);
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
  set_tiles(rt, default_tiles(spec));
}

Conv3dTiles Conv3d::default_tiles(const Conv3dSpec& spec) {
  // Measured on PoCL's AVX-512 CPU device (test "[tune]"), see the report in the commit log:
  // - stride 1: 2 float16 of output channels x 8 voxels along W = 16 accumulator registers; each broadcast
  //   input feeds 6 FMAs, each weight vector 8. 20+ accumulators spill and halve the speed.
  // - stride 2, cout > 32: 4 float16 x 4 voxels (stride 2 reuses each input along W less, so reuse it
  //   across more channels instead): ~220 vs ~180 GFLOP/s for 32->64 and 64->64.
  // - cout <= 4 at stride 1 (the 32->1 heads): the W-vector kernel, ~4x the scalar channel tile; each
  //   work-item walks 8 output planes so the input planes they share come from cache: 32->1 at 48x64x128
  //   9.6 ms vs 17.5 ms with one plane per work-item (4 planes 10.4, 16 10.5, all 48 12.2 ms).
  // - otherwise one vector of the narrowest width covering cout.
  Conv3dTiles t;
  if (spec.cout <= 4 && spec.stride == 1) {
    t.along_w = true;
    t.co = spec.cout;
    t.rows = 4;
    t.planes = 8;
    return t;
  }
  t.co = detail::default_tile_co(spec.cout);
  t.vectors = spec.cout <= 16 ? 1 : (spec.stride == 2 && spec.cout > 32 ? 4 : 2);
  t.w = t.vectors == 4 ? 4 : 8;
  return t;
}

void Conv3d::set_tiles(ocl::Runtime& rt, const Conv3dTiles& t) {
  const bool ok = t.along_w ? (t.co >= 1 && t.co <= 4 && t.rows >= 1 && t.rows <= 8 && t.planes >= 1 && t.planes <= 64)
                            : ((t.co == 1 || t.co == 2 || t.co == 4 || t.co == 8 || t.co == 16) && t.w >= 1 &&
                               t.w <= 16 && t.vectors >= 1 && t.vectors <= 4);
  if (!ok || (t.along_w && spec_.stride != 1))
    throw Error(ErrorCode::InvalidArgument,
                "Conv3d: bad tiles " + std::string(t.along_w ? "along W, " : "") + "co " + std::to_string(t.co) +
                    " vectors " + std::to_string(t.vectors) + " w " + std::to_string(t.w) + " rows " +
                    std::to_string(t.rows) +
                    " (channel vectors: co 1/2/4/8/16, vectors 1..4, w 1..16; along W: stride 1, co 1..4, rows 1..8)");
  tiles_ = t;
  const int g = t.along_w ? t.co : t.co * t.vectors;
  wt_buf_ = rt.upload(detail::relayout_weights(weights_, spec_.cin, spec_.cout, g, std::size_t(spec_.cin) * 27, 27));
  bias_buf_ = rt.upload(detail::pad_bias(bias_, spec_.cout, g));
  cv_wt_buf_ = cv_bias_buf_ = cl::Buffer();
  kernels_.clear();
}

std::size_t Conv3d::weight_bytes() const {
  const std::size_t g = tiles_.along_w ? tiles_.co : tiles_.co * tiles_.vectors;
  const std::size_t padded = (spec_.cout + g - 1) / g * g;
  return (padded * spec_.cin * 27 + padded) * sizeof(float);
}

void Conv3d::enqueue(ocl::Runtime& rt, const Conv3dTiles& t, const cl::Buffer& wt, const cl::Buffer& bias,
                     bool cost_volume, const TensorView& in, const TensorView& in2, int id, int ih, int iw,
                     const TensorView* residual, const TensorView& out, const std::string& label) {
  const char* name = t.along_w ? "conv3d_xvec" : "conv3d";
  std::string opts = "-DTCO=" + std::to_string(t.co) + " -DRELU=" + (spec_.relu ? "1" : "0") +
                     " -DRESIDUAL=" + (residual ? "1" : "0");
  if (t.along_w)
    opts += " -DXVEC=1 -DTH=" + std::to_string(t.rows) + " -DTZ=" + std::to_string(t.planes);
  else
    opts += " -DNV=" + std::to_string(t.vectors) + " -DTW=" + std::to_string(t.w) +
            " -DSTRIDE=" + std::to_string(spec_.stride) + " -DCOST_VOLUME=" + (cost_volume ? "1" : "0");
  const std::string key = std::string(name) + " " + opts;
  auto it = kernels_.find(key);
  if (it == kernels_.end()) it = kernels_.emplace(key, rt.kernel("conv3d", name, opts)).first;
  cl::Kernel& k = it->second;
  ocl::set_args(k, "conv3d " + label, *in.buffer, cl_int(in.offset), *in2.buffer, cl_int(in2.offset), wt, bias,
                residual ? *residual->buffer : *out.buffer, cl_int(residual ? residual->offset : 0), *out.buffer,
                cl_int(out.offset), cl_int(spec_.cin), cl_int(spec_.cout), cl_int(id), cl_int(ih), cl_int(iw),
                cl_int(out.d), cl_int(out.h), cl_int(out.w));
  if (t.along_w) {
    const std::size_t groups = (spec_.cout + t.co - 1) / t.co;
    const std::size_t zchunks = (out.d + t.planes - 1) / t.planes;
    rt.enqueue_fixed(k, cl::NDRange((out.w + 15) / 16, (out.h + t.rows - 1) / t.rows, zchunks * groups), label);
  } else {
    const std::size_t g = t.co * t.vectors, groups = (spec_.cout + g - 1) / g;
    rt.enqueue_fixed(k, cl::NDRange((out.w + t.w - 1) / t.w, out.h, out.d * groups), label);
  }
}

void Conv3d::run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
                 const std::string& label) {
  if (in.d < 1 || in.h < 1 || in.w < 1)
    throw Error(ErrorCode::InvalidArgument, label + ": input is " + in.shape_string() + ", expected non-empty");
  const int od = out_size(in.d), oh = out_size(in.h), ow = out_size(in.w);
  check_view(label, "input", in, spec_.cin, in.d, in.h, in.w);
  check_view(label, "output", out, spec_.cout, od, oh, ow);
  if (residual) {
    check_view(label, "residual", *residual, spec_.cout, od, oh, ow);
    detail::check_residual(label, *residual, out);
  }
  detail::check_disjoint(label, "input", in, "output", out);
  enqueue(rt, tiles_, wt_buf_, bias_buf_, false, in, in, in.d, in.h, in.w, residual, out, label);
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
  if (!tiles_.along_w) {
    enqueue(rt, tiles_, wt_buf_, bias_buf_, true, left, right, disparities, left.h, left.w, nullptr, out, label);
    return;
  }
  // The W-vector kernel has no cost-volume variant: use the channel-vector one with its own weight layout.
  if (!cv_wt_buf_()) {
    cv_tiles_ = default_tiles({spec_.cin, spec_.cout, 2, spec_.relu});  // stride 2 never picks along_w
    const int g = cv_tiles_.co * cv_tiles_.vectors;
    cv_wt_buf_ = rt.upload(detail::relayout_weights(weights_, spec_.cin, spec_.cout, g, std::size_t(spec_.cin) * 27, 27));
    cv_bias_buf_ = rt.upload(detail::pad_bias(bias_, spec_.cout, g));
  }
  enqueue(rt, cv_tiles_, cv_wt_buf_, cv_bias_buf_, true, left, right, disparities, left.h, left.w, nullptr, out, label);
}

}  // namespace psmnet::ops
