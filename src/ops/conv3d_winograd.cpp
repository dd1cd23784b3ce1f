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

// wino3d_gemm_output runs one slice per work-item below this many tile x co blocks, the whole chunk above.
// Measured (CPU time and device time, interleaved): 64 channels at 24x32x64 (32 blocks) and 12x16x32 (16)
// ran 1.1-2x faster split, 32 channels at 64x128 (64) and 96x312 (240) as fast or faster unsplit.
constexpr int kSplitBelow = 64;

}  // namespace

bool Conv3dWinograd::supports(const Conv3dSpec& s) { return s.cin >= 1 && s.cout >= 1 && s.stride == 1; }

// Measured at 256x512 D=192 on the shared 2-core Xeon (AVX-512) under PoCL 3.1, with other processes
// keeping ~83% of the CPUs busy (so: ratios of interleaved runs). Kernel bench (device time, median of 7
// interleaved): 64->64 at 24x32x64 177 vs 355 ms direct (2.0x), 64->64 at 12x16x32 27.9 vs 30.3 ms (1.09x),
// 32->32 at 48x64x128 753 vs 755 ms (even). The 32->1 heads would pad cout to the 8-channel GEMM tile and
// stay direct.
bool Conv3dWinograd::considered(const Conv3dSpec& s) { return supports(s) && s.cin >= 32 && s.cout >= 32; }

// Winograd where a depth chunk of at least 3 output slices fits the workspace budget. Measured with the
// fused kernels (wino_input + wino3d_gemm_output), psmnet-kernel-bench conv3d_size/..., 3 randomly
// interleaved repetitions, medians, quiet 2-core Xeon (AVX-512), PoCL 3.1, Winograd / direct time:
//   384x1248 D=192: 32->32 at 48x96x312 0.85 (chunk 3: 259 vs 303 ms), 64->64 at 24x48x156 0.74 (chunk 4).
// Before the fusion (shared host, 5 repetitions): 256x512 32->32 at 48x64x128 0.45, 64->64 at 24x32x64 0.39,
// at 12x16x32 0.68; 300x250 D=64 32->32 at 16x64x76 0.79, 64->64 at 8x32x38 0.44 (all chunk 4); and at
// 384x1248 the unfused op lost at chunk 2 (1.14), which is why smaller chunks (larger images) stay direct
// until measured.
bool Conv3dWinograd::preferred(const Conv3dSpec& s, int h, int w) {
  return considered(s) && default_depth_chunk(s, h, w) >= 3;
}

Conv3dWinograd::Layout Conv3dWinograd::layout(const Conv3dSpec& s, int nt, int chunk, int h, int w) {
  Layout l;
  l.th = ceil_div(h, 4);
  l.twg = ceil_div(ceil_div(w, 4), kGroup);
  l.blocks = ceil_div(l.th * l.twg, nt);  // the last block may end in padding vectors
  l.slot = std::size_t(s.cin) * nt * kGroup;
  l.ps = std::size_t(chunk + 2) * l.slot;
  l.bs = kPositions * l.ps;
  l.v_floats = std::size_t(l.blocks) * l.bs;
  if (l.v_floats > std::size_t(INT_MAX))
    invalid(spec_string(s) + ": " + std::to_string(h) + "x" + std::to_string(w) +
            " slices need a workspace too large for int indexing");
  return l;
}

// At 384x1248 (32 channels, 96 x 312 slices) one V slice is 8.9 MB: chunk 4 would add 53 MB to the
// arena's peak, chunk 3 adds 45 MB and keeps arena + weights under 0.8 GB.
int Conv3dWinograd::default_depth_chunk(const Conv3dSpec& spec, int h, int w) {
  int chunk = kMaxDepthChunk;
  while (chunk > 1 && planned_v_floats(spec, chunk, h, w) * sizeof(float) > kWorkspaceBudget) --chunk;
  return chunk;
}

