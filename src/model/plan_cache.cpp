#include "model/plan_cache.hpp"

#include <algorithm>

#include "psmnet/error.hpp"

namespace psmnet::model {

std::size_t plan_alignment(const ocl::DeviceInfo& info) { return std::max<std::size_t>(info.base_addr_align_bytes, 128); }

DeviceLimits limits_of(const ocl::DeviceInfo& info) {
  DeviceLimits l;
  l.name = info.name, l.global_mem_bytes = info.global_mem_bytes, l.max_alloc_bytes = info.max_alloc_bytes;
  l.alignment = plan_alignment(info);
  return l;
}

std::unique_ptr<Plan> PlanCache::make_unallocated(ocl::Runtime& rt, Architecture arch, const GraphOptions& o,
                                                  std::size_t weights_bytes) {
  // Before any allocation: does it fit the device, and the kernels' int indexing, at all (one line with
  // what would fit if not)?
  DevicePlan d = plan_for_device(arch, o, weights_bytes, limits_of(rt.info()));
  if (!d.fit_problem.empty()) throw Error(ErrorCode::Device, d.fit_problem);
  auto p = std::make_unique<Plan>();
  p->graph = std::move(d.graph);
  p->memory = std::move(d.memory);
  return p;
}

LayerOp* PlanCache::op_for(ocl::Runtime& rt, const graph::Graph& g, const graph::Node& n,
                           const std::map<std::string, std::unique_ptr<LayerOp>>& layers,
                           const std::map<graph::OpType, nlohmann::json>& node_tiles) {
  if (!n.layer.empty()) return layers.at(n.layer).get();
  const OpKind& k = op_kind(n.type);
  const std::string key = std::string(graph::op_name(n.type)) + " " + k.instance_key(g, n);
  auto it = node_ops_.find(key);
  if (it == node_ops_.end()) {
    const auto t = node_tiles.find(n.type);
    it = node_ops_.emplace(key, k.make_node(rt, g, n, t == node_tiles.end() ? nlohmann::json::object() : t->second)).first;
  }
  return it->second.get();
}

void validate_plan(const Plan& p) {
  const graph::Graph& g = p.graph;
  for (std::size_t i = 0; i < g.nodes.size(); ++i) p.ops[i]->validate(NodeIo{g, g.nodes[i], p.views, p.images});
}

PlanCache::Key PlanCache::key_of(const GraphOptions& o) {
  return std::make_tuple(o.height, o.width, o.max_disparity, o.align_corners, o.keep_intermediates, o.confidence,
                         o.half_storage, o.part, o.band_rows4, o.band_out_rows);
}

void PlanCache::clear(const GraphOptions* keep) {
  for (auto it = plans_.begin(); it != plans_.end();)
    it = keep && it->first == key_of(*keep) ? std::next(it) : plans_.erase(it);
}

Plan& PlanCache::get(ocl::Runtime& rt, Architecture arch, const GraphOptions& o, std::size_t weights_bytes,
                     const std::map<std::string, std::unique_ptr<LayerOp>>& layers,
                     const std::map<graph::OpType, nlohmann::json>& node_tiles, bool reverse) {
  const Key key = key_of(o);
  auto it = plans_.find(key);
  if (it != plans_.end()) return *it->second;
  std::unique_ptr<Plan> p = make_unallocated(rt, arch, o, weights_bytes);
  // Plans of other sizes keep their arenas; drop them when they and this one do not fit together, and
  // keep at most kMaxCachedPlans (on a CPU device "device memory" is the host's RAM).
  const std::size_t need = p->memory.arena_bytes + weights_bytes + images_bytes(o.height, o.width);
  std::size_t cached = 0;
  for (const auto& [k, q] : plans_) cached += q->memory.arena_bytes + images_bytes(q->graph.height, q->graph.width);
  if (need + cached > rt.info().global_mem_bytes || plans_.size() >= kMaxCachedPlans) plans_.clear();
  for (auto& img : p->images) img = rt.alloc(std::size_t(o.height) * o.width * 3, CL_MEM_READ_ONLY);
  // Planned views of the arena (no buffer yet): the nodes are validated on shapes, so a plan an op refuses
  // allocates nothing but the two images.
  for (std::size_t t = 0; t < p->graph.tensors.size(); ++t) {
    const auto& ti = p->graph.tensors[t];
    const std::size_t eb = element_bytes(ti.storage);
    p->views.push_back(TensorView{nullptr, int(p->memory.offsets[t] / eb), ti.c, ti.d, ti.h, ti.w, ti.storage,
                                  std::max<std::size_t>(1, p->memory.arena_bytes / eb)});
  }
  const std::size_t nodes = p->graph.nodes.size();
  p->ops.resize(nodes);
  for (std::size_t k = 0; k < nodes; ++k) {
    const std::size_t i = reverse ? nodes - 1 - k : k;
    p->ops[i] = op_for(rt, p->graph, p->graph.nodes[i], layers, node_tiles);
  }
  validate_plan(*p);
  p->arena = rt.alloc(p->memory.arena_bytes);
  for (TensorView& v : p->views) v.buffer = &p->arena, v.capacity = 0;
  return *plans_.emplace(key, std::move(p)).first->second;
}

}  // namespace psmnet::model
