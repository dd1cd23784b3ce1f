#include "ops/conv3d_winograd.hpp"
#include "ops/op_kind.hpp"
#include "ops/layer_specs.hpp"

#include <algorithm>
#include <climits>
#include <sstream>

#include "ops/tile_schema.hpp"
#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

namespace {

constexpr int kPositions = 36;  // 6 x 6 positions of the transformed tile
constexpr int kGroup = 16;      // tiles per vector (one float16)
// Conv2dWinograd's default GEMM tile but blocks of 2 vectors (32 tiles) instead of 3: PSMNet's slices have
// 4, 8 and 32 (256x512) or 120 (384x1248) vectors, which nt 3 pads by up to 50% (the hourglasses' conv4:
// 1.4x the CPU time, conv2 ~1.1x; the 32-channel layers even). One more build of the program (-DWNT=2).
// The 3D op does not use wg_x and wg_y (its GEMM work-group is the co blocks of one tile block).
const WinogradTiles kDefault = [] {
  WinogradTiles t = Conv2dWinograd::default_tiles();
  t.nt = 2;
  return t;
}();

std::string spec_string(const Conv3dSpec& s) {
  std::ostringstream o;
  o << "conv3d_winograd(cin=" << s.cin << ", cout=" << s.cout << ", stride=" << s.stride << ")";
  return o.str();
}

int ceil_div(int a, int b) { return (a + b - 1) / b; }

// Depth ranges until the work-groups (tile blocks x ranges) reach this many per compute unit: few tile
// blocks (the hourglasses' 64-channel layers: 4 and 2 blocks at 256x512) would otherwise leave cores idle,
// and each range transforms the two slices before its first again. Measured (Zen 5, 2 cores, PoCL,
// kernel bench, medians of 3 interleaved), 64->64 at 24x32x64 (4 blocks) with 1, 2, 4, 8 ranges: 12.8,
// 13.8, 14.4, 15.7 ms; at 12x16x32 (2 blocks) 3.9, 3.1, 5.1 (4), 5.5 ms (8): 2 groups per unit.
constexpr int kGroupsPerUnit = 2;
constexpr int kMaxRanges = 64;

}  // namespace

bool Conv3dWinograd::supports(const Conv3dSpec& s) { return s.cin >= 1 && s.cout >= 1 && s.stride == 1; }

// Measured at 256x512 D=192 on the shared 2-core Xeon (AVX-512) under PoCL 3.1, with other processes
// keeping ~83% of the CPUs busy (so: ratios of interleaved runs). Kernel bench (device time, median of 7
// interleaved): 64->64 at 24x32x64 177 vs 355 ms direct (2.0x), 64->64 at 12x16x32 27.9 vs 30.3 ms (1.09x),
// 32->32 at 48x64x128 753 vs 755 ms (even). The 32->1 heads would pad cout to the 8-channel GEMM tile and
// stay direct.
bool Conv3dWinograd::considered(const Conv3dSpec& s) { return supports(s) && s.cin >= 32 && s.cout >= 32; }

// Winograd where one depth range's workspace fits the budget. Measured with the earlier split kernels (wino_input
// into a V ring of depth chunk + 2 slices, then the GEMM; psmnet-kernel-bench conv3d_size/..., 3 randomly
// interleaved repetitions, medians, quiet 2-core Xeon (AVX-512), PoCL 3.1, Winograd / direct time):
//   384x1248 D=192: 32->32 at 48x96x312 0.85 (chunk 3: 259 vs 303 ms), 64->64 at 24x48x156 0.74 (chunk 4);
//   256x512: 32->32 at 48x64x128 0.45, 64->64 at 24x32x64 0.39, at 12x16x32 0.68; 300x250 D=64: 32->32 at
//   16x64x76 0.79, 64->64 at 8x32x38 0.44.
// The fused kernel then took 0.83x the split kernels' time at 256x512 and 0.82x at 384x1248 (Zen 5, bench,
// interleaved), in a smaller workspace (3 V slices instead of chunk + 2). Sizes past the budget (e.g.
// 800x2400's 32-channel layers, ~110 MB) stay direct, unmeasured.
bool Conv3dWinograd::preferred(const Conv3dSpec& s, int h, int w) {
  return considered(s) && workspace_floats(s, h, w, 1) * sizeof(float) <= kWorkspaceBudget;
}