// V's size depends on the GEMM tile's nt (blocks of nt vectors, the last padded): the graph plans the
// largest over every nt the schema allows, so a tuned tile always fits the planned workspace.
std::size_t Conv3dWinograd::planned_v_floats(const Conv3dSpec& spec, int chunk, int h, int w) {
  std::size_t most = 0;
  for (const auto& f : Conv2dWinograd::schema())
    if (f.member == &WinogradTiles::nt)
      for (int nt : f.allowed) most = std::max(most, layout(spec, nt, chunk, h, w).v_floats);
  return most;
}

double Conv3dWinograd::gemm_flops(const Conv3dSpec& s, int d, int h, int w) {
  const double tiles = double(d) * ceil_div(h, 4) * ceil_div(w, 4);
  return 2.0 * kPositions * tiles * 3.0 * s.cin * s.cout;
}

std::size_t Conv3dWinograd::workspace_floats(const Conv3dSpec& spec, int h, int w) {
  return planned_v_floats(spec, default_depth_chunk(spec, h, w), h, w);
}

WinogradTiles Conv3dWinograd::default_tiles() { return kDefault; }

std::size_t Conv3dWinograd::workspace_floats(int h, int w) const {
  return layout(spec_, tiles_.nt, depth_chunk(h, w), h, w).v_floats;
}

std::size_t Conv3dWinograd::weight_bytes(const Conv3dSpec& s) {
  const std::size_t co_blocks = std::size_t(ceil_div(s.cout, kDefault.co));
  return (std::size_t(kPositions) * co_blocks * kDefault.co * 3 * s.cin + std::size_t(s.cout)) * sizeof(float);
}

Conv3dWinograd::Conv3dWinograd(ocl::Runtime& rt, const Conv3dSpec& spec, const std::vector<float>& weights,
                               const std::vector<float>& bias, int depth_chunk, const WinogradTiles& tiles)
    : spec_(spec) {
  const Conv3dSpec& s = spec_;
  if (!supports(s)) invalid(spec_string(s) + ": needs cin, cout >= 1 and stride 1");
  const std::size_t want_w = std::size_t(s.cout) * s.cin * 27;
  if (weights.size() != want_w)
    invalid(spec_string(s) + ": expected " + std::to_string(want_w) + " weights ([cout][cin][3][3][3]), got " +
            std::to_string(weights.size()));
  if (bias.size() != std::size_t(s.cout))
    invalid(spec_string(s) + ": expected " + std::to_string(s.cout) + " biases, got " + std::to_string(bias.size()));
  if (depth_chunk < 0 || depth_chunk > 64)
    invalid(spec_string(s) + ": depth chunk must be 1..64 (0: default), got " + std::to_string(depth_chunk));
  depth_chunk_ = depth_chunk;
  tiles_ = with_defaults(Conv2dWinograd::schema(), tiles, kDefault);
  if (std::string why = tile_problem(Conv2dWinograd::schema(), tiles_); !why.empty())
    invalid(spec_string(s) + ": bad GEMM tile " + tile_string(Conv2dWinograd::schema(), tiles_) + ": " + why);
  tiles_.in_lanes = Conv2dWinograd::input_lanes(rt.info(), tiles_);
  const int co = tiles_.co, k = 3 * s.cin;
  co_blocks_ = ceil_div(s.cout, co);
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

  const std::string opts = tile_defines(Conv2dWinograd::schema(), tiles_);  // as Conv2dWinograd: one build
  // Float: the 2D op's program. Half (fp16 storage): its half variant (half tensors; U, V float). The
  // input transform reads the input, the fused kernel writes the output and reads the residual: each
  // takes the program of its tensors' storage, so a mix needs no new one.
  input_ = rt.kernel("conv2d_winograd", "wino_input", opts + storage_define(s.storage));
  gemm_output_ = rt.kernel("conv2d_winograd", "wino3d_gemm_output", opts + storage_define(s.out_storage));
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
  const Layout l = layout(s, tiles_.nt, depth_chunk(H, W), H, W);
  winograd::check_workspace(label, workspace, l.v_floats, in, out, residual);
}

