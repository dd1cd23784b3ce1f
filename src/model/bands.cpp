#include "model/bands.hpp"

#include <algorithm>
#include <cctype>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>

#include "graph/planner.hpp"
#include "model/executor.hpp"
#include "ops/op_kind.hpp"
#include "psmnet/error.hpp"

namespace psmnet::model {

using graph::Graph;
using graph::Node;
using graph::OpType;

namespace {

// The coarsest grid of the 3D part, in rows of the 1/4-resolution map (1/16: two stride-2 convs). A window
// starting at a multiple of it puts every stride-2 grid where the whole image has it.
constexpr int kRowAlignment = 4;
// Where windows start: a multiple of 16 rows also puts the 3D Winograd's 4-row output tiles of every grid
// (1/4, 1/8, 1/16) where the whole image has them, so a band's rows are summed as the whole image's
// (measured at 1600x1200: max 1.3e-3 px off with windows at multiples of 4, from rounding alone).
constexpr int kWindowAlignment = 4 * kRowAlignment;
// The smallest band: one row of the coarsest grid.
constexpr int kMinBandRows = 4;

int floor_to(int x, int m) { return x >= 0 ? x / m * m : -((-x + m - 1) / m * m); }

[[noreturn]] void invalid(const std::string& m) { throw Error(ErrorCode::InvalidArgument, m); }

}  // namespace

int receptive_radius(const Graph& g) {
  constexpr int kUnreached = INT_MIN;
  const std::size_t n = g.tensors.size();
  // Per root tensor: its row y (scale sc rows of the 1/4 map) depends on feature rows within
  // [y sc - lo, y sc + sc - 1 + hi].
  std::vector<int> lo(n, kUnreached), hi(n, kUnreached);
  auto root = [&](int t) {
    while (g.tensors[t].parent >= 0) t = g.tensors[t].parent;
    return t;
  };
  std::size_t start = 0;
  while (start < g.nodes.size() && !ops::op_kind(g.nodes[start].type).makes_cost_volume()) ++start;
  if (start == g.nodes.size()) invalid("receptive_radius: the graph has no cost-volume node (no 3D part)");
  const int base_rows = g.tensors[g.nodes[start].inputs.at(0)].h;
  for (int t : g.nodes[start].inputs) lo[root(t)] = hi[root(t)] = 0;
  auto scale = [&](int t) {
    const int h = g.tensors[t].h;
    if (h <= 0 || base_rows % h != 0 || base_rows / h > kRowAlignment)
      invalid("receptive_radius: tensor " + g.tensors[t].name + " has " + std::to_string(h) + " rows against the " +
              std::to_string(base_rows) + "-row features (not a grid of at most 1/" +
              std::to_string(4 * kRowAlignment) + " resolution)");
    return base_rows / h;
  };
  for (std::size_t i = start; i < g.nodes.size(); ++i) {
    const Node& node = g.nodes[i];
    const int in = root(node.inputs.at(0));
    if (lo[in] == kUnreached) invalid("receptive_radius: " + node.label + " reads a tensor outside the 3D part");
    const int sc_in = scale(node.inputs[0]);
    // The output's scale (checked as the input's) where it is a grid of the features (not the regression's
    // full-resolution disparity).
    const int out_rows = g.tensors[node.output].h;
    const int sc_out = out_rows > 0 && out_rows <= base_rows ? scale(node.output) : 0;
    const auto reach = ops::op_kind(node.type).row_reach(g, node, sc_in, sc_out);
    if (!reach)
      invalid(std::string("receptive_radius: ") + graph::op_name(node.type) + " (" + node.label +
              ") has no known reach in rows");
    if (reach->last) return std::max({lo[in], hi[in], 0}) + std::max(reach->above, reach->below);
    int l = reach->above + lo[in], h = reach->below + hi[in];
    for (std::size_t j = 1; j < node.inputs.size(); ++j) {  // residuals, the right features: at the output's rows
      const int r = root(node.inputs[j]);
      if (lo[r] == kUnreached) invalid("receptive_radius: " + node.label + " reads a tensor outside the 3D part");
      l = std::max(l, lo[r]);
      h = std::max(h, hi[r]);
    }
    const int out = root(node.output);  // in place or a slice: the widest of what was written there
    lo[out] = lo[out] == kUnreached ? l : std::max(lo[out], l);
    hi[out] = hi[out] == kUnreached ? h : std::max(hi[out], h);
  }
  invalid("receptive_radius: the graph has no regression after its cost volume");
}

BandLayout band_layout(int rows4, int height, int top_pad, int stride, int radius) {
  if (rows4 < kMinBandRows || rows4 % kRowAlignment != 0 || stride < 1 || radius < 0)
    invalid("band_layout: " + std::to_string(rows4) + " rows, bands of " + std::to_string(stride) + ", radius " +
            std::to_string(radius));
  BandLayout l;
  l.rows4 = rows4, l.radius = radius;
  // A window starts at the multiple of the alignment at or above own0 - radius and ends radius rows past
  // own1 (or at the map's edges): the widest band's need. Its height is rows4 modulo the alignment, so a
  // window moved to end at the map's end starts at a multiple too.
  int need = 0;
  for (int own0 = 0; own0 < rows4; own0 += stride) {
    const int start = floor_to(std::max(0, own0 - radius), kWindowAlignment);
    need = std::max(need, std::min(rows4, own0 + stride + radius) - start);
  }
  l.window = need + ((rows4 - need) % kWindowAlignment + kWindowAlignment) % kWindowAlignment;
  if (l.window >= rows4) {  // no band smaller than the map: one band of every row
    l.stride = l.window = rows4;
    l.out_rows = height;
    l.bands.push_back(Band{0, rows4, 0, 0, height});
    return l;
  }
  l.stride = stride;
  for (int own0 = 0; own0 < rows4; own0 += stride) {
    Band b;
    b.own0 = own0, b.own1 = std::min(own0 + stride, rows4);
    b.window0 = std::clamp(floor_to(own0 - radius, kWindowAlignment), 0, rows4 - l.window);
    // Own rows at full resolution, less the top padding, within the image.
    b.out0 = std::max(0, 4 * b.own0 - top_pad);
    const int out1 = std::min(height, 4 * b.own1 - top_pad);
    b.out_rows = out1 - b.out0;
    if (b.out_rows <= 0) continue;  // only padding rows
    l.out_rows = std::max(l.out_rows, b.out_rows);
    l.bands.push_back(b);
  }
  return l;
}

std::size_t ExecutionPlan::total_bytes() const {
  const std::size_t arena = banded ? std::max(features_arena_bytes, band_arena_bytes) : whole.arena_bytes;
  return arena + weights_bytes + images_bytes;
}

namespace {

struct Planned {
  std::size_t arena_bytes = 0;
  double flops = 0;
  bool ok = false;  // false: beyond the kernels' int indexing
  std::map<std::string, OpType> layer_forms;  // by label: the form each layer of several forms runs
};

Planned plan_of(Architecture a, const GraphOptions& o, std::size_t alignment) {
  Planned p;
  try {
    Graph g = build_graph(a, o);
    p.arena_bytes = graph::plan_memory(g, alignment).arena_bytes;
    p.flops = g.total_flops();
    for (const Node& n : g.nodes)
      if (!n.layer.empty() && g.layers.at(n.layer).forms.size() > 1) p.layer_forms[n.label] = n.type;
    p.ok = true;
  } catch (const Error& e) {
    if (e.code() != ErrorCode::InvalidArgument) throw;
  }
  return p;
}

std::string fixed(double x, int digits) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", digits, x);
  return buf;
}

}  // namespace

