// Per-device register tiles: the ops' built-in defaults (their default_tiles), overridden by what
// `psmnet-cl tune` measured and stored in a JSON cache file, keyed by device and layer class.
//
// File: {"version": 1, "devices": {"<platform> / <device> / <version>": {"<layer key>": {tiles...}}}}
// Layer keys: "conv2d 64->64 k3 s1 d1", "conv3d 32->32 s1", "costvolume 64->32", "deconv3d 64->32".
#pragma once
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "cl/runtime.hpp"
#include "graph/graph.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv3d.hpp"
#include "ops/deconv3d.hpp"

namespace psmnet::model {

std::string device_key(const ocl::DeviceInfo& d);

// $PSMNET_TILE_CACHE, else $XDG_CACHE_HOME/psmnet-cl/tiles.json, else $HOME/.cache/psmnet-cl/tiles.json
// ("" when none of these variables is set).
std::string default_tile_cache_path();

// The tile class of a layer: layers with the same key share tuned tiles.
std::string layer_tile_key(const graph::LayerSpec& spec);

nlohmann::json to_json(const ops::Conv2dTiles& t);
nlohmann::json to_json(const ops::Conv3dTiles& t);
nlohmann::json to_json(const ops::Deconv3dTiles& t);
std::string describe_tiles(const nlohmann::json& tiles);

class TileCache {
 public:
  TileCache() = default;
  // A missing file is an empty cache; a file that is not a tile cache throws Error(InvalidArgument)
  // naming it (delete it or run `psmnet-cl tune` again).
  static TileCache load(const std::string& path, const ocl::DeviceInfo& device);

  bool empty() const { return entries_.empty(); }
  std::size_t size() const { return entries_.size(); }
  // The stored tiles of a layer key, or nullptr. Values are checked by the ops' set_tiles.
  const nlohmann::json* find(const std::string& key) const;
  const std::map<std::string, nlohmann::json>& entries() const { return entries_; }
  ops::Conv2dTiles conv2d(const std::string& key, const ops::Conv2dTiles& fallback) const;
  ops::Conv3dTiles conv3d(const std::string& key, const ops::Conv3dTiles& fallback) const;
  ops::Deconv3dTiles deconv3d(const std::string& key, const ops::Deconv3dTiles& fallback) const;

  // Replaces this device's entries in `path` (other devices' entries are kept), atomically.
  static void store(const std::string& path, const ocl::DeviceInfo& device,
                    const std::map<std::string, nlohmann::json>& entries);

 private:
  std::string path_;
  std::map<std::string, nlohmann::json> entries_;
};

}  // namespace psmnet::model
