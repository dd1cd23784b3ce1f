// Does one inference fit a device? Checked before any plan's arena is allocated, so a too-large input
// fails in milliseconds with one line saying what would fit, instead of an allocation failure (or the
// host swapping) minutes in. Three limits:
//   arena (one cl::Buffer)           <= CL_DEVICE_MAX_MEM_ALLOC_SIZE
//   arena                            <= 2^31 - 1 floats (the kernels index it with int)
//   arena + weights + input images   <= CL_DEVICE_GLOBAL_MEM_SIZE
// The planner is cheap (build_graph + plan_memory: ~1 ms), so the largest size that fits is found by
// planning candidates: a binary search over sizes of the same aspect ratio, sides multiples of 16.
#pragma once
#include <cstddef>
#include <string>

#include "graph/planner.hpp"
#include "model/architecture.hpp"

namespace psmnet::model {

struct DeviceLimits {
  std::string name;
  std::size_t global_mem_bytes = 0;
  std::size_t max_alloc_bytes = 0;
  std::size_t alignment = 128;  // byte alignment the plans are made with
};

struct MemoryNeed {
  std::size_t arena_bytes = 0;
  std::size_t weights_bytes = 0;
  std::size_t images_bytes = 0;  // the two raw 8-bit BGR input buffers
  std::size_t element_bytes = 4;  // of the arena's tensors (2 with fp16 storage): the kernels index elements by int
  std::size_t total() const { return arena_bytes + weights_bytes + images_bytes; }
};

// The two raw 8-bit BGR input images of an h x w inference.
std::size_t images_bytes(int height, int width);

// The most bytes the arena may have on this device: min(max alloc, the kernels' int index limit).
std::size_t max_arena_bytes(const DeviceLimits& limits, std::size_t element_bytes = 4);
bool fits(const MemoryNeed& need, const DeviceLimits& limits);

// Plans o (its height, width, max disparity) and returns what it needs. Throws InvalidArgument for sizes
// validate_size refuses.
MemoryNeed memory_need(Architecture a, const GraphOptions& o, std::size_t weights_bytes, std::size_t alignment);

struct InputSize {
  int height = 0, width = 0;  // 0 x 0: none
};

// The n-th candidate of the aspect ratio of height x width: the longer side is 16 n, the shorter side
// 16 round(n * shorter / longer) (at least 16).
InputSize aspect_candidate(int height, int width, int n);

// The largest candidate of o's aspect ratio (see aspect_candidate), its longer side no longer than o's
// (the shorter side is rounded to a multiple of 16, so it may exceed o's by up to 8), that validate_size
// accepts and that fits at o's max disparity; {0, 0} when none does.
InputSize largest_fitting_size(Architecture a, const GraphOptions& o, std::size_t weights_bytes, const DeviceLimits& limits);

// The largest max disparity below o's (a multiple of 16 for stackhourglass, of 4 for basic) at which o's
// size fits; 0 when none does.
int largest_fitting_disparity(Architecture a, const GraphOptions& o, std::size_t weights_bytes, const DeviceLimits& limits);

// "" when `need` (the plan of o) fits; else the one-line reason: what the input needs, what the device
// has, and the largest input of this aspect ratio (and the largest max disparity) that fits.
std::string fit_problem(Architecture a, const GraphOptions& o, const MemoryNeed& need, const DeviceLimits& limits);

// Throws psmnet::Error(ErrorCode::Device, fit_problem(...)) when need does not fit.
void require_fit(Architecture a, const GraphOptions& o, const MemoryNeed& need, const DeviceLimits& limits);

// An input validate_size accepts (up to 32768 a side) may still be more than an op can address with its
// int offsets (a workspace or intermediate above 2^31 - 1 elements): the graph cannot be built. That is a
// "does not fit" like any other, with the reason and what would fit; never the op's internal message.
struct DevicePlan {
  graph::Graph graph;
  graph::MemoryPlan memory;  // all zero when not planned
  bool planned = false;      // false: beyond the kernels' int indexing (fit_problem says so)
  std::string fit_problem;   // "" when it fits
};

// Plans o (validate_size first: a size or disparity the network refuses throws InvalidArgument as before)
// and checks it against the device; never throws for an input beyond the device or the kernels' indexing.
DevicePlan plan_for_device(Architecture a, const GraphOptions& o, std::size_t weights_bytes, const DeviceLimits& limits);

// "15.3 GiB" (digits after the point: 1, or 2 below 1 GiB).
std::string gib(std::size_t bytes);

}  // namespace psmnet::model
