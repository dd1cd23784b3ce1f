#include "ops/cost_volume_split.hpp"
#include "ops/op_kind.hpp"
#include "ops/layer_specs.hpp"

#include <algorithm>

#include "ops/tile_schema.hpp"
#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

namespace {

constexpr int kEdgeChannels = 4;  // output channels per cvs_edges work-item
constexpr int kCombineWidth = 16;  // outputs along W per cvs_combine work-item

std::string spec_string(const Conv3dSpec& s) {
  return "cost_volume_split(cin=" + std::to_string(s.cin) + ", cout=" + std::to_string(s.cout) + ", stride=" +
         std::to_string(s.stride) + ")";
}

const Conv3dSpec& checked(const Conv3dSpec& s, const std::vector<float>& w, const std::vector<float>& b) {
  if (s.cin < 2 || s.cin % 2 != 0 || s.cout < 1 || s.stride != 1)
    invalid(spec_string(s) + ": needs an even cin >= 2, cout >= 1 and stride 1");
  // The two 2D convs read the features as float (the feature net stays float with fp16 storage).
  if (s.storage != Storage::Float) invalid(spec_string(s) + ": the features must be float");
  const std::size_t nw = std::size_t(s.cout) * s.cin * 27;
  if (w.size() != nw || b.size() != std::size_t(s.cout))
    invalid(spec_string(s) + ": got " + std::to_string(w.size()) + " weights and " + std::to_string(b.size()) +
            " biases, expected " + std::to_string(nw) + " and " + std::to_string(s.cout));
  return s;
}


// [kd * cout + o][c][ky][kx] = W[o][side * C + c][kd][ky][kx].
std::vector<float> side_weights(const Conv3dSpec& s, const std::vector<float>& w, int side) {
  const int c2 = s.cin / 2;
  std::vector<float> out(std::size_t(3) * s.cout * c2 * 9);
  for (int kd = 0; kd < 3; ++kd)
    for (int o = 0; o < s.cout; ++o)
      for (int c = 0; c < c2; ++c)
        for (int k = 0; k < 9; ++k)
          out[((std::size_t(kd) * s.cout + o) * c2 + c) * 9 + k] = w[(std::size_t(o) * s.cin + side * c2 + c) * 27 + kd * 9 + k];
  return out;
}

int padded_cout(const Conv3dSpec& s) { return (s.cout + kEdgeChannels - 1) / kEdgeChannels * kEdgeChannels; }

// The edge columns' weights [kind * 3 + kd][ky][c][opad]: kind 0 = left kx 2, 1 = left kx 0, 2 = right kx 2.
std::vector<float> edge_weights(const Conv3dSpec& s, const std::vector<float>& w) {
  const int c2 = s.cin / 2, opad = padded_cout(s);
  const int side[3] = {0, 0, 1}, kx[3] = {2, 0, 2};
  std::vector<float> out(std::size_t(9) * 3 * c2 * opad, 0.f);
  for (int kind = 0; kind < 3; ++kind)
    for (int kd = 0; kd < 3; ++kd)
      for (int ky = 0; ky < 3; ++ky)
        for (int c = 0; c < c2; ++c)
          for (int o = 0; o < s.cout; ++o)
            out[(((std::size_t(kind) * 3 + kd) * 3 + ky) * c2 + c) * opad + o] =
                w[(std::size_t(o) * s.cin + side[kind] * c2 + c) * 27 + kd * 9 + ky * 3 + kx[kind]];
  return out;
}

std::vector<float> zeros(int n) { return std::vector<float>(std::size_t(n), 0.f); }

std::size_t align16(std::size_t n) { return (n + 15) / 16 * 16; }

}  // namespace

Conv2dSpec CostVolumeSplit::conv2d_spec(const Conv3dSpec& s) { return {s.cin / 2, 3 * s.cout, 3, 1, 1, 1, false}; }

CostVolumeSplit::CostVolumeSplit(ocl::Runtime& rt, const Conv3dSpec& spec, const std::vector<float>& weights,
                                 const std::vector<float>& bias, const Conv2dTiles& tiles)
    : spec_(checked(spec, weights, bias)),
      left_(rt, conv2d_spec(spec), side_weights(spec, weights, 0), zeros(3 * spec.cout), tiles),
      right_(rt, conv2d_spec(spec), side_weights(spec, weights, 1), zeros(3 * spec.cout), tiles) {
  const std::vector<float> ew = edge_weights(spec_, weights);
  edge_weights_ = rt.upload(ew);
  bias_ = rt.upload(bias);
  weight_bytes_ = left_.weight_bytes() + right_.weight_bytes() + (ew.size() + bias.size()) * sizeof(float);
  edges_ = rt.kernel("cost_volume_split", "cvs_edges");
  const char* out_opt = spec_.out_storage == Storage::Half ? "-DOUT_HALF=1" : "";
  combine_ = rt.kernel("cost_volume_split", "cvs_combine", out_opt);
}

