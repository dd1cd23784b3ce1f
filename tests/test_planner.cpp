// The memory planner against an independent check: no two tensors alive at the same step may overlap in
// the arena, offsets are aligned, and the arena stays within 5% of the live-bytes lower bound.
#include <catch2/catch.hpp>

#include <algorithm>
#include <map>
#include <utility>
#include "psmnet/psmnet.hpp"

#include "graph/planner.hpp"
#include "model/architecture.hpp"
#include "model/forms.hpp"

using namespace psmnet;
using namespace psmnet::graph;

namespace {

int root_of(const Graph& g, int t) {
  while (g.tensors[t].parent >= 0) t = g.tensors[t].parent;
  return t;
}

// Independent lifetime computation: a tensor is alive from the first node touching it (or a slice of
// it) to the last; outputs to the end.
void check_no_overlap(const Graph& g, const MemoryPlan& plan, std::size_t align) {
  const int n = int(g.tensors.size());
  std::vector<int> first(n, 1 << 30), last(n, -1);
  for (int i = 0; i < int(g.nodes.size()); ++i) {
    std::vector<int> touched = g.nodes[i].inputs;
    touched.push_back(g.nodes[i].output);
    if (g.nodes[i].workspace >= 0) touched.push_back(g.nodes[i].workspace);
    for (int t : touched) {
      int r = root_of(g, t);
      first[r] = std::min(first[r], i);
      last[r] = std::max(last[r], i);
    }
  }
  for (int t = 0; t < n; ++t)
    if (g.tensors[t].is_output) last[root_of(g, t)] = int(g.nodes.size());
  for (int a = 0; a < n; ++a) {
    if (g.tensors[a].parent >= 0 || last[a] < 0) continue;
    REQUIRE(plan.offsets[a] % align == 0);
    REQUIRE(plan.offsets[a] + g.tensors[a].bytes() <= plan.arena_bytes);
    for (int b = a + 1; b < n; ++b) {
      if (g.tensors[b].parent >= 0 || last[b] < 0) continue;
      bool live_together = first[a] <= last[b] && first[b] <= last[a];
      bool overlap = plan.offsets[a] < plan.offsets[b] + g.tensors[b].bytes() &&
                     plan.offsets[b] < plan.offsets[a] + g.tensors[a].bytes();
      if (live_together && overlap) FAIL(g.tensors[a].name << " overlaps " << g.tensors[b].name);
    }
  }
  // Slices lie inside their parent at their channel offset.
  for (int t = 0; t < n; ++t) {
    const TensorInfo& s = g.tensors[t];
    if (s.parent < 0) continue;
    const TensorInfo& p = g.tensors[s.parent];
    REQUIRE(plan.offsets[t] == plan.offsets[s.parent] + std::size_t(s.channel_offset) * p.d * p.h * p.w * psmnet::element_bytes(p.storage));
  }
}

}  // namespace

TEST_CASE("planner shares memory between tensors whose lifetimes do not overlap", "[planner]") {
  // a -> b -> c -> d, each 1024 floats: at most two are alive at once.
  Graph g;
  for (const char* name : {"a", "b", "c", "d"}) {
    TensorInfo t;
    t.name = name;
    t.c = 1024;
    g.tensors.push_back(t);
  }
  g.tensors[3].is_output = true;
  for (int i = 0; i < 3; ++i) {
    Node n;
    n.inputs = {i};
    n.output = i + 1;
    g.nodes.push_back(n);
  }
  MemoryPlan plan = plan_memory(g, 64);
  CHECK(plan.unshared_bytes == 16384);
  CHECK(plan.lower_bound_bytes == 8192);
  CHECK(plan.arena_bytes == 8192);
  check_no_overlap(g, plan, 64);
  CHECK_THROWS(plan_memory(g, 48));
}

TEST_CASE("planner keeps the PSMNet arena within 5% of the lower bound", "[planner]") {
  struct Case {
    psmnet::Architecture arch;
    int h, w, d;
  };
  for (Case c : {Case{psmnet::Architecture::StackHourglass, 384, 1248, 192}, Case{psmnet::Architecture::StackHourglass, 250, 300, 64},
                 Case{psmnet::Architecture::Basic, 500, 741, 192}, Case{psmnet::Architecture::StackHourglass, 500, 741, 192}}) {
    model::GraphOptions o;
    o.height = c.h, o.width = c.w, o.max_disparity = c.d;
    Graph g = model::build_graph(c.arch, o);
    MemoryPlan plan = plan_memory(g, 128);
    INFO(psmnet::architecture_name(c.arch) << " " << c.h << "x" << c.w << " D=" << c.d << ": arena " << plan.arena_bytes
                                  << " lower bound " << plan.lower_bound_bytes);
    check_no_overlap(g, plan, 128);
    CHECK(plan.arena_bytes >= plan.lower_bound_bytes);
    CHECK(double(plan.arena_bytes) <= 1.05 * double(plan.lower_bound_bytes));
    CHECK(plan.unshared_bytes > plan.arena_bytes);
  }
}