// Blocks of nt vectors (the last may end in padding vectors); each position's rows, cin x nt * 16 floats,
// padded to an odd number of 64-byte lines so that a transform's 36 stores (and a GEMM's rows) do not all
// map to the same few L1 sets.
Conv3dWinograd::Layout Conv3dWinograd::layout(const Conv3dSpec& s, int nt, int h, int w) {
  Layout l;
  l.th = ceil_div(h, 4);
  l.twg = ceil_div(ceil_div(w, 4), kGroup);
  l.blocks = ceil_div(l.th * l.twg, nt);
  const std::size_t lines = std::size_t(s.cin) * nt;  // 16 floats = one line
  l.ps = (lines % 2 ? lines : lines + 1) * kGroup;
  l.ring = 3 * kPositions * l.ps;
  return l;
}

// Within the workspace budget where more than one range would pass it.
int Conv3dWinograd::default_depth_ranges(const Conv3dSpec& s, int nt, int h, int w, unsigned compute_units) {
  const Layout l = layout(s, nt, h, w);
  const int units = int(std::clamp(compute_units, 1u, 1024u));
  int ranges = std::min(kMaxRanges, ceil_div(kGroupsPerUnit * units, l.blocks));
  while (ranges > 1 && double(ranges) * l.blocks * l.ring * sizeof(float) > double(kWorkspaceBudget)) --ranges;
  return ranges;
}

std::size_t Conv3dWinograd::workspace_floats(const Conv3dSpec& s, int nt, int ranges, int h, int w) {
  const Layout l = layout(s, nt, h, w);
  const std::size_t n = std::size_t(ranges) * l.blocks * l.ring;
  if (n > std::size_t(INT_MAX))
    invalid(spec_string(s) + ": " + std::to_string(h) + "x" + std::to_string(w) +
            " slices need a workspace too large for int indexing");
  return n;
}

// V's size depends on the GEMM tile's nt: the graph plans the largest over every nt the schema allows, so
// a tuned tile always fits the planned workspace.
std::size_t Conv3dWinograd::workspace_floats(const Conv3dSpec& spec, int h, int w, unsigned compute_units) {
  std::size_t most = 0;
  for (const auto& f : Conv2dWinograd::schema())
    if (f.member == &WinogradTiles::nt)
      for (int nt : f.allowed)
        most = std::max(most, workspace_floats(spec, nt, default_depth_ranges(spec, nt, h, w, compute_units), h, w));
  return most;
}

std::size_t Conv3dWinograd::workspace_floats(int h, int w) const {
  return workspace_floats(spec_, tiles_.nt, depth_ranges(h, w), h, w);
}

double Conv3dWinograd::gemm_flops(const Conv3dSpec& s, int d, int h, int w) {
  const double tiles = double(d) * ceil_div(h, 4) * ceil_div(w, 4);
  return 2.0 * kPositions * tiles * 3.0 * s.cin * s.cout;
}

WinogradTiles Conv3dWinograd::default_tiles() { return kDefault; }

std::size_t Conv3dWinograd::weight_bytes(const Conv3dSpec& s) {
  const std::size_t co_blocks = std::size_t(ceil_div(s.cout, kDefault.co));
  return (std::size_t(kPositions) * co_blocks * kDefault.co * 3 * s.cin + std::size_t(s.cout)) * sizeof(float);
}

