#include "ops/conv2d_winograd.hpp"
#include "ops/op_kind.hpp"
#include "ops/layer_specs.hpp"

#include <climits>
#include <sstream>

#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

namespace {

constexpr int kAlpha = 6;           // input tile side: m + r - 1 = 4 + 3 - 1
constexpr int kPositions = 36;      // kAlpha * kAlpha
constexpr int kGroup = 16;          // tiles per vector (one float16)
constexpr int kPixelGroup = 64;     // the pixel transforms' work-group: 64 tiles of a row (two warps, one wavefront)
// In the 256x512 network: Winograd total 161 ms vs 175 (8x2), 174 (16x1). The GEMM's work-group: 8 tile
// blocks x all co blocks of one p, so each 16 * nt x cin block of V is read from memory once and then from
// L1 by every co block (the GEMM is memory-bound otherwise), and is big enough that PoCL's per-work-group
// cost (~1 us) stays small. Its local size is 8 x 4 work-items, each looping over every 4th co block: one
// PoCL work-group function for every cout (8 x co_blocks compiled one per cout, ~0.2 s each on a cold
// start) at the same speed (kernel alone, 32..128 couts, interleaved: within +-5%).
constexpr WinogradTiles kDefault{8, 3, 8, 4};

std::string spec_string(const Conv2dSpec& s) {
  std::ostringstream o;
  o << "conv2d_winograd(cin=" << s.cin << ", cout=" << s.cout << ", kernel=" << s.kernel << ", stride=" << s.stride
    << ", dilation=" << s.dilation << ", pad=" << s.pad << ")";
  return o.str();
}

// G of F(4x4, 3x3) for the points 0, 1, -1, 2, -2 (and infinity); kernels/conv2d_winograd.cl holds the
// matching B^T and A^T.
constexpr double kG[kAlpha][3] = {
    {1.0 / 4, 0, 0},
    {-1.0 / 6, -1.0 / 6, -1.0 / 6},
    {-1.0 / 6, 1.0 / 6, -1.0 / 6},
    {1.0 / 24, 1.0 / 12, 1.0 / 6},
    {1.0 / 24, -1.0 / 12, 1.0 / 6},
    {0, 0, 1},
};

int ceil_div(int a, int b) { return (a + b - 1) / b; }

}  // namespace

namespace winograd {

void transform_kernel(const float* g, double u[36]) {
  double gg[kAlpha][3];  // G g
  for (int a = 0; a < kAlpha; ++a)
    for (int kx = 0; kx < 3; ++kx) gg[a][kx] = kG[a][0] * g[kx] + kG[a][1] * g[3 + kx] + kG[a][2] * g[6 + kx];
  for (int a = 0; a < kAlpha; ++a)
    for (int b = 0; b < kAlpha; ++b) u[a * kAlpha + b] = gg[a][0] * kG[b][0] + gg[a][1] * kG[b][1] + gg[a][2] * kG[b][2];
}

std::size_t odd_lines(std::size_t floats) { return (floats / kGroup) % 2 == 0 ? floats + kGroup : floats; }

void check_workspace(const std::string& label, const TensorView& workspace, std::size_t needed, const TensorView& in,
                     const TensorView& out, const TensorView* residual) {
  ops::check_workspace(label, workspace, needed);
  check_disjoint(label, "workspace", workspace, "input", in);
  check_disjoint(label, "workspace", workspace, "output", out);
  if (residual) check_disjoint(label, "workspace", workspace, "residual", *residual);
}

}  // namespace winograd

bool Conv2dWinograd::supports(const Conv2dSpec& s) {
  return s.cin >= 1 && s.cout >= 1 && s.kernel == 3 && s.stride == 1 && (s.dilation == 1 || s.dilation == 2) &&
         s.pad >= 0;
}

// Measured on the 2-core Zen 5 under PoCL 3.1. Alone (a hidden test case, since replaced by benchmarks/kernel_bench; device time, best of 5,
// two rounds; the spread between rounds is large on this shared machine): 128->128 at 64x128 1.3-1.8x
// (dilation 1 and 2 alike), 320->128 at 64x128 2.0-2.9x, 64->64 at 64x128 0.95-1.5x, 32->32 at 128x256
// 0.36-0.9x. Inside the 256x512 network (psmnet-cl bench, per layer): 128->128 3.4-4.0 ms vs 7.9-8.5 ms
// direct, 64->64 1.4 vs 2.4-2.6 ms, 32->32 2.5-4.6 vs 2.4-4.8 ms (no gain). With 32 channels the
// transforms (V and M are 2.25x the input and output) are not amortised over enough GEMM work, so
// cin >= 64 takes Winograd.
bool Conv2dWinograd::preferred(const Conv2dSpec& s) { return supports(s) && s.cin >= 64; }