// fp16 storage: the 3D part's tensors are half, except the ones model::network keeps float for precision
// (the cost-volume conv's output, the hourglasses' conv1/conv3/conv4) and the classifiers' costs (the
// regression's float input); the feature net ("left." / "right."), every workspace and the disparity stay
// float. The costs after the first are added in place (no tensor of their own), and the classifiers'
// first conv is direct (no workspace at the memory peak).
TEST_CASE("planner with fp16 storage: which tensors are half, and the arena at the issue's size", "[planner][fp16]") {
  struct Case {
    psmnet::Architecture arch;
    int h, w, d;
  };
  auto ends_with = [](const std::string& s, const std::string& t) {
    return s.size() >= t.size() && s.compare(s.size() - t.size(), t.size(), t) == 0;
  };
  for (Case c : {Case{psmnet::Architecture::StackHourglass, 384, 1248, 192}, Case{psmnet::Architecture::StackHourglass, 250, 300, 64},
                 Case{psmnet::Architecture::Basic, 500, 741, 192}}) {
    model::GraphOptions o;
    o.height = c.h, o.width = c.w, o.max_disparity = c.d;
    o.half_storage = true;
    const Graph half = model::build_graph(c.arch, o);
    int costs = 0, half_tensors = 0;
    for (std::size_t t = 0; t < half.tensors.size(); ++t) {
      const std::string& name = half.tensors[t].name;
      INFO(name);
      const bool cost = ends_with(name, ".2") && name.find("classif") != std::string::npos;
      const bool is_float = int(t) == half.disparity || cost || name.rfind("left.", 0) == 0 ||
                            name.rfind("right.", 0) == 0 || ends_with(name, ".workspace") || name == "dres0.0" ||
                            ends_with(name, ".conv1.0") || ends_with(name, ".conv3.0") || ends_with(name, ".conv4.0");
      costs += cost;
      half_tensors += !is_float;
      CHECK(half.tensors[t].storage == (is_float ? psmnet::Storage::Float : psmnet::Storage::Half));
      CHECK(half.tensors[t].bytes() == half.tensors[t].elements() * (is_float ? 4 : 2));
    }
    CHECK(costs == 1);  // the later costs are written in place over the first
    CHECK(half_tensors >= 10);  // basic: dres0.2, dres1.x, dres2-4, classify.0
    for (const Node& n : half.nodes)
      if (n.label.rfind("classif", 0) == 0) CHECK(n.type == OpType::Conv3d);
    const MemoryPlan ph = plan_memory(half, 128);
    check_no_overlap(half, ph, 128);
    CHECK(ph.arena_bytes >= ph.lower_bound_bytes);
  }
  // The size: arena + weights within 0.4 GB, about half the fp32 arena.
  model::GraphOptions o;
  o.height = 384, o.width = 1248, o.max_disparity = 192;
  const std::size_t fp32 = plan_memory(model::build_graph(psmnet::Architecture::StackHourglass, o), 128).arena_bytes;
  const psmnet::MemoryReport r = psmnet::plan_memory(psmnet::Architecture::StackHourglass, 384, 1248, 192, "",
                                                     psmnet::Precision::Fp16Storage);
  INFO("fp32 arena " << fp32 << ", fp16 arena " << r.arena_bytes << ", weights " << r.weights_bytes);
  CHECK(r.arena_bytes + r.weights_bytes <= 400000000u);
  CHECK(double(r.arena_bytes) <= 0.5 * double(fp32));
}

