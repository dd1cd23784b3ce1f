// The shipped tile database (tiles/database.json, CLBlast's idea): per device family, the register tiles
// `psmnet-cl tune` chose on a machine of that family, so a user who never tunes gets tiles that fit the
// CPU at hand. The loader takes a layer class's tiles from the user's tile cache first, then from the
// first database entry that matches the device, then the op's built-in default (which was tuned on
// AVX-512 under PoCL; AMD's AVX-512 CPUs have an entry for a few classes).
//
// File: {"version": 1, "entries": [{"name": "pocl-avx2", "source": "how it was measured",
//         "match": {"platform": "<substring>", "device": "<substring>", "device_class": "cpu"|"gpu",
//                   "native_float_width": N}, "tiles": {"<layer key>": {tiles...}}}]}
// Every field given in "match" must hold (substrings case-insensitively); the tiles are the tile cache's.
// PSMNET_TILE_DATABASE=off ignores the database (the built-in defaults, for comparing the two);
// PSMNET_TILE_DATABASE=<name> takes that entry whatever the device (tests, and a user's own choice).
#pragma once
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "cl/runtime.hpp"

namespace psmnet::model {

struct TileDatabaseEntry {
  std::string name;    // e.g. "pocl-avx2"
  std::string source;  // where its tiles were measured
  std::map<std::string, nlohmann::json> tiles;  // by layer key
};

// tiles/database.json as embedded at build time.
const char* tile_database_text();

// The first entry of `text` (a database) that matches the device, or none; with `forced`, the entry of
// that name whatever the device. Throws Error(InvalidArgument) for a malformed database or an unknown
// forced name.
std::optional<TileDatabaseEntry> match_tile_database(const std::string& text, const ocl::DeviceInfo& device,
                                                     const std::string& forced = "");
// match_tile_database of the shipped database, none when PSMNET_TILE_DATABASE=off.
std::optional<TileDatabaseEntry> shipped_tile_entry(const ocl::DeviceInfo& device);

}  // namespace psmnet::model
