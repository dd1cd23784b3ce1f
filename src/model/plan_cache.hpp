// The plan cache: per input size (and options) the graph, its memory plan, the arena and input buffers,
// every tensor's view into the arena, and each node's op. Plans are checked against the device before
// anything is allocated and evicted when they would not fit beside the new one.
#pragma once
#include <map>
#include <memory>
#include <string>
#include <tuple>
#include <vector>

#include "cl/runtime.hpp"
#include "graph/planner.hpp"
#include "model/architecture.hpp"
#include "model/fit.hpp"
#include "model/forms.hpp"

namespace psmnet::model {

std::size_t plan_alignment(const ocl::DeviceInfo& info);
DeviceLimits limits_of(const ocl::DeviceInfo& info);

struct Plan {
  graph::Graph graph;
  graph::MemoryPlan memory;
  cl::Buffer arena;
  cl::Buffer images[2];              // raw 8-bit BGR input images
  std::vector<TensorView> views;     // of every tensor, into the arena
  std::vector<LayerOp*> ops;         // of every node
};

// Every node's op validated against its views (LayerOp::validate): throws InvalidArgument naming the node's
// label for the first wrong shape. PlanCache::get calls it once per plan, on planned views (the arena's
// offsets and size, before the arena exists: ComputeLibrary's validate on tensor infos); the executor
// does not check.
void validate_plan(const Plan& p);

class PlanCache {
 public:
  static constexpr std::size_t kMaxCachedPlans = 2;

  // The graph and memory plan of these options, checked against the device (Error(Device) naming what
  // would fit otherwise); nothing is allocated and no cached plan is touched.
  static std::unique_ptr<Plan> make_unallocated(ocl::Runtime& rt, Architecture arch, const GraphOptions& o,
                                                std::size_t weights_bytes);

  // The plan of these options, made (and allocated) on first use. Ops without weights are made here,
  // once per variant, with their tile from `node_tiles` (by op type; none: not tunable); ops with weights
  // come from `layers` (by node layer key). Validated (validate_plan) before its arena is allocated. reverse: the ops
  // without weights are made (their programs built) last to first, as warm_kernel_cache builds everything.
  Plan& get(ocl::Runtime& rt, Architecture arch, const GraphOptions& o, std::size_t weights_bytes,
            const std::map<std::string, std::unique_ptr<LayerOp>>& layers,
            const std::map<graph::OpType, nlohmann::json>& node_tiles, bool reverse = false);

 private:
  LayerOp* op_for(ocl::Runtime& rt, const graph::Graph& g, const graph::Node& n,
                  const std::map<std::string, std::unique_ptr<LayerOp>>& layers,
                  const std::map<graph::OpType, nlohmann::json>& node_tiles);

  using Key = std::tuple<int, int, int, bool, bool, bool, bool, NetworkPart, int, int>;
  static Key key_of(const GraphOptions& o);

 public:
  // Whether the plan of these options is made (get returns it without planning or allocating).
  bool contains(const GraphOptions& o) const { return plans_.count(key_of(o)) > 0; }

  // Frees every cached plan's arena but that of `keep` (if given): under a memory budget (banded runs and
  // whole runs within one) only the plan about to run may hold device memory.
  void clear(const GraphOptions* keep = nullptr);

 private:
  std::map<Key, std::unique_ptr<Plan>> plans_;
  std::map<std::string, std::unique_ptr<LayerOp>> node_ops_;  // weightless ops, by op name + variant
};

}  // namespace psmnet::model