Conv3dWinograd::Conv3dWinograd(ocl::Runtime& rt, const Conv3dSpec& spec, const std::vector<float>& weights,
                               const std::vector<float>& bias, int depth_ranges, const WinogradTiles& tiles)
    : spec_(spec), stream_(StreamStores::for_device(rt.info())) {
  const Conv3dSpec& s = spec_;
  if (!supports(s)) invalid(spec_string(s) + ": needs cin, cout >= 1 and stride 1");
  const std::size_t want_w = std::size_t(s.cout) * s.cin * 27;
  if (weights.size() != want_w)
    invalid(spec_string(s) + ": expected " + std::to_string(want_w) + " weights ([cout][cin][3][3][3]), got " +
            std::to_string(weights.size()));
  if (bias.size() != std::size_t(s.cout))
    invalid(spec_string(s) + ": expected " + std::to_string(s.cout) + " biases, got " + std::to_string(bias.size()));
  if (depth_ranges < 0 || depth_ranges > kMaxRanges)
    invalid(spec_string(s) + ": depth ranges must be 1.." + std::to_string(kMaxRanges) + " (0: by size), got " +
            std::to_string(depth_ranges));
  depth_ranges_ = depth_ranges;
  compute_units_ = rt.info().compute_units;
  tiles_ = with_defaults(Conv2dWinograd::schema(), tiles, kDefault);
  if (std::string why = tile_problem(Conv2dWinograd::schema(), tiles_); !why.empty())
    invalid(spec_string(s) + ": bad GEMM tile " + tile_string(Conv2dWinograd::schema(), tiles_) + ": " + why);
  tiles_.in_lanes = Conv2dWinograd::input_lanes(rt.info(), tiles_);
  const int co = tiles_.co, k = 3 * s.cin;
  co_blocks_ = ceil_div(s.cout, co);
  if (std::size_t(co_blocks_) > rt.info().max_work_group_size)  // a work-group is the co blocks of a tile block
    invalid(spec_string(s) + ": " + std::to_string(co_blocks_) + " co blocks of " + std::to_string(co) +
            " exceed the device's work-group size " + std::to_string(rt.info().max_work_group_size));
  const std::size_t u_floats = std::size_t(kPositions) * co_blocks_ * co * k;
  if (u_floats > std::size_t(INT_MAX)) invalid(spec_string(s) + ": too many weights for int indexing");

  // U[p][co_block][kd * cin + ci][co_tile] = (G g[kd] G^T)[p] in double, zero past cout: K runs over the
  // three depth taps, matching the three consecutive V slots of input slices d - 1, d, d + 1.
  std::vector<float> u(u_floats, 0.0f);
  for (int o = 0; o < s.cout; ++o)
    for (int i = 0; i < s.cin; ++i)
      for (int kd = 0; kd < 3; ++kd) {
        const float* g = &weights[(std::size_t(o) * s.cin + i) * 27 + kd * 9];
        double t[kPositions];
        winograd::transform_kernel(g, t);
        for (int p = 0; p < kPositions; ++p)
          u[((std::size_t(p) * co_blocks_ + o / co) * k + kd * s.cin + i) * co + o % co] = float(t[p]);
      }
  u_ = rt.upload(u);
  bias_ = rt.upload(bias);
  weight_bytes_ = (u.size() + bias.size()) * sizeof(float);

  // As Conv2dWinograd: the 2D op's program (one build per GEMM tile), its half variant for fp16 storage
  // (half tensors; U, V float), and OUT_FLOAT / OUT_HALF where the output is stored otherwise than the input.
  const std::string opts = tile_defines(Conv2dWinograd::schema(), tiles_) + storage_define(s.storage) +
                           (s.out_storage == s.storage ? "" : s.out_storage == Storage::Float ? " -DOUT_FLOAT=1" : " -DOUT_HALF=1");
  kernel_ = rt.kernel("conv2d_winograd", "wino3d_fused", opts);
}

void Conv3dWinograd::validate(const TensorView& in, const TensorView& out, const TensorView* residual,
                              const TensorView& workspace, const std::string& label) const {
  const Conv3dSpec& s = spec_;
  check_view(label, "input", in);
  check_storage(label, "input", in, s.storage);  // the program was built for it
  if (in.c != s.cin)
    invalid(label + ": " + spec_string(s) + ": input is " + in.shape_string() + ", expected " + std::to_string(s.cin) +
            " channels");
  const int D = in.d, H = in.h, W = in.w;
  check_shape(label, "output", out, s.cout, D, H, W);
  if (residual) {
    check_shape(label, "residual", *residual, s.cout, D, H, W);
    check_residual(label, *residual, out);
    check_storage(label, "residual", *residual, s.out_storage);
  }
  check_disjoint(label, "input", in, "output", out);
  check_storage(label, "output", out, s.out_storage);
  check_storage(label, "workspace", workspace, Storage::Float);  // V stays float with half tensors
  winograd::check_workspace(label, workspace, workspace_floats(H, W), in, out, residual);
}

void Conv3dWinograd::run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
                         const TensorView& workspace, const std::string& label) {
  const Conv3dSpec& s = spec_;
  const int D = in.d, H = in.h, W = in.w;
  const Layout l = layout(s, tiles_.nt, H, W);
  const int chunk = ceil_div(D, depth_ranges(H, W)), ranges = ceil_div(D, chunk);
  const TensorView& res = residual ? *residual : out;  // unused (has_res = 0) without a residual
  ocl::set_args(kernel_, "wino3d_fused " + label, *in.buffer, cl_int(in.offset), *workspace.buffer,
                cl_int(workspace.offset), u_, bias_, *out.buffer, cl_int(out.offset), *res.buffer, cl_int(res.offset),
                cl_int(residual ? 1 : 0), cl_int(s.cin), cl_int(s.cout), cl_int(D), cl_int(H), cl_int(W), cl_int(l.th),
                cl_int(l.twg), cl_int(chunk), cl_int(l.ps), cl_int(s.relu ? 1 : 0), cl_int(stream_(out) ? 1 : 0));
  // A work-group: the co blocks of one tile block and depth range, in step so that they share its V in L1.
  rt.enqueue(kernel_, cl::NDRange(co_blocks_, l.blocks, ranges), cl::NDRange(co_blocks_, 1, 1), label);
}

