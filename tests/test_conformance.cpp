// One conformance test per op with weights, over every form of the op that runs on this device and every
// tile `tune` would try for it (model::form_candidates): each made through its ops::OpKind as the loader
// makes it, validated and enqueued on one node of a small graph, against the op's host reference (the one
// selftest uses, src/selftest/references). A new form, or a new tile of a form, is covered here without a
// test of its own. The output is a channel slice of a bigger tensor each time; the ops' own tests keep the
// cases of one form (in place, half storage, refusals, the Oclgrind sizes).
#include <catch2/catch.hpp>

#include <string>
#include <vector>

#include "graph/graph.hpp"
#include "model/forms.hpp"
#include "selftest/references.hpp"
#include "test_util.hpp"

using namespace psmnet;
using graph::LayerSpec;
using graph::OpType;

namespace {

struct Case {
  LayerSpec spec;
  int d, h, w;            // the input's (per feature map for the cost volume; d unused in 2D)
  bool residual = false;  // an input added before the ReLU
  int disparities = 0;    // the cost-volume conv: its output's depth
};

LayerSpec layer(OpType type, int cin, int cout, int kernel, int stride, int dilation, bool relu) {
  LayerSpec s;
  s.type = type;
  s.cin = cin, s.cout = cout, s.kernel = kernel, s.stride = stride, s.dilation = dilation;
  s.pad = kernel == 1 ? 0 : dilation;
  s.relu = relu;
  return s;
}

std::size_t elements(const graph::TensorInfo& t) { return std::size_t(t.c) * t.d * t.h * t.w; }

// The node's tensors (inputs, output, workspace) and the reference output, for the case's op.
struct Io {
  std::vector<graph::TensorInfo> tensors;
  std::vector<std::vector<float>> inputs;
  std::vector<int> input_ids;
  int output = -1;
  std::vector<float> want;
};

Io make_io(const Case& c, const ops::FoldedLayer& f) {
  const LayerSpec& s = c.spec;
  Io io;
  auto add = [&](int ch, int d, int h, int w, unsigned seed) {
    io.tensors.push_back({"t" + std::to_string(io.tensors.size()), ch, d, h, w});
    io.inputs.push_back(test::random_vector(elements(io.tensors.back()), seed));
    io.input_ids.push_back(int(io.tensors.size()) - 1);
    return io.inputs.back();
  };
  const std::vector<float>* res = nullptr;
  switch (s.type) {
    case OpType::Conv2d: {
      const auto in = add(s.cin, 1, c.h, c.w, 11);
      const int oh = (c.h + 2 * s.pad - s.dilation * (s.kernel - 1) - 1) / s.stride + 1;
      const int ow = (c.w + 2 * s.pad - s.dilation * (s.kernel - 1) - 1) / s.stride + 1;
      if (c.residual) res = &(add(s.cout, 1, oh, ow, 12), io.inputs.back());
      int rh = 0, rw = 0;
      io.want = selftest::conv2d(in, s.cin, c.h, c.w, f.weights, f.bias, s.cout, s.kernel, s.stride, s.pad, s.dilation,
                                 res, s.relu, rh, rw);
      io.tensors.push_back({"out", s.cout, 1, oh, ow});
      break;
    }
    case OpType::Conv3d: {
      const auto in = add(s.cin, c.d, c.h, c.w, 11);
      const int od = (c.d - 1) / s.stride + 1, oh = (c.h - 1) / s.stride + 1, ow = (c.w - 1) / s.stride + 1;
      if (c.residual) res = &(add(s.cout, od, oh, ow, 12), io.inputs.back());
      io.want = selftest::conv3d(in, s.cin, c.d, c.h, c.w, f.weights, f.bias, s.cout, s.stride, res, s.relu);
      io.tensors.push_back({"out", s.cout, od, oh, ow});
      break;
    }
    case OpType::CostVolumeConv3d: {
      const int ch = s.cin / 2;
      const auto left = add(ch, 1, c.h, c.w, 11);
      const auto right = add(ch, 1, c.h, c.w, 12);
      const auto cost = selftest::cost_volume(left, right, ch, c.disparities, c.h, c.w);
      io.want = selftest::conv3d(cost, s.cin, c.disparities, c.h, c.w, f.weights, f.bias, s.cout, 1, nullptr, s.relu);
      io.tensors.push_back({"out", s.cout, c.disparities, c.h, c.w});
      break;
    }
    case OpType::Deconv3d: {
      const auto in = add(s.cin, c.d, c.h, c.w, 11);
      res = &(add(s.cout, 2 * c.d, 2 * c.h, 2 * c.w, 12), io.inputs.back());  // the node always has one
      io.want = selftest::deconv3d(in, s.cin, c.d, c.h, c.w, f.weights, f.bias, s.cout, c.residual ? res : nullptr, s.relu);
      if (!c.residual) io.input_ids.pop_back();
      io.tensors.push_back({"out", s.cout, 2 * c.d, 2 * c.h, 2 * c.w});
      break;
    }
    default:
      FAIL("no conformance case for " << graph::op_name(s.type));
  }
  io.output = int(io.tensors.size()) - 1;
  return io;
}

// Every form of the case's op that a layer like it may run on this device, each with every candidate tile.
void check_every_form(const Case& c) {
  auto& rt = test::runtime();
  LayerSpec spec = c.spec;
  spec.forms = {spec.type};
  for (OpType f : ops::forms_of(spec.type))
    if (model::op_kind(f).use(spec) != ops::FormUse::Never) spec.forms.push_back(f);
  std::size_t nw = 1;
  for (long long d : model::weight_shape(spec)) nw *= std::size_t(d);
  const ops::FoldedLayer folded{test::random_vector(nw, 3), test::random_vector(std::size_t(spec.cout), 4)};
  const Io io = make_io(c, folded);
  std::vector<test::DeviceTensor> bufs;
  for (std::size_t i = 0; i < io.inputs.size(); ++i) {
    const graph::TensorInfo& t = io.tensors[i];
    bufs.push_back(test::to_device(io.inputs[i], t.c, t.d, t.h, t.w));
  }
  const graph::TensorInfo& out = io.tensors[io.output];
  int ran = 0;
  for (OpType form : model::runnable_forms(spec, rt.info().is_cpu)) {
    const ops::OpKind& kind = model::op_kind(form);
    graph::Graph g;
    g.layers["layer"] = spec;
    g.tensors = io.tensors;
    graph::Node n;
    n.type = form, n.label = std::string(graph::op_name(form)) + " " + kind.tile_key(spec), n.layer = "layer";
    n.inputs = io.input_ids, n.output = io.output, n.param = c.disparities;
    // The output is a channel slice of a bigger tensor (as the feature net's concatenation writes), the
    // rest of which must stay as it was.
    const test::SentinelSlice result(out.c + 5, 2, out.c, out.h, out.w, out.d);
    test::DeviceTensor work;
    if (kind.needs_workspace()) {
      const std::size_t ws = kind.workspace_floats(spec, out.h, out.w);
      g.tensors.push_back({"workspace", int(ws), 1, 1, 1});
      n.workspace = int(g.tensors.size()) - 1;
      work = test::device_zeros(int(ws), 1, 1, 1);
    }
    std::vector<TensorView> views(g.tensors.size());
    for (std::size_t i = 0; i < bufs.size(); ++i) views[i] = bufs[i].view;
    views[io.output] = result.view;
    if (n.workspace >= 0) views[n.workspace] = work.view;
    // Direct sums round as the reference's float result; the Winograd transforms about 2x more.
    const double tol = form == spec.type ? 2e-5 : 1e-4;
    for (const nlohmann::json& tiles : model::form_candidates(rt.info(), spec, form)) {
      if (kind.choice_field() && !tiles.value(kind.choice_field(), true)) continue;  // the first form: above
      const nlohmann::json fields = model::without_choice(kind, tiles);
      INFO(n.label << " " << fields.dump());
      ops::TileSource src;
      src.tiles = &fields, src.key = kind.tile_key(spec);
      std::unique_ptr<ops::LayerOp> op;
      try {
        op = kind.make_layer(rt, spec, folded, src);
      } catch (const Error& e) {  // a candidate this device refuses (tune skips it too)
        CHECK(e.code() == ErrorCode::InvalidArgument);
        continue;
      }
      const ops::NodeIo node_io{g, n, views};
      op->validate(node_io);
      op->enqueue(rt, node_io);
      const test::Diff d = test::compare(result.slice(), io.want);
      INFO("max err " << d.max_abs << ", max |ref| " << d.max_ref);
      CHECK(d.max_abs <= tol * (1.0 + d.max_ref));
      CHECK(result.touched_outside() == 0);
      ++ran;
    }
  }
  CHECK(ran >= 2);  // at least the default tile and one other of some form
}

}  // namespace

