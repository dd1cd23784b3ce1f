// A tunable op's register tile, declared once: every field with its name (the tile cache's JSON key),
// its -D build option (nullptr for launch-only fields such as the work-group size), the values it may
// take and the values `tune` tries. That one declaration gives the ops their build options, tile checks
// and defaults for the fields left 0, the tile cache its JSON reading and writing, and `tune` its
// candidates (every combination of the tried values that the op's constraint keeps, like CLBlast's
// parameters and constraints).
#pragma once
#include <algorithm>
#include <climits>
#include <cstddef>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "cl/runtime.hpp"

namespace psmnet::ops {

template <typename Tiles>
struct TileField {
  const char* name;    // JSON key in the tile cache, e.g. "co"
  const char* define;  // build option, e.g. "TCO" for -DTCO=16; nullptr: not a build option
  int Tiles::*member;
  std::vector<int> allowed;  // every value the op accepts
  std::vector<int> tries = {};      // what `tune` tries; empty: the default's value only
  std::vector<int> gpu_tries = {};  // a GPU's tries where they differ; empty: `tries`
};

template <typename Tiles>
using TileSchema = std::vector<TileField<Tiles>>;

inline std::string list_values(const std::vector<int>& v) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + std::to_string(v[i]);
  return s;
}

inline bool allowed_value(const std::vector<int>& allowed, long long v) {
  for (int a : allowed)
    if (a == v) return true;
  return false;
}

// "" when every field holds an allowed value, else "'co' is 3 (allowed: 1, 2, 4, 8, 16)".
template <typename Tiles>
std::string tile_problem(const TileSchema<Tiles>& schema, const Tiles& t) {
  for (const auto& f : schema)
    if (!allowed_value(f.allowed, t.*f.member))
      return std::string("'") + f.name + "' is " + std::to_string(t.*f.member) + " (allowed: " + list_values(f.allowed) + ")";
  return "";
}

// The fields' build options: " -DTCO=16 -DNV=1 ...".
template <typename Tiles>
std::string tile_defines(const TileSchema<Tiles>& schema, const Tiles& t) {
  std::string s;
  for (const auto& f : schema)
    if (f.define) s += std::string(" -D") + f.define + "=" + std::to_string(t.*f.member);
  return s;
}

template <typename Tiles>
bool same_tiles(const TileSchema<Tiles>& schema, const Tiles& a, const Tiles& b) {
  for (const auto& f : schema)
    if (a.*f.member != b.*f.member) return false;
  return true;
}

// A true/false field (0 is one of its values, not "unset").
template <typename Tiles>
bool is_flag(const TileField<Tiles>& f) {
  return f.allowed == std::vector<int>{0, 1};
}

// "0 means the op picks": the fields of t left 0 take def's, where 0 is what the tile struct starts with
// (a field the struct starts at a value of its own, such as Conv3dTiles::w = 8, is always given; 0 there is
// refused by the tile check) and the field is not a flag.
template <typename Tiles>
Tiles with_defaults(const TileSchema<Tiles>& schema, Tiles t, const Tiles& def) {
  const Tiles unset{};
  for (const auto& f : schema)
    if (t.*f.member == 0 && unset.*f.member == 0 && !is_flag(f)) t.*f.member = def.*f.member;
  return t;
}

// `tune`'s register tiles: def first, then every combination of the fields' tries (the device class's;
// a field without tries keeps def's value) that `fits` keeps (the op's constraint and its tile check),
// each once, in the schema's field order.
template <typename Tiles, typename Fits>
std::vector<Tiles> schema_candidates(const TileSchema<Tiles>& schema, const Tiles& def, bool is_cpu, Fits fits) {
  std::vector<Tiles> out{def};
  std::vector<Tiles> partial{def};
  for (const auto& f : schema) {
    const std::vector<int>& tries = !is_cpu && !f.gpu_tries.empty() ? f.gpu_tries : f.tries;
    if (tries.empty()) continue;
    std::vector<Tiles> next;
    for (const Tiles& p : partial)
      for (int v : tries) {
        Tiles t = p;
        t.*f.member = v;
        next.push_back(t);
      }
    partial = std::move(next);
  }
  for (const Tiles& t : partial) {
    if (!fits(t)) continue;
    bool seen = false;
    for (const Tiles& o : out) seen = seen || same_tiles(schema, o, t);
    if (!seen) out.push_back(t);
  }
  return out;
}