std::size_t CostVolumeSplit::weight_bytes(const ocl::DeviceInfo& device, const Conv3dSpec& spec,
                                          const Conv2dTiles& tiles) {
  const Conv2dSpec s2 = conv2d_spec(spec);
  const std::size_t conv2d = Conv2d::weight_bytes(s2, Conv2d::resolve(device, s2, tiles));
  const std::size_t edges = std::size_t(9) * 3 * (spec.cin / 2) * padded_cout(spec);
  return 2 * conv2d + (edges + spec.cout) * sizeof(float);
}

CostVolumeSplit::Layout CostVolumeSplit::layout(const Conv3dSpec& s, int h, int w, int disparities) {
  Layout l;
  l.j = std::min(disparities, w + 1);
  const std::size_t map = std::size_t(3) * s.cout * h * w;
  l.a = 0;
  l.b = align16(map);
  l.e = l.b + align16(map);
  l.floats = l.e + align16(std::size_t(9) * s.cout * h * l.j);
  return l;
}

std::size_t CostVolumeSplit::workspace_floats(const Conv3dSpec& spec, int h, int w, int disparities) {
  return layout(spec, h, w, disparities).floats;
}

std::size_t CostVolumeSplit::workspace_floats(const Conv3dSpec& spec, int h, int w) {
  return workspace_floats(spec, h, w, w + 1);  // more levels than w + 1 need no more edge columns
}

void CostVolumeSplit::validate(const TensorView& left, const TensorView& right, int disparities,
                               const TensorView& out, const TensorView& workspace, const std::string& label) const {
  const Conv3dSpec& s = spec_;
  check_view(label, "left features", left);
  if (disparities < 1)
    invalid(label + ": cost volume of " + std::to_string(disparities) + " disparities over " + left.shape_string() +
            " features is empty");
  const int c = s.cin / 2, h = left.h, w = left.w;
  check_shape(label, "left features", left, c, 1, h, w);
  check_shape(label, "right features", right, c, 1, h, w);
  check_storage(label, "left features", left, Storage::Float);
  check_storage(label, "right features", right, Storage::Float);
  check_shape(label, "output", out, s.cout, disparities, h, w);
  check_storage(label, "output", out, s.out_storage);
  check_int_range(label, double(s.cout) * disparities * h * w);
  check_disjoint(label, "left features", left, "output", out);
  check_disjoint(label, "right features", right, "output", out);
  const Layout l = layout(s, h, w, disparities);
  check_workspace(label, workspace, l.floats);
  check_storage(label, "workspace", workspace, Storage::Float);
  check_disjoint(label, "workspace", workspace, "left features", left);
  check_disjoint(label, "workspace", workspace, "right features", right);
  check_disjoint(label, "workspace", workspace, "output", out);
  // The two 2D convs' outputs in the workspace (planned views like it, where it is one).
  const TensorView a{workspace.buffer, int(workspace.offset + l.a), 3 * s.cout, 1, h, w, Storage::Float, workspace.capacity};
  const TensorView b{workspace.buffer, int(workspace.offset + l.b), 3 * s.cout, 1, h, w, Storage::Float, workspace.capacity};
  left_.validate(left, a, nullptr, label);
  right_.validate(right, b, nullptr, label);
}

