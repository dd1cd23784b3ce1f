#include "selftest/selftest.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <random>
#include <sstream>

#include "cl/runtime.hpp"
#include "ops/avg_pool.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv2d_winograd.hpp"
#include "ops/conv3d.hpp"
#include "ops/cost_volume.hpp"
#include "ops/cost_volume_split.hpp"
#include "ops/deconv3d.hpp"
#include "ops/disparity_regression.hpp"
#include "ops/preprocess.hpp"
#include "ops/random_vector.hpp"
#include "ops/upsample_bilinear.hpp"
#include "psmnet/error.hpp"
#include "selftest/references.hpp"

namespace psmnet::selftest {
namespace {

// Weights at PyTorch's init scale (1/sqrt(fan-in)), so outputs stay O(1) whatever the channel count.
std::vector<float> weights(std::size_t n, int fan_in, std::uint32_t seed) {
  const float s = 1.f / std::sqrt(float(fan_in));
  return random_vector(n, seed, -s, s);
}

// A device tensor made from host data (or zeros) and read back.
struct Tensor {
  cl::Buffer buffer;
  TensorView view;
  Tensor(ocl::Runtime& rt, const std::vector<float>& data, int c, int d, int h, int w)
      : buffer(rt.upload(data, CL_MEM_READ_WRITE)), view{&buffer, 0, c, d, h, w} {}
  Tensor(ocl::Runtime& rt, int c, int d, int h, int w)
      : Tensor(rt, std::vector<float>(std::size_t(c) * d * h * w, 0.f), c, d, h, w) {}
  Tensor(const Tensor&) = delete;
  std::vector<float> read(ocl::Runtime& rt) const {
    std::vector<float> out(view.elements());
    rt.read(buffer, 0, view.bytes(), out.data());
    return out;
  }
};

// The first line of an error (OpenCL build errors carry the log after it) plus the log's first
// "error" line, so a broken kernel is named with its reason on one line.
std::string short_error(const std::string& what) {
  std::istringstream in(what);
  std::string first, line;
  std::getline(in, first);
  while (std::getline(in, line))
    if (line.find("error") != std::string::npos) return first + " | " + line;
  return first;
}

// Compares got against the reference: max |got - want| <= rel * (1 + max |want|); NaN fails. The bounds
// (1e-5 for direct sums of float products, 1e-4 for Winograd) are those of the kernel tests: a few
// hundred float ulps, far below what a wrong index, sign or tap gives.
void compare_within(CheckResult& r, const std::vector<float>& got, const std::vector<float>& want, double tolerance);

void compare(CheckResult& r, const std::vector<float>& got, const std::vector<float>& want, double rel) {
  double max_ref = 0;
  for (float v : want) max_ref = std::max(max_ref, double(std::fabs(v)));
  compare_within(r, got, want, rel * (1 + max_ref));
}

// max |got - want| <= tolerance (an absolute bound); NaN fails.
void compare_within(CheckResult& r, const std::vector<float>& got, const std::vector<float>& want, double tolerance) {
  r.tolerance = tolerance;
  if (got.size() != want.size()) {
    r.problem = "produced " + std::to_string(got.size()) + " values, expected " + std::to_string(want.size());
    return;
  }
  std::size_t worst = 0;
  double max_err = 0;
  for (std::size_t i = 0; i < got.size(); ++i) {
    double e = std::fabs(double(got[i]) - double(want[i]));
    if (std::isnan(e)) e = INFINITY;
    if (e > max_err) max_err = e, worst = i;
  }
  r.max_error = max_err;
  r.pass = max_err <= r.tolerance;
  if (!r.pass) {
    std::ostringstream s;
    s << "max error " << max_err << " > tolerance " << r.tolerance << " at element " << worst << " (device "
      << got[worst] << ", reference " << want[worst] << ")";
    r.problem = s.str();
  }
}

using Check = std::function<void(ocl::Runtime&, CheckResult&)>;

struct Case {
  std::string name;
  Check run;
};

Case conv2d_case(const std::string& variant, ops::Conv2dSpec s, int h, int w, bool residual, std::uint32_t seed) {
  return {"conv2d.cl conv2d " + variant, [=](ocl::Runtime& rt, CheckResult& r) {
            auto in = random_vector(std::size_t(s.cin) * h * w, seed);
            auto wt = weights(std::size_t(s.cout) * s.cin * s.kernel * s.kernel, s.cin * s.kernel * s.kernel, seed + 1);
            auto b = random_vector(std::size_t(s.cout), seed + 2);
            ops::Conv2d conv(rt, s, wt, b);
            const int oh = conv.out_size(h), ow = conv.out_size(w);
            auto res = random_vector(std::size_t(s.cout) * oh * ow, seed + 3);
            int rh = 0, rw = 0;
            auto want = conv2d(in, s.cin, h, w, wt, b, s.cout, s.kernel, s.stride, s.pad, s.dilation,
                               residual ? &res : nullptr, s.relu, rh, rw);
            Tensor din(rt, in, s.cin, 1, h, w), dres(rt, res, s.cout, 1, oh, ow), dout(rt, s.cout, 1, oh, ow);
            conv.run(rt, din.view, dout.view, residual ? &dres.view : nullptr, "selftest conv2d");
            compare(r, dout.read(rt), want, 1e-5);
          }};
}

// transforms: the CPU form's (conv2d_winograd.cl) or the GPU form's (conv2d_winograd_px.cl), the same GEMM.
Case winograd_case(int dilation, std::uint32_t seed, ops::WinogradTransforms transforms = ops::WinogradTransforms::Vectors) {
  const bool px = transforms == ops::WinogradTransforms::Pixels;
  return {(px ? "conv2d_winograd_px.cl wino_input_px/wino_gemm/wino_output_px dilation "
              : "conv2d_winograd.cl wino_input/wino_gemm/wino_output dilation ") + std::to_string(dilation),
          [=](ocl::Runtime& rt, CheckResult& r) {
            ops::Conv2dSpec s{16, 16, 3, 1, dilation, dilation, true};
            const int h = 13, w = 21;
            auto in = random_vector(std::size_t(s.cin) * h * w, seed);
            auto wt = weights(std::size_t(s.cout) * s.cin * 9, s.cin * 9, seed + 1);
            auto b = random_vector(std::size_t(s.cout), seed + 2);
            ops::Conv2dWinograd conv(rt, s, wt, b, {}, ops::Conv2dWinograd::kWorkspaceBudget, transforms);
            const int oh = conv.out_size(h), ow = conv.out_size(w);
            auto res = random_vector(std::size_t(s.cout) * oh * ow, seed + 3);
            int rh = 0, rw = 0;
            auto want = conv2d(in, s.cin, h, w, wt, b, s.cout, 3, 1, s.pad, s.dilation, &res, true, rh, rw);
            Tensor din(rt, in, s.cin, 1, h, w), dres(rt, res, s.cout, 1, oh, ow), dout(rt, s.cout, 1, oh, ow);
            Tensor ws(rt, 1, 1, 1, int(conv.workspace_floats(oh, ow)));
            conv.run(rt, din.view, dout.view, &dres.view, ws.view, "selftest winograd");
            compare(r, dout.read(rt), want, 1e-4);  // F(4x4, 3x3) rounds more than the direct sum
          }};
}

Case conv3d_case(const std::string& variant, int cin, int cout, int stride, int d, int h, int w, bool residual,
                 std::uint32_t seed) {
  return {"conv3d.cl " + variant, [=](ocl::Runtime& rt, CheckResult& r) {
            auto in = random_vector(std::size_t(cin) * d * h * w, seed);
            auto wt = weights(std::size_t(cout) * cin * 27, cin * 27, seed + 1);
            auto b = random_vector(std::size_t(cout), seed + 2);
            ops::Conv3d conv(rt, {cin, cout, stride, true}, wt, b);
            const int od = conv.out_size(d), oh = conv.out_size(h), ow = conv.out_size(w);
            auto res = random_vector(std::size_t(cout) * od * oh * ow, seed + 3);
            auto want = conv3d(in, cin, d, h, w, wt, b, cout, stride, residual ? &res : nullptr, true);
            Tensor din(rt, in, cin, d, h, w), dres(rt, res, cout, od, oh, ow), dout(rt, cout, od, oh, ow);
            conv.run(rt, din.view, dout.view, residual ? &dres.view : nullptr, "selftest conv3d");
            compare(r, dout.read(rt), want, 1e-5);
          }};
}

// One tiny PSMNet-shaped chain on the device, every intermediate tensor staying there, against the same
// chain through the host references: two 13x30 BGR images -> preprocess (padded to 16x32) -> a shared 3x3
// stride-4 conv2d + ReLU (4 features at 4x8) -> conv3d reading the cost volume implicitly (D4 = 4) ->
// conv3d stride 2 -> deconv3d + residual -> the cout-1 conv3d head -> regression (16 px, confidence).
// Each stage is read back only after the whole chain ran; the first one off is named, so a kernel that is
// right alone but wrong in a chain (a view, an offset, a shape handed on) shows up here.
Case end_to_end_case() {
  return {"end-to-end (preprocess -> conv2d -> cost volume conv3d -> conv3d -> deconv3d -> head -> regression)",
          [](ocl::Runtime& rt, CheckResult& r) {
            const int h = 13, w = 30, c = 4, f = 8, d4 = 4;
            const ops::PaddedSize p = ops::Preprocess::padded_size(h, w);
            std::vector<std::uint8_t> bgr_l(std::size_t(h) * w * 3), bgr_r(bgr_l.size());
            std::mt19937 gen(200);
            for (auto& v : bgr_l) v = std::uint8_t(gen() & 255);
            for (auto& v : bgr_r) v = std::uint8_t(gen() & 255);
            const ops::Conv2dSpec fs{3, c, 3, 4, 1, 1, true};
            auto w2 = weights(std::size_t(c) * 3 * 9, 3 * 9, 201), b2 = random_vector(std::size_t(c), 202);
            auto wcv = weights(std::size_t(f) * 2 * c * 27, 2 * c * 27, 203), bcv = random_vector(std::size_t(f), 204);
            auto wdn = weights(std::size_t(f) * f * 27, f * 27, 205), bdn = random_vector(std::size_t(f), 206);
            auto wup = weights(std::size_t(f) * f * 27, f * 27, 207), bup = random_vector(std::size_t(f), 208);
            // The head's weights 7x the init scale, so the cost spans several units and the softmax is peaked
            // (a flat one would give ~7.5 px whatever the cost).
            auto whd = random_vector(std::size_t(f) * 27, 209, -0.5f, 0.5f), bhd = random_vector(1, 210);

            // The device chain.
            ops::Preprocess pre(rt);
            ops::Conv2d feature(rt, fs, w2, b2);
            ops::Conv3d cv_conv(rt, {2 * c, f, 1, true}, wcv, bcv), down(rt, {f, f, 2, true}, wdn, bdn),
                head(rt, {f, 1, 1, false}, whd, bhd);
            ops::Deconv3d up(rt, {f, f, true}, wup, bup);
            ops::DisparityRegression regression(rt, false);
            const int h4 = feature.out_size(p.hp), w4 = feature.out_size(p.wp);
            const int dd = down.out_size(d4), hd = down.out_size(h4), wd = down.out_size(w4);
            cl::Buffer img_l = rt.upload(bgr_l), img_r = rt.upload(bgr_r);
            Tensor in_l(rt, 3, 1, p.hp, p.wp), in_r(rt, 3, 1, p.hp, p.wp), feat_l(rt, c, 1, h4, w4),
                feat_r(rt, c, 1, h4, w4), vol(rt, f, d4, h4, w4), low(rt, f, dd, hd, wd), vol2(rt, f, d4, h4, w4),
                cost(rt, 1, d4, h4, w4), disp(rt, 1, 1, h, w), conf(rt, 1, 1, h, w);
            pre.run(rt, img_l, h, w, in_l.view, "selftest end-to-end preprocess");
            pre.run(rt, img_r, h, w, in_r.view, "selftest end-to-end preprocess");
            feature.run(rt, in_l.view, feat_l.view, nullptr, "selftest end-to-end conv2d");
            feature.run(rt, in_r.view, feat_r.view, nullptr, "selftest end-to-end conv2d");
            cv_conv.run_cost_volume(rt, feat_l.view, feat_r.view, d4, vol.view, "selftest end-to-end cost volume");
            down.run(rt, vol.view, low.view, nullptr, "selftest end-to-end conv3d");
            up.run(rt, low.view, vol2.view, &vol.view, "selftest end-to-end deconv3d");
            head.run(rt, vol2.view, cost.view, nullptr, "selftest end-to-end head");
            regression.run(rt, cost.view, 4 * d4, p.top_pad, disp.view, &conf.view, "selftest end-to-end regression");

            // The host chain, each stage from the previous host result.
            auto pre_l = preprocess(bgr_l, h, w, p.hp, p.wp), pre_r = preprocess(bgr_r, h, w, p.hp, p.wp);
            int rh = 0, rw = 0;
            auto fl = conv2d(pre_l, 3, p.hp, p.wp, w2, b2, c, 3, 4, 1, 1, nullptr, true, rh, rw);
            auto fr = conv2d(pre_r, 3, p.hp, p.wp, w2, b2, c, 3, 4, 1, 1, nullptr, true, rh, rw);
            auto v1 = conv3d(cost_volume(fl, fr, c, d4, rh, rw), 2 * c, d4, rh, rw, wcv, bcv, f, 1, nullptr, true);
            auto v2 = conv3d(v1, f, d4, rh, rw, wdn, bdn, f, 2, nullptr, true);
            auto v3 = deconv3d(v2, f, dd, hd, wd, wup, bup, f, &v1, true);
            auto c4 = conv3d(v3, f, d4, rh, rw, whd, bhd, 1, 1, nullptr, false);
            std::vector<float> want_disp, want_conf;
            disparity_regression(c4, d4, rh, rw, false, p.top_pad, h, w, want_disp, want_conf);

            // Stages in chain order: the first whose device output is off is the one named. Direct float
            // sums stay within the kernel checks' 1e-5 (relative to the stage's magnitude) over this short
            // chain; the disparity within 1e-3 px.
            struct Stage {
              const char* name;
              const Tensor& got;
              std::vector<float> want;
            };
            const Stage stages[] = {{"preprocess (left)", in_l, pre_l},
                                    {"preprocess (right)", in_r, pre_r},
                                    {"conv2d (left)", feat_l, fl},
                                    {"conv2d (right)", feat_r, fr},
                                    {"cost volume conv3d", vol, v1},
                                    {"conv3d stride 2", low, v2},
                                    {"deconv3d + residual", vol2, v3},
                                    {"head conv3d (cout 1)", cost, c4},
                                    {"regression confidence", conf, want_conf}};
            for (const Stage& s : stages) {
              compare(r, s.got.read(rt), s.want, 1e-5);
              if (!r.pass) {
                r.problem = std::string("stage ") + s.name + ": " + r.problem;
                return;
              }
            }
            compare_within(r, disp.read(rt), want_disp, 1e-3);
            if (!r.pass) r.problem = "stage regression disparity (px): " + r.problem;
          }};
}

std::vector<Case> cases() {
  std::vector<Case> c;
  c.push_back({"preprocess.cl preprocess", [](ocl::Runtime& rt, CheckResult& r) {
                 const int h = 21, w = 35;
                 const ops::PaddedSize p = ops::Preprocess::padded_size(h, w);
                 std::vector<std::uint8_t> bgr(std::size_t(h) * w * 3);
                 std::mt19937 gen(7);
                 for (auto& v : bgr) v = std::uint8_t(gen() & 255);
                 bgr[0] = 0, bgr[1] = 255;
                 ops::Preprocess pre(rt);
                 cl::Buffer img = rt.upload(bgr);
                 Tensor out(rt, 3, 1, p.hp, p.wp);
                 pre.run(rt, img, h, w, out.view, "selftest preprocess");
                 compare(r, out.read(rt), preprocess(bgr, h, w, p.hp, p.wp), 1e-5);
               }});
  // The feature net's shapes: 3x3 stride 1 (+ residual, ReLU), stride 2, 1x1, dilation 2.
  c.push_back(conv2d_case("3x3 stride 1", {3, 16, 3, 1, 1, 1, true}, 11, 19, true, 10));
  c.push_back(conv2d_case("3x3 stride 2", {8, 8, 3, 2, 1, 1, true}, 12, 17, false, 20));
  c.push_back(conv2d_case("1x1", {16, 8, 1, 1, 1, 0, false}, 9, 13, false, 30));
  c.push_back(conv2d_case("3x3 dilation 2", {8, 8, 3, 1, 2, 2, true}, 10, 14, true, 40));
  c.push_back(winograd_case(1, 50));
  c.push_back(winograd_case(2, 60));
  c.push_back(winograd_case(1, 50, ops::WinogradTransforms::Pixels));
  c.push_back(winograd_case(2, 60, ops::WinogradTransforms::Pixels));
  c.push_back({"pool.cl avg_pool2d k 8", [](ocl::Runtime& rt, CheckResult& r) {
                 const int ch = 2, h = 20, w = 36, k = 8;
                 auto in = random_vector(std::size_t(ch) * h * w, 70);
                 ops::AvgPool2d pool(rt, k);
                 Tensor din(rt, in, ch, 1, h, w), dout(rt, ch, 1, h / k, w / k);
                 pool.run(rt, din.view, dout.view, "selftest avg_pool");
                 compare(r, dout.read(rt), avg_pool(in, ch, h, w, k), 1e-5);
               }});
  for (bool align : {false, true})
    c.push_back({std::string("upsample.cl upsample_bilinear align_corners ") + (align ? "true" : "false"),
                 [align](ocl::Runtime& rt, CheckResult& r) {
                   const int ch = 3, h = 5, w = 7, oh = 12, ow = 17;
                   auto in = random_vector(std::size_t(ch) * h * w, 80);
                   ops::UpsampleBilinear up(rt, align);
                   Tensor din(rt, in, ch, 1, h, w), dout(rt, ch, 1, oh, ow);
                   up.run(rt, din.view, dout.view, "selftest upsample");
                   compare(r, dout.read(rt), upsample_bilinear(in, ch, h, w, oh, ow, align), 1e-5);
                 }});
  c.push_back({"cost_volume.cl cost_volume", [](ocl::Runtime& rt, CheckResult& r) {
                 const int ch = 4, disp = 6, h = 5, w = 19;
                 auto left = random_vector(std::size_t(ch) * h * w, 90), right = random_vector(std::size_t(ch) * h * w, 91);
                 ops::CostVolume cv(rt);
                 Tensor dl(rt, left, ch, 1, h, w), dr(rt, right, ch, 1, h, w), dout(rt, 2 * ch, disp, h, w);
                 cv.run(rt, dl.view, dr.view, dout.view, "selftest cost_volume");
                 compare(r, dout.read(rt), cost_volume(left, right, ch, disp, h, w), 0.0);  // a copy: exact
               }});
  // The 3D net: channel-vector tiles at stride 1 and 2, the W-vector kernel (cout <= 4), and dres0 reading
  // the cost volume implicitly from the features.
  c.push_back(conv3d_case("conv3d stride 1", 8, 16, 1, 4, 5, 9, true, 100));
  c.push_back(conv3d_case("conv3d stride 2", 8, 16, 2, 5, 6, 7, false, 110));
  c.push_back(conv3d_case("conv3d_xvec (cout 1)", 8, 1, 1, 3, 4, 20, true, 120));
  c.push_back({"conv3d.cl conv3d from the features (implicit cost volume)", [](ocl::Runtime& rt, CheckResult& r) {
                 const int ch = 4, disp = 6, h = 4, w = 15, cout = 8;
                 auto left = random_vector(std::size_t(ch) * h * w, 130), right = random_vector(std::size_t(ch) * h * w, 131);
                 auto wt = weights(std::size_t(cout) * 2 * ch * 27, 2 * ch * 27, 132);
                 auto b = random_vector(std::size_t(cout), 133);
                 ops::Conv3d conv(rt, {2 * ch, cout, 1, true}, wt, b);
                 auto want = conv3d(cost_volume(left, right, ch, disp, h, w), 2 * ch, disp, h, w, wt, b, cout, 1, nullptr, true);
                 Tensor dl(rt, left, ch, 1, h, w), dr(rt, right, ch, 1, h, w), dout(rt, cout, disp, h, w);
                 conv.run_cost_volume(rt, dl.view, dr.view, disp, dout.view, "selftest conv3d cost volume");
                 compare(r, dout.read(rt), want, 1e-5);
               }});
  // dres0 as the network runs it: two 2D convs (conv2d.cl) and the edge columns and combine of
  // cost_volume_split.cl; W = 21 holds a full 16-wide strip, the x = d boundary and a row tail.
  c.push_back({"cost_volume_split.cl cvs_edges/cvs_combine (cost-volume conv by linearity)",
               [](ocl::Runtime& rt, CheckResult& r) {
                 const int ch = 4, disp = 6, h = 4, w = 21, cout = 8;
                 auto left = random_vector(std::size_t(ch) * h * w, 134), right = random_vector(std::size_t(ch) * h * w, 135);
                 auto wt = weights(std::size_t(cout) * 2 * ch * 27, 2 * ch * 27, 136);
                 auto b = random_vector(std::size_t(cout), 137);
                 ops::CostVolumeSplit conv(rt, {2 * ch, cout, 1, true}, wt, b);
                 auto want = conv3d(cost_volume(left, right, ch, disp, h, w), 2 * ch, disp, h, w, wt, b, cout, 1, nullptr, true);
                 Tensor dl(rt, left, ch, 1, h, w), dr(rt, right, ch, 1, h, w), dout(rt, cout, disp, h, w);
                 Tensor ws(rt, 1, 1, 1, int(ops::CostVolumeSplit::workspace_floats(conv.spec(), h, w, disp)));
                 conv.run(rt, dl.view, dr.view, disp, dout.view, ws.view, "selftest cost volume split");
                 compare(r, dout.read(rt), want, 1e-5);
               }});
  for (bool residual : {true, false})
    // The hourglass's deconvs: with the fused residual + ReLU, and plain.
    c.push_back({std::string("deconv3d.cl deconv3d") + (residual ? " + residual, ReLU" : ""),
                 [residual](ocl::Runtime& rt, CheckResult& r) {
                   const int cin = 8, cout = 4, d = 3, h = 4, w = 5;
                   auto in = random_vector(std::size_t(cin) * d * h * w, 140);
                   auto wt = weights(std::size_t(cin) * cout * 27, cin * 27, 141);
                   auto b = random_vector(std::size_t(cout), 142);
                   auto res = random_vector(std::size_t(cout) * 8 * d * h * w, 143);
                   ops::Deconv3d deconv(rt, {cin, cout, residual}, wt, b);
                   auto want = deconv3d(in, cin, d, h, w, wt, b, cout, residual ? &res : nullptr, residual);
                   Tensor din(rt, in, cin, d, h, w), dres(rt, res, cout, 2 * d, 2 * h, 2 * w),
                       dout(rt, cout, 2 * d, 2 * h, 2 * w);
                   deconv.run(rt, din.view, dout.view, residual ? &dres.view : nullptr, "selftest deconv3d");
                   compare(r, dout.read(rt), want, 1e-5);
                 }});
  for (bool align : {false, true})
    c.push_back({std::string("regression.cl disparity_regression(_conf) align_corners ") + (align ? "true" : "false"),
                 [align](ocl::Runtime& rt, CheckResult& r) {
                   const int d4 = 4, h4 = 3, w4 = 5, top_pad = 2, out_h = 10, out_w = 18;
                   auto cost = random_vector(std::size_t(d4) * h4 * w4, 150, -4.f, 4.f);
                   std::vector<float> want_disp, want_conf;
                   disparity_regression(cost, d4, h4, w4, align, top_pad, out_h, out_w, want_disp, want_conf);
                   ops::DisparityRegression head(rt, align);
                   Tensor dc(rt, cost, 1, d4, h4, w4), disp(rt, 1, 1, out_h, out_w), conf(rt, 1, 1, out_h, out_w),
                       disp_only(rt, 1, 1, out_h, out_w);
                   head.run(rt, dc.view, 4 * d4, top_pad, disp.view, &conf.view, "selftest regression");
                   head.run(rt, dc.view, 4 * d4, top_pad, disp_only.view, nullptr, "selftest regression");
                   // disparities below 16 px: 1.6e-4 px is a few float ulps of a 16-term weighted mean
                   compare(r, disp.read(rt), want_disp, 1e-5);
                   if (!r.pass) return;
                   std::vector<float> both = disp_only.read(rt), conf_got = conf.read(rt);
                   both.insert(both.end(), conf_got.begin(), conf_got.end());
                   std::vector<float> want = want_disp;
                   want.insert(want.end(), want_conf.begin(), want_conf.end());
                   compare(r, both, want, 1e-5);
                 }});
  c.push_back({"peak.cl fma_peak", [](ocl::Runtime& rt, CheckResult& r) {
                 const int items = 4, iters = 200, nacc = 8;
                 const float a = 0.999f, b = 1e-3f;
                 cl::Kernel k = rt.kernel("peak", "fma_peak", "-DNACC=" + std::to_string(nacc));
                 cl::Buffer out = rt.alloc(items * sizeof(float));
                 ocl::set_args(k, "fma_peak", out, cl_int(iters), a, b);
                 rt.enqueue(k, cl::NDRange(items), cl::NullRange, "selftest fma_peak");
                 std::vector<float> got(items), want(items);
                 rt.read(out, 0, items * sizeof(float), got.data());
                 for (int i = 0; i < items; ++i) want[std::size_t(i)] = fma_peak(i, iters, a, b, nacc);
                 compare(r, got, want, 1e-5);
               }});
  c.push_back(end_to_end_case());
  return c;
}

}  // namespace

bool DeviceReport::pass() const {
  return problem.empty() && std::all_of(checks.begin(), checks.end(), [](const CheckResult& c) { return c.pass; });
}

std::vector<DeviceReport> run(const std::string& selector,
                              const std::function<void(const DeviceReport&, const CheckResult&)>& progress) {
  std::vector<std::string> selectors;
  if (selector == "all") {
    for (const auto& d : ocl::list_devices()) selectors.push_back(std::to_string(d.index));
    if (selectors.empty()) throw Error(ErrorCode::Device, "no OpenCL device found (is pocl-opencl-icd installed?)");
  } else {
    selectors.push_back(selector);
  }
  std::vector<DeviceReport> reports;
  for (const std::string& sel : selectors) {
    DeviceReport rep;
    std::unique_ptr<ocl::Runtime> rt;
    try {
      rt = std::make_unique<ocl::Runtime>(sel);
      rep.device = std::to_string(rt->info().index) + ": " + rt->info().platform + " / " + rt->info().name;
    } catch (const Error& e) {
      if (selector != "all") throw;  // a selector that names no device is the user's error
      rep.device = sel;
      rep.problem = short_error(e.what());
      reports.push_back(rep);
      continue;
    }
    for (const Case& c : cases()) {
      CheckResult r;
      r.name = c.name;
      try {
        c.run(*rt, r);
      } catch (const Error& e) {
        r.pass = false;
        r.problem = short_error(e.what());
      } catch (const std::exception& e) {
        r.pass = false;
        r.problem = short_error(e.what());
      }
      rep.checks.push_back(r);
      if (progress) progress(rep, r);
    }
    rep.build_seconds = rt->build_seconds();
    reports.push_back(rep);
  }
  return reports;
}

}  // namespace psmnet::selftest
