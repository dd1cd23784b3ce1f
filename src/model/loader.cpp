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

namespace psmnet::model {

LoadedModel load_model(ocl::Runtime& rt, const std::string& path, const Architecture* requested, const std::string& tile_cache,
                       bool reverse, bool half_storage) {
  Checkpoint ckpt = load_checkpoint(path);
  LoadedModel m;
  m.arch = check_checkpoint(ckpt, path, requested);
  m.gpu_class = !rt.info().is_cpu;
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
    TileSource src;
    src.key = layer_tile_key(spec);
    lookup(src);
    TileSource direct;  // a 3D Winograd layer's direct form: its own class's tiles
    if (spec.type == graph::OpType::Conv3dWinograd) {
      direct.key = layer_tile_key(direct_form(spec));
      lookup(direct);
      src.direct = &direct;
    }
    auto op = op_entry(spec.type).make_layer(rt, spec, f, src);
    if (const auto winograd = winograd_choice(src)) m.winograd3d_classes[src.key] = *winograd;
    m.weights_bytes += op->weight_bytes();
    m.layers[key] = std::move(op);
  }
  // Ops without weights are made per plan; their tile is checked now, so a bad entry fails the load too.
  for (int i = 0; i < graph::kOpTypeCount; ++i) {
    const OpEntry& e = op_entry(graph::OpType(i));
    if (!e.resolve_node_tiles) continue;
    TileSource src;
    src.key = layer_tile_key(weightless_spec(e.type));
    lookup(src);
    m.node_tiles[e.type] = e.resolve_node_tiles(rt.info(), src);
  }
  m.tuned_classes = int(tuned.size());
  if (!from_db.empty()) m.tile_database_entry = db->name, m.database_classes = int(from_db.size());
  return m;
}

}  // namespace psmnet::model