void CostVolumeSplit::run(ocl::Runtime& rt, const TensorView& left, const TensorView& right, int disparities,
                          const TensorView& out, const TensorView& workspace, const std::string& label) {
  const Conv3dSpec& s = spec_;
  const int c = s.cin / 2, h = left.h, w = left.w;
  const Layout l = layout(s, h, w, disparities);
  const cl_int a_off = cl_int(workspace.offset + l.a), b_off = cl_int(workspace.offset + l.b),
               e_off = cl_int(workspace.offset + l.e);
  const TensorView a{workspace.buffer, a_off, 3 * s.cout, 1, h, w}, b{workspace.buffer, b_off, 3 * s.cout, 1, h, w};
  left_.run(rt, left, a, nullptr, label);
  right_.run(rt, right, b, nullptr, label);

  int wg_x = 0, wg_y = 0;
  default_work_group(rt.info(), wg_x, wg_y);
  const int groups = padded_cout(s) / kEdgeChannels;
  ocl::set_args(edges_, "cvs_edges " + label, *left.buffer, cl_int(left.offset), *right.buffer, cl_int(right.offset),
                edge_weights_, *workspace.buffer, e_off, cl_int(c), cl_int(s.cout), cl_int(h), cl_int(w), cl_int(l.j));
  detail::enqueue_3d(rt, edges_, (l.j + 15) / 16, h, std::size_t(9) * groups, wg_x, wg_y, label);

  ocl::set_args(combine_, "cvs_combine " + label, *workspace.buffer, a_off, b_off, e_off, bias_, *out.buffer,
                cl_int(out.offset), cl_int(s.cout), cl_int(disparities), cl_int(h), cl_int(w), cl_int(l.j),
                cl_int(s.relu ? 1 : 0));
  // 8 x 8 work-items (128 columns x 8 rows of one channel) where the device runs that many: on PoCL's CPU
  // device the default 4 x 4 groups took ~1.7x as long (each group is a task of its own; 256x512, shared
  // 2-core Xeon, against the implicit-volume conv3d in the same runs).
  const bool wide = work_group_problem(rt.info(), 8, 8).empty();
  detail::enqueue_3d(rt, combine_, (w + kCombineWidth - 1) / kCombineWidth, h, std::size_t(s.cout), wide ? 8 : wg_x,
                     wide ? 8 : wg_y, label);
}

// --- its op kind ---------------------------------------------------------------------------------------

namespace {

struct CostVolumeSplitOp : LayerOp {
  CostVolumeSplit op;
  CostVolumeSplitOp(ocl::Runtime& rt, const Conv3dSpec& s, const FoldedLayer& f, const Conv2dTiles& t)
      : op(rt, s, f.weights, f.bias, t) {}
  void validate(const NodeIo& io) const override {
    op.validate(io.in(0), io.in(1), io.node.param, io.out(), io.workspace(), io.node.label);
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    op.run(rt, io.in(0), io.in(1), io.node.param, io.out(), io.workspace(), io.node.label);
  }
  std::size_t weight_bytes() const override { return op.weight_bytes(); }
};

// A form of the cost-volume conv, run instead of it everywhere. Its tile is the register tile of its two
// 2D convs (a class of its own: they are C -> 3 x cout).
struct CostVolumeSplitKind : OpKind {
  CostVolumeSplitKind() : OpKind(graph::OpType::CostVolumeSplit) {}
  graph::OpType form_of() const override { return graph::OpType::CostVolumeConv3d; }
  // Its 2D convs read float features: a cost volume of half features keeps the direct conv.
  FormUse use(const graph::LayerSpec& l) const override {
    return l.storage == Storage::Float ? FormUse::Instead : FormUse::Never;
  }
  std::size_t weight_bytes(const ocl::DeviceInfo& d, const graph::LayerSpec& l) const override {
    return CostVolumeSplit::weight_bytes(d, conv3d_spec(l));
  }
  std::unique_ptr<LayerOp> make_layer(ocl::Runtime& rt, const graph::LayerSpec& l, const FoldedLayer& f,
                                      const TileSource& src) const override {
    const Conv2dSpec s = CostVolumeSplit::conv2d_spec(conv3d_spec(l));
    const Conv2dTiles t = pick_tiles(Conv2d::schema(), Conv2d::resolve(rt.info(), s, {}), src,
                                     [&](const Conv2dTiles& x) { return Conv2d::tile_problem(rt.info(), x); });
    return std::make_unique<CostVolumeSplitOp>(rt, conv3d_spec(l), f, t);
  }
  std::string tile_key(const graph::LayerSpec& l) const override { return "costvolume_split " + io_string(l); }
  std::vector<nlohmann::json> tile_candidates(const ocl::DeviceInfo& d, const graph::LayerSpec& l) const override {
    return tiles_as_json(Conv2d::schema(), Conv2d::candidates(d, CostVolumeSplit::conv2d_spec(conv3d_spec(l))));
  }
  bool needs_workspace() const override { return true; }
  std::size_t workspace_floats(const graph::LayerSpec& l, int oh, int ow, unsigned) const override {
    return CostVolumeSplit::workspace_floats(conv3d_spec(l), oh, ow);
  }
  // Its two 2D convs (one per feature map); the edge terms and the combine, adds over D shifts, are not
  // counted.
  double performed_flops(const graph::Graph& g, const graph::Node& n) const override {
    const graph::TensorInfo& o = g.tensors[n.output];
    return 2 * Conv2d::flops(CostVolumeSplit::conv2d_spec(conv3d_spec(g.layers.at(n.layer))), o.h, o.w);
  }
  const char* performed_kernel() const override { return "conv2d"; }
};

}  // namespace

const OpKind& cost_volume_split_kind() {
  static const CostVolumeSplitKind k;
  return k;
}

}  // namespace psmnet::ops
