// One conformance test per op with weights, over every form of the op that runs on this device and every
// tile `tune` would try for it (model::form_candidates; a case's fp16 and in-place repeats, and a second
// runtime, take a covering subset of them: Tiles below): each made through its ops::OpKind as the loader
// makes it, validated and enqueued on one node of a small graph, against the op's host reference (the one
// selftest uses, src/selftest/references). A new form, or a new tile of a form, is covered here without a
// test of its own. The output is a channel slice of a bigger tensor each time; cases add a residual, the
// output written over that residual (in place, as the graph plans the classifiers' last convs), fp16
// storage, and the shapes each form must refuse; the [oclgrind] case runs every form's default tile at
// sizes Oclgrind checks in seconds (races, out-of-bounds accesses).
#include <catch2/catch.hpp>

#include <cstdlib>
#include <map>
#include <set>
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
  bool in_place = false;  // the output written over the residual
  Storage storage = Storage::Float, out_storage = Storage::Float;  // the 3D ops' input and output/residual
};

LayerSpec layer(OpType type, int cin, int cout, int kernel, int stride, int dilation, bool relu) {
  LayerSpec s;
  s.type = type;
  s.cin = cin, s.cout = cout, s.kernel = kernel, s.stride = stride, s.dilation = dilation;
  s.pad = kernel == 1 ? 0 : dilation;
  s.relu = relu;
  return s;
}

Case in_place(Case c) {
  c.residual = c.in_place = true;
  return c;
}
Case stored(Case c, Storage in, Storage out) {
  c.storage = in, c.out_storage = out;
  c.spec.storage = in, c.spec.out_storage = out;
  return c;
}

// The node's tensors (inputs, output, workspace), the inputs' values (as stored) and the reference output.
struct Io {
  std::vector<graph::TensorInfo> tensors;
  std::map<int, std::vector<float>> inputs;  // by tensor; in place, the output's is the residual
  std::vector<int> input_ids;
  int output = -1;
  std::vector<float> want;
};

Io make_io(const Case& c, const ops::FoldedLayer& f) {
  const LayerSpec& s = c.spec;
  Io io;
  // A tensor of the node, random-valued when it is an input (rounded as its storage keeps it).
  auto add = [&](int ch, int d, int h, int w, Storage storage, unsigned seed) -> const std::vector<float>& {
    graph::TensorInfo t{"t" + std::to_string(io.tensors.size()), ch, d, h, w};
    t.storage = storage;
    io.tensors.push_back(t);
    const int id = int(io.tensors.size()) - 1;
    std::vector<float> v = test::random_vector(t.elements(), seed);
    io.inputs[id] = storage == Storage::Half ? test::rounded_to_half(v) : v;
    io.input_ids.push_back(id);
    return io.inputs[id];
  };
  // The output: the residual itself in place, else a tensor of its own.
  auto output = [&](int ch, int d, int h, int w) {
    if (c.in_place) {
      io.output = io.input_ids.back();
      return;
    }
    graph::TensorInfo t{"out", ch, d, h, w};
    t.storage = c.out_storage;
    io.tensors.push_back(t);
    io.output = int(io.tensors.size()) - 1;
  };
  const std::vector<float>* res = nullptr;
  switch (s.type) {
    case OpType::Conv2d: {
      const auto& in = add(s.cin, 1, c.h, c.w, Storage::Float, 11);
      const int oh = (c.h + 2 * s.pad - s.dilation * (s.kernel - 1) - 1) / s.stride + 1;
      const int ow = (c.w + 2 * s.pad - s.dilation * (s.kernel - 1) - 1) / s.stride + 1;
      if (c.residual) res = &add(s.cout, 1, oh, ow, Storage::Float, 12);
      int rh = 0, rw = 0;
      io.want = selftest::conv2d(in, s.cin, c.h, c.w, f.weights, f.bias, s.cout, s.kernel, s.stride, s.pad, s.dilation,
                                 res, s.relu, rh, rw);
      output(s.cout, 1, oh, ow);
      break;
    }
    case OpType::Conv3d: {
      const auto& in = add(s.cin, c.d, c.h, c.w, c.storage, 11);
      const int od = (c.d - 1) / s.stride + 1, oh = (c.h - 1) / s.stride + 1, ow = (c.w - 1) / s.stride + 1;
      if (c.residual) res = &add(s.cout, od, oh, ow, c.out_storage, 12);
      io.want = selftest::conv3d(in, s.cin, c.d, c.h, c.w, f.weights, f.bias, s.cout, s.stride, res, s.relu);
      output(s.cout, od, oh, ow);
      break;
    }
    case OpType::CostVolumeConv3d: {
      const int ch = s.cin / 2;
      const auto& left = add(ch, 1, c.h, c.w, c.storage, 11);
      const auto& right = add(ch, 1, c.h, c.w, c.storage, 12);
      const auto cost = selftest::cost_volume(left, right, ch, c.disparities, c.h, c.w);
      io.want = selftest::conv3d(cost, s.cin, c.disparities, c.h, c.w, f.weights, f.bias, s.cout, 1, nullptr, s.relu);
      output(s.cout, c.disparities, c.h, c.w);
      break;
    }
    case OpType::Deconv3d: {
      const auto& in = add(s.cin, c.d, c.h, c.w, c.storage, 11);
      if (c.residual) res = &add(s.cout, 2 * c.d, 2 * c.h, 2 * c.w, c.out_storage, 12);
      io.want = selftest::deconv3d(in, s.cin, c.d, c.h, c.w, f.weights, f.bias, s.cout, res, s.relu);
      output(s.cout, 2 * c.d, 2 * c.h, 2 * c.w);
      break;
    }
    default:
      FAIL("no conformance case for " << graph::op_name(s.type));
  }
  return io;
}