Conv2dWinograd::Layout Conv2dWinograd::layout(const Conv2dSpec& s, int co, int out_h, int out_w,
                                              std::size_t budget_bytes) {
  // DIL x DIL interleaved tiles per block of 4*DIL x 4*DIL output pixels (the dilated tile lattice).
  const int d = s.dilation;
  Layout l;
  l.th = d * ceil_div(out_h, 4 * d);
  const int tw = d * ceil_div(out_w, 4 * d);
  l.twg = ceil_div(tw, kGroup);
  const int coutp = ceil_div(s.cout, co) * co;
  using winograd::odd_lines;  // between rows and between planes
  // V and M of `rows` tile rows; false when beyond int indexing.
  auto size_for = [&](int rows) {
    l.chunk_th = rows;
    l.tp = rows * l.twg * kGroup;
    l.rs = int(odd_lines(std::size_t(l.tp)));
    const std::size_t vps = odd_lines(std::size_t(s.cin) * l.rs), mps = odd_lines(std::size_t(coutp) * l.rs);
    if (vps > std::size_t(INT_MAX) / kPositions || mps > std::size_t(INT_MAX) / kPositions) return false;
    l.vps = int(vps), l.mps = int(mps);
    l.v_floats = kPositions * vps;
    l.m_floats = kPositions * mps;
    return true;
  };
  auto bytes = [&] { return (l.v_floats + l.m_floats) * sizeof(float); };
  // Chunks of tile rows (a multiple of the dilation, so each starts on the lattice) bound the workspace:
  // the largest that fits the budget, at least one lattice row. Each tile is computed as in one pass.
  int rows = l.th;
  if (!size_for(rows) || bytes() > budget_bytes) {
    rows = std::max(d, int(double(l.th) * double(budget_bytes) / (double(l.tp) * kPositions * (s.cin + coutp) * 4.0)) / d * d);
    while (rows > d && (!size_for(rows) || bytes() > budget_bytes)) rows -= d;
    if (!size_for(rows))
      invalid(spec_string(s) + ": " + std::to_string(out_h) + "x" + std::to_string(out_w) +
              " output needs a workspace too large for int indexing");
  }
  return l;
}

double Conv2dWinograd::gemm_flops(const Conv2dSpec& s, int out_h, int out_w) {
  const int d = s.dilation;
  const double tiles = double(d * ceil_div(out_h, 4 * d)) * double(d * ceil_div(out_w, 4 * d));
  return 2.0 * kPositions * tiles * s.cin * s.cout;
}

std::size_t Conv2dWinograd::workspace_floats(const Conv2dSpec& spec, int out_h, int out_w) {
  const Layout l = layout(spec, kDefault.co, out_h, out_w, kWorkspaceBudget);
  return l.v_floats + l.m_floats;
}

std::size_t Conv2dWinograd::weight_bytes(const Conv2dSpec& s, const WinogradTiles& tiles) {
  const int co = with_defaults(schema(), tiles, kDefault).co;
  const std::size_t co_blocks = std::size_t(ceil_div(s.cout, co));
  return (std::size_t(kPositions) * co_blocks * co * s.cin + std::size_t(s.cout)) * sizeof(float);
}

WinogradTiles Conv2dWinograd::default_tiles() { return kDefault; }

const TileSchema<WinogradTiles>& Conv2dWinograd::schema() {
  static const TileSchema<WinogradTiles> s{
      {"co", "WCO", &WinogradTiles::co, {1,  2,  3,  4,  5,  6,  7,  8,  9,  10, 11, 12, 13, 14, 15, 16,
                                         17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32},
       {4, 8, 16}},
      {"nt", "WNT", &WinogradTiles::nt, {1, 2, 3, 4}, {1, 2, 3, 4}},
      {"wg_x", nullptr, &WinogradTiles::wg_x, work_group_sizes()},
      {"wg_y", nullptr, &WinogradTiles::wg_y, [] {
         std::vector<int> v{0};  // 0: the default (tile caches written when it meant all co blocks stay valid)
         for (int x : work_group_sizes()) v.push_back(x);
         return v;
       }()},
      {"in_lanes", "WIN_LANES", &WinogradTiles::in_lanes, {0, 8, 16}},
  };
  return s;
}

