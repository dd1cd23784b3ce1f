// `psmnet-cl tune`: for every tile class of the network at one input size (ops::OpKind::tile_key of each
// form of each layer that runs on the device: a layer class, or "regression" for the op without weights
// that has one), time the candidate register tiles of that form (model::form_candidates) on the device,
// then the work-group shapes around the fastest of them (device time from profiling events, best of 3
// after a warm-up that also compiles), and keep the fastest; the built-in default is always the first
// candidate. A per-size form's class (e.g. "conv3d C->C s1 winograd") is timed both ways: its own tiles,
// and the layer's first form with the best tiles of that form's class, tuned just before it; its entry
// keeps the form's choice field (OpKind::choice_field) where the measurement overrules the size rule.
#pragma once
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "model/architecture.hpp"

namespace psmnet::model {

struct TunedTiles {
  std::string key;            // layer class
  std::string example;        // the first layer of that class, e.g. "dres1.0"
  nlohmann::json best;        // tiles (as in the cache file) + "ms" and "default_ms"
  nlohmann::json default_tiles;
  double best_ms = 0, default_ms = 0;
  int candidates = 0;
  std::vector<std::pair<nlohmann::json, double>> timed;  // every candidate tried (the default first) and its ms
  std::vector<std::string> skipped;  // candidates the device could not build or run: "tiles: the error"
};

// Which classes, and whether to time them.
struct TuneScope {
  std::string only;         // just the classes whose key contains it ("" = all)
  bool build_only = false;  // make every candidate's op (its programs built) and time none: every ms is 0
};

// rt must be a profiling runtime. on_done is called after each layer class (progress).
std::vector<TunedTiles> tune_tiles(ocl::Runtime& rt, Architecture arch, const GraphOptions& options,
                                   const std::function<void(const TunedTiles&)>& on_done = {},
                                   const TuneScope& scope = {});

}  // namespace psmnet::model
