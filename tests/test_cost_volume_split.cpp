// ops::CostVolumeSplit (kernels/cost_volume_split.cl + two conv2d) against the naive cost volume and 3D
// conv of tests/naive_conv3d.hpp (double accumulation), at the conv3d tests' tolerance: the split sums the
// same n = cin * 27 products in a different order (two 2D sums of C * 9 per depth tap, then the taps), so
// its float32 rounding is of the same size as the direct conv's, kTol = 1e-5 x (1 + max |ref|).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "graph/planner.hpp"
#include "model/architecture.hpp"
#include "naive_conv3d.hpp"
#include "ops/conv3d.hpp"
#include "ops/cost_volume_split.hpp"
#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;

namespace {

constexpr double kTol = 1e-5;

struct SplitCase {
  int c, cout, disp, h, w;
  bool relu = true;
};

std::vector<float> random_weights(int cout, int cin, std::uint32_t seed) {
  const float s = 1.f / std::sqrt(float(cin * 27));
  return test::random_vector(std::size_t(cout) * cin * 27, seed, -s, s);
}

// Runs the split op on features at offsets of one buffer, the output at an offset of a buffer filled with
// garbage and the workspace at an offset of a NaN-filled one (a read of anything it did not write shows).
// Returns the output; checks the elements around it are untouched.
std::vector<float> run_split(ocl::Runtime& rt, const ops::Conv3dSpec& spec, const std::vector<float>& w,
                             const std::vector<float>& b, const std::vector<float>& left,
                             const std::vector<float>& right, const SplitCase& k, const ops::Conv2dTiles& tiles) {
  ops::CostVolumeSplit op(rt, spec, w, b, tiles);
  const int fs = k.c * k.h * k.w;
  std::vector<float> feats(1, 7.f);
  feats.insert(feats.end(), left.begin(), left.end());
  feats.insert(feats.end(), right.begin(), right.end());
  auto dfeat = test::to_device(feats, 1, 1, 1, int(feats.size()));
  const TensorView lv{&dfeat.buffer, 1, k.c, 1, k.h, k.w}, rv{&dfeat.buffer, 1 + fs, k.c, 1, k.h, k.w};
  const int n_out = k.cout * k.disp * k.h * k.w;
  const bool half = spec.out_storage == Storage::Half;
  auto dout = half ? test::to_device_half(std::vector<float>(std::size_t(n_out) + 5, 99.f), 1, 1, 1, n_out + 5)
                   : test::to_device(std::vector<float>(std::size_t(n_out) + 5, 99.f), 1, 1, 1, n_out + 5);
  const TensorView ov{&dout.buffer, 3, k.cout, k.disp, k.h, k.w, spec.out_storage};
  const int ws = int(ops::CostVolumeSplit::workspace_floats(spec, k.h, k.w, k.disp));
  auto dws = test::to_device(std::vector<float>(std::size_t(ws) + 16, std::numeric_limits<float>::quiet_NaN()), 1, 1,
                             1, ws + 16);
  const TensorView wv{&dws.buffer, 16, ws, 1, 1, 1};
  op.validate(lv, rv, k.disp, ov, wv, "split");
  op.run(rt, lv, rv, k.disp, ov, wv, "split");
  const auto all = test::from_device(dout.view);
  CHECK(std::count(all.begin(), all.begin() + 3, 99.f) == 3);
  CHECK(std::count(all.begin() + 3 + n_out, all.end(), 99.f) == 2);
  return std::vector<float>(all.begin() + 3, all.begin() + 3 + n_out);
}

void check_case(ocl::Runtime& rt, const SplitCase& k, const ops::Conv2dTiles& tiles = {}) {
  INFO("C " << k.c << " cout " << k.cout << " disparities " << k.disp << " H " << k.h << " W " << k.w << " relu "
            << k.relu << " 2D tile co " << tiles.co << " px " << tiles.px << " wg " << tiles.wg_x << "x" << tiles.wg_y);
  const int cin = 2 * k.c, fs = k.c * k.h * k.w;
  auto w = random_weights(k.cout, cin, 41 + k.c + k.w);
  auto b = test::random_vector(k.cout, 42 + k.disp, -0.2f, 0.2f);
  auto left = test::random_vector(std::size_t(fs), 43 + k.h);
  auto right = test::random_vector(std::size_t(fs), 44 + k.w);
  auto want = test::naive_conv3d(test::naive_cost_volume(left, right, k.c, k.disp, k.h, k.w), {cin, k.disp, k.h, k.w},
                                 w, b, k.cout, 1, nullptr, k.relu);
  const auto got = run_split(rt, {cin, k.cout, 1, k.relu}, w, b, left, right, k, tiles);
  const test::Diff diff = test::compare(got, want);
  INFO("max abs " << diff.max_abs << " max |ref| " << diff.max_ref);
  CHECK(diff.max_abs <= kTol * (1 + diff.max_ref));
}

}  // namespace

TEST_CASE("split cost-volume conv under the checker: one small case", "[cost_volume_split][kernel][oclgrind]") {
  // A row tail, a full 16-wide strip with the x = d boundary and the right border inside it, W < D.
  check_case(test::runtime(), {3, 5, 20, 2, 19});
}