TEST_CASE("planner gives each Winograd conv a workspace alive during that node only", "[planner]") {
  model::GraphOptions o;
  o.height = 256, o.width = 512, o.max_disparity = 192;
  // The 2D convs only (the 3D ones: the next test; the split cost volume's workspace: test_cost_volume_split.cpp).
  o.forms_off = {OpType::Conv3dWinograd, OpType::CostVolumeSplit};
  Graph g = model::build_graph(psmnet::Architecture::StackHourglass, o);
  const std::vector<Lifetime> life = root_lifetimes(g);
  int winograd = 0;
  for (int i = 0; i < int(g.nodes.size()); ++i) {
    const Node& n = g.nodes[i];
    if (n.type != OpType::Conv2dWinograd) {
      CHECK(n.workspace < 0);
      continue;
    }
    ++winograd;
    const LayerSpec& s = g.layers.at(n.layer);
    CHECK(s.type == OpType::Conv2d);  // the layer's op; Winograd its one form
    // Winograd instead of the direct conv: its transforms in vectors (CPU) or per tile (GPU, chosen there).
    CHECK(s.forms == std::vector<OpType>{OpType::Conv2dWinograd, OpType::Conv2dWinogradPixels});
    CHECK((s.kernel == 3 && s.stride == 1));
    REQUIRE(n.workspace >= 0);
    CHECK(life[n.workspace].first == i);
    CHECK(life[n.workspace].last == i);
  }
  // layer2 (15 blocks x 2 + conv2 of block 0), layer3 (6), layer4 (6), lastconv.0, per image.
  CHECK(winograd == 2 * (31 + 6 + 6 + 1));
  // The whole feature net is far below the 3D peak: the workspaces cost no arena.
  model::GraphOptions direct = o;
  direct.forms_off.insert({OpType::Conv2dWinograd, OpType::Conv2dWinogradPixels});
  Graph gd = model::build_graph(psmnet::Architecture::StackHourglass, direct);
  for (const Node& n : gd.nodes) CHECK(n.type != OpType::Conv2dWinograd);
  CHECK(plan_memory(g, 128).arena_bytes == plan_memory(gd, 128).arena_bytes);
}

TEST_CASE("planner gives each 3D Winograd conv a chunked workspace alive during that node only", "[planner]") {
  for (const auto& [h, w] : {std::pair{256, 512}, std::pair{384, 1248}}) {
    model::GraphOptions o;
    o.height = h, o.width = w, o.max_disparity = 192;
    // Every layer that may be Winograd is (at 384x1248 the built-in rule keeps the 32-channel ones direct).
    o.tuned_forms = {{"conv3d 32->32 s1 winograd", true}, {"conv3d 64->64 s1 winograd", true}};
    Graph g = model::build_graph(psmnet::Architecture::StackHourglass, o);
    const std::vector<Lifetime> life = root_lifetimes(g);
    int winograd = 0;
    std::size_t largest_ws = 0;
    for (int i = 0; i < int(g.nodes.size()); ++i) {
      const Node& n = g.nodes[i];
      if (n.type != OpType::Conv3dWinograd) continue;
      ++winograd;
      const LayerSpec& s = g.layers.at(n.layer);
      CHECK((s.forms == std::vector<OpType>{OpType::Conv3d, OpType::Conv3dWinograd} && s.stride == 1 && s.cout >= 32));
      REQUIRE(n.workspace >= 0);
      CHECK(life[n.workspace].first == i);
      CHECK(life[n.workspace].last == i);
      largest_ws = std::max(largest_ws, g.tensors[n.workspace].bytes());
    }
    // A chunk of depth slices (the all-depth V would be 2.25x the input): the same at half the disparities.
    model::GraphOptions half = o;
    half.max_disparity = 96;
    Graph gh = model::build_graph(psmnet::Architecture::StackHourglass, half);
    REQUIRE(gh.nodes.size() == g.nodes.size());
    for (std::size_t i = 0; i < g.nodes.size(); ++i)
      if (g.nodes[i].type == OpType::Conv3dWinograd) {
        REQUIRE(gh.nodes[i].workspace >= 0);
        CHECK(gh.tensors[gh.nodes[i].workspace].bytes() == g.tensors[g.nodes[i].workspace].bytes());
      }
    // dres0.2, dres1.0, dres1.2, the three hourglasses' conv2 and conv4, the three heads' first conv.
    CHECK(winograd == 3 + 3 * 2 + 3);
    model::GraphOptions direct = o;
    direct.forms_off = {OpType::Conv3dWinograd};
    Graph gd = model::build_graph(psmnet::Architecture::StackHourglass, direct);
    for (const Node& n : gd.nodes) CHECK(n.type != OpType::Conv3dWinograd);
    const MemoryPlan plan = plan_memory(g, 128), plan_d = plan_memory(gd, 128);
    INFO(h << "x" << w << ": arena " << plan.arena_bytes << " (direct " << plan_d.arena_bytes << "), lower bound "
           << plan.lower_bound_bytes << ", largest workspace " << largest_ws);
    check_no_overlap(g, plan, 128);
    CHECK(double(plan.arena_bytes) <= 1.05 * double(plan.lower_bound_bytes));
    // The workspace adds at most its own size to the arena.
    CHECK(plan.arena_bytes <= plan_d.arena_bytes + largest_ws + 128);
  }
}