int Conv2dWinograd::input_lanes(const ocl::DeviceInfo& device, const WinogradTiles& tiles) {
  // 8 lanes where registers hold 8 floats: on a Zen 3 (AVX2, 256x512, interleaved medians) the input
  // transforms took 0.62x (2D) and 0.64x (3D) of the 16-lane form's time under PoCL, 0.67x and 0.74x
  // under Intel's runtime (tiles/README.md). AVX-512 and GPUs keep 16 (their measured form).
  if (tiles.in_lanes) return tiles.in_lanes;
  return register_lanes(device) == 8 ? 8 : 16;
}

std::vector<WinogradTiles> Conv2dWinograd::gemm_candidates(const ocl::DeviceInfo& device, int cout,
                                                           const WinogradTiles& def) {
  // Channel tiles that divide cout: the graph plans the workspace for the default's co blocks.
  return schema_candidates(schema(), def, device.is_cpu, [&](const WinogradTiles& t) {
    return cout % t.co == 0 && work_group_problem(device, t.wg_x, t.wg_y).empty();
  });
}

std::string Conv2dWinograd::tile_problem(const ocl::DeviceInfo& device, const Conv2dSpec& /*spec*/, WinogradTiles t) {
  t = with_defaults(schema(), t, kDefault);
  if (std::string why = ops::tile_problem(schema(), t); !why.empty()) return why;
  if (std::string why = work_group_problem(device, t.wg_x, t.wg_y); !why.empty()) return "GEMM " + why;
  return "";
}

std::size_t Conv2dWinograd::workspace_floats(int out_h, int out_w) const {
  const Layout l = layout(spec_, tiles_.co, out_h, out_w, workspace_budget_);
  return l.v_floats + l.m_floats;
}

Conv2dWinograd::Conv2dWinograd(ocl::Runtime& rt, const Conv2dSpec& spec, const std::vector<float>& weights,
                               const std::vector<float>& bias, const WinogradTiles& tiles,
                               std::size_t workspace_budget_bytes, WinogradTransforms transforms)
    : spec_(spec), workspace_budget_(workspace_budget_bytes), transforms_(transforms) {
  const Conv2dSpec& s = spec_;
  if (!supports(s)) invalid(spec_string(s) + ": needs cin, cout >= 1, kernel 3, stride 1, dilation 1 or 2, pad >= 0");
  const std::size_t want_w = std::size_t(s.cout) * s.cin * 9;
  if (weights.size() != want_w)
    invalid(spec_string(s) + ": expected " + std::to_string(want_w) + " weights ([cout][cin][3][3]), got " +
            std::to_string(weights.size()));
  if (bias.size() != std::size_t(s.cout))
    invalid(spec_string(s) + ": expected " + std::to_string(s.cout) + " biases, got " + std::to_string(bias.size()));
  tiles_ = with_defaults(schema(), tiles, kDefault);
  if (std::string why = tile_problem(rt.info(), s, tiles_); !why.empty())
    invalid(spec_string(s) + ": bad GEMM tile " + tile_string(schema(), tiles_) + ": " + why);
  tiles_.in_lanes = input_lanes(rt.info(), tiles_);
  const int co = tiles_.co;
  co_blocks_ = ceil_div(s.cout, co);
  const std::size_t u_floats = std::size_t(kPositions) * co_blocks_ * co * s.cin;
  if (u_floats > std::size_t(INT_MAX)) invalid(spec_string(s) + ": too many weights for int indexing");

  // U[p][co_block][ci][co_tile] = (G g G^T)[p] in double, zero past cout.
  std::vector<float> u(u_floats, 0.0f);
  for (int o = 0; o < s.cout; ++o)
    for (int i = 0; i < s.cin; ++i) {
      double t[kPositions];
      winograd::transform_kernel(&weights[(std::size_t(o) * s.cin + i) * 9], t);
      for (int p = 0; p < kPositions; ++p) u[((std::size_t(p) * co_blocks_ + o / co) * s.cin + i) * co + o % co] = float(t[p]);
    }
  u_ = rt.upload(u);
  bias_ = rt.upload(bias);
  weight_bytes_ = (u.size() + bias.size()) * sizeof(float);

  // The dilation is a kernel argument: one build (per GEMM tile) serves both dilations and Conv3dWinograd.
  const std::string opts = tile_defines(schema(), tiles_);
  // The pixel transforms take no tile option: one build for every layer.
  const bool px = transforms_ == WinogradTransforms::Pixels;
  input_ = px ? rt.kernel("conv2d_winograd_px", "wino_input_px") : rt.kernel("conv2d_winograd", "wino_input", opts);
  gemm_ = rt.kernel("conv2d_winograd", "wino_gemm", opts);
  output_ = px ? rt.kernel("conv2d_winograd_px", "wino_output_px") : rt.kernel("conv2d_winograd", "wino_output", opts);
}

