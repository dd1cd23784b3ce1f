#include "graph/planner.hpp"

#include <algorithm>
#include <numeric>

#include "psmnet/error.hpp"

namespace psmnet::graph {
namespace {

int root_of(const Graph& g, int t) {
  while (g.tensors[t].parent >= 0) t = g.tensors[t].parent;
  return t;
}

std::size_t align_up(std::size_t n, std::size_t a) { return (n + a - 1) / a * a; }

}  // namespace

std::vector<Lifetime> root_lifetimes(const Graph& g) {
  std::vector<Lifetime> life(g.tensors.size());
  auto touch = [&](int t, int step) {
    Lifetime& l = life[root_of(g, t)];
    l.first = l.first < 0 ? step : std::min(l.first, step);
    l.last = std::max(l.last, step);
  };
  for (int i = 0; i < int(g.nodes.size()); ++i) {
    for (int t : g.nodes[i].inputs) touch(t, i);
    touch(g.nodes[i].output, i);
    // A workspace lives for its node only, so it goes into memory that is free at that step.
    if (g.nodes[i].workspace >= 0) touch(g.nodes[i].workspace, i);
  }
  const int end = int(g.nodes.size());
  for (int t = 0; t < int(g.tensors.size()); ++t)
    if (g.tensors[t].is_output && life[root_of(g, t)].first >= 0) life[root_of(g, t)].last = end;
  return life;
}

MemoryPlan plan_memory(const Graph& g, std::size_t alignment) {
  if (alignment == 0 || (alignment & (alignment - 1)) != 0)
    throw Error(ErrorCode::InvalidArgument, "memory plan alignment must be a power of two");
  std::vector<Lifetime> life = root_lifetimes(g);
  const std::size_t n = g.tensors.size();

  std::vector<int> roots;
  for (int t = 0; t < int(n); ++t)
    if (g.tensors[t].parent < 0 && life[t].first >= 0) roots.push_back(t);

  MemoryPlan plan;
  plan.offsets.assign(n, 0);

  // Lower bound: the most bytes alive at any one step.
  std::vector<std::size_t> alive(g.nodes.size() + 1, 0);
  for (int t : roots) {
    plan.unshared_bytes += g.tensors[t].bytes();
    for (int s = life[t].first; s <= life[t].last; ++s) alive[s] += g.tensors[t].bytes();
  }
  plan.lower_bound_bytes = alive.empty() ? 0 : *std::max_element(alive.begin(), alive.end());

  // Greedy by size: largest first; each goes into the tightest gap between the already placed tensors
  // whose lifetimes overlap its own, or after the last of them.
  std::stable_sort(roots.begin(), roots.end(),
                   [&](int a, int b) { return g.tensors[a].bytes() > g.tensors[b].bytes(); });
  std::vector<int> placed;
  for (int t : roots) {
    const std::size_t size = align_up(g.tensors[t].bytes(), alignment);
    std::vector<int> overlapping;
    for (int p : placed)
      if (life[p].first <= life[t].last && life[t].first <= life[p].last) overlapping.push_back(p);
    std::sort(overlapping.begin(), overlapping.end(),
              [&](int a, int b) { return plan.offsets[a] < plan.offsets[b]; });
    std::size_t best = 0, best_gap = SIZE_MAX, cursor = 0;
    bool found = false;
    for (int p : overlapping) {
      if (plan.offsets[p] >= cursor) {
        std::size_t gap = plan.offsets[p] - cursor;
        if (gap >= size && gap < best_gap) best = cursor, best_gap = gap, found = true;
      }
      cursor = std::max(cursor, plan.offsets[p] + align_up(g.tensors[p].bytes(), alignment));
    }
    if (!found) best = cursor;
    plan.offsets[t] = best;
    plan.arena_bytes = std::max(plan.arena_bytes, best + size);
    placed.push_back(t);
  }

  // Slices sit inside their parent.
  for (int t = 0; t < int(n); ++t) {
    if (g.tensors[t].parent < 0) continue;
    std::size_t off = 0;
    int u = t;
    while (g.tensors[u].parent >= 0) {
      const TensorInfo& parent = g.tensors[g.tensors[u].parent];
      off += std::size_t(g.tensors[u].channel_offset) * parent.d * parent.h * parent.w *
             element_bytes(parent.storage);
      u = g.tensors[u].parent;
    }
    plan.offsets[t] = plan.offsets[u] + off;
  }
  return plan;
}

}  // namespace psmnet::graph
