#include "model/tile_cache.hpp"

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "io/array_io.hpp"
#include "psmnet/error.hpp"

namespace fs = std::filesystem;

namespace psmnet::model {

std::string device_key(const ocl::DeviceInfo& d) { return d.platform + " / " + d.name + " / " + d.version; }

std::string default_tile_cache_path() {
  if (const char* p = std::getenv("PSMNET_TILE_CACHE")) return p;
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) return std::string(x) + "/psmnet-cl/tiles.json";
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache/psmnet-cl/tiles.json";
  return "";
}

std::string layer_tile_key(const graph::LayerSpec& s) {
  const std::string io = std::to_string(s.cin) + "->" + std::to_string(s.cout);
  switch (s.type) {
    case graph::OpType::Conv2d:
      return "conv2d " + io + " k" + std::to_string(s.kernel) + " s" + std::to_string(s.stride) + " d" +
             std::to_string(s.dilation);
    case graph::OpType::Conv3d: return "conv3d " + io + " s" + std::to_string(s.stride);
    case graph::OpType::CostVolumeConv3d: return "costvolume " + io;
    case graph::OpType::Deconv3d: return "deconv3d " + io;
    default: return "";
  }
}

nlohmann::json to_json(const ops::Conv2dTiles& t) { return {{"co", t.co}, {"px", t.px}}; }
nlohmann::json to_json(const ops::Conv3dTiles& t) {
  if (t.along_w) return {{"along_w", true}, {"co", t.co}, {"rows", t.rows}, {"planes", t.planes}};
  return {{"along_w", false}, {"co", t.co}, {"vectors", t.vectors}, {"w", t.w}};
}
nlohmann::json to_json(const ops::Deconv3dTiles& t) { return {{"co", t.co}, {"vectors", t.vectors}, {"x", t.x}}; }

std::string describe_tiles(const nlohmann::json& t) {
  std::ostringstream o;
  bool first = true;
  for (auto it = t.begin(); it != t.end(); ++it) {
    if (it.key() == "ms" || it.key() == "default_ms") continue;
    o << (first ? "" : " ") << it.key() << "=" << it.value().dump();
    first = false;
  }
  return o.str();
}

namespace {

[[noreturn]] void bad(const std::string& path, const std::string& why) {
  throw Error(ErrorCode::InvalidArgument, "tile cache '" + path + "': " + why +
                                              " (delete it or run 'psmnet-cl tune' again)");
}

nlohmann::json read_json(const std::string& path) {
  io::check_input_file(path, "tile cache", io::kMaxTextInputBytes);  // not a FIFO, nor /dev/zero
  std::ifstream in(path, std::ios::binary);
  if (!in) bad(path, "cannot be read");
  std::stringstream s;
  s << in.rdbuf();
  nlohmann::json j = nlohmann::json::parse(s.str(), nullptr, false);
  if (j.is_discarded()) bad(path, "is not JSON");
  if (!j.is_object() || j.value("version", 0) != 1 || !j.contains("devices") || !j["devices"].is_object())
    bad(path, "is not a version 1 tile cache");
  return j;
}

int get_int(const nlohmann::json& t, const char* key, int fallback, const std::string& path, const std::string& layer) {
  if (!t.contains(key)) return fallback;
  if (!t[key].is_number_integer()) bad(path, "layer '" + layer + "': '" + key + "' is not an integer");
  return t[key].get<int>();
}

}  // namespace

TileCache TileCache::load(const std::string& path, const ocl::DeviceInfo& device) {
  TileCache c;
  c.path_ = path;
  std::error_code ec;
  if (path.empty() || !fs::exists(path, ec)) return c;
  nlohmann::json j = read_json(path);
  const std::string key = device_key(device);
  if (!j["devices"].contains(key)) return c;
  const auto& d = j["devices"][key];
  if (!d.is_object()) bad(path, "the entry of device '" + key + "' is not an object");
  for (auto it = d.begin(); it != d.end(); ++it) {
    if (!it.value().is_object()) bad(path, "layer '" + it.key() + "' is not an object");
    c.entries_[it.key()] = it.value();
  }
  return c;
}

const nlohmann::json* TileCache::find(const std::string& key) const {
  auto it = entries_.find(key);
  return it == entries_.end() ? nullptr : &it->second;
}

ops::Conv2dTiles TileCache::conv2d(const std::string& key, const ops::Conv2dTiles& fallback) const {
  const nlohmann::json* t = find(key);
  if (!t) return fallback;
  return {get_int(*t, "co", fallback.co, path_, key), get_int(*t, "px", fallback.px, path_, key)};
}

ops::Conv3dTiles TileCache::conv3d(const std::string& key, const ops::Conv3dTiles& fallback) const {
  const nlohmann::json* t = find(key);
  if (!t) return fallback;
  ops::Conv3dTiles r = fallback;
  if (t->contains("along_w")) {
    if (!(*t)["along_w"].is_boolean()) bad(path_, "layer '" + key + "': 'along_w' is not true/false");
    r.along_w = (*t)["along_w"].get<bool>();
  }
  r.co = get_int(*t, "co", r.co, path_, key);
  r.vectors = get_int(*t, "vectors", r.vectors, path_, key);
  r.w = get_int(*t, "w", r.w, path_, key);
  r.rows = get_int(*t, "rows", r.rows, path_, key);
  r.planes = get_int(*t, "planes", r.planes, path_, key);
  return r;
}

ops::Deconv3dTiles TileCache::deconv3d(const std::string& key, const ops::Deconv3dTiles& fallback) const {
  const nlohmann::json* t = find(key);
  if (!t) return fallback;
  return {get_int(*t, "co", fallback.co, path_, key), get_int(*t, "vectors", fallback.vectors, path_, key),
          get_int(*t, "x", fallback.x, path_, key)};
}

void TileCache::store(const std::string& path, const ocl::DeviceInfo& device,
                      const std::map<std::string, nlohmann::json>& entries) {
  if (path.empty()) throw Error(ErrorCode::InvalidArgument, "no tile cache path (set --cache or HOME)");
  std::error_code ec;
  nlohmann::json j{{"version", 1}, {"devices", nlohmann::json::object()}};
  if (fs::exists(path, ec)) j = read_json(path);
  nlohmann::json d = nlohmann::json::object();
  for (const auto& [k, v] : entries) d[k] = v;
  j["devices"][device_key(device)] = d;
  const fs::path parent = fs::path(path).parent_path();
  if (!parent.empty()) fs::create_directories(parent, ec);
  if (!parent.empty() && !fs::is_directory(parent, ec))
    throw Error(ErrorCode::Io, "tile cache '" + path + "': cannot create folder '" + parent.string() + "'");
  io::write_file_atomic(path, j.dump(2) + "\n");
}

}  // namespace psmnet::model