void Conv2dWinograd::validate(const TensorView& in, const TensorView& out, const TensorView* residual,
                              const TensorView& workspace, const std::string& label) const {
  Conv2d::validate(spec_, in, out, residual, label);
  const Layout l = layout(spec_, tiles_.co, out.h, out.w, workspace_budget_);
  winograd::check_workspace(label, workspace, l.v_floats + l.m_floats, in, out, residual);
}

void Conv2dWinograd::run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
                         const TensorView& workspace, const std::string& label) {
  const Conv2dSpec& s = spec_;
  const int ho = out.h, wo = out.w;
  const Layout l = layout(s, tiles_.co, ho, wo, workspace_budget_);
  const cl_int v_off = workspace.offset, m_off = cl_int(workspace.offset + l.v_floats);
  // One work-group of 32 along the channels: PoCL compiles one work-group function per local size, so a
  // fixed one avoids rebuilds per map size; PSMNet's channel counts are multiples of 32.
  const cl::NDRange local(1, 1, 32);
  const bool px = transforms_ == WinogradTransforms::Pixels;
  const TensorView& res = residual ? *residual : out;  // unused (has_res = 0) without a residual
  // Chunk by chunk of tile rows through the one workspace: the input transform reads from row y0 - pad,
  // the output transform writes from row y0 (its views shifted there, the channel strides the whole map's).
  for (int ty0 = 0; ty0 < l.th; ty0 += l.chunk_th) {
    const int rows = std::min(l.chunk_th, l.th - ty0);
    const int y0 = 4 * ty0;  // ty0 is a multiple of the dilation: the lattice's row of tile row ty0
    const int tp = rows * l.twg * kGroup;
    const int twp = l.twg * kGroup;
    if (px) {
      ocl::set_args(input_, "wino_input_px " + label, *in.buffer, cl_int(in.offset), *workspace.buffer, v_off,
                    cl_int(s.cin), cl_int(in.h), cl_int(in.w), cl_int(s.pad), cl_int(s.dilation), cl_int(rows),
                    cl_int(twp), cl_int(l.rs), cl_int(l.vps), cl_int(in.h * in.w), cl_int(y0));
      rt.enqueue(input_, cl::NDRange(ocl::round_up(twp, kPixelGroup), rows, s.cin), cl::NDRange(kPixelGroup, 1, 1),
                 label);
    } else {
      ocl::set_args(input_, "wino_input " + label, *in.buffer, cl_int(in.offset), *workspace.buffer, v_off,
                    cl_int(s.cin), cl_int(in.h), cl_int(in.w), cl_int(s.pad), cl_int(s.dilation), cl_int(rows),
                    cl_int(l.twg), cl_int(l.rs), cl_int(l.vps), cl_int(in.h * in.w), cl_int(y0));
      rt.enqueue(input_, cl::NDRange(l.twg, rows, ocl::round_up(s.cin, 32)), local, label);
    }

    ocl::set_args(gemm_, "wino_gemm " + label, *workspace.buffer, v_off, u_, *workspace.buffer, m_off, cl_int(s.cin),
                  cl_int(co_blocks_), cl_int(tp), cl_int(l.rs), cl_int(l.vps), cl_int(l.mps));
    const std::size_t tblocks = std::size_t(ceil_div(tp, kGroup * tiles_.nt));
    // One work-group along the co blocks (see kDefault): its wy work-items loop over all of them.
    const std::size_t wx = tiles_.wg_x, wy = tiles_.wg_y;
    rt.enqueue(gemm_, cl::NDRange(ocl::round_up(tblocks, wx), wy, kPositions), cl::NDRange(wx, wy, 1), label);

    const cl_int shift = cl_int(y0 * wo);
    ocl::set_args(output_, (px ? "wino_output_px " : "wino_output ") + label, *workspace.buffer, m_off, bias_,
                  *out.buffer, cl_int(out.offset + shift), *res.buffer, cl_int(res.offset + shift),
                  cl_int(residual ? 1 : 0), cl_int(s.cout), cl_int(ho - y0), cl_int(wo), cl_int(s.dilation),
                  cl_int(rows), cl_int(px ? twp : l.twg), cl_int(l.rs), cl_int(l.mps), cl_int(s.relu ? 1 : 0),
                  cl_int(ho * wo));
    if (px)
      rt.enqueue(output_, cl::NDRange(ocl::round_up(twp, kPixelGroup), rows, s.cout), cl::NDRange(kPixelGroup, 1, 1),
                 label);
    else
      rt.enqueue(output_, cl::NDRange(l.twg, rows, ocl::round_up(s.cout, 32)), local, label);
  }
}