// A layer of the case's shape, with every other form it may run (the builder's LayerSpec::forms).
LayerSpec layer_of_forms(const Case& c) {
  LayerSpec spec = c.spec;
  spec.forms = {spec.type};
  for (OpType f : ops::forms_of(spec.type))
    if (model::op_kind(f).use(spec) != ops::FormUse::Never) spec.forms.push_back(f);
  return spec;
}

// Every: each candidate tile. Covering: the default and then each candidate that gives some field a value no
// earlier one gave it, so every value of every field runs at least once (about a fifth of the candidates):
// a case's fp16 and in-place repeats, and every case on a second runtime (PSMNET_TEST_DEVICE, the CTest
// label "intel"), where the tiles' code has run in full on PoCL already and each program is a compile of
// about 2 s, most of the CI time. DefaultOnly: the default tile (Oclgrind).
enum class Tiles { Every, Covering, DefaultOnly };

std::vector<nlohmann::json> covering(const std::vector<nlohmann::json>& all) {
  std::set<std::pair<std::string, std::string>> given;
  std::vector<nlohmann::json> out;
  for (const nlohmann::json& t : all) {
    bool adds = out.empty();
    for (auto f = t.begin(); f != t.end(); ++f) adds = given.insert({f.key(), f.value().dump()}).second || adds;
    if (adds) out.push_back(t);
  }
  return out;
}

// The variant cases of an op (another storage, in place): the covering tiles; on a second runtime, all cases.
Tiles variant() { return Tiles::Covering; }
Tiles first() { return std::getenv("PSMNET_TEST_DEVICE") ? Tiles::Covering : Tiles::Every; }

