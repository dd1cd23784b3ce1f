// Shapes are checked once, when a plan is made (model::validate_plan, which PlanCache::get calls): a node
// whose bound views do not fit its op is refused then, naming the node's label.
#include <catch2/catch.hpp>

#include "model/forms.hpp"
#include "model/plan_cache.hpp"
#include "test_util.hpp"

using namespace psmnet;
using graph::OpType;

namespace {

// conv2d 4 -> 6 (3x3, pad 1) on 4 x 1 x 8 x 8, then a 2x2 average pool: the nodes, their views in one
// buffer, their ops from their kinds (ops::OpKind).
struct SmallPlan {
  model::Plan plan;
  std::unique_ptr<model::LayerOp> conv, pool;

  explicit SmallPlan(ocl::Runtime& rt) {
    graph::Graph& g = plan.graph;
    graph::LayerSpec s;
    s.type = OpType::Conv2d, s.cin = 4, s.cout = 6, s.kernel = 3, s.pad = 1;
    g.layers["conv"] = s;
    g.tensors = {{"in", 4, 1, 8, 8}, {"conv", 6, 1, 8, 8}, {"pool", 6, 1, 4, 4}};
    graph::Node c;
    c.type = OpType::Conv2d, c.label = "net.conv", c.layer = "conv", c.inputs = {0}, c.output = 1;
    graph::Node p;
    p.type = OpType::AvgPool, p.label = "net.pool", p.inputs = {1}, p.output = 2, p.param = 2;
    g.nodes = {c, p};
    model::FoldedLayer f{test::random_vector(6 * 4 * 9, 1), test::random_vector(6, 2)};
    conv = model::op_kind(OpType::Conv2d).make_layer(rt, s, f, model::TileSource{});
    pool = model::op_kind(OpType::AvgPool).make_node(rt, g, p, nlohmann::json::object());
    plan.ops = {conv.get(), pool.get()};
    plan.arena = rt.alloc((4 * 64 + 6 * 64 + 6 * 16) * sizeof(float));
    int offset = 0;
    for (const auto& t : g.tensors) {
      plan.views.push_back(TensorView{&plan.arena, offset, t.c, t.d, t.h, t.w});
      offset += int(t.elements());
    }
  }
};

}  // namespace

TEST_CASE("plan: a wrong shape is refused when the plan is made, naming the layer", "[plan_cache]") {
  ocl::Runtime& rt = test::runtime();
  SmallPlan s(rt);
  CHECK_NOTHROW(model::validate_plan(s.plan));
  // The conv's output one column short: the conv refuses it (the pool after it is not reached).
  s.plan.views[1].w = 7;
  test::expect_invalid([&] { model::validate_plan(s.plan); }, "net.conv: output is 6x1x8x7, expected 6x1x8x8");
  s.plan.views[1].w = 8;
  // The pool's output with a channel too many.
  s.plan.views[2].c = 7;
  test::expect_invalid([&] { model::validate_plan(s.plan); }, "net.pool");
  s.plan.views[2].c = 6;
  // Overlapping views: the pool writing into the conv's output.
  s.plan.views[2].offset = s.plan.views[1].offset;
  test::expect_invalid([&] { model::validate_plan(s.plan); }, "net.pool: output overlaps the input");
}

TEST_CASE("plan: planned views, before the arena exists, are validated on shapes, offsets and the arena's size",
          "[plan_cache]") {
  ocl::Runtime& rt = test::runtime();
  SmallPlan s(rt);
  const std::size_t arena = 4 * 64 + 6 * 64 + 6 * 16;  // the elements SmallPlan's arena holds
  auto planned = [&](std::size_t capacity) {
    for (TensorView& v : s.plan.views) v.buffer = nullptr, v.capacity = capacity;
  };
  planned(arena);
  CHECK_NOTHROW(model::validate_plan(s.plan));
  // An arena one element short: the pool's output (its last 96 elements) does not fit.
  planned(arena - 1);
  test::expect_invalid([&] { model::validate_plan(s.plan); }, "net.pool: output 6x1x4x4 at offset");
  planned(arena);
  // Overlap is seen between planned views as between views of one buffer.
  s.plan.views[2].offset = s.plan.views[1].offset;
  test::expect_invalid([&] { model::validate_plan(s.plan); }, "net.pool: output overlaps the input");
  s.plan.views[2].offset = 4 * 64 + 6 * 64;
  // No buffer and no capacity: refused as before.
  planned(0);
  test::expect_invalid([&] { model::validate_plan(s.plan); }, "has no buffer");
}