void Conv3dWinograd::run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
                         const TensorView& workspace, const std::string& label) {
  const Conv3dSpec& s = spec_;
  const int D = in.d, H = in.h, W = in.w;
  const int chunk = depth_chunk(H, W);
  const Layout l = layout(s, tiles_.nt, chunk, H, W);
  const int HW = H * W;
  const cl_int cs_in = cl_int(std::size_t(D) * HW), slot = cl_int(l.slot), ps = cl_int(l.ps), bs = cl_int(l.bs);
  const cl_int v_off = workspace.offset;
  const TensorView& res = residual ? *residual : out;  // unused (has_res = 0) without a residual
  const cl::NDRange local(1, 1, 32);  // as Conv2dWinograd: one local size, one PoCL work-group function
  // V is a ring of chunk + 2 slots: input slice z (-1..D, zero slices at both ends) in slot (z + 1) % ring,
  // so each slice is transformed once; a chunk's output slices d0..d0+n-1 read slices d0-1..d0+n.
  const int ring = chunk + 2;
  for (int d0 = 0; d0 < D; d0 += chunk) {
    const int n = std::min(chunk, D - d0);
    for (int z = d0 == 0 ? -1 : d0 + 1; z <= d0 + n; ++z) {
      const bool inside = z >= 0 && z < D;  // H = 0: the transform of a zero slice
      ocl::set_args(input_, "wino_input " + label, *in.buffer, cl_int(in.offset + (inside ? z : 0) * HW),
                    *workspace.buffer, cl_int(v_off + (z + 1) % ring * slot), cl_int(s.cin), cl_int(inside ? H : 0),
                    cl_int(W), cl_int(1), cl_int(1), cl_int(l.th), cl_int(l.twg), cl_int(tiles_.nt), bs,
                    cl_int(tiles_.nt * kGroup), ps, cs_in, cl_int(0));
      rt.enqueue(input_, cl::NDRange(l.twg, l.th, ocl::round_up(s.cin, 32)), local, label);
    }
    // Few tile and co blocks (the hourglasses' 64-channel layers): one slice per work-item, so that both
    // cores stay busy; else the whole chunk (the V block then serves its slices from one work-item's cache).
    const int blocks = co_blocks_ * l.blocks, per_item = blocks < kSplitBelow ? 1 : n;
    ocl::set_args(gemm_output_, "wino3d_gemm_output " + label, *workspace.buffer, v_off, slot, cl_int(ring),
                  cl_int(d0 % ring), cl_int(n), cl_int(per_item), u_, bias_, *out.buffer, cl_int(out.offset + d0 * HW), *res.buffer,
                  cl_int(res.offset + d0 * HW), cl_int(residual ? 1 : 0), cl_int(s.cin), cl_int(s.cout),
                  cl_int(co_blocks_), cl_int(H), cl_int(W), cl_int(l.th), cl_int(l.twg), ps, bs,
                  cl_int(s.relu ? 1 : 0), cs_in);
    // One work-item per co block, tile block and per_item slices; a work-group holds the co blocks of one
    // tile block, in step so that they share its V in L1 (kernels/conv2d_winograd.cl).
    const std::size_t items = std::size_t(ceil_div(n, per_item)) * co_blocks_;
    const std::size_t group = std::size_t(co_blocks_) <= rt.info().max_work_group_size ? co_blocks_ : 1;
    rt.enqueue(gemm_output_, cl::NDRange(items, std::size_t(l.blocks)), cl::NDRange(group, 1), label);
  }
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
  std::size_t workspace_floats(const graph::LayerSpec& l, int oh, int ow) const override {
    return Conv3dWinograd::workspace_floats(conv3d_spec(l), oh, ow);
  }
  double performed_flops(const graph::Graph& g, const graph::Node& n) const override {
    const graph::TensorInfo& o = g.tensors[n.output];
    return Conv3dWinograd::gemm_flops(conv3d_spec(g.layers.at(n.layer)), o.d, o.h, o.w);
  }
  const char* performed_kernel() const override { return "wino3d_gemm_output"; }  // the GEMM, fused with A^T . A
};

}  // namespace

const OpKind& conv3d_winograd_kind() {
  static const Conv3dWinogradKind k;
  return k;
}

}  // namespace psmnet::ops