ExecutionPlan choose_execution(Architecture a, const GraphOptions& o_in, std::size_t weights_bytes,
                               const DeviceLimits& limits, const BandRequest& request) {
  validate_size(a, o_in);
  if (request.band_rows != 0 && request.band_rows < kMinBandRows)
    invalid("a band needs at least " + std::to_string(kMinBandRows) + " rows at 1/4 resolution, got " +
            std::to_string(request.band_rows));
  GraphOptions o = o_in;
  o.keep_intermediates = false;
  ExecutionPlan e;
  e.weights_bytes = weights_bytes;
  e.images_bytes = images_bytes(o.height, o.width);
  e.budget_bytes = limits.global_mem_bytes;
  if (request.max_memory_bytes > 0) e.budget_bytes = std::min(e.budget_bytes, request.max_memory_bytes);
  DeviceLimits budget = limits;
  budget.global_mem_bytes = e.budget_bytes;
  const std::size_t element_bytes = o.half_storage ? 2 : 4;
  auto arena_ok = [&](std::size_t arena) {
    return fits(MemoryNeed{arena, weights_bytes, e.images_bytes, element_bytes}, budget);
  };

  const Planned whole = plan_of(a, o, limits.alignment);
  if (whole.ok) {
    e.whole.arena_bytes = whole.arena_bytes;
    e.whole_fits = arena_ok(whole.arena_bytes);
  }
  if (request.band_rows == 0 && e.whole_fits) {
    e.summary = "runs whole";
    return e;
  }

  // The radius does not depend on the size: taken from a small graph that always builds.
  GraphOptions small = o;
  small.height = small.width = 256;
  small.part = NetworkPart::Whole;
  const int radius = receptive_radius(build_graph(a, small));
  const ops::PaddedSize padded = ops::Preprocess::padded_size(o.height, o.width);
  const int rows4 = padded.hp / 4;

  e.features_options = o;
  e.features_options.part = NetworkPart::Features;
  e.features_options.confidence = false;
  const Planned features = plan_of(a, e.features_options, limits.alignment);
  e.features_arena_bytes = features.arena_bytes;

  auto band_options = [&](const BandLayout& l) {
    GraphOptions b = o;
    b.part = NetworkPart::Band;
    b.band_rows4 = l.window, b.band_out_rows = l.out_rows;
    // The whole image's algorithm per layer (where its graph builds; else the size rule for the band).
    b.layer_forms = whole.layer_forms;
    return b;
  };
  auto layout_of = [&](int stride) { return band_layout(rows4, o.height, padded.top_pad, stride, radius); };
  auto band_fits = [&](int stride) {
    const Planned p = plan_of(a, band_options(layout_of(stride)), limits.alignment);
    return p.ok && arena_ok(p.arena_bytes);
  };

  int stride = request.band_rows;
  if (stride == 0 && features.ok && arena_ok(features.arena_bytes) && band_fits(kMinBandRows)) {
    // The largest band that fits (the arena grows with the window), then as many bands of equal height.
    int lo = kMinBandRows, hi = rows4;
    while (lo < hi) {
      const int mid = lo + (hi - lo + 1) / 2;
      if (band_fits(mid)) lo = mid; else hi = mid - 1;
    }
    const int count = (rows4 + lo - 1) / lo;
    stride = (rows4 + count - 1) / count;
    // A shorter band may still need a taller window (where its rows fall on the alignment grid).
    if (stride != lo && !band_fits(stride)) stride = lo;
  }
  const int shown_stride = stride > 0 ? stride : kMinBandRows;
  e.layout = layout_of(shown_stride);
  if (e.layout.bands.size() <= 1 && e.whole_fits) {  // a forced band as tall as the map: the whole image
    e.layout = BandLayout();
    e.summary = "runs whole (a band with its halo of " + std::to_string(radius) + " rows is the whole map)";
    return e;
  }
  e.band_options = band_options(e.layout);
  const Planned band = plan_of(a, e.band_options, limits.alignment);
  e.band_arena_bytes = band.arena_bytes;
  e.banded = true;
  const double banded_flops = features.flops + double(e.layout.bands.size()) * band.flops;
  e.compute_ratio = whole.ok && whole.flops > 0 ? banded_flops / whole.flops : 0;

  // One band is a run too: the feature net and the 3D part one after the other, never both in memory.
  const bool runs = stride > 0 && features.ok && band.ok && arena_ok(features.arena_bytes) && arena_ok(band.arena_bytes);
  const std::string size = std::to_string(o.width) + "x" + std::to_string(o.height) + " input at max disparity " +
                           std::to_string(o.max_disparity);
  const std::string where = limits.name + (request.max_memory_bytes > 0 && e.budget_bytes < limits.global_mem_bytes
                                               ? " within the budget of " + gib(e.budget_bytes)
                                               : " (" + gib(e.budget_bytes) + ")");
  if (runs) {
    const std::size_t n = e.layout.bands.size();
    e.summary = "runs in " + std::to_string(n) + (n == 1 ? " band of " : " bands of ") + std::to_string(e.layout.stride) +
                " rows at 1/4 resolution (halo " + std::to_string(radius) + "), " + fixed(e.compute_ratio, 1) +
                "x the compute of a whole-image run";
    return e;
  }
  std::string why;
  if (!features.ok)
    why = "the feature net of the whole image is more than the kernels can address with 32-bit offsets";
  else if (!arena_ok(features.arena_bytes))
    why = "the feature net of the whole image needs " + gib(features.arena_bytes + weights_bytes + e.images_bytes) +
          " (arena " + gib(features.arena_bytes) + " + weights " + gib(weights_bytes) + " + images " +
          gib(e.images_bytes) + ")";
  else if (!band.ok)
    why = "a band of " + std::to_string(e.layout.stride) + " rows at 1/4 resolution (window " +
          std::to_string(e.layout.window) + " rows) is more than the kernels can address with 32-bit offsets";
  else
    why = "a band of " + std::to_string(e.layout.stride) + " rows at 1/4 resolution (window " +
          std::to_string(e.layout.window) + " rows) needs " + gib(band.arena_bytes + weights_bytes + e.images_bytes) +
          " (arena " + gib(band.arena_bytes) + " + weights " + gib(weights_bytes) + " + images " +
          gib(e.images_bytes) + ")";
  if (request.max_memory_bytes == 0 && request.band_rows == 0) {
    // Asked for nothing but a run: the whole image's verdict (what it needs, the largest input that fits
    // whole), then why bands do not help.
    const std::string whole_problem =
        whole.ok ? fit_problem(a, o, MemoryNeed{whole.arena_bytes, weights_bytes, e.images_bytes, element_bytes}, limits)
                 : plan_for_device(a, o, weights_bytes, limits).fit_problem;
    e.problem = whole_problem + "; nor in bands: " + why;
  } else {
    const InputSize fits_whole = largest_fitting_size(a, o, weights_bytes, budget);
    e.problem = "a " + size + " does not fit " + where + " even in bands: " + why +
                (fits_whole.width > 0 ? "; the largest input of this aspect ratio that fits whole is " +
                                            std::to_string(fits_whole.width) + "x" + std::to_string(fits_whole.height)
                                      : "");
  }
  e.summary = "does not run: " + e.problem;
  return e;
}

