#include "model/tune.hpp"

#include <algorithm>
#include <limits>
#include <map>
#include <random>
#include <set>

#include "model/tile_cache.hpp"
#include "psmnet/error.hpp"

namespace psmnet::model {

using graph::OpType;

namespace {

std::vector<float> random_values(std::size_t n, unsigned seed) {
  std::mt19937 gen(seed);
  std::uniform_real_distribution<float> dist(-1.f, 1.f);
  std::vector<float> v(n);
  for (auto& x : v) x = dist(gen);
  return v;
}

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

int pow2_ceil(int n) {
  int p = 1;
  while (p < n) p *= 2;
  return p;
}

std::vector<ops::Conv2dTiles> conv2d_candidates(const ocl::DeviceInfo& d, const ops::Conv2dSpec& s) {
  std::vector<ops::Conv2dTiles> c{ops::Conv2d::default_tiles(d, s)};
  const int cmax = std::min(32, pow2_ceil(s.cout));
  for (int co : {8, 16, 32})
    for (int px : d.is_cpu ? std::vector<int>{4, 8, 12, 16} : std::vector<int>{1, 2, 4, 8})
      if (co <= cmax) c.push_back({co, px});
  return c;
}

std::vector<ops::Conv3dTiles> conv3d_candidates(const ops::Conv3dSpec& s, bool cost_volume) {
  std::vector<ops::Conv3dTiles> c{ops::Conv3d::default_tiles(s)};
  if (s.cout <= 4 && s.stride == 1 && !cost_volume) {
    for (int rows : {2, 4, 8})
      for (int planes : {1, 4, 8, 16}) c.push_back({true, s.cout, 1, 8, rows, planes});
    return c;
  }
  if (cost_volume && c[0].along_w) c[0] = ops::Conv3d::default_tiles({s.cin, s.cout, 2, s.relu});
  const int co = std::min(16, pow2_ceil(s.cout));
  const int tiles[][2] = {{1, 8}, {1, 16}, {2, 4}, {2, 6}, {2, 8}, {4, 4}};  // {vectors, w}
  for (const auto& t : tiles)
    if (co * t[0] <= std::max(16, 2 * s.cout)) c.push_back({false, co, t[0], t[1]});
  return c;
}

std::vector<ops::Deconv3dTiles> deconv3d_candidates(const ops::Deconv3dSpec& s) {
  std::vector<ops::Deconv3dTiles> c{ops::Deconv3d::default_tiles(s)};
  const int co = std::min(16, pow2_ceil(s.cout));
  const int tiles[][2] = {{1, 4}, {1, 6}, {1, 8}, {2, 4}, {2, 5}};  // {vectors, x}
  for (const auto& t : tiles) c.push_back({co, t[0], t[1]});
  return c;
}

// Random input(s) and an output of a layer's shapes. The views point at the buffers inside this object,
// so it is neither copied nor moved.
struct Scratch {
  cl::Buffer in, in2, out;
  TensorView iv, iv2, ov;
  Scratch(ocl::Runtime& rt, const graph::TensorInfo& in, const graph::TensorInfo* in2, const graph::TensorInfo& out);
  Scratch(const Scratch&) = delete;
  Scratch& operator=(const Scratch&) = delete;
};

Scratch::Scratch(ocl::Runtime& rt, const graph::TensorInfo& in_info, const graph::TensorInfo* in2_info,
                 const graph::TensorInfo& out_info) {
  Scratch& s = *this;
  const graph::TensorInfo& in = in_info;
  const graph::TensorInfo* in2 = in2_info;
  const graph::TensorInfo& out = out_info;
  s.in = rt.upload(random_values(in.elements(), 1));
  s.iv = TensorView{&s.in, 0, in.c, in.d, in.h, in.w};
  if (in2) {
    s.in2 = rt.upload(random_values(in2->elements(), 2));
    s.iv2 = TensorView{&s.in2, 0, in2->c, in2->d, in2->h, in2->w};
  }
  s.out = rt.alloc(out.bytes());
  s.ov = TensorView{&s.out, 0, out.c, out.d, out.h, out.w};
}

// Candidates are compared by time; equal tiles are tried once.
template <typename T, typename Key>
void dedupe(std::vector<T>& v, Key key) {
  std::set<std::string> seen;
  std::vector<T> out;
  for (const auto& t : v)
    if (seen.insert(key(t)).second) out.push_back(t);
  v.swap(out);
}

}  // namespace

std::vector<TunedTiles> tune_tiles(ocl::Runtime& rt, Arch arch, const GraphOptions& options,
                                   const std::function<void(const TunedTiles&)>& on_done, const std::string& only) {
  if (!rt.profiling()) throw Error(ErrorCode::InvalidArgument, "tune_tiles needs a profiling runtime");
  validate_size(arch, options);
  const graph::Graph g = build_graph(arch, options);
  // Each class is timed at its most expensive layer (e.g. "conv2d 128->32 k1" at lastconv.2, not at the
  // SPP branch that applies it to a 1x2 map).
  std::map<std::string, const graph::Node*> largest;
  std::vector<std::string> order;
  for (const graph::Node& n : g.nodes) {
    if (n.layer.empty()) continue;
    if (g.layers.at(n.layer).winograd) continue;  // runs as Conv2dWinograd: no direct-conv tiles to tune
    const std::string key = layer_tile_key(g.layers.at(n.layer));
    if (key.empty() || (!only.empty() && key.find(only) == std::string::npos)) continue;
    auto [it, fresh] = largest.emplace(key, &n);
    if (fresh) order.push_back(key);
    else if (n.flops > it->second->flops) it->second = &n;
  }
  if (order.empty()) throw Error(ErrorCode::InvalidArgument, "no layer class contains '" + only + "'");
  std::vector<TunedTiles> results;
  for (const std::string& key : order) {
    const graph::Node& n = *largest.at(key);
    const graph::LayerSpec& spec = g.layers.at(n.layer);
    const auto& in = g.tensors[n.inputs.at(0)];
    const auto& out = g.tensors[n.output];
    TunedTiles r;
    r.key = key;
    r.example = n.label;
    const std::size_t nw = std::size_t(spec.cin) * spec.cout * spec.kernel * spec.kernel * (spec.type == OpType::Conv2d ? 1 : 3);
    const auto weights = random_values(nw, 3);
    const auto bias = random_values(std::size_t(spec.cout), 4);
    std::vector<std::pair<nlohmann::json, double>> timed;
    if (spec.type == OpType::Conv2d) {
      ops::Conv2dSpec s;
      s.cin = spec.cin, s.cout = spec.cout, s.kernel = spec.kernel, s.stride = spec.stride;
      s.dilation = spec.dilation, s.pad = spec.pad, s.relu = spec.relu;
      Scratch x(rt, in, nullptr, out);
      auto cands = conv2d_candidates(rt.info(), s);
      dedupe(cands, [](const ops::Conv2dTiles& t) { return to_json(t).dump(); });
      for (const auto& t : cands) {
        ops::Conv2d op(rt, s, weights, bias, t);
        timed.push_back({to_json(op.tiles()), best_ms(rt, [&] { op.run(rt, x.iv, x.ov, nullptr, n.label); })});
      }
    } else if (spec.type == OpType::Conv3d || spec.type == OpType::CostVolumeConv3d) {
      const bool cv = spec.type == OpType::CostVolumeConv3d;
      ops::Conv3dSpec s{spec.cin, spec.cout, spec.stride, spec.relu};
      Scratch x(rt, in, cv ? &g.tensors[n.inputs.at(1)] : nullptr, out);
      ops::Conv3d op(rt, s, weights, bias);
      auto cands = conv3d_candidates(s, cv);
      dedupe(cands, [](const ops::Conv3dTiles& t) { return to_json(t).dump(); });
      for (const auto& t : cands) {
        op.set_tiles(rt, t);
        timed.push_back({to_json(t), best_ms(rt, [&] {
                           if (cv)
                             op.run_cost_volume(rt, x.iv, x.iv2, out.d, x.ov, n.label);
                           else
                             op.run(rt, x.iv, x.ov, nullptr, n.label);
                         })});
      }
    } else if (spec.type == OpType::Deconv3d) {
      ops::Deconv3dSpec s{spec.cin, spec.cout, spec.relu};
      Scratch x(rt, in, nullptr, out);
      ops::Deconv3d op(rt, s, weights, bias);
      auto cands = deconv3d_candidates(s);
      dedupe(cands, [](const ops::Deconv3dTiles& t) { return to_json(t).dump(); });
      for (const auto& t : cands) {
        op.set_tiles(rt, t);
        timed.push_back({to_json(t), best_ms(rt, [&] { op.run(rt, x.iv, x.ov, nullptr, n.label); })});
      }
    } else {
      continue;
    }
    r.candidates = int(timed.size());
    r.default_ms = timed.at(0).second;  // the built-in default is the first candidate
    r.default_tiles = timed.at(0).first;
    auto best = std::min_element(timed.begin(), timed.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
    r.best = best->first;
    r.best_ms = best->second;
    r.best["ms"] = r.best_ms;
    r.best["default_ms"] = r.default_ms;
    results.push_back(r);
    if (on_done) on_done(r);
  }
  return results;
}

}  // namespace psmnet::model