// Every form of the case's op that a layer like it may run on this device, each with every candidate tile
// (or its default only), then the shapes each form must refuse.
void check_every_form(const Case& c, Tiles which) {
  auto& rt = test::runtime();
  const LayerSpec spec = layer_of_forms(c);
  std::size_t nw = 1;
  for (long long d : model::weight_shape(spec)) nw *= std::size_t(d);
  const ops::FoldedLayer folded{test::random_vector(nw, 3), test::random_vector(std::size_t(spec.cout), 4)};
  const Io io = make_io(c, folded);
  std::map<int, test::DeviceTensor> bufs;
  for (const auto& [id, values] : io.inputs) {
    const graph::TensorInfo& t = io.tensors[id];
    if (id != io.output)
      bufs[id] = t.storage == Storage::Half ? test::to_device_half(values, t.c, t.d, t.h, t.w)
                                            : test::to_device(values, t.c, t.d, t.h, t.w);
  }
  const graph::TensorInfo& out = io.tensors[io.output];
  const bool half_out = out.storage == Storage::Half;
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
    const test::SentinelSlice result(out.c + 5, 2, out.c, out.h, out.w, out.d, out.storage);
    test::DeviceTensor work;
    if (kind.needs_workspace()) {
      const std::size_t ws = kind.workspace_floats(spec, out.h, out.w, test::runtime().info().compute_units);
      g.tensors.push_back({"workspace", int(ws), 1, 1, 1});
      n.workspace = int(g.tensors.size()) - 1;
      work = test::device_zeros(int(ws), 1, 1, 1);
    }
    std::vector<TensorView> views(g.tensors.size());
    for (const auto& [id, b] : bufs) views[id] = b.view;
    views[io.output] = result.view;
    if (n.workspace >= 0) views[n.workspace] = work.view;
    // Direct sums round as the reference's float result; the Winograd transforms about 2x more.
    const double tol = form == spec.type ? 2e-5 : 1e-4;
    std::vector<nlohmann::json> candidates = model::form_candidates(rt.info(), spec, form);
    if (which == Tiles::DefaultOnly) candidates.resize(1);
    if (which == Tiles::Covering) candidates = covering(candidates);
    for (const nlohmann::json& tiles : candidates) {
      if (kind.choice_field() && !tiles.value(kind.choice_field(), true)) continue;  // the first form: above
      const nlohmann::json fields = model::without_choice(kind, tiles);
      INFO(n.label << " " << fields.dump() << (c.in_place ? ", in place" : "") << (half_out ? ", half output" : ""));
      ops::TileSource src;
      src.tiles = &fields, src.key = kind.tile_key(spec);
      std::unique_ptr<ops::LayerOp> op;
      try {
        op = kind.make_layer(rt, spec, folded, src);
      } catch (const Error& e) {  // a candidate this device refuses (tune skips it too)
        CHECK(e.code() == ErrorCode::InvalidArgument);
        continue;
      }
      if (c.in_place) result.fill(io.inputs.at(io.output));  // the residual, overwritten by each run
      const ops::NodeIo node_io{g, n, views};
      op->validate(node_io);
      op->enqueue(rt, node_io);
      const std::vector<float> got = result.slice();
      const test::Diff d = test::compare(got, io.want);
      INFO("max err " << d.max_abs << ", max |ref| " << d.max_ref);
      if (half_out)
        CHECK(test::half_output_ratio(got, io.want, tol * (1.0 + d.max_ref)) <= 1.0);
      else
        CHECK(d.max_abs <= tol * (1.0 + d.max_ref));
      CHECK(result.touched_outside() == 0);
      ++ran;
    }

    // Refused before anything runs: an output one row taller than the input gives, or stored otherwise
    // than the layer says.
    std::unique_ptr<ops::LayerOp> op = kind.make_layer(rt, spec, folded, ops::TileSource{});
    const test::DeviceTensor tall = half_out ? test::device_zeros_half(out.c, out.d, out.h + 1, out.w)
                                             : test::device_zeros(out.c, out.d, out.h + 1, out.w);
    const test::DeviceTensor other = half_out ? test::device_zeros(out.c, out.d, out.h, out.w)
                                              : test::device_zeros_half(out.c, out.d, out.h, out.w);
    for (const test::DeviceTensor* wrong : {&tall, &other}) {
      if (wrong == &other && spec.type == OpType::Conv2d) continue;  // the 2D ops hold float only
      INFO(n.label << ": refuses an output " << wrong->view.shape_string());
      std::vector<TensorView> bad = views;
      bad[io.output] = wrong->view;
      CHECK_THROWS_AS(op->validate(ops::NodeIo{g, n, bad}), Error);
    }
  }
  CHECK(ran >= (which == Tiles::DefaultOnly ? 1 : 2));  // the default tile and, tuned, another of some form
}

}  // namespace

TEST_CASE("conformance: conv2d in every form and tile equals the reference", "[conformance][conv2d][kernel]") {
  // 64 input channels: the 3x3 stride-1 convs also run as Winograd (dilation 1 and 2).
  check_every_form({layer(OpType::Conv2d, 64, 24, 3, 1, 1, true), 1, 11, 19, true}, first());
  check_every_form({layer(OpType::Conv2d, 64, 16, 3, 1, 2, false), 1, 10, 21}, first());
  check_every_form({layer(OpType::Conv2d, 5, 12, 3, 2, 1, true), 1, 13, 17}, first());
  check_every_form({layer(OpType::Conv2d, 32, 8, 1, 1, 1, false), 1, 7, 9, true}, first());
  check_every_form(in_place({layer(OpType::Conv2d, 64, 32, 3, 1, 1, true), 1, 9, 13}), variant());
}

