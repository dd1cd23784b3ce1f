// Kernel microbenchmarks (Google Benchmark): every op of the stackhourglass model at its real shapes for a
// 256x512 input and max disparity 192 (features 32 x 64 x 128, cost volume over 48 disparities).
//
// Time is the device time of the op's kernels from OpenCL profiling events (manual time), not wall clock.
// Counters per benchmark:
//   GFLOP/s      direct-algorithm FLOPs (multiply-add = 2) per second, the graph's own counts (graph::Node::flops);
//                absent for ops without arithmetic worth counting (upsample, preprocess)
//   GB/s         (inputs + outputs + weights) bytes per second: the minimum traffic, each byte once
//   others_busy  fraction of all CPUs that OTHER processes kept busy while it ran (the machine may be shared)
//
//   ./build/benchmarks/psmnet-kernel-bench --benchmark_min_time=0.2
//   ./build/benchmarks/psmnet-kernel-bench --benchmark_filter='^conv3d/'
// Exit status 1 when no benchmark matched the filter or one failed (the CTest smoke test relies on it).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "bench_util.hpp"
#include "cl/runtime.hpp"
#include "ops/avg_pool.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv2d_winograd.hpp"
#include "ops/cost_volume.hpp"
#include "ops/cost_volume_split.hpp"
#include "ops/conv3d.hpp"
#include "ops/conv3d_winograd.hpp"
#include "ops/deconv3d.hpp"
#include "ops/disparity_regression.hpp"
#include "ops/preprocess.hpp"
#include "ops/random_vector.hpp"
#include "ops/tensor.hpp"
#include "ops/upsample_bilinear.hpp"