// --- its op kind ---------------------------------------------------------------------------------------

namespace {

struct Conv2dWinogradOp : LayerOp {
  Conv2dWinograd op;
  Conv2dWinogradOp(ocl::Runtime& rt, const Conv2dSpec& s, const FoldedLayer& f, const WinogradTiles& t,
                   WinogradTransforms transforms)
      : op(rt, s, f.weights, f.bias, t, Conv2dWinograd::kWorkspaceBudget, transforms) {}
  void validate(const NodeIo& io) const override {
    op.validate(io.in(0), io.out(), io.second_input(), io.workspace(), io.node.label);
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    op.run(rt, io.in(0), io.out(), io.second_input(), io.workspace(), io.node.label);
  }
  std::size_t weight_bytes() const override { return op.weight_bytes(); }
};

// Forms of conv2d for the layers Conv2dWinograd::preferred picks (whatever the size): Conv2dWinograd, its
// transforms in vectors, on a CPU-class device, instead of the direct conv; Conv2dWinogradPixels, its
// transforms per tile (a GPU's coalesced form), listed beside it and chosen wherever it runs, a GPU class.
struct Conv2dWinogradKind : OpKind {
  const WinogradTransforms transforms;
  Conv2dWinogradKind(graph::OpType type, WinogradTransforms t) : OpKind(type), transforms(t) {}
  bool pixels() const { return transforms == WinogradTransforms::Pixels; }
  graph::OpType form_of() const override { return graph::OpType::Conv2d; }
  FormUse use(const graph::LayerSpec& l) const override {
    if (!Conv2dWinograd::preferred(conv2d_spec(l))) return FormUse::Never;
    return pixels() ? FormUse::PerSize : FormUse::Instead;
  }
  bool runs_on(bool cpu_class) const override { return cpu_class != pixels(); }
  bool chosen(const graph::LayerSpec&, int, int) const override { return true; }
  std::size_t weight_bytes(const ocl::DeviceInfo&, const graph::LayerSpec& l) const override {
    return Conv2dWinograd::weight_bytes(conv2d_spec(l));
  }
  std::unique_ptr<LayerOp> make_layer(ocl::Runtime& rt, const graph::LayerSpec& l, const FoldedLayer& f,
                                      const TileSource& src) const override {
    const Conv2dSpec s = conv2d_spec(l);
    const WinogradTiles t = pick_tiles(Conv2dWinograd::schema(), Conv2dWinograd::default_tiles(), src,
                                       [&](const WinogradTiles& x) { return Conv2dWinograd::tile_problem(rt.info(), s, x); });
    return std::make_unique<Conv2dWinogradOp>(rt, s, f, t, transforms);
  }
  std::string tile_key(const graph::LayerSpec& l) const override {
    return (pixels() ? "winograd_px " : "winograd ") + io_string(l) + " d" + std::to_string(l.dilation);
  }
  std::vector<nlohmann::json> tile_candidates(const ocl::DeviceInfo& d, const graph::LayerSpec& l) const override {
    return tiles_as_json(Conv2dWinograd::schema(), Conv2dWinograd::gemm_candidates(d, l.cout, Conv2dWinograd::default_tiles()));
  }
  bool needs_workspace() const override { return true; }
  std::size_t workspace_floats(const graph::LayerSpec& l, int oh, int ow, unsigned) const override {
    return Conv2dWinograd::workspace_floats(conv2d_spec(l), oh, ow);
  }
  double performed_flops(const graph::Graph& g, const graph::Node& n) const override {
    const graph::TensorInfo& o = g.tensors[n.output];
    return Conv2dWinograd::gemm_flops(conv2d_spec(g.layers.at(n.layer)), o.h, o.w);
  }
  const char* performed_kernel() const override { return "wino_gemm"; }
};

}  // namespace

const OpKind& conv2d_winograd_kind() {
  static const Conv2dWinogradKind k(graph::OpType::Conv2dWinograd, WinogradTransforms::Vectors);
  return k;
}

const OpKind& conv2d_winograd_pixels_kind() {
  static const Conv2dWinogradKind k(graph::OpType::Conv2dWinogradPixels, WinogradTransforms::Pixels);
  return k;
}

}  // namespace psmnet::ops
