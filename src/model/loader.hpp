// Loading a Model: the checkpoint checked and folded into one op per layer (per form that runs on the
// device: ops::OpKind::make_layer), each built once with its tile (the tile cache's, else the shipped
// database's, else the op's default); the tiles of the tunable ops without weights (the regression)
// resolved and checked too, for the plan cache that makes those ops.
#pragma once
#include <map>
#include <memory>
#include <string>

#include "cl/runtime.hpp"
#include "model/architecture.hpp"
#include "model/forms.hpp"

namespace psmnet::model {

struct LoadedModel {
  Architecture arch = Architecture::StackHourglass;
  std::map<std::string, std::unique_ptr<LayerOp>> layers;  // by graph::Node::layer
  // The tiles of the tunable ops without weights (OpKind::node_tiles), for the plan cache's make_node.
  std::map<graph::OpType, nlohmann::json> node_tiles;
  // The per-size forms' classes whose choice the tile cache fixes (GraphOptions::tuned_forms).
  std::map<std::string, bool> tuned_forms;
  bool gpu_class = false;  // loaded for a GPU-class device (GraphOptions::gpu_class)
  unsigned compute_units = 0;  // the device's (GraphOptions::compute_units)
  std::size_t weights_bytes = 0;                          // device bytes of every layer's weights
  std::string tile_cache_path;                            // "" when no tile cache applied
  std::string tile_cache_note;                            // "" or TileCache::note()
  int tuned_classes = 0;                                  // layer classes whose tiles came from the cache
  std::string tile_database_entry;                        // "" or the shipped database entry that gave tiles
  int database_classes = 0;                               // layer classes whose tiles came from it
};

// requested: nullptr = whatever the checkpoint holds. tile_cache: "" = the default path, "none" = none
// (and no shipped database either: the ops' built-in defaults).
// reverse: construct the layers (and so build their programs) in reverse order of their keys.
// half_storage: the layers of fp16 storage (architecture_layers(a, true): the 3D part's weights as half).
LoadedModel load_model(ocl::Runtime& rt, const std::string& checkpoint_path, const Architecture* requested,
                       const std::string& tile_cache, bool reverse = false, bool half_storage = false);

}  // namespace psmnet::model
