#include "model/fit.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>

#include "graph/planner.hpp"
#include "psmnet/error.hpp"

namespace psmnet::model {
namespace {


std::string size_str(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

bool plan_fits(Architecture a, GraphOptions o, std::size_t weights_bytes, const DeviceLimits& limits) {
  try {
    return fits(memory_need(a, o, weights_bytes, limits.alignment), limits);
  } catch (const Error& e) {
    if (e.code() == ErrorCode::InvalidArgument) return false;  // a size or disparity the network refuses
    throw;
  }
}

// Largest n in [lo, hi] with ok(n), assuming ok is monotone (true up to some n, false after); lo - 1 if none.
template <typename F>
int largest_true(int lo, int hi, F ok) {
  if (lo > hi || !ok(lo)) return lo - 1;
  while (lo < hi) {  // invariant: ok(lo)
    int mid = lo + (hi - lo + 1) / 2;
    if (ok(mid))
      lo = mid;
    else
      hi = mid - 1;
  }
  return lo;
}

}  // namespace

std::string gib(std::size_t bytes) {
  double g = double(bytes) / double(1ull << 30);
  char buf[32];
  std::snprintf(buf, sizeof buf, g < 1.0 ? "%.2f GiB" : "%.1f GiB", g);
  return buf;
}

std::size_t images_bytes(int height, int width) { return 2 * std::size_t(height) * std::size_t(width) * 3; }

// The kernels address the arena with int element offsets.
std::size_t max_arena_bytes(const DeviceLimits& limits, std::size_t element_bytes) {
  return std::min(limits.max_alloc_bytes, std::size_t(INT32_MAX) * element_bytes);
}

bool fits(const MemoryNeed& need, const DeviceLimits& limits) {
  return need.arena_bytes <= max_arena_bytes(limits, need.element_bytes) && need.total() <= limits.global_mem_bytes;
}

MemoryNeed memory_need(Architecture a, const GraphOptions& o, std::size_t weights_bytes, std::size_t alignment) {
  GraphOptions p = o;
  p.keep_intermediates = false;
  MemoryNeed n;
  n.arena_bytes = graph::plan_memory(build_graph(a, p), alignment).arena_bytes;
  n.weights_bytes = weights_bytes;
  n.images_bytes = images_bytes(o.height, o.width);
  n.element_bytes = o.half_storage ? 2 : 4;
  return n;
}

InputSize aspect_candidate(int height, int width, int n) {
  const bool landscape = width >= height;
  const int longer = landscape ? width : height, shorter = landscape ? height : width;
  const int l = 16 * n;
  const int s = 16 * std::max(1L, std::lround(double(n) * shorter / longer));
  return landscape ? InputSize{s, l} : InputSize{l, s};
}

InputSize largest_fitting_size(Architecture a, const GraphOptions& o, std::size_t weights_bytes, const DeviceLimits& limits) {
  if (o.height <= 0 || o.width <= 0) return {};
  const int longer = std::max(o.height, o.width);
  const int hi = std::min(longer, 32768) / 16;
  // The smallest candidate validate_size accepts: both sides >= 256 (multiples of 16 pad to themselves).
  int lo = 16;
  while (lo <= hi) {
    InputSize c = aspect_candidate(o.height, o.width, lo);
    if (c.height >= 256 && c.width >= 256) break;
    ++lo;
  }
  auto ok = [&](int n) {
    InputSize c = aspect_candidate(o.height, o.width, n);
    GraphOptions g = o;
    g.height = c.height, g.width = c.width;
    return plan_fits(a, g, weights_bytes, limits);
  };
  int n = largest_true(lo, hi, ok);
  if (n < lo) return {};
  return aspect_candidate(o.height, o.width, n);
}

int largest_fitting_disparity(Architecture a, const GraphOptions& o, std::size_t weights_bytes, const DeviceLimits& limits) {
  const int step = a == Architecture::StackHourglass ? 16 : 4;
  const int hi = std::min(o.max_disparity - 1, 1024) / step;  // strictly below o's
  auto ok = [&](int k) {
    GraphOptions g = o;
    g.max_disparity = k * step;
    return plan_fits(a, g, weights_bytes, limits);
  };
  int k = largest_true(1, hi, ok);
  return k < 1 ? 0 : k * step;
}

std::string fit_problem(Architecture a, const GraphOptions& o, const MemoryNeed& need, const DeviceLimits& limits) {
  if (fits(need, limits)) return "";
  std::string m = "a " + size_str(o.width, o.height) + " input at max disparity " + std::to_string(o.max_disparity) +
                  " needs " + gib(need.total()) + " of device memory (arena " + gib(need.arena_bytes) +
                  " in one buffer + weights " + gib(need.weights_bytes) + " + images " + gib(need.images_bytes) +
                  "); " + limits.name + " has " + gib(limits.global_mem_bytes) + " and allows " +
                  gib(limits.max_alloc_bytes) + " in one buffer";
  if (gib(max_arena_bytes(limits, need.element_bytes)) != gib(limits.max_alloc_bytes))
    m += " (the kernels index at most " + gib(max_arena_bytes(limits, need.element_bytes)) + ")";
  InputSize s = largest_fitting_size(a, o, need.weights_bytes, limits);
  int d = largest_fitting_disparity(a, o, need.weights_bytes, limits);
  if (s.width > 0)
    m += ": the largest input of this aspect ratio that fits is " + size_str(s.width, s.height);
  else
    m += ": no input of this aspect ratio fits at max disparity " + std::to_string(o.max_disparity);
  if (d > 0)
    m += " (or lower the max disparity: " + size_str(o.width, o.height) + " fits at " + std::to_string(d) + ")";
  else
    m += " (no max disparity makes " + size_str(o.width, o.height) + " fit)";
  return m;
}

DevicePlan plan_for_device(Architecture a, const GraphOptions& o, std::size_t weights_bytes, const DeviceLimits& limits) {
  validate_size(a, o);  // the user's size or disparity refused: InvalidArgument, as before
  DevicePlan p;
  try {
    p.graph = build_graph(a, o);
  } catch (const Error& e) {
    if (e.code() != ErrorCode::InvalidArgument) throw;
    // validate_size accepted it: an op's int range (a workspace or tensor above 2^31 - 1 elements).
    p.graph = graph::Graph();
    std::string m = "a " + size_str(o.width, o.height) + " input at max disparity " + std::to_string(o.max_disparity) +
                    " is more than the kernels can address with 32-bit offsets (one layer's intermediate or scratch "
                    "buffer would exceed 2^31 - 1 elements)";
    InputSize s = largest_fitting_size(a, o, weights_bytes, limits);
    int d = largest_fitting_disparity(a, o, weights_bytes, limits);
    if (s.width > 0)
      m += ": the largest input of this aspect ratio that fits " + limits.name + " is " + size_str(s.width, s.height);
    else
      m += ": no input of this aspect ratio fits " + limits.name + " at max disparity " + std::to_string(o.max_disparity);
    if (d > 0)
      m += " (or lower the max disparity: " + size_str(o.width, o.height) + " fits at " + std::to_string(d) + ")";
    else
      m += " (no max disparity makes " + size_str(o.width, o.height) + " fit)";
    p.fit_problem = m;
    return p;
  }
  p.memory = graph::plan_memory(p.graph, limits.alignment);
  p.planned = true;
  const MemoryNeed need{p.memory.arena_bytes, weights_bytes, images_bytes(o.height, o.width), o.half_storage ? 2u : 4u};
  p.fit_problem = fit_problem(a, o, need, limits);
  return p;
}

void require_fit(Architecture a, const GraphOptions& o, const MemoryNeed& need, const DeviceLimits& limits) {
  std::string problem = fit_problem(a, o, need, limits);
  if (!problem.empty()) throw Error(ErrorCode::Device, problem);
}

}  // namespace psmnet::model