// "co=16 vectors=1 w=8 wg_x=4 wg_y=4": a tile in one line (errors, logs).
template <typename Tiles>
std::string tile_string(const TileSchema<Tiles>& schema, const Tiles& t) {
  std::string s;
  for (const auto& f : schema) s += (s.empty() ? "" : " ") + std::string(f.name) + "=" + std::to_string(t.*f.member);
  return s;
}

// The smallest power of two >= n (n >= 1): channel tiles that cover a layer's channels.
inline int pow2_ceil(int n) {
  int p = 1;
  while (p < n) p *= 2;
  return p;
}

// Channel-vector tiles (conv3d, deconv3d: lane = output channel): the registers one vector of co lanes
// takes, and whether tune tries co. A CPU's register holds native_float_width lanes (PoCL: 8 on AVX2, 16
// on AVX-512; unknown, and GPUs, count as 16), so a co-16 vector is two AVX2 registers; besides the
// layer's natural co (the narrowest power of two covering cout, at most 16), a CPU tries one register's
// worth (AVX2: co 8) where that is narrower.
inline int register_lanes(const ocl::DeviceInfo& device) {
  return device.is_cpu && device.native_float_width > 0 ? int(device.native_float_width) : 16;
}
inline int vector_registers(const ocl::DeviceInfo& device, int co) { return std::max(1, co / register_lanes(device)); }
inline bool channel_tile_tried(const ocl::DeviceInfo& device, int co, int natural_co) {
  const int width = register_lanes(device);
  return co == natural_co || (device.is_cpu && co == width && width < natural_co);
}

// Work-group sizes along one axis that every tunable op accepts.
inline std::vector<int> work_group_sizes() { return {1, 2, 4, 8, 16, 32, 64}; }

// The work-group shapes `tune` tries on the best register tile of a class (a second pass: a group shape
// does not change the program, so it is timed once the register tile is chosen).
inline std::vector<std::pair<int, int>> work_group_candidates(const ocl::DeviceInfo& device) {
  if (device.is_cpu) return {{4, 4}, {8, 1}, {8, 2}, {16, 1}, {2, 8}};
  return {{8, 8}, {16, 4}, {16, 8}, {32, 2}, {32, 4}};
}

// "" or why a wg_x x wg_y work-group is more than the device runs (CL_DEVICE_MAX_WORK_GROUP_SIZE).
inline std::string work_group_problem(const ocl::DeviceInfo& device, int wg_x, int wg_y) {
  if (std::size_t(wg_x) * std::size_t(wg_y) <= device.max_work_group_size) return "";
  return "work-group " + std::to_string(wg_x) + "x" + std::to_string(wg_y) + " is above the device's " +
         std::to_string(device.max_work_group_size) + " work-items";
}

// The JSON of a tile (the tile cache, the shipped database, tune's candidates).
// Fields left 0 where 0 is not allowed (the tile structs' "the op picks") are not written.
template <typename Tiles>
nlohmann::json tiles_to_json(const TileSchema<Tiles>& schema, const Tiles& t) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& f : schema) {
    if (t.*f.member == 0 && !allowed_value(f.allowed, 0)) continue;  // 0: unset, the op's default
    if (is_flag(f))
      j[f.name] = t.*f.member != 0;  // a flag: true/false, as the file has always held it
    else
      j[f.name] = t.*f.member;
  }
  return j;
}

// Reads the fields present in j over t; "" or why j is refused (not an object, an unknown field, a value
// that is not an integer or not one the schema allows). "ms" and "default_ms" (tune's timings) are skipped;
// true/false are read as 1/0.
template <typename Tiles>
std::string tiles_from_json(const TileSchema<Tiles>& schema, const nlohmann::json& j, Tiles& t) {
  if (!j.is_object()) return "is not an object";
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (it.key() == "ms" || it.key() == "default_ms") continue;
    const TileField<Tiles>* field = nullptr;
    for (const auto& f : schema)
      if (it.key() == f.name) field = &f;
    if (!field) return "unknown tile field '" + it.key() + "'";
    const nlohmann::json& v = it.value();
    long long x = 0;
    if (v.is_boolean())
      x = v.get<bool>() ? 1 : 0;
    else if (v.is_number_unsigned())
      x = v.get<unsigned long long>() > (unsigned long long)INT_MAX ? -1 : (long long)v.get<unsigned long long>();
    else if (v.is_number_integer())
      x = v.get<long long>();
    else
      return "'" + it.key() + "' is not an integer";
    if (!allowed_value(field->allowed, x))
      return "'" + it.key() + "' is " + v.dump() + " (allowed: " + list_values(field->allowed) + ")";
    t.*field->member = int(x);
  }
  return "";
}

}  // namespace psmnet::ops