TEST_CASE("conformance: conv2d in every form and tile equals the reference", "[conformance][conv2d][kernel]") {
  // 64 input channels: the 3x3 stride-1 convs also run as Winograd (dilation 1 and 2).
  check_every_form({layer(OpType::Conv2d, 64, 24, 3, 1, 1, true), 1, 11, 19, true});
  check_every_form({layer(OpType::Conv2d, 64, 16, 3, 1, 2, false), 1, 10, 21});
  check_every_form({layer(OpType::Conv2d, 5, 12, 3, 2, 1, true), 1, 13, 17});
  check_every_form({layer(OpType::Conv2d, 32, 8, 1, 1, 1, false), 1, 7, 9, true});
}

TEST_CASE("conformance: conv3d in every form and tile equals the reference", "[conformance][conv3d][kernel]") {
  // 32 -> 32 stride 1: also the 3D Winograd on a CPU-class device.
  check_every_form({layer(OpType::Conv3d, 32, 32, 3, 1, 1, true), 5, 6, 10, true});
  check_every_form({layer(OpType::Conv3d, 16, 24, 3, 2, 1, true), 6, 7, 9});
  check_every_form({layer(OpType::Conv3d, 32, 1, 3, 1, 1, false), 4, 6, 8});  // a head
}

TEST_CASE("conformance: the cost-volume conv in every form and tile equals the reference",
          "[conformance][cost_volume_split][kernel]") {
  Case c{layer(OpType::CostVolumeConv3d, 16, 8, 3, 1, 1, true), 1, 6, 20};
  c.disparities = 5;
  check_every_form(c);
}

TEST_CASE("conformance: deconv3d in every tile equals the reference", "[conformance][deconv3d][kernel]") {
  check_every_form({layer(OpType::Deconv3d, 16, 8, 3, 2, 1, true), 3, 4, 5, true});
  check_every_form({layer(OpType::Deconv3d, 8, 16, 3, 2, 1, false), 2, 3, 7});
}