namespace {
// Device bytes of a graph's weights with a CPU device's default tiles (as psmnet::plan_memory without a device).
std::size_t weight_bytes(const Graph& g) {
  ocl::DeviceInfo cpu;
  cpu.is_cpu = true;
  std::size_t bytes = 0;
  for (const auto& [key, spec] : g.layers) bytes += model::layer_weight_bytes(cpu, spec);
  return bytes;
}
}  // namespace

TEST_CASE("graph runs each Winograd-capable 3D conv direct or as Winograd by size, or as its class's entry says",
          "[planner][conv3d_winograd]") {
  struct Case {
    int h, w;
    std::map<std::string, bool> classes;  // GraphOptions::tuned_forms (the tile cache's "winograd")
    int winograd_32, winograd_64;         // of the 6 32->32 layers and the 6 64->64 ones
  };
  const std::string k32 = "conv3d 32->32 s1 winograd", k64 = "conv3d 64->64 s1 winograd";
  const Case cases[] = {
      {256, 512, {}, 6, 6},               // every layer Winograd (chunk 4 fits the workspace budget)
      {384, 1248, {}, 6, 6},              // every layer Winograd (chunk 3 for the 32-channel ones)
      {250, 300, {}, 6, 6},               // the quick-start size
      {384, 1248, {{k32, true}}, 6, 6},   // tune chose Winograd for the class
      {256, 512, {{k64, false}}, 6, 0},   // tune chose direct
      {384, 1248, {{k32, false}, {k64, false}}, 0, 0},
  };
  for (const Case& c : cases) {
    model::GraphOptions o;
    o.height = c.h, o.width = c.w, o.max_disparity = c.h == 250 ? 64 : 192;
    o.tuned_forms = c.classes;
    const Graph g = model::build_graph(psmnet::Architecture::StackHourglass, o);
    const std::vector<Lifetime> life = root_lifetimes(g);
    int winograd[2] = {0, 0}, capable[2] = {0, 0};
    for (const Node& n : g.nodes) {
      if (n.layer.empty()) continue;
      const LayerSpec& s = g.layers.at(n.layer);
      if (s.type != OpType::Conv3d || s.forms.size() == 1) {  // not a 3D layer of two forms
        CHECK(n.type != OpType::Conv3dWinograd);
        continue;
      }
      INFO(c.w << "x" << c.h << " " << n.label);
      REQUIRE((s.cin == s.cout && (s.cin == 32 || s.cin == 64)));
      const int i = s.cin == 64;
      ++capable[i];
      if (n.type == OpType::Conv3dWinograd) {
        ++winograd[i];
        REQUIRE(n.workspace >= 0);
        CHECK(g.tensors[n.workspace].bytes() > 0);
      } else {
        CHECK(n.type == OpType::Conv3d);
        CHECK(n.workspace < 0);
      }
    }
    INFO(c.w << "x" << c.h);
    // The direct nodes' workspace tensors are never planned (no node touches them).
    int planned_3d_workspaces = 0;
    for (std::size_t t = 0; t < g.tensors.size(); ++t) {
      const std::string& name = g.tensors[t].name;
      if (name.rfind("left.", 0) != 0 && name.rfind("right.", 0) != 0 && name.rfind("dres0.0", 0) != 0 &&
          name.find(".workspace") != std::string::npos)  // dres0.0: the split cost-volume conv's
        planned_3d_workspaces += life[t].first >= 0;
    }
    CHECK(planned_3d_workspaces == winograd[0] + winograd[1]);
    CHECK(capable[0] == 6);
    CHECK(capable[1] == 6);
    CHECK(winograd[0] == c.winograd_32);
    CHECK(winograd[1] == c.winograd_64);
    // The arena stays at its lower bound, and at 384x1248 arena + weights within 0.8 GB whatever tune chose.
    const MemoryPlan plan = plan_memory(g, 128);
    check_no_overlap(g, plan, 128);
    CHECK(double(plan.arena_bytes) <= 1.05 * double(plan.lower_bound_bytes));
    if (c.w == 1248) CHECK(plan.arena_bytes + weight_bytes(g) <= 800000000u);
  }
  // Where a depth chunk of 3 does not fit the budget (768x2496: chunk 1) the direct 32-channel layers take
  // no workspace: the arena is below the all-Winograd one's.
  model::GraphOptions o;
  o.height = 768, o.width = 2496, o.max_disparity = 192;
  const std::size_t by_size = plan_memory(model::build_graph(psmnet::Architecture::StackHourglass, o), 128).arena_bytes;
  o.tuned_forms = {{k32, true}};
  const std::size_t all = plan_memory(model::build_graph(psmnet::Architecture::StackHourglass, o), 128).arena_bytes;
  INFO("arena by size " << by_size << ", all Winograd " << all);
  CHECK(by_size < all);
}

