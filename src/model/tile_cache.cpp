#include "model/tile_cache.hpp"

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "io/array_io.hpp"
#include "io/files.hpp"
#include "psmnet/error.hpp"

namespace fs = std::filesystem;

namespace psmnet::model {

std::string device_key(const ocl::DeviceInfo& d) { return d.platform + " / " + d.name + " / " + d.version; }

std::string default_tile_cache_path() {
  if (const char* p = std::getenv("PSMNET_TILE_CACHE")) return p;
  const std::string home = io::user_cache_dir();
  return home.empty() ? "" : home + "/psmnet-cl/tiles.json";
}

nlohmann::json to_json(const ops::Conv2dTiles& t) { return tiles_to_json(ops::Conv2d::schema(), t); }
nlohmann::json to_json(const ops::Conv3dTiles& t) { return tiles_to_json(ops::Conv3d::schema(), t); }
nlohmann::json to_json(const ops::Deconv3dTiles& t) { return tiles_to_json(ops::Deconv3d::schema(), t); }
nlohmann::json to_json(const ops::RegressionTiles& t) { return tiles_to_json(ops::DisparityRegression::schema(), t); }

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
  if (!j.is_object()) bad(path, "is not a version 1 tile cache (not a JSON object)");
  if (!j.contains("version") || !j["version"].is_number_integer() || j["version"].get<long long>() != 1)
    bad(path, "is not a version 1 tile cache ('version' is " + (j.contains("version") ? j["version"].dump() : "missing") + ")");
  if (!j.contains("devices") || !j["devices"].is_object()) bad(path, "is not a version 1 tile cache (no 'devices' object)");
  return j;
}

}  // namespace

TileCache TileCache::load(const std::string& path, const ocl::DeviceInfo& device) {
  TileCache c;
  c.path_ = path;
  std::error_code ec;
  if (path.empty() || !fs::exists(path, ec)) return c;
  nlohmann::json j = read_json(path);
  std::string key = device_key(device);
  if (!j["devices"].contains(key)) {
    // A driver update changes CL_DEVICE_VERSION, not the chip: the same platform and name still fit.
    const std::string same_chip = device.platform + " / " + device.name + " / ";
    std::string found;
    for (auto it = j["devices"].begin(); it != j["devices"].end(); ++it)
      if (it.key().compare(0, same_chip.size(), same_chip) == 0) found = it.key();
    if (found.empty()) return c;
    c.note_ = "tile cache '" + path + "': no tiles for '" + key + "'; using those tuned under '" + found +
              "' (another driver version; run 'psmnet-cl tune' to retune)";
    key = found;
  }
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
