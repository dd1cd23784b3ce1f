#include "model/tile_database.hpp"

#include <algorithm>
#include <cctype>
#include <cstdlib>

#include "psmnet/error.hpp"

namespace psmnet::model {

namespace {

[[noreturn]] void bad(const std::string& why) {
  throw Error(ErrorCode::InvalidArgument, "tile database: " + why);
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

bool contains(const std::string& text, const nlohmann::json& part) {
  if (!part.is_string()) bad("a match substring is not a string: " + part.dump());
  return lower(text).find(lower(part.get<std::string>())) != std::string::npos;
}

bool matches(const nlohmann::json& m, const ocl::DeviceInfo& d) {
  if (!m.is_object()) bad("'match' is not an object");
  for (auto it = m.begin(); it != m.end(); ++it) {
    const std::string& k = it.key();
    const nlohmann::json& v = it.value();
    if (k == "platform") {
      if (!contains(d.platform, v)) return false;
    } else if (k == "device") {
      if (!contains(d.name, v)) return false;
    } else if (k == "device_class") {
      if (v != "cpu" && v != "gpu") bad("device_class must be \"cpu\" or \"gpu\", got " + v.dump());
      if ((v == "cpu") != d.is_cpu) return false;
    } else if (k == "native_float_width") {
      if (!v.is_number_unsigned()) bad("native_float_width must be a whole number, got " + v.dump());
      if (v.get<unsigned>() != d.native_float_width) return false;
    } else {
      bad("unknown match field '" + k + "'");
    }
  }
  return true;
}

}  // namespace

std::optional<TileDatabaseEntry> match_tile_database(const std::string& text, const ocl::DeviceInfo& device,
                                                     const std::string& forced) {
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) bad("not a JSON object");
  if (j.value("version", 0) != 1) bad("not version 1");
  if (!j.contains("entries") || !j["entries"].is_array()) bad("no 'entries' array");
  for (const auto& e : j["entries"]) {
    if (!e.is_object() || !e.contains("name") || !e["name"].is_string() || !e.contains("tiles") ||
        !e["tiles"].is_object() || !e.contains("match"))
      bad("an entry needs a string 'name', an object 'match' and an object 'tiles': " + e.dump().substr(0, 80));
    const bool match = matches(e["match"], device);  // checked in every case, so a bad match always shows
    if (forced.empty() ? !match : e["name"] != forced) continue;
    TileDatabaseEntry r;
    r.name = e["name"].get<std::string>();
    r.source = e.value("source", "");
    for (auto it = e["tiles"].begin(); it != e["tiles"].end(); ++it) {
      if (!it.value().is_object()) bad("entry '" + r.name + "', layer '" + it.key() + "' is not an object");
      r.tiles[it.key()] = it.value();
    }
    return r;
  }
  if (!forced.empty()) bad("no entry named '" + forced + "' (PSMNET_TILE_DATABASE)");
  return std::nullopt;
}

std::optional<TileDatabaseEntry> shipped_tile_entry(const ocl::DeviceInfo& device) {
  const char* env = std::getenv("PSMNET_TILE_DATABASE");
  const std::string choice = env ? env : "";
  if (choice == "off") return std::nullopt;
  return match_tile_database(tile_database_text(), device, choice);
}

}  // namespace psmnet::model
