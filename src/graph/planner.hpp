// Memory planner: every intermediate tensor gets an offset in ONE device arena, chosen by greedy-by-size
// best fit over tensor lifetimes (as TensorFlow Lite's arena planner). Slices share their parent's block.
#pragma once
#include <cstddef>
#include <vector>

#include "graph/graph.hpp"

namespace psmnet::graph {

struct MemoryPlan {
  std::vector<std::size_t> offsets;  // byte offset of every tensor (slices: parent offset + slice start)
  std::size_t arena_bytes = 0;        // size of the arena this plan needs
  std::size_t lower_bound_bytes = 0;  // max over steps of the bytes alive at that step
  std::size_t unshared_bytes = 0;     // sum of all root tensors: the arena without any sharing
};

// alignment: byte alignment of every offset (CL_DEVICE_MEM_BASE_ADDR_ALIGN or more), a power of two.
MemoryPlan plan_memory(const Graph& g, std::size_t alignment);

// First and last node index at which each tensor is alive (resolved to its root); exposed for tests.
struct Lifetime {
  int first = -1, last = -1;
};
std::vector<Lifetime> root_lifetimes(const Graph& g);

}  // namespace psmnet::graph