namespace {

using namespace psmnet;

// PSMNet stackhourglass at 256x512, max disparity 192.
constexpr int kH = 256, kW = 512, kMaxDisp = 192;
constexpr int kH4 = kH / 4, kW4 = kW / 4, kD4 = kMaxDisp / 4;  // 64 x 128, 48 disparities

bool g_failed = false;  // some benchmark hit an error (SkipWithError)

// One profiling runtime for the whole binary, so program builds are shared between benchmarks.
ocl::Runtime& runtime() {
  static ocl::Runtime rt("", /*profiling=*/true);
  return rt;
}

// A device tensor with random contents (or uninitialised, for outputs) and its view.
struct Tensor {
  cl::Buffer buf;
  TensorView view;
  Tensor(ocl::Runtime& rt, int c, int d, int h, int w, std::uint32_t seed) {
    const std::size_t n = std::size_t(c) * d * h * w;
    buf = seed ? rt.upload(random_vector(n, seed), CL_MEM_READ_WRITE) : rt.alloc(n * sizeof(float));
    view = TensorView{&buf, 0, c, d, h, w};
  }
  Tensor(const Tensor&) = delete;  // view points at buf
  Tensor& operator=(const Tensor&) = delete;
  double bytes() const { return double(view.bytes()); }
};

// One prepared op: its buffers and one enqueue of its kernel(s).
struct Bench {
  virtual ~Bench() = default;
  virtual void enqueue(ocl::Runtime& rt) = 0;
  double flops = 0;   // 0: no GFLOP/s counter
  double bytes = 0;   // inputs + outputs + weights
  std::string label;  // the tile or variant actually used
};
using Factory = std::function<std::unique_ptr<Bench>(ocl::Runtime&)>;

// Logical weight + bias bytes (PyTorch layout, no tile padding), as graph::Node::bytes counts them.
double weight_bytes(double weights, int cout) { return (weights + cout) * sizeof(float); }

// ---- conv2d ------------------------------------------------------------------------------------------------

struct Conv2dBench : Bench {
  ops::Conv2d conv;
  Tensor in, out;
  Conv2dBench(ocl::Runtime& rt, const ops::Conv2dSpec& s, int h, int w)
      : conv(rt, s, random_vector(std::size_t(s.cout) * s.cin * s.kernel * s.kernel, 1, -0.1f, 0.1f),
             random_vector(s.cout, 2)),
        in(rt, s.cin, 1, h, w, 3),
        out(rt, s.cout, 1, conv.out_size(h), conv.out_size(w), 0) {
    flops = conv.flops(out.view.h, out.view.w);
    bytes = in.bytes() + out.bytes() + weight_bytes(double(s.cout) * s.cin * s.kernel * s.kernel, s.cout);
    label = "co" + std::to_string(conv.tiles().co) + " px" + std::to_string(conv.tiles().px);
  }
  void enqueue(ocl::Runtime& rt) override { conv.run(rt, in.view, out.view, nullptr, "conv2d"); }
};

// The same 3x3 stride-1 layers as Winograd F(4x4, 3x3); the workspace is a buffer of its own here (the
// network plans it in the arena). FLOPs are the direct convolution's, so GFLOP/s compare with conv2d's.
struct Conv2dWinogradBench : Bench {
  ops::Conv2dWinograd conv;
  Tensor in, out;
  cl::Buffer ws_buffer;
  TensorView ws;
  Conv2dWinogradBench(ocl::Runtime& rt, const ops::Conv2dSpec& s, int h, int w)
      : conv(rt, s, random_vector(std::size_t(s.cout) * s.cin * 9, 1, -0.1f, 0.1f), random_vector(s.cout, 2)),
        in(rt, s.cin, 1, h, w, 3),
        out(rt, s.cout, 1, conv.out_size(h), conv.out_size(w), 0) {
    const std::size_t n = conv.workspace_floats(out.view.h, out.view.w);
    ws_buffer = rt.alloc(n * sizeof(float));
    ws = TensorView{&ws_buffer, 0, int(n), 1, 1, 1};
    flops = conv.flops(out.view.h, out.view.w);
    bytes = in.bytes() + out.bytes() + weight_bytes(double(s.cout) * s.cin * 9, s.cout);
    label = "F(4x4,3x3) co" + std::to_string(conv.tiles().co) + " nt" + std::to_string(conv.tiles().nt);
  }
  void enqueue(ocl::Runtime& rt) override { conv.run(rt, in.view, out.view, nullptr, ws, "conv2d_winograd"); }
};

ops::Conv2dSpec conv2d_spec(int cin, int cout, int kernel, int stride, int dilation) {
  ops::Conv2dSpec s;
  s.cin = cin, s.cout = cout, s.kernel = kernel, s.stride = stride, s.dilation = dilation;
  s.pad = kernel == 1 ? 0 : dilation;  // as the architecture pads
  s.relu = true;
  return s;
}

// ---- conv3d / deconv3d -------------------------------------------------------------------------------------

std::vector<float> conv3d_weights(int cout, int cin, std::uint32_t seed) {
  const float s = 1.f / std::sqrt(float(cin * 27));
  return random_vector(std::size_t(cout) * cin * 27, seed, -s, s);
}

std::string conv3d_label(const ops::Conv3dTiles& t) {
  return t.along_w ? "W-vec co" + std::to_string(t.co) + " rows" + std::to_string(t.rows)
                   : "C-vec co" + std::to_string(t.co) + "x" + std::to_string(t.vectors) + " w" + std::to_string(t.w);
}

struct Conv3dBench : Bench {
  ops::Conv3d conv;
  Tensor in, out;
  Conv3dBench(ocl::Runtime& rt, int cin, int cout, int stride, bool relu, int d, int h, int w)
      : conv(rt, {cin, cout, stride, relu}, conv3d_weights(cout, cin, 1), random_vector(cout, 2)),
        in(rt, cin, d, h, w, 3),
        out(rt, cout, conv.out_size(d), conv.out_size(h), conv.out_size(w), 0) {
    flops = conv.flops(out.view.d, out.view.h, out.view.w);
    bytes = in.bytes() + out.bytes() + weight_bytes(double(cout) * cin * 27, cout);
    label = conv3d_label(conv.tiles());
  }
  void enqueue(ocl::Runtime& rt) override { conv.run(rt, in.view, out.view, nullptr, "conv3d"); }
};

// The same stride-1 layers as Winograd F(4x4, 3x3) over H x W (ops::Conv3dWinograd); direct-convolution
// FLOPs, so GFLOP/s compare with conv3d's. The workspace is a buffer of its own (the network plans it).
struct Conv3dWinogradBench : Bench {
  ops::Conv3dWinograd conv;
  Tensor in, out;
  cl::Buffer ws_buffer;
  TensorView ws;
  Conv3dWinogradBench(ocl::Runtime& rt, int cin, int cout, bool relu, int d, int h, int w, int ranges,
                      ops::WinogradTiles tiles = {})
      : conv(rt, {cin, cout, 1, relu}, conv3d_weights(cout, cin, 1), random_vector(cout, 2), ranges, tiles),
        in(rt, cin, d, h, w, 3),
        out(rt, cout, d, h, w, 0) {
    const std::size_t n = conv.workspace_floats(h, w);
    ws_buffer = rt.alloc(n * sizeof(float));
    ws = TensorView{&ws_buffer, 0, int(n), 1, 1, 1};
    flops = conv.flops(d, h, w);
    bytes = in.bytes() + out.bytes() + weight_bytes(double(cout) * cin * 27, cout);
    label = "F(4x4,3x3) depth ranges " + std::to_string(conv.depth_ranges(h, w)) + " co" + std::to_string(conv.tiles().co) +
            " nt" + std::to_string(conv.tiles().nt);
  }
  void enqueue(ocl::Runtime& rt) override { conv.run(rt, in.view, out.view, nullptr, ws, "conv3d_winograd"); }
};

// dres0's first conv: 64 -> 32 over the (never materialised) cost volume of the 32-channel features.
struct CostVolumeConv3dBench : Bench {
  ops::Conv3d conv;
  Tensor left, right, out;
  CostVolumeConv3dBench(ocl::Runtime& rt, int c, int cout, int disparities, int h, int w)
      : conv(rt, {2 * c, cout, 1, true}, conv3d_weights(cout, 2 * c, 1), random_vector(cout, 2)),
        left(rt, c, 1, h, w, 3),
        right(rt, c, 1, h, w, 4),
        out(rt, cout, disparities, h, w, 0) {
    flops = conv.flops(disparities, h, w);
    bytes = left.bytes() + right.bytes() + out.bytes() + weight_bytes(double(cout) * 2 * c * 27, cout);
    label = "implicit volume";
  }
  void enqueue(ocl::Runtime& rt) override {
    conv.run_cost_volume(rt, left.view, right.view, out.view.d, out.view, "cost volume conv3d");
  }
};

// The same conv by linearity (ops::CostVolumeSplit, what the network runs): two 2D convs + edges + combine.
struct CostVolumeSplitBench : Bench {
  ops::CostVolumeSplit conv;
  Tensor left, right, out;
  cl::Buffer ws_buffer;
  TensorView ws;
  CostVolumeSplitBench(ocl::Runtime& rt, int c, int cout, int disparities, int h, int w)
      : conv(rt, {2 * c, cout, 1, true}, conv3d_weights(cout, 2 * c, 1), random_vector(cout, 2)),
        left(rt, c, 1, h, w, 3),
        right(rt, c, 1, h, w, 4),
        out(rt, cout, disparities, h, w, 0) {
    const std::size_t n = ops::CostVolumeSplit::workspace_floats(conv.spec(), h, w, disparities);
    ws_buffer = rt.alloc(n * sizeof(float));
    ws = TensorView{&ws_buffer, 0, int(n), 1, 1, 1};
    flops = conv.flops(disparities, h, w);
    bytes = left.bytes() + right.bytes() + out.bytes() + weight_bytes(double(cout) * 2 * c * 27, cout);
    label = "split by linearity";
  }
  void enqueue(ocl::Runtime& rt) override {
    conv.run(rt, left.view, right.view, out.view.d, out.view, ws, "cost volume split");
  }
};

// The same conv the way PyTorch runs it: the 64 x D/4 x H/4 x W/4 cost volume built explicitly
// (kernels/cost_volume.cl), then an ordinary 3D conv over it: what the implicit read above saves.
struct ExplicitCostVolumeConv3dBench : Bench {
  ops::CostVolume volume;
  ops::Conv3d conv;
  Tensor left, right, cost, out;
  ExplicitCostVolumeConv3dBench(ocl::Runtime& rt, int c, int cout, int disparities, int h, int w)
      : volume(rt),
        conv(rt, {2 * c, cout, 1, true}, conv3d_weights(cout, 2 * c, 1), random_vector(cout, 2)),
        left(rt, c, 1, h, w, 3),
        right(rt, c, 1, h, w, 4),
        cost(rt, 2 * c, disparities, h, w, 0),
        out(rt, cout, disparities, h, w, 0) {
    flops = conv.flops(disparities, h, w);
    bytes = left.bytes() + right.bytes() + 2 * cost.bytes() + out.bytes() + weight_bytes(double(cout) * 2 * c * 27, cout);
    label = "explicit volume + " + conv3d_label(conv.tiles());
  }
  void enqueue(ocl::Runtime& rt) override {
    volume.run(rt, left.view, right.view, cost.view, "cost volume");
    conv.run(rt, cost.view, out.view, nullptr, "conv3d");
  }
};

// Every deconv of the hourglass adds a residual (presqu/pre, or cost0); so does the benchmark.
struct Deconv3dBench : Bench {
  ops::Deconv3d deconv;
  Tensor in, residual, out;
  Deconv3dBench(ocl::Runtime& rt, int cin, int cout, bool relu, int d, int h, int w)
      : deconv(rt, {cin, cout, relu}, conv3d_weights(cin, cout, 1), random_vector(cout, 2)),
        in(rt, cin, d, h, w, 3),
        residual(rt, cout, 2 * d, 2 * h, 2 * w, 4),
        out(rt, cout, 2 * d, 2 * h, 2 * w, 0) {
    flops = deconv.flops(d, h, w);
    bytes = in.bytes() + residual.bytes() + out.bytes() + weight_bytes(double(cin) * cout * 27, cout);
    const auto& t = deconv.tiles();
    label = "co" + std::to_string(t.co) + "x" + std::to_string(t.vectors) + " x" + std::to_string(t.x);
  }
  void enqueue(ocl::Runtime& rt) override { deconv.run(rt, in.view, out.view, &residual.view, "deconv3d"); }
};

// ---- SPP, head, preprocessing ------------------------------------------------------------------------------

struct AvgPoolBench : Bench {
  ops::AvgPool2d pool;
  Tensor in, out;
  AvgPoolBench(ocl::Runtime& rt, int k, int c, int h, int w)
      : pool(rt, k), in(rt, c, 1, h, w, 3), out(rt, c, 1, pool.out_size(h), pool.out_size(w), 0) {
    flops = double(c) * h * w;  // one add per input element (graph::Node::flops)
    bytes = in.bytes() + out.bytes();
  }
  void enqueue(ocl::Runtime& rt) override { pool.run(rt, in.view, out.view, "avg_pool"); }
};

struct UpsampleBench : Bench {
  ops::UpsampleBilinear up;
  Tensor in, out;
  UpsampleBench(ocl::Runtime& rt, int c, int h, int w, int oh, int ow)
      : up(rt, /*align_corners=*/false), in(rt, c, 1, h, w, 3), out(rt, c, 1, oh, ow, 0) {
    bytes = in.bytes() + out.bytes();
  }
  void enqueue(ocl::Runtime& rt) override { up.run(rt, in.view, out.view, "upsample_bilinear"); }
};

struct RegressionBench : Bench {
  ops::DisparityRegression reg;
  Tensor cost, disparity;
  RegressionBench(ocl::Runtime& rt, int d4, int h4, int w4)
      : reg(rt, /*align_corners=*/false), cost(rt, 1, d4, h4, w4, 3), disparity(rt, 1, 1, 4 * h4, 4 * w4, 0) {
    flops = 4.0 * (4 * d4) * (4 * h4) * (4 * w4);  // graph::Node::flops: 4 per full-resolution voxel
    bytes = cost.bytes() + disparity.bytes();
    label = "vec" + std::to_string(reg.vec());
  }
  void enqueue(ocl::Runtime& rt) override {
    reg.run(rt, cost.view, 4 * cost.view.d, /*top_pad=*/0, disparity.view, nullptr, "disparity_regression");
  }
};

struct PreprocessBench : Bench {
  ops::Preprocess pre;
  cl::Buffer bgr8;
  Tensor out;
  int h, w;
  PreprocessBench(ocl::Runtime& rt, int h_, int w_)
      : pre(rt), out(rt, 3, 1, ops::Preprocess::padded_size(h_, w_).hp, ops::Preprocess::padded_size(h_, w_).wp, 0),
        h(h_), w(w_) {
    std::vector<std::uint8_t> img(std::size_t(h) * w * 3);
    std::mt19937 gen(3);
    for (auto& b : img) b = std::uint8_t(gen());
    bgr8 = rt.upload(img);
    bytes = double(img.size()) + out.bytes() + 3 * 256 * sizeof(float);  // + the value table
  }
  void enqueue(ocl::Runtime& rt) override { pre.run(rt, bgr8, h, w, out.view, "preprocess"); }
};

// ---- the harness -------------------------------------------------------------------------------------------

double device_seconds(ocl::Runtime& rt) {
  double s = 0;
  for (auto& p : rt.take_profile())
    s += 1e-9 * double(p.event.getProfilingInfo<CL_PROFILING_COMMAND_END>() -
                       p.event.getProfilingInfo<CL_PROFILING_COMMAND_START>());
  return s;
}

void run_bench(benchmark::State& state, const Factory& make) {
  ocl::Runtime& rt = runtime();
  std::unique_ptr<Bench> b;
  try {
    b = make(rt);
    b->enqueue(rt);  // warm-up: kernel builds, first touch of the buffers
    rt.finish();
    rt.take_profile();
  } catch (const std::exception& e) {
    g_failed = true;
    state.SkipWithError(e.what());
    return;
  }
  const test::CpuClock c0 = test::CpuClock::now();
  double seconds = 0;  // device time of all iterations
  for (auto _ : state) {
    try {
      b->enqueue(rt);
      rt.finish();
      const double t = device_seconds(rt);
      seconds += t;
      state.SetIterationTime(t);
    } catch (const std::exception& e) {
      g_failed = true;
      state.SkipWithError(e.what());
      break;
    }
  }
  const test::CpuClock c1 = test::CpuClock::now();
  const double span = c1.total - c0.total;
  const double others = span > 0 ? std::max(0.0, (c1.busy - c0.busy) - (c1.own - c0.own)) / span : 0.0;
  // Rates computed here rather than with Counter::kIsRate, which would print "GFLOP/s=.../s".
  if (seconds <= 0) return;
  const double n = double(state.iterations());
  if (b->flops > 0) state.counters["GFLOP/s"] = b->flops * n / seconds * 1e-9;
  state.counters["GB/s"] = b->bytes * n / seconds * 1e-9;
  state.counters["others_busy"] = others;
  if (!b->label.empty()) state.SetLabel(b->label);
}

template <typename T, typename... Args>
void add(const std::string& name, Args... args) {
  Factory make = [=](ocl::Runtime& rt) -> std::unique_ptr<Bench> { return std::make_unique<T>(rt, args...); };
  benchmark::RegisterBenchmark(name.c_str(), [make](benchmark::State& s) { run_bench(s, make); })
      ->UseManualTime()
      ->Unit(benchmark::kMillisecond);
}

std::string dims(int d, int h, int w) { return std::to_string(d) + "x" + std::to_string(h) + "x" + std::to_string(w); }
std::string dims(int h, int w) { return std::to_string(h) + "x" + std::to_string(w); }
std::string chans(int cin, int cout) { return std::to_string(cin) + "x" + std::to_string(cout); }

void register_all() {
  // conv2d: name conv2d/<cin>x<cout>/<s stride | d dilation | 1x1>/<input HxW>.
  struct C2 {
    int cin, cout, kernel, stride, dilation, h, w;
    const char* what;
  };
  const C2 c2[] = {
      {3, 32, 3, 2, 1, kH, kW, "s2"},                 // firstconv.0
      {32, 32, 3, 1, 1, kH / 2, kW / 2, "s1"},        // firstconv.2/.4, layer1
      {64, 64, 3, 1, 1, kH4, kW4, "s1"},              // layer2
      {128, 128, 3, 1, 2, kH4, kW4, "d2"},            // layer4 (dilation 2)
      {320, 128, 3, 1, 1, kH4, kW4, "s1"},            // lastconv.0 (3x3 over the SPP concat)
      {128, 32, 1, 1, 1, kH4, kW4, "1x1"},            // lastconv.2
  };
  for (const C2& c : c2)
    add<Conv2dBench>("conv2d/" + chans(c.cin, c.cout) + "/" + c.what + "/" + dims(c.h, c.w),
                     conv2d_spec(c.cin, c.cout, c.kernel, c.stride, c.dilation), c.h, c.w);

  // conv2d_winograd: the layers the network runs as Winograd (Conv2dWinograd::preferred), same names.
  for (const C2& c : c2) {
    const ops::Conv2dSpec spec = conv2d_spec(c.cin, c.cout, c.kernel, c.stride, c.dilation);
    if (ops::Conv2dWinograd::supports(spec))
      add<Conv2dWinogradBench>("conv2d_winograd/" + chans(c.cin, c.cout) + "/" + c.what + "/" + dims(c.h, c.w), spec,
                               c.h, c.w);
  }

  // SPP: pool layer4's 128 x 64 x 128 output, then upsample each branch's 32 channels back.
  for (int k : {64, 32, 16, 8}) add<AvgPoolBench>("avg_pool/k" + std::to_string(k) + "/" + dims(128, kH4, kW4), k, 128, kH4, kW4);
  for (int k : {64, 32, 16, 8})
    add<UpsampleBench>("upsample_bilinear/" + dims(32, kH4 / k, kW4 / k) + "/" + dims(kH4, kW4), 32, kH4 / k, kW4 / k, kH4, kW4);

  // conv3d: name conv3d/<cin>x<cout>/<s stride | cost_volume>/<input DxHxW>.
  add<CostVolumeConv3dBench>("conv3d/64x32/cost_volume/" + dims(kD4, kH4, kW4), 32, 32, kD4, kH4, kW4);  // dres0.0
  add<CostVolumeSplitBench>("conv3d/64x32/cost_volume_split/" + dims(kD4, kH4, kW4), 32, 32, kD4, kH4, kW4);
  add<ExplicitCostVolumeConv3dBench>("conv3d/64x32/explicit_cost_volume/" + dims(kD4, kH4, kW4), 32, 32, kD4, kH4, kW4);
  struct C3 {
    int cin, cout, stride;
    bool relu;
    int d, h, w;
  };
  const C3 c3[] = {
      {32, 32, 1, true, kD4, kH4, kW4},               // dres0.2, dres1, classif*.0
      {32, 64, 2, true, kD4, kH4, kW4},               // hourglass conv1
      {64, 64, 1, true, kD4 / 2, kH4 / 2, kW4 / 2},   // hourglass conv2
      {64, 64, 2, true, kD4 / 2, kH4 / 2, kW4 / 2},   // hourglass conv3
      {64, 64, 1, true, kD4 / 4, kH4 / 4, kW4 / 4},   // hourglass conv4
      {32, 1, 1, false, kD4, kH4, kW4},               // classif*.2 (the head)
  };
  for (const C3& c : c3)
    add<Conv3dBench>("conv3d/" + chans(c.cin, c.cout) + "/s" + std::to_string(c.stride) + "/" + dims(c.d, c.h, c.w),
                     c.cin, c.cout, c.stride, c.relu, c.d, c.h, c.w);

  // conv3d_winograd: the stride-1 layers above as Winograd, name conv3d_winograd/<cin>x<cout>/r<depth
  // ranges>/<input DxHxW> (r0: the ranges the network uses, by size).
  for (const C3& c : c3)
    if (c.stride == 1 && c.cout > 1)
      for (int ranges : {0, 1, 2, 4, 8, 16})
        add<Conv3dWinogradBench>("conv3d_winograd/" + chans(c.cin, c.cout) + "/r" + std::to_string(ranges) + "/" +
                                     dims(c.d, c.h, c.w),
                                 c.cin, c.cout, c.relu, c.d, c.h, c.w, ranges);
  // The 32-channel layers at 384x1248 (96 x 312 slices), where the workspace's bytes weigh most.
  add<Conv3dBench>("conv3d/32x32/s1/" + dims(kD4, 96, 312), 32, 32, 1, true, kD4, 96, 312);
  add<Conv3dWinogradBench>("conv3d_winograd/32x32/r0/" + dims(kD4, 96, 312), 32, 32, true, kD4, 96, 312, 0);
  // Direct vs Winograd (ranges by size) at the other sizes Conv3dWinograd::preferred decides for, name
  // conv3d_size/<cin>x<cout>/<direct | winograd>/<input DxHxW>: 384x1248 and 300x250 (D = 64), both stride-1
  // layer shapes. Compare them with --benchmark_repetitions and --benchmark_enable_random_interleaving.
  struct Sized {
    int c, d, h, w;
  };
  for (const Sized& z : {Sized{32, 48, 96, 312}, Sized{64, 24, 48, 156}, Sized{64, 12, 24, 78}, Sized{32, 16, 64, 76},
                         Sized{64, 8, 32, 38}}) {
    const std::string shape = chans(z.c, z.c) + "/", at = "/" + dims(z.d, z.h, z.w);
    add<Conv3dBench>("conv3d_size/" + shape + "direct" + at, z.c, z.c, 1, true, z.d, z.h, z.w);
    add<Conv3dWinogradBench>("conv3d_size/" + shape + "winograd" + at, z.c, z.c, true, z.d, z.h, z.w, 0);
  }
  // GEMM register tiles other than the default co8 nt2 (each one more build of the program).
  for (ops::WinogradTiles t : {ops::WinogradTiles{8, 3}, ops::WinogradTiles{16, 2}, ops::WinogradTiles{16, 1}})
    add<Conv3dWinogradBench>("conv3d_winograd/32x32/r0/co" + std::to_string(t.co) + "nt" + std::to_string(t.nt) + "/" +
                                 dims(kD4, kH4, kW4),
                             32, 32, true, kD4, kH4, kW4, 0, t);

  // deconv3d (stride 2, out = 2 x in): name deconv3d/<cin>x<cout>/s2/<input DxHxW>.
  add<Deconv3dBench>("deconv3d/64x64/s2/" + dims(kD4 / 4, kH4 / 4, kW4 / 4), 64, 64, true, kD4 / 4, kH4 / 4, kW4 / 4);   // conv5
  add<Deconv3dBench>("deconv3d/64x32/s2/" + dims(kD4 / 2, kH4 / 2, kW4 / 2), 64, 32, false, kD4 / 2, kH4 / 2, kW4 / 2);  // conv6

  add<RegressionBench>("disparity_regression/" + dims(kD4, kH4, kW4) + "/" + dims(kH, kW), kD4, kH4, kW4);
  add<PreprocessBench>("preprocess/" + dims(kH, kW), kH, kW);
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  try {
    const ocl::DeviceInfo& d = runtime().info();
    benchmark::AddCustomContext("opencl_device", d.platform + " / " + d.name);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "psmnet-kernel-bench: no OpenCL device: %s\n", e.what());
    return 1;
  }
  register_all();
  const std::size_t ran = benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  if (ran == 0) {
    std::fprintf(stderr, "psmnet-kernel-bench: no benchmark matched the filter\n");
    return 1;
  }
  return g_failed ? 1 : 0;
}
