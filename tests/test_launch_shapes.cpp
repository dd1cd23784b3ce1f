// The GPU class's launch shapes at KITTI size, without a GPU: PSMNET_DEVICE_CLASS=gpu on the test device
// (a GPU's limits: 256 work-items per group, 48 KiB local memory), the whole network planned at 384x1248
// D=192 and every launch recorded but not run (Runtime::record_launches), so the check takes seconds.
//
// A GPU needs, per launch, work-groups of at least 32 work-items (a warp; a wavefront is 32 or 64) and
// enough of them to fill the device: at least 4 x compute units x 64 work-items. The compute-unit count is
// a mid-size GPU's, 16 (the Oclgrind GPU-class CTest uses the same), not PoCL's core count. A launch whose
// node writes fewer elements than that (the pyramid pooling's 1/64 and 1/32 maps: 4 and 30 pixels x 32
// channels) cannot fill a GPU and is exempt from the second rule only.
#include <catch2/catch.hpp>

#include <numeric>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "model/executor.hpp"
#include "model/loader.hpp"
#include "model/plan_cache.hpp"
#include "test_util.hpp"

using namespace psmnet;

namespace {

constexpr std::size_t kMinGroup = 32;
constexpr std::size_t kGpuComputeUnits = 16;
constexpr std::size_t kMinItems = 4 * kGpuComputeUnits * 64;

std::size_t product(const std::vector<std::size_t>& v) {
  return std::accumulate(v.begin(), v.end(), std::size_t(1), std::multiplies<>());
}

// The node a launch belongs to: its label is the node's label, or the node's label and a suffix
// ("<label>.transform").
const graph::Node* node_of(const graph::Graph& g, const std::string& label) {
  const graph::Node* best = nullptr;
  for (const graph::Node& n : g.nodes)
    if (label.rfind(n.label, 0) == 0 && (label.size() == n.label.size() || label[n.label.size()] == '.') &&
        (!best || n.label.size() > best->label.size()))
      best = &n;
  return best;
}

// Every launch of one inference of `checkpoint` at 384x1248 D=192 on the GPU class, and the problems
// with them, one line each.
std::vector<std::string> launch_problems(const std::string& checkpoint, bool half_storage, int* launches_seen) {
  test::ScopedEnv gpu("PSMNET_DEVICE_CLASS", "gpu");
  ocl::Runtime rt(test::device_selector());
  REQUIRE_FALSE(rt.info().is_cpu);
  model::LoadedModel m = model::load_model(rt, checkpoint, nullptr, "none", false, half_storage);
  model::GraphOptions o;
  o.height = 384, o.width = 1248, o.max_disparity = 192, o.half_storage = half_storage;
  o.gpu_class = m.gpu_class;
  model::PlanCache plans;
  model::Plan& p = plans.get(rt, m.arch, o, m.weights_bytes, m.layers, m.node_tiles);
  const cv::Mat left(384, 1248, CV_8UC3, cv::Scalar(90, 120, 150)), right(384, 1248, CV_8UC3, cv::Scalar(80, 110, 140));
  std::vector<ocl::Launch> launches;
  rt.record_launches(&launches, false);
  model::execute(rt, p, left, right);
  rt.record_launches(nullptr, true);
  *launches_seen = int(launches.size());

  std::vector<std::string> problems;
  for (const ocl::Launch& l : launches) {
    std::ostringstream shape;
    for (std::size_t i = 0; i < l.global.size(); ++i) shape << (i ? "x" : "") << l.global[i];
    shape << " / ";
    for (std::size_t i = 0; i < l.local.size(); ++i) shape << (i ? "x" : "") << l.local[i];
    const std::string what = l.label + " (" + l.kernel + ", " + shape.str() + ")";
    if (l.local.empty()) {
      problems.push_back(what + ": no work-group size");
      continue;
    }
    if (product(l.local) < kMinGroup) problems.push_back(what + ": fewer than 32 work-items per group");
    const graph::Node* n = node_of(p.graph, l.label);
    if (!n) {
      problems.push_back(what + ": no node of the graph has this label");
      continue;
    }
    if (product(l.global) < kMinItems && p.graph.tensors[n->output].elements() >= kMinItems)
      problems.push_back(what + ": fewer than 4 x 16 CUs x 64 work-items for an output of " +
                         std::to_string(p.graph.tensors[n->output].elements()) + " elements");
  }
  return problems;
}

void check_launches(const std::string& checkpoint, bool half_storage) {
  int seen = 0;
  const std::vector<std::string> problems = launch_problems(checkpoint, half_storage, &seen);
  CHECK(seen > 50);  // the whole network was enqueued, not a part of it
  for (const std::string& s : problems) FAIL_CHECK(s);
}

}  // namespace

TEST_CASE("gpu class at 384x1248: every launch has groups of >= 32 work-items and fills 16 compute units",
          "[launch_shapes]") {
  SECTION("stackhourglass") { check_launches(std::string(PSMNET_TEST_DATA) + "/psmnet_stackhourglass_seed1.tar", false); }
  SECTION("stackhourglass, fp16 storage") {
    check_launches(std::string(PSMNET_TEST_DATA) + "/psmnet_stackhourglass_seed1.tar", true);
  }
  SECTION("basic") { check_launches(std::string(PSMNET_TEST_DATA) + "/psmnet_basic_seed1.tar", false); }
}