TEST_CASE("planner places the confidence output beside the disparity, alive to the end", "[planner]") {
  for (psmnet::Architecture a : {psmnet::Architecture::StackHourglass, psmnet::Architecture::Basic}) {
    model::GraphOptions o;
    o.height = 250, o.width = 300, o.max_disparity = 64;
    Graph plain = model::build_graph(a, o);
    o.confidence = true;
    Graph g = model::build_graph(a, o);
    REQUIRE(plain.confidence == -1);
    REQUIRE(g.confidence >= 0);
    MemoryPlan plan = plan_memory(g, 128);
    check_no_overlap(g, plan, 128);
    const TensorInfo& d = g.tensors[g.disparity];
    const TensorInfo& c = g.tensors[g.confidence];
    CHECK(d.parent == c.parent);
    CHECK(c.channel_offset == 1);
    CHECK((c.c == 1 && c.h == 250 && c.w == 300));
    CHECK(c.is_output);
    CHECK(plan.offsets[g.confidence] == plan.offsets[g.disparity] + d.bytes());
    // One extra H x W map at most (plus alignment).
    CHECK(plan.arena_bytes <= plan_memory(plain, 128).arena_bytes + c.bytes() + 128);
  }
}

TEST_CASE("graph has the reference's FLOP count", "[planner]") {
  // 1350 GFLOP at 384x1248, D = 192, and 369 GFLOP at 256x512 (both images).
  model::GraphOptions o;
  o.height = 384, o.width = 1248, o.max_disparity = 192;
  CHECK(model::build_graph(psmnet::Architecture::StackHourglass, o).total_flops() / 1e9 == Approx(1350).epsilon(0.01));
  o.height = 256, o.width = 512;
  CHECK(model::build_graph(psmnet::Architecture::StackHourglass, o).total_flops() / 1e9 == Approx(369).epsilon(0.01));
}

TEST_CASE("graph rejects sizes the network cannot run", "[planner]") {
  model::GraphOptions o;
  o.height = 200, o.width = 300, o.max_disparity = 192;
  CHECK_THROWS_WITH(model::build_graph(psmnet::Architecture::StackHourglass, o), Catch::Contains("below 256x256"));
  o.height = 256, o.max_disparity = 190;
  CHECK_THROWS_WITH(model::build_graph(psmnet::Architecture::StackHourglass, o), Catch::Contains("positive multiple of 4"));
  o.max_disparity = 0;
  CHECK_THROWS_WITH(model::build_graph(psmnet::Architecture::Basic, o), Catch::Contains("positive multiple of 4"));
  o.max_disparity = 36;
  CHECK_THROWS_WITH(model::build_graph(psmnet::Architecture::StackHourglass, o), Catch::Contains("multiple of 16"));
  CHECK_NOTHROW(model::build_graph(psmnet::Architecture::Basic, o));
}

TEST_CASE("expected checkpoint tensors match the published parameter counts", "[planner]") {
  // 514 / 428 tensors in the checkpoints include one num_batches_tracked per BatchNorm.
  for (auto [arch, tensors, params] : {std::tuple{psmnet::Architecture::StackHourglass, 514, 5224768LL},
                                       std::tuple{psmnet::Architecture::Basic, 428, 3672896LL}}) {
    auto expected = model::expected_tensors(arch);
    int bn = 0;
    long long count = 0;
    for (auto& [key, shape] : expected) {
      if (key.find("running_mean") != std::string::npos) ++bn;
      if (key.find("running_") != std::string::npos) continue;
      long long n = 1;
      for (auto d : shape) n *= d;
      count += n;
    }
    CHECK(int(expected.size()) + bn == tensors);
    CHECK(count == params);
  }
}