std::size_t parse_memory_size(const std::string& text) {
  auto bad = [&](const std::string& why) -> std::size_t {
    invalid("memory size \"" + text + "\" " + why + " (bytes, or a number with K, M, G or T: 2G, 300M, 1.5G)");
  };
  std::size_t i = 0;
  while (i < text.size() && (std::isdigit(static_cast<unsigned char>(text[i])) || text[i] == '.')) ++i;
  const std::string number = text.substr(0, i);
  if (number.empty() || std::count(number.begin(), number.end(), '.') > 1 || number.front() == '.' ||
      number.back() == '.')
    return bad("is not a number");
  std::string suffix = text.substr(i);
  if (!suffix.empty() && (suffix.back() == 'B' || suffix.back() == 'b')) suffix.pop_back();
  double unit = 1;
  if (suffix.size() == 1) {
    const char* units = "KMGT";
    const char* u = std::strchr(units, std::toupper(static_cast<unsigned char>(suffix[0])));
    if (!u) return bad("has an unknown suffix");
    unit = std::pow(1024.0, double(u - units + 1));
  } else if (!suffix.empty()) {
    return bad("has an unknown suffix");
  } else if (text.back() == 'B' || text.back() == 'b') {
    return bad("has a B without K, M, G or T");
  }
  if (unit == 1 && number.find('.') != std::string::npos) return bad("is a fraction of a byte");
  const double bytes = std::stod(number) * unit;
  if (!(bytes >= 1)) return bad("is zero");
  if (bytes > 1.0e18) return bad("is too large");
  return std::size_t(std::llround(bytes));
}