TEST_CASE("split cost-volume conv matches the naive cost volume + conv3d", "[cost_volume_split][kernel]") {
  auto& rt = test::runtime();
  const SplitCase cases[] = {
      {5, 13, 3, 4, 6},            // rows shorter than a strip (the scalar tail only)
      {5, 13, 7, 4, 6},            // W < D: whole slices zero
      {2, 3, 1, 3, 20},            // one disparity level
      {2, 3, 2, 3, 20},            // two
      {3, 4, 5, 1, 33},            // H = 1; two strips and a tail
      {4, 5, 5, 3, 1},             // W = 1
      {3, 9, 40, 2, 37},           // D > W + 1: levels past the edge columns
      {5, 13, 17, 2, 16},          // one strip; d' = W: u = -1 at x = W - 1 meets the right border
      {4, 8, 20, 3, 48},           // x = d' - 1, d' and u = -1 inside full strips; right border in one
      {4, 8, 20, 3, 48, false},    // no ReLU: the negative sums too
      {32, 32, 12, 3, 64},         // PSMNet's channels (64 -> 32)
      {3, 20, 6, 2, 21},           // cout not a multiple of the edge kernel's 8 channels
  };
  for (const SplitCase& k : cases) check_case(rt, k);
}

TEST_CASE("split cost-volume conv with other 2D-conv tiles still matches the naive reference", "[cost_volume_split][kernel]") {
  // Its tile class (costvolume_split) sets the register tile of its two 2D convs: the shipped AVX2 entry's,
  // tune's pick there, a GPU-like narrow one; C -> 3 x cout channels that no tile's co divides evenly too.
  auto& rt = test::runtime();
  const ops::Conv2dTiles tiles[] = {{16, 4, 16, 1}, {16, 12, 8, 2}, {8, 1, 4, 4}};
  for (const ops::Conv2dTiles& t : tiles) {
    check_case(rt, {32, 32, 12, 3, 64}, t);
    check_case(rt, {3, 20, 6, 2, 21}, t);
  }
}

TEST_CASE("split cost-volume conv agrees with the implicit-volume conv3d", "[cost_volume_split][kernel]") {
  // The two forms of dres0.0 (CostVolumeConv3d and its form CostVolumeSplit), both against the naive reference above;
  // here against each other at a PSMNet-like shape (both within kTol of the reference: 2 kTol apart).
  auto& rt = test::runtime();
  const SplitCase k{32, 32, 24, 5, 70};
  const int cin = 2 * k.c, fs = k.c * k.h * k.w;
  auto w = random_weights(k.cout, cin, 51);
  auto b = test::random_vector(k.cout, 52, -0.2f, 0.2f);
  auto left = test::random_vector(std::size_t(fs), 53), right = test::random_vector(std::size_t(fs), 54);
  const ops::Conv3dSpec spec{cin, k.cout, 1, true};
  const auto split = run_split(rt, spec, w, b, left, right, k, {});
  ops::Conv3d direct(rt, spec, w, b);
  auto l = test::to_device(left, k.c, 1, k.h, k.w), r = test::to_device(right, k.c, 1, k.h, k.w);
  auto out = test::device_zeros(k.cout, k.disp, k.h, k.w);
  direct.validate_cost_volume(l.view, r.view, k.disp, out.view, "direct");
  direct.run_cost_volume(rt, l.view, r.view, k.disp, out.view, "direct");
  const test::Diff diff = test::compare(split, test::from_device(out.view));
  INFO("max abs " << diff.max_abs << " max |direct| " << diff.max_ref);
  CHECK(diff.max_abs <= 2 * kTol * (1 + diff.max_ref));
}

TEST_CASE("split cost-volume conv stores a half output", "[cost_volume_split][kernel][fp16]") {
  auto& rt = test::runtime();
  const SplitCase k{4, 8, 9, 3, 37};
  const int cin = 2 * k.c, fs = k.c * k.h * k.w;
  auto w = random_weights(k.cout, cin, 61);
  auto b = test::random_vector(k.cout, 62, -0.2f, 0.2f);
  auto left = test::random_vector(std::size_t(fs), 63), right = test::random_vector(std::size_t(fs), 64);
  auto want = test::naive_conv3d(test::naive_cost_volume(left, right, k.c, k.disp, k.h, k.w), {cin, k.disp, k.h, k.w},
                                 w, b, k.cout, 1, nullptr, true);
  const auto got = run_split(rt, {cin, k.cout, 1, true, Storage::Float, Storage::Half}, w, b, left, right, k, {});
  const double ratio = test::half_output_ratio(got, want, kTol * (1 + test::compare(got, want).max_ref));
  INFO("worst |d| / tolerance " << ratio);
  CHECK(ratio <= 1.0);
}

