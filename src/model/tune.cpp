#include "model/tune.hpp"

#include <algorithm>
#include <limits>
#include <map>
#include <random>
#include <set>

#include "model/layer_ops.hpp"
#include "model/tile_cache.hpp"
#include "ops/random_vector.hpp"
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
  // Every layer that may run as 3D Winograd is Winograd in this graph (so its node has a workspace); its
  // direct form is timed on the same node without one, and its class's entry keeps the faster algorithm.
  GraphOptions all_winograd = options;
  for (const auto& [path, s] : architecture_layers(arch, options.half_storage))
    if (s.type == graph::OpType::Conv3dWinograd) all_winograd.winograd3d_classes[layer_tile_key(s)] = true;
  const graph::Graph g = build_graph(arch, all_winograd);
  auto direct_node = [](graph::Node n) {
    n.type = graph::OpType::Conv3d, n.workspace = -1;
    return n;
  };
  // Each class is timed at its most expensive layer (e.g. "conv2d 128->32 k1" at lastconv.2, not at the
  // SPP branch that applies it to a 1x2 map).
  struct Target {
    graph::Node node;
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
    // A 3D Winograd layer's direct form first: its class's best tiles are the Winograd class's direct candidate.
    // (spec, not node: on a GPU class such a layer's node is direct, and its direct class is tuned all the same.)
    if (spec.type == graph::OpType::Conv3dWinograd) add(layer_tile_key(direct_form(spec)), direct_node(n), direct_form(spec));
    add(layer_tile_key(spec), n, spec);
  }
  if (order.empty()) throw Error(ErrorCode::InvalidArgument, "no layer class contains '" + only + "'");
  std::vector<TunedTiles> results;
  std::map<std::string, nlohmann::json> best_of;  // the classes tuned so far
  for (const std::string& key : order) {
    const graph::Node& n = largest.at(key).node;
    const graph::LayerSpec& spec = largest.at(key).spec;
    const graph::Node direct = direct_node(n);
    const OpEntry& entry = op_entry(spec.type);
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
      TileSource src;
      src.tiles = &tiles, src.key = key;
      TileSource direct_src;  // a 3D Winograd class's direct form: its class's tiles as tuned above, else defaults
      if (spec.type == graph::OpType::Conv3dWinograd) {
        direct_src.key = layer_tile_key(direct_form(spec));
        if (const auto done = best_of.find(direct_src.key); done != best_of.end()) direct_src.tiles = &done->second;
        src.direct = &direct_src;
      }
      const NodeIo io{g, tiles.value(kAlgorithmField, true) ? n : direct, x.views};
      std::unique_ptr<LayerOp> op;
      try {
        op = n.layer.empty() ? entry.make_node(rt, g, n, entry.resolve_node_tiles(rt.info(), src))
                             : entry.make_layer(rt, spec, weights, src);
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
    std::vector<nlohmann::json> candidates = entry.tile_candidates(rt.info(), spec);
    // The built-in default first: for a 3D Winograd class, the algorithm Conv3dWinograd::preferred picks here.
    const graph::TensorInfo& out = g.tensors[n.output];
    if (spec.type == graph::OpType::Conv3dWinograd && !runs_winograd3d(spec, out.h, out.w, options))
      std::stable_partition(candidates.begin(), candidates.end(),
                            [](const nlohmann::json& t) { return !t.value(kAlgorithmField, true); });
    for (const nlohmann::json& t : candidates) time(t);
    // Then the work-group shapes around the best register tile (of the algorithm that has them).
    nlohmann::json best_tile;
    double best_tile_ms = std::numeric_limits<double>::infinity();
    for (const auto& [t, ms] : timed)
      if (t.value(kAlgorithmField, true) && ms < best_tile_ms) best_tile = t, best_tile_ms = ms;
    if (!best_tile.is_null())
      for (const auto& [wx, wy] : work_group_candidates(rt.info())) {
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
    // A 3D Winograd class keeps its algorithm field only where the measurement overrules the built-in size
    // rule: where they agree the rule still decides at other sizes (tuned at 256x512, where Winograd is
    // faster, 384x1248 keeps its direct 32-channel layers).
    if (spec.type == graph::OpType::Conv3dWinograd &&
        r.best.value(kAlgorithmField, true) == r.default_tiles.value(kAlgorithmField, true))
      r.best.erase(kAlgorithmField);
    r.best["ms"] = r.best_ms;
    r.best["default_ms"] = r.default_ms;
    best_of[key] = r.best;
    results.push_back(r);
    if (on_done) on_done(r);
  }
  return results;
}

}  // namespace psmnet::model