cv::Mat run_banded(ocl::Runtime& rt, PlanCache& plans, const LoadedModel& loaded, const ExecutionPlan& plan,
                   const cv::Mat& left, const cv::Mat& right, cv::Mat* confidence,
                   std::vector<LayerProfile>* profile, const std::function<void(int, int)>& on_band) {
  const Architecture a = loaded.arch;
  // One arena alive at a time: the budget counts the larger of the two, not both.
  plans.clear();
  Plan& fp = plans.get(rt, a, plan.features_options, loaded.weights_bytes, loaded.layers, loaded.node_tiles);
  execute(rt, fp, left, right);
  if (profile) *profile = collect_profile(rt, fp.graph);
  // The features of both images, kept on the host while the bands run.
  const int rows4 = plan.layout.rows4;
  std::vector<float> feats[2];
  int channels = 0, cols4 = 0;
  for (int side = 0; side < 2; ++side) {
    const TensorView& v = fp.views[fp.graph.named_outputs.at(side == 0 ? "feat_left" : "feat_right")];
    if (v.h != rows4 || v.storage != Storage::Float)
      throw Error(ErrorCode::InvalidArgument, "banded run: the features have " + std::to_string(v.h) + " rows, the bands " +
                                           std::to_string(rows4));
    channels = v.c, cols4 = v.w;
    feats[side].resize(v.elements());
    rt.read(*v.buffer, std::size_t(v.offset) * sizeof(float), v.bytes(), feats[side].data());
  }
  plans.clear();

  Plan& bp = plans.get(rt, a, plan.band_options, loaded.weights_bytes, loaded.layers, loaded.node_tiles);
  Graph& g = bp.graph;
  const int window = plan.layout.window;
  const int width = left.cols;
  cv::Mat disparity(left.rows, width, CV_32F);
  if (confidence) *confidence = cv::Mat(left.rows, width, CV_32F);
  int feature_tensor[2] = {-1, -1};
  for (std::size_t t = 0; t < g.tensors.size(); ++t) {
    if (g.tensors[t].name == "left.features") feature_tensor[0] = int(t);
    if (g.tensors[t].name == "right.features") feature_tensor[1] = int(t);
  }
  if (feature_tensor[0] < 0 || feature_tensor[1] < 0) throw Error(ErrorCode::InvalidArgument, "banded run: a band graph without its features");
  const std::size_t band_count = plan.layout.bands.size();
  for (std::size_t i = 0; i < band_count; ++i) {
    const Band& b = plan.layout.bands[i];
    if (on_band) on_band(int(i), int(band_count));
    g.band.window_row0 = b.window0;
    g.band.out_row0 = b.out0;
    g.band.out_rows = b.out_rows;
    validate_plan(bp);  // the regression's rows differ per band
    for (int side = 0; side < 2; ++side) {  // the window's rows of every channel
      const TensorView& v = bp.views[feature_tensor[side]];
      for (int c = 0; c < channels; ++c)
        rt.write(*v.buffer, (std::size_t(v.offset) + std::size_t(c) * window * cols4) * sizeof(float),
                 std::size_t(window) * cols4 * sizeof(float),
                 feats[side].data() + std::size_t(c) * rows4 * cols4 + std::size_t(b.window0) * cols4);
    }
    for (std::size_t n = 0; n < g.nodes.size(); ++n)
      bp.ops[n]->enqueue(rt, NodeIo{g, g.nodes[n], bp.views, bp.images});
    try {
      rt.finish();
    } catch (const Error& e) {
      throw Error(e.code(), std::string(e.what()) + " in band " + std::to_string(i + 1) + " of " +
                                std::to_string(band_count) + " of a " + std::to_string(width) + "x" +
                                std::to_string(left.rows) + " inference");
    }
    if (profile) {
      for (LayerProfile& p : collect_profile(rt, g)) {
        p.label = "band" + std::to_string(i) + "." + p.label;
        profile->push_back(std::move(p));
      }
    }
    const std::size_t bytes = std::size_t(b.out_rows) * width * sizeof(float);
    rt.read(bp.arena, bp.memory.offsets[g.disparity], bytes, disparity.ptr<float>(b.out0));
    if (confidence) rt.read(bp.arena, bp.memory.offsets[g.confidence], bytes, confidence->ptr<float>(b.out0));
  }
  return disparity;
}

}  // namespace psmnet::model