TEST_CASE("split cost-volume conv refuses what it cannot run", "[cost_volume_split]") {
  auto& rt = test::runtime();
  const int c = 2, cout = 3, disp = 4, h = 3, wd = 5;
  auto w = random_weights(cout, 2 * c, 71);
  auto b = test::random_vector(cout, 72);
  test::expect_invalid([&] { ops::CostVolumeSplit(rt, {3, cout, 1, true}, random_weights(cout, 3, 1), b); }, "even cin");
  test::expect_invalid([&] { ops::CostVolumeSplit(rt, {2 * c, cout, 2, true}, w, b); }, "stride 1");
  test::expect_invalid([&] { ops::CostVolumeSplit(rt, {2 * c, cout, 1, true, Storage::Half}, w, b); }, "float");
  test::expect_invalid([&] { ops::CostVolumeSplit(rt, {2 * c, cout, 1, true}, w, {1.f}); }, "biases");
  ops::CostVolumeSplit op(rt, {2 * c, cout, 1, true}, w, b);
  auto l = test::device_zeros(c, 1, h, wd), r = test::device_zeros(c, 1, h, wd);
  auto out = test::device_zeros(cout, disp, h, wd);
  const int need = int(ops::CostVolumeSplit::workspace_floats(op.spec(), h, wd, disp));
  auto ws = test::device_zeros(need + 64, 1, 1, 1);
  const TensorView wv{&ws.buffer, 0, need, 1, 1, 1};
  CHECK_NOTHROW(op.validate(l.view, r.view, disp, out.view, wv, "cv"));
  const TensorView small{&ws.buffer, 0, need - 1, 1, 1, 1}, shifted{&ws.buffer, 8, need, 1, 1, 1};
  test::expect_invalid([&] { op.validate(l.view, r.view, disp, out.view, small, "cv1"); }, "needs");
  test::expect_invalid([&] { op.validate(l.view, r.view, disp, out.view, shifted, "cv2"); }, "multiple of 16");
  const TensorView l_in_ws{&ws.buffer, need - 8, c, 1, h, wd};  // the features' tail inside the workspace
  test::expect_invalid([&] { op.validate(l_in_ws, r.view, disp, out.view, wv, "cv3"); }, "overlaps");
  test::expect_invalid([&] { op.validate(l.view, r.view, disp + 1, out.view, wv, "cv4"); }, "output");
  test::expect_invalid([&] { op.validate(l.view, r.view, 0, out.view, wv, "cv5"); }, "empty");
  auto r_wide = test::device_zeros(c, 1, h, wd + 1);
  test::expect_invalid([&] { op.validate(l.view, r_wide.view, disp, out.view, wv, "cv6"); }, "right features");
  // More levels than W + 1 need no more edge columns: the graph's bound covers every depth.
  CHECK(ops::CostVolumeSplit::workspace_floats(op.spec(), h, wd, 1000) ==
        ops::CostVolumeSplit::workspace_floats(op.spec(), h, wd));
}

TEST_CASE("graph runs dres0.0 split, with a workspace of its own node and the direct conv's FLOPs",
          "[cost_volume_split][planner]") {
  for (const auto& [h, w] : {std::pair{256, 512}, std::pair{384, 1248}}) {
    INFO(h << "x" << w);
    model::GraphOptions o;
    o.height = h, o.width = w, o.max_disparity = 192;
    const graph::Graph g = model::build_graph(Architecture::StackHourglass, o);
    model::GraphOptions old = o;
    old.forms_off = {graph::OpType::CostVolumeSplit};
    const graph::Graph gd = model::build_graph(Architecture::StackHourglass, old);
    REQUIRE(g.nodes.size() == gd.nodes.size());
    int found = 0;
    for (std::size_t i = 0; i < g.nodes.size(); ++i) {
      if (g.nodes[i].label != "dres0.0") continue;
      ++found;
      CHECK(g.nodes[i].type == graph::OpType::CostVolumeSplit);
      CHECK(gd.nodes[i].type == graph::OpType::CostVolumeConv3d);
      REQUIRE(g.nodes[i].workspace >= 0);
      CHECK(gd.nodes[i].workspace < 0);
      // 2 x 64 x 27 x 32 per output voxel (32 x 48 x h/4 x w/4), as the direct conv counts them.
      CHECK(g.nodes[i].flops == 2.0 * 64 * 27 * 32 * 48 * (h / 4) * (w / 4));
      CHECK(g.nodes[i].flops == gd.nodes[i].flops);
      for (std::size_t j = 0; j < g.nodes.size(); ++j)
        if (j != i) {
          const auto& in = g.nodes[j].inputs;
          CHECK(std::find(in.begin(), in.end(), g.nodes[i].workspace) == in.end());
          CHECK(g.nodes[j].output != g.nodes[i].workspace);
        }
    }
    CHECK(found == 1);
    // The workspace lies in memory free at that step: the arena does not grow and stays at its lower bound.
    const graph::MemoryPlan p = graph::plan_memory(g, 128), pd = graph::plan_memory(gd, 128);
    INFO("arena " << p.arena_bytes << " (direct " << pd.arena_bytes << "), lower bound " << p.lower_bound_bytes);
    CHECK(p.arena_bytes == pd.arena_bytes);
    CHECK(double(p.arena_bytes) <= 1.05 * double(p.lower_bound_bytes));
  }
}

