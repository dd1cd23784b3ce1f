#include "model/loader.hpp"

#include <algorithm>
#include <optional>
#include <set>
#include <utility>
#include <vector>

#include "checkpoint/checkpoint.hpp"
#include "model/tile_cache.hpp"
#include "model/tile_database.hpp"
#include "model/weights.hpp"
#include "psmnet/error.hpp"

namespace psmnet::model {

LoadedModel load_model(ocl::Runtime& rt, const std::string& path, const Architecture* requested, const std::string& tile_cache,
                       bool reverse, bool half_storage) {
  Checkpoint ckpt = load_checkpoint(path);
  LoadedModel m;
  m.arch = check_checkpoint(ckpt, path, requested);
  m.gpu_class = !rt.info().is_cpu;
  m.compute_units = rt.info().compute_units;
  const std::string cache_path = tile_cache == "none" ? "" : tile_cache.empty() ? default_tile_cache_path() : tile_cache;
  const TileCache tiles = TileCache::load(cache_path, rt.info());
  if (!tiles.empty()) m.tile_cache_path = cache_path, m.tile_cache_note = tiles.note();
  // "none" means the ops' built-in defaults alone: neither a cache nor the shipped database.
  const std::optional<TileDatabaseEntry> db = tile_cache == "none" ? std::nullopt : shipped_tile_entry(rt.info());
  const std::string db_label = db ? "tiles/database.json entry '" + db->name + "'" : "";
  std::set<std::string> tuned, from_db;
  // A layer class's tiles: the user's cache, else the database entry, else none (the op's default).
  auto lookup = [&](TileSource& src) {
    src.cache_path = cache_path;
    src.tiles = src.key.empty() ? nullptr : tiles.find(src.key);
    if (src.tiles) {
      tuned.insert(src.key);
    } else if (db && !src.key.empty()) {
      if (auto it = db->tiles.find(src.key); it != db->tiles.end())
        src.tiles = &it->second, src.cache_path = db_label, from_db.insert(src.key);
    }
  };
  const auto layers = architecture_layers(m.arch, half_storage);
  std::vector<std::pair<std::string, graph::LayerSpec>> order(layers.begin(), layers.end());
  if (reverse) std::reverse(order.begin(), order.end());
  for (const auto& [key, spec] : order) {
    FoldedLayer f = fold_batchnorm(ckpt, spec);
    check_folded(f, spec, path);
    // One op per form that runs on this device, each with its own class's tiles; in a layer of several
    // forms the first (the fallback at sizes where another is chosen) builds its programs at its first run.
    const std::vector<graph::OpType> forms = runnable_forms(spec, rt.info().is_cpu);
    if (forms.empty())  // only where GraphOptions::forms_off took the one form of this device class
      throw Error(ErrorCode::InvalidArgument, "layer '" + key + "': none of its forms runs on this device");
    std::vector<std::pair<graph::OpType, std::unique_ptr<LayerOp>>> ops;
    for (graph::OpType form : forms) {
      const OpKind& kind = op_kind(form);
      TileSource src;
      src.key = kind.tile_key(spec);
      lookup(src);
      nlohmann::json fields;
      if (const auto chosen = form_choice(kind, src)) {  // a bad value fails the load, whichever form runs
        m.tuned_forms[src.key] = *chosen;
        fields = without_choice(kind, *src.tiles);
        src.tiles = &fields;
      }
      ops.emplace_back(form, kind.make_layer(rt, spec, f, src));
      if (forms.size() == 1 || form != forms.front()) ops.back().second->prepare(rt);
    }
    auto op = layer_of_forms(std::move(ops));
    m.weights_bytes += op->weight_bytes();
    m.layers[key] = std::move(op);
  }
  // Ops without weights are made per plan; their tile is checked now, so a bad entry fails the load too.
  for (int i = 0; i < graph::kOpTypeCount; ++i) {
    const OpKind& kind = op_kind(graph::OpType(i));
    const graph::LayerSpec spec = weightless_spec(kind.type());
    const bool weightless = kind.form_of() == kind.type() && kind.weight_shape(spec).empty();
    TileSource src;
    src.key = kind.tile_key(spec);
    if (!weightless || src.key.empty()) continue;
    lookup(src);
    nlohmann::json tiles = kind.node_tiles(rt.info(), src);
    if (!tiles.is_null()) m.node_tiles[kind.type()] = std::move(tiles);
  }
  m.tuned_classes = int(tuned.size());
  if (!from_db.empty()) m.tile_database_entry = db->name, m.database_classes = int(from_db.size());
  return m;
}

}  // namespace psmnet::model
