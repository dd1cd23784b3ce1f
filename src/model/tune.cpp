#include "model/tune.hpp"

#include <algorithm>
#include <limits>
#include <map>
#include <random>
#include <set>

#include "model/forms.hpp"
#include "model/tile_cache.hpp"
#include "ops/random_vector.hpp"
#include "ops/tile_schema.hpp"
#include "psmnet/error.hpp"

namespace psmnet::model {

namespace {

// Best device time in ms of `runs` launches of f, after one untimed launch (which compiles).
template <typename F>
double best_ms(ocl::Runtime& rt, F f, int runs = 3) {
  f();
  rt.finish();
  rt.take_profile();
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i < runs; ++i) {
    f();
    rt.finish();
    double ms = 0;
    for (const auto& p : rt.take_profile()) ms += p.seconds() * 1e3;
    best = std::min(best, ms);
  }
  return best;
}

// Random buffers for every tensor a node reads and writes (and its workspace), as views at the node's
// tensor ids, so the op is enqueued exactly as the executor would.
struct Scratch {
  std::vector<cl::Buffer> buffers;
  std::vector<TensorView> views;
  Scratch(ocl::Runtime& rt, const graph::Graph& g, const graph::Node& n) : views(g.tensors.size()) {
    std::vector<int> ids = n.inputs;
    ids.push_back(n.output);
    if (n.workspace >= 0) ids.push_back(n.workspace);
    buffers.reserve(ids.size());
    for (std::size_t i = 0; i < ids.size(); ++i) {
      const graph::TensorInfo& t = g.tensors[ids[i]];
      buffers.push_back(rt.upload(random_vector(t.elements(), unsigned(i + 1)), CL_MEM_READ_WRITE));
      views[ids[i]] = TensorView{&buffers.back(), 0, t.c, t.d, t.h, t.w};
    }
  }
  Scratch(const Scratch&) = delete;
  Scratch& operator=(const Scratch&) = delete;
};

// An error of the device or driver (a build failure, CL_OUT_OF_RESOURCES, a work-group above a kernel's
// limit): a candidate that fails so is skipped, not fatal.
bool device_refused(const Error& e) { return e.code() == ErrorCode::OpenCL || e.code() == ErrorCode::Device; }

}  // namespace