// --- its op kind ---------------------------------------------------------------------------------------

namespace {

struct Conv3dWinogradOp : LayerOp {
  Conv3dWinograd op;
  Conv3dWinogradOp(ocl::Runtime& rt, const Conv3dSpec& s, const FoldedLayer& f, const WinogradTiles& t)
      : op(rt, s, f.weights, f.bias, 0, t) {}
  void validate(const NodeIo& io) const override {
    op.validate(io.in(0), io.out(), io.second_input(), io.workspace(), io.node.label);
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    op.run(rt, io.in(0), io.out(), io.second_input(), io.workspace(), io.node.label);
  }
  std::size_t weight_bytes() const override { return op.weight_bytes(); }
};

// A form of conv3d, chosen per size: a layer Conv3dWinograd::considered picks holds both, and each graph
// runs this one where Conv3dWinograd::preferred says so at its size (or the class's tuned "winograd" field
// does). A CPU form: its fused GEMM runs one work-item per group holding a 36 KiB private tile.
struct Conv3dWinogradKind : OpKind {
  Conv3dWinogradKind() : OpKind(graph::OpType::Conv3dWinograd) {}
  graph::OpType form_of() const override { return graph::OpType::Conv3d; }
  FormUse use(const graph::LayerSpec& l) const override {
    return Conv3dWinograd::considered(conv3d_spec(l)) ? FormUse::PerSize : FormUse::Never;
  }
  bool runs_on(bool cpu_class) const override { return cpu_class; }
  bool chosen(const graph::LayerSpec& l, int out_h, int out_w) const override {
    return Conv3dWinograd::preferred(conv3d_spec(l), out_h, out_w);
  }
  const char* choice_field() const override { return "winograd"; }
  std::size_t weight_bytes(const ocl::DeviceInfo&, const graph::LayerSpec& l) const override {
    return Conv3dWinograd::weight_bytes(conv3d_spec(l));
  }
  std::unique_ptr<LayerOp> make_layer(ocl::Runtime& rt, const graph::LayerSpec& l, const FoldedLayer& f,
                                      const TileSource& src) const override {
    const WinogradTiles t =
        pick_tiles(Conv2dWinograd::schema(), Conv3dWinograd::default_tiles(), src, [&](const WinogradTiles& x) {
          if (x.co > 0 && l.cout % x.co != 0)  // the graph plans the workspace for cout channels
            return "'co' is " + std::to_string(x.co) + ", which does not divide cout " + std::to_string(l.cout);
          return Conv2dWinograd::tile_problem(rt.info(), conv2d_spec(l), x);
        });
    return std::make_unique<Conv3dWinogradOp>(rt, conv3d_spec(l), f, t);
  }
  std::string tile_key(const graph::LayerSpec& l) const override {
    return "conv3d " + io_string(l) + " s" + std::to_string(l.stride) + " winograd";
  }
  std::vector<nlohmann::json> tile_candidates(const ocl::DeviceInfo& d, const graph::LayerSpec& l) const override {
    return tiles_as_json(Conv2dWinograd::schema(), Conv2dWinograd::gemm_candidates(d, l.cout, Conv3dWinograd::default_tiles()));
  }
  bool needs_workspace() const override { return true; }
  std::size_t workspace_floats(const graph::LayerSpec& l, int oh, int ow, unsigned compute_units) const override {
    return Conv3dWinograd::workspace_floats(conv3d_spec(l), oh, ow, compute_units);
  }
  double performed_flops(const graph::Graph& g, const graph::Node& n) const override {
    const graph::TensorInfo& o = g.tensors[n.output];
    return Conv3dWinograd::gemm_flops(conv3d_spec(g.layers.at(n.layer)), o.d, o.h, o.w);
  }
  const char* performed_kernel() const override { return "wino3d_fused"; }  // the GEMM, with both transforms
};

}  // namespace

const OpKind& conv3d_winograd_kind() {
  static const Conv3dWinogradKind k;
  return k;
}

}  // namespace psmnet::ops