TEST_CASE("conformance: conv3d in every form and tile equals the reference", "[conformance][conv3d][kernel]") {
  // 32 -> 32 stride 1: also the 3D Winograd on a CPU-class device.
  check_every_form({layer(OpType::Conv3d, 32, 32, 3, 1, 1, true), 5, 6, 10, true}, first());
  check_every_form({layer(OpType::Conv3d, 16, 24, 3, 2, 1, true), 6, 7, 9}, first());
  check_every_form({layer(OpType::Conv3d, 32, 1, 3, 1, 1, false), 4, 6, 8}, first());  // a head
}

TEST_CASE("conformance: conv3d in place and in fp16 storage equals the reference", "[conformance][conv3d][fp16][kernel]") {
  const Case hourglass{layer(OpType::Conv3d, 32, 32, 3, 1, 1, true), 4, 5, 9, true};
  check_every_form(stored(hourglass, Storage::Half, Storage::Half), variant());
  check_every_form(in_place(stored(hourglass, Storage::Half, Storage::Half)), variant());
  check_every_form(stored({layer(OpType::Conv3d, 16, 32, 3, 2, 1, true), 6, 5, 8}, Storage::Half, Storage::Half), variant());
  // The classifiers' last conv with fp16 storage: half input, float cost added in place (the graph's plan).
  const Case head{layer(OpType::Conv3d, 32, 1, 3, 1, 1, false), 4, 6, 8};
  check_every_form(in_place(stored(head, Storage::Half, Storage::Float)), variant());
  check_every_form(in_place(head), variant());
}

TEST_CASE("conformance: the cost-volume conv in every form and tile equals the reference",
          "[conformance][cost_volume_split][kernel]") {
  Case c{layer(OpType::CostVolumeConv3d, 16, 8, 3, 1, 1, true), 1, 6, 20};
  c.disparities = 5;
  check_every_form(c, first());
  check_every_form(stored(c, Storage::Float, Storage::Half), variant());  // the graph's, with fp16 storage
  check_every_form(stored(c, Storage::Half, Storage::Half), variant());   // half features: the direct conv only
}

TEST_CASE("conformance: deconv3d in every tile equals the reference", "[conformance][deconv3d][kernel]") {
  check_every_form({layer(OpType::Deconv3d, 16, 8, 3, 2, 1, true), 3, 4, 5, true}, first());
  check_every_form({layer(OpType::Deconv3d, 8, 16, 3, 2, 1, false), 2, 3, 7}, first());
  check_every_form(stored({layer(OpType::Deconv3d, 16, 8, 3, 2, 1, true), 3, 4, 5, true}, Storage::Half, Storage::Half), variant());
  check_every_form(in_place({layer(OpType::Deconv3d, 16, 16, 3, 2, 1, true), 2, 3, 4}), variant());
}

TEST_CASE("conformance: every form's default tile at Oclgrind's sizes", "[conformance][oclgrind]") {
  check_every_form({layer(OpType::Conv2d, 64, 8, 3, 1, 1, true), 1, 5, 7, true}, Tiles::DefaultOnly);
  check_every_form(in_place(stored({layer(OpType::Conv3d, 32, 32, 3, 1, 1, true), 3, 4, 5}, Storage::Half, Storage::Half)),
                   Tiles::DefaultOnly);
  check_every_form({layer(OpType::Conv3d, 8, 16, 3, 2, 1, true), 4, 4, 6}, Tiles::DefaultOnly);
  check_every_form(in_place(stored({layer(OpType::Conv3d, 32, 1, 3, 1, 1, false), 2, 3, 5}, Storage::Half, Storage::Float)),
                   Tiles::DefaultOnly);
  Case cv{layer(OpType::CostVolumeConv3d, 8, 8, 3, 1, 1, true), 1, 3, 10};
  cv.disparities = 3;
  check_every_form(cv, Tiles::DefaultOnly);
  check_every_form(stored({layer(OpType::Deconv3d, 8, 8, 3, 2, 1, true), 2, 2, 3, true}, Storage::Half, Storage::Half),
                   Tiles::DefaultOnly);
}