std::vector<TunedTiles> tune_tiles(ocl::Runtime& rt, Architecture arch, const GraphOptions& options,
                                   const std::function<void(const TunedTiles&)>& on_done, const TuneScope& scope) {
  const std::string& only = scope.only;
  if (!rt.profiling()) throw Error(ErrorCode::InvalidArgument, "tune_tiles needs a profiling runtime");
  validate_size(arch, options);
  const bool cpu_class = !options.gpu_class;
  // Every per-size form is chosen in this graph (so its node has a workspace); a layer's other forms are
  // timed on the same node as that form (without the workspace where it needs none), and a per-size form's
  // class keeps the faster of it and the layer's first form (its choice field).
  GraphOptions all_forms = options;
  for (const auto& [path, s] : architecture_layers(arch, options.half_storage))
    for (std::size_t i = 1; i < s.forms.size(); ++i)
      if (op_kind(s.forms[i]).runs_on(cpu_class)) all_forms.tuned_forms[op_kind(s.forms[i]).tile_key(s)] = true;
  const graph::Graph g = build_graph(arch, all_forms);
  auto as_form = [](graph::Node n, graph::OpType form) {
    n.type = form;
    if (!op_kind(form).needs_workspace()) n.workspace = -1;
    return n;
  };
  // Each class is timed at its most expensive layer (e.g. "conv2d 128->32 k1" at lastconv.2, not at the
  // SPP branch that applies it to a 1x2 map).
  struct Target {
    graph::Node node;  // as the class's form
    graph::LayerSpec spec;
  };
  std::map<std::string, Target> largest;
  std::vector<std::string> order;
  auto add = [&](const std::string& key, const graph::Node& n, const graph::LayerSpec& spec) {
    if (key.empty() || (!only.empty() && key.find(only) == std::string::npos)) return;
    auto [it, fresh] = largest.emplace(key, Target{n, spec});
    if (fresh) order.push_back(key);
    else if (n.flops > it->second.node.flops) it->second = Target{n, spec};
  };
  for (const graph::Node& n : g.nodes) {
    const graph::LayerSpec spec = node_spec(g, n);
    // A layer's first form first: a per-size form's {choice: false} candidate runs it with its tuned tiles.
    for (graph::OpType form : runnable_forms(spec, cpu_class)) add(op_kind(form).tile_key(spec), as_form(n, form), spec);
  }
  if (order.empty()) throw Error(ErrorCode::InvalidArgument, "no layer class contains '" + only + "'");
  std::vector<TunedTiles> results;
  std::map<std::string, nlohmann::json> best_of;  // the classes tuned so far
  for (const std::string& key : order) {
    const graph::Node& n = largest.at(key).node;
    const graph::LayerSpec& spec = largest.at(key).spec;
    const OpKind& kind = op_kind(n.type);
    const char* choice = kind.choice_field();  // a per-size form's: false runs the layer's first form
    const OpKind& first = op_kind(spec.forms.front());
    const graph::Node first_node = as_form(n, first.type());
    TunedTiles r;
    r.key = key;
    r.example = n.label;
    FoldedLayer weights;  // ops with weights: random ones of the layer's shape
    if (!n.layer.empty()) {
      std::size_t nw = 1;
      for (long long d : weight_shape(spec)) nw *= std::size_t(d);
      weights = FoldedLayer{random_vector(nw, 3), random_vector(std::size_t(spec.cout), 4)};
    }
    Scratch x(rt, g, n);
    std::vector<std::pair<nlohmann::json, double>> timed;
    std::set<std::string> seen;
    // Each distinct tile once; a tile the op refuses on this device (e.g. a work-group too large) is skipped.
    auto time = [&](const nlohmann::json& tiles) {
      if (!seen.insert(tiles.dump()).second) return;
      const bool as_first = choice && !tiles.value(choice, true);
      const nlohmann::json fields = choice ? without_choice(kind, tiles) : tiles;
      TileSource src;
      src.tiles = &fields, src.key = key;
      if (as_first) {  // the layer's first form, with its class's tiles as tuned above (else its defaults)
        src.key = first.tile_key(spec);
        const auto done = best_of.find(src.key);
        src.tiles = done != best_of.end() ? &done->second : nullptr;
      }
      const NodeIo io{g, as_first ? first_node : n, x.views};
      std::unique_ptr<LayerOp> op;
      try {
        op = n.layer.empty() ? kind.make_node(rt, g, n, kind.node_tiles(rt.info(), src))
                             : (as_first ? first : kind).make_layer(rt, spec, weights, src);
      } catch (const Error& e) {
        if ((e.code() != ErrorCode::InvalidArgument && !device_refused(e)) || timed.empty()) throw;
        if (device_refused(e)) r.skipped.push_back(tiles.dump() + ": " + e.what());
        return;
      }
      try {
        op->validate(io);  // e.g. a workspace the graph planned for other tiles
      } catch (const Error& e) {
        if (e.code() != ErrorCode::InvalidArgument || timed.empty()) throw;
        return;
      }
      // A candidate the device cannot run (a build failure, CL_OUT_OF_RESOURCES, a work-group above the
      // kernel's limit) is skipped and tune goes on; only the built-in default must run.
      double ms = 0;
      try {
        if (!scope.build_only) ms = best_ms(rt, [&] { op->enqueue(rt, io); });
      } catch (const Error& e) {
        if (!device_refused(e) || timed.empty()) throw;
        r.skipped.push_back(tiles.dump() + ": " + e.what());
        return;
      }
      timed.push_back({tiles, ms});
    };
    std::vector<nlohmann::json> candidates = form_candidates(rt.info(), spec, n.type);
    // The built-in default first: for a per-size form, the form its size rule picks here.
    const graph::TensorInfo& out = g.tensors[n.output];
    if (choice && chosen_form(spec, n.label, out.h, out.w, options) != n.type)
      std::stable_partition(candidates.begin(), candidates.end(),
                            [&](const nlohmann::json& t) { return !t.value(choice, true); });
    for (const nlohmann::json& t : candidates) time(t);
    // Then the work-group shapes around the best register tile (of the form that has them).
    nlohmann::json best_tile;
    double best_tile_ms = std::numeric_limits<double>::infinity();
    for (const auto& [t, ms] : timed)
      if ((!choice || t.value(choice, true)) && ms < best_tile_ms) best_tile = t, best_tile_ms = ms;
    if (!best_tile.is_null())
      for (const auto& [wx, wy] : ops::work_group_candidates(rt.info())) {
        nlohmann::json t = best_tile;
        t["wg_x"] = wx, t["wg_y"] = wy;
        time(t);
      }
    r.candidates = int(timed.size());
    r.default_ms = timed.at(0).second;  // the built-in default is the first candidate
    r.default_tiles = timed.at(0).first;
    r.timed = timed;
    auto best = std::min_element(timed.begin(), timed.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
    r.best = best->first;
    r.best_ms = best->second;
    // A per-size form's class keeps its choice field only where the measurement overrules the built-in size
    // rule: where they agree the rule still decides at other sizes (tuned at 256x512, where the 3D Winograd
    // is faster, 384x1248 keeps its direct 32-channel layers).
    if (choice && r.best.value(choice, true) == r.default_tiles.value(choice, true)) r.best.erase(choice);
    r.best["ms"] = r.best_ms;
    r.best["default_ms"] = r.default_ms;
    best_of[key] = r.best;
    results.push_back(r);
    if (on_done) on_done(r);
  }
  return results;
}

}  // namespace psmnet::model
