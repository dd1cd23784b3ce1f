// Per-device register tiles: the ops' built-in defaults (their default_tiles), overridden by what
// `psmnet-cl tune` measured and stored in a JSON cache file, keyed by device and layer class. A tile's
// JSON fields are its op's tile schema (ops::TileSchema): the same names, values checked against it.
//
// File: {"version": 1, "devices": {"<platform> / <device> / <version>": {"<layer key>": {tiles...}}}}
// Layer keys (ops::OpKind::tile_key of each form of a layer): "conv2d 64->64 k3 s1 d1", "conv3d 32->32 s1", "costvolume 64->32",
// "deconv3d 64->32", "winograd 64->64 d1" (2D Winograd: its GEMM tile), "conv3d 32->32 s1 winograd" (a 3D
// layer that runs either way: its Winograd GEMM tile and "winograd": true/false, the algorithm `tune` found
// faster where that overrules Conv3dWinograd::preferred at the tuned size, which then holds at every size;
// without it the size rule picks; the direct form
// takes the tiles of its own class, "conv3d 32->32 s1"), and "regression" (the disparity regression: one
// class, it has no weights). Files written before the work-group fields, the regression entry or the 3D
// Winograd classes existed are read as they are (the missing fields and entries keep their defaults).
#pragma once
#include <climits>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "cl/runtime.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv3d.hpp"
#include "ops/deconv3d.hpp"
#include "ops/disparity_regression.hpp"
#include "ops/tile_schema.hpp"

namespace psmnet::model {

std::string device_key(const ocl::DeviceInfo& d);

// $PSMNET_TILE_CACHE, else $XDG_CACHE_HOME/psmnet-cl/tiles.json, else $HOME/.cache/psmnet-cl/tiles.json
// ("" when none of these variables is set).
std::string default_tile_cache_path();

using ops::tiles_from_json;
using ops::tiles_to_json;

nlohmann::json to_json(const ops::Conv2dTiles& t);
nlohmann::json to_json(const ops::Conv3dTiles& t);
nlohmann::json to_json(const ops::Deconv3dTiles& t);
nlohmann::json to_json(const ops::RegressionTiles& t);
std::string describe_tiles(const nlohmann::json& tiles);

class TileCache {
 public:
  TileCache() = default;
  // A missing file is an empty cache; a file that is not a tile cache throws Error(InvalidArgument)
  // naming it (delete it or run `psmnet-cl tune` again). With no entry for this exact device but one for
  // the same platform and device name under another CL_DEVICE_VERSION (a driver update), that one is used
  // and note() says so.
  static TileCache load(const std::string& path, const ocl::DeviceInfo& device);

  bool empty() const { return entries_.empty(); }
  std::size_t size() const { return entries_.size(); }
  const std::string& path() const { return path_; }
  // "" or one line saying the tiles are another driver version's.
  const std::string& note() const { return note_; }
  // The stored tiles of a layer key, or nullptr. Values are checked against the op's schema when the op
  // is made (ops::OpKind::make_layer).
  const nlohmann::json* find(const std::string& key) const;
  const std::map<std::string, nlohmann::json>& entries() const { return entries_; }

  // Replaces this device's entries in `path` (other devices' entries are kept), atomically.
  static void store(const std::string& path, const ocl::DeviceInfo& device,
                    const std::map<std::string, nlohmann::json>& entries);

 private:
  std::string path_, note_;
  std::map<std::string, nlohmann::json> entries_;
};

}  // namespace psmnet::model
