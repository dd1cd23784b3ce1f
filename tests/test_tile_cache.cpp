// The tile cache (`psmnet-cl tune` writes it, Model reads it): round trips, refusal of broken files,
// tuned tiles giving the reference disparity, and a real (narrowed) tuning run.
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cli_util.hpp"
#include "io/array_io.hpp"
#include "model/forms.hpp"
#include "model/tile_cache.hpp"
#include "model/tile_database.hpp"
#include "model/tune.hpp"
#include "psmnet/psmnet.hpp"
#include "test_util.hpp"

using namespace psmnet;
using test::TempDir;

namespace {
const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";

void write_text(const std::string& path, const std::string& text) { std::ofstream(path) << text; }

// The tiles of `best` (without tune's "ms" and "default_ms") are `tiles`.
bool describe_json_equal(nlohmann::json best, const nlohmann::json& tiles) {
  best.erase("ms");
  best.erase("default_ms");
  return best == tiles;
}

ocl::DeviceInfo fake_device(const std::string& name) {
  ocl::DeviceInfo d;
  d.platform = "P", d.name = name, d.version = "1";
  return d;
}

// A cache holding only `tile` for layer class `key` makes loading the Model fail with one line naming the
// cache, the class, `phrase` (why) and the way out (tune).
void check_refused_at_load(ocl::Runtime& rt, const std::string& path, const std::string& key, const nlohmann::json& tile,
                           const std::string& phrase) {
  INFO(key << ": " << tile.dump());
  model::TileCache::store(path, rt.info(), {{key, tile}});
  ModelOptions mo;
  mo.tile_cache = path;
  try {
    Model m(kSh, mo);  // refused at load, before any plan makes the layer
    FAIL("accepted");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::InvalidArgument);
    CHECK_THAT(e.what(), Catch::Contains(path) && Catch::Contains("layer '" + key + "'") && Catch::Contains(phrase) &&
                             Catch::Contains("tune"));
  }
}
}  // namespace

TEST_CASE("tile cache: round trip per device, other devices kept", "[tiles][tile_cache_file]") {
  TempDir t;
  const std::string path = t / "sub/tiles.json";
  const auto a = fake_device("a"), b = fake_device("b");
  CHECK(model::TileCache::load(path, a).empty());  // no file yet
  model::TileCache::store(path, a, {{"conv3d 32->32 s1", model::to_json(ops::Conv3dTiles{false, 8, 2, 6})}});
  model::TileCache::store(path, b, {{"deconv3d 64->32", model::to_json(ops::Deconv3dTiles{16, 2, 4})},
                                    {"regression", model::to_json(ops::RegressionTiles{4, 16, 2})}});
  const auto ca = model::TileCache::load(path, a), cb = model::TileCache::load(path, b);
  REQUIRE(ca.size() == 1);
  REQUIRE(cb.size() == 2);
  ops::Conv3dTiles t3;
  REQUIRE(ca.find("conv3d 32->32 s1"));
  CHECK(model::tiles_from_json(ops::Conv3d::schema(), *ca.find("conv3d 32->32 s1"), t3).empty());
  CHECK((!t3.along_w && t3.co == 8 && t3.vectors == 2 && t3.w == 6));
  ops::Deconv3dTiles td;
  REQUIRE(cb.find("deconv3d 64->32"));
  CHECK(model::tiles_from_json(ops::Deconv3d::schema(), *cb.find("deconv3d 64->32"), td).empty());
  CHECK((td.co == 16 && td.vectors == 2 && td.x == 4));
  ops::RegressionTiles tr;
  REQUIRE(cb.find("regression"));
  CHECK(*cb.find("regression") == nlohmann::json({{"vec", 4}, {"wg_x", 16}, {"wg_y", 2}}));
  CHECK(model::tiles_from_json(ops::DisparityRegression::schema(), *cb.find("regression"), tr).empty());
  CHECK((tr.vec == 4 && tr.wg_x == 16 && tr.wg_y == 2));
  CHECK(ca.find("deconv3d 64->32") == nullptr);  // b's entry is not a's
  CHECK(ca.find("conv2d 64->64 k3 s1 d1") == nullptr);
  CHECK(ca.note().empty());
}

TEST_CASE("tile cache: the same device under another driver version falls back and says so", "[tiles][tile_cache_file]") {
  TempDir t;
  const std::string path = t / "tiles.json";
  ocl::DeviceInfo old_driver = fake_device("a"), new_driver = fake_device("a"), other = fake_device("b");
  new_driver.version = "2";
  model::TileCache::store(path, old_driver, {{"deconv3d 64->32", model::to_json(ops::Deconv3dTiles{8, 2, 4})}});
  const auto c = model::TileCache::load(path, new_driver);
  REQUIRE(c.find("deconv3d 64->32"));
  CHECK((*c.find("deconv3d 64->32"))["co"] == 8);
  CHECK_THAT(c.note(), Catch::Contains("P / a / 1") && Catch::Contains("P / a / 2") && Catch::Contains("tune"));
  CHECK(model::TileCache::load(path, other).empty());  // another chip: no fallback
}

TEST_CASE("tile cache: tile values outside the op's schema are refused", "[tiles][tile_cache_file]") {
  // Negative, zero, past INT_MAX (which would wrap to a small int), not in the allowed set, unknown fields.
  const std::pair<const char*, const char*> bad[] = {
      {R"({"co": -16})", "'co' is -16"},
      {R"({"co": 0})", "'co' is 0"},
      {R"({"x": 2147483648})", "'x' is 2147483648"},
      {R"({"x": 4294967304})", "'x' is 4294967304"},
      {R"({"co": 3})", "'co' is 3"},
      {R"({"wg_x": 0})", "'wg_x' is 0"},
      {R"({"wg_y": 3})", "'wg_y' is 3"},
      {R"({"co": 16.5})", "not an integer"},
      {R"({"tile": 4})", "unknown tile field 'tile'"},
      {R"(5)", "is not an object"},
  };
  for (const auto& [text, phrase] : bad) {
    INFO(text);
    ops::Deconv3dTiles td;
    CHECK_THAT(model::tiles_from_json(ops::Deconv3d::schema(), nlohmann::json::parse(text), td), Catch::Contains(phrase));
  }
  ops::Deconv3dTiles td;
  CHECK(model::tiles_from_json(ops::Deconv3d::schema(), nlohmann::json::parse(R"({"co": 4, "wg_x": 16, "ms": 1.5})"), td).empty());
  CHECK((td.co == 4 && td.wg_x == 16 && td.x == 8));
  // The format before the work-group fields (along_w as true/false) still reads.
  ops::Conv3dTiles t3;
  CHECK(model::tiles_from_json(ops::Conv3d::schema(),
                               nlohmann::json::parse(R"({"along_w": true, "co": 1, "rows": 2, "planes": 8})"), t3)
            .empty());
  CHECK((t3.along_w == 1 && t3.co == 1 && t3.rows == 2 && t3.planes == 8 && t3.wg_x == 0));
}

TEST_CASE("tile cache: a file that is not one is refused naming it", "[tiles][tile_cache_file]") {
  TempDir t;
  const auto d = fake_device("a");
  const std::pair<const char*, const char*> bad[] = {
      {"not json {", "is not JSON"},
      {"[1, 2]", "version 1"},
      {R"({"version": 2, "devices": {}})", "version 1"},
      {R"({"version": "1"})", "'version' is \"1\""},
      {R"({"version": 1})", "no 'devices'"},
      {R"({"version": 1, "devices": {"P / a / 1": {"conv3d 32->32 s1": 5}}})", "is not an object"},
  };
  for (const auto& [text, phrase] : bad) {
    INFO(text);
    write_text(t / "tiles.json", text);
    try {
      auto c = model::TileCache::load(t / "tiles.json", d);
      FAIL("accepted");
    } catch (const Error& e) {
      CHECK(e.code() == ErrorCode::InvalidArgument);
      CHECK_THAT(e.what(), Catch::Contains(t / "tiles.json") && Catch::Contains(phrase));
    }
  }
}

TEST_CASE("tile cache: a Model with non-default tiles gives the reference disparity", "[tiles][golden]") {
  TempDir t;
  const std::string path = t / "tiles.json";
  ocl::Runtime rt("");
  model::TileCache::store(path, rt.info(),
                          // Register tiles and work-group shapes other than the defaults (2D 64->64 and the
                          // 3D stride-1 32->32 and 64->64 are Winograd, the cost-volume conv is split).
                          {{"conv2d 32->32 k3 s1 d1", model::to_json(ops::Conv2dTiles{16, 5, 4, 2})},
                           {"conv3d 32->64 s2", model::to_json(ops::Conv3dTiles{false, 8, 1, 3, 4, 1, 8, 2})},
                           {"conv3d 32->1 s1", model::to_json(ops::Conv3dTiles{true, 1, 1, 8, 2, 3, 2, 8})},
                           {"deconv3d 64->32", model::to_json(ops::Deconv3dTiles{16, 2, 4, 1, 16})},
                           {"regression", model::to_json(ops::RegressionTiles{4, 4, 2})},
                           // The 3D Winograd classes: 32->32 direct (with its direct class's tiles), 64->64
                           // Winograd with another GEMM tile (the built-in rule makes both Winograd here).
                           {"conv3d 32->32 s1 winograd", nlohmann::json{{"winograd", false}}},
                           {"conv3d 32->32 s1", model::to_json(ops::Conv3dTiles{false, 8, 2, 6, 4, 1, 4, 4})},
                           {"conv3d 64->64 s1 winograd", nlohmann::json{{"winograd", true}, {"co", 16}, {"nt", 2}}}});
  cv::Mat left = cv::imread(kData + "/crop_left.png"), right = cv::imread(kData + "/crop_right.png");
  InferOptions io;
  io.max_disparity = 64;
  ModelOptions mo;
  mo.tile_cache = path;
  mo.profiling = true;
  Model model(kSh, mo);
  CHECK(model.tile_cache_path() == path);
  // A GPU class makes no 3D Winograd form (OpKind::runs_on): its two classes are not read there.
  CHECK(model.tuned_layer_classes() == (rt.info().is_cpu ? 8 : 6));
  cv::Mat disp = model.infer(left, right, io);
  std::map<std::string, std::string> op;
  for (const LayerProfile& l : model.last_profile()) op[l.label] = l.op;
  CHECK(op["dres1.0"] == "conv3d");
  CHECK(op["classif3.0"] == "conv3d");
  // A GPU-class device never runs the 3D Winograd (OpKind::runs_on): the cache's choice is moot there.
  const char* winograd = rt.info().is_cpu ? "conv3d_winograd" : "conv3d";
  CHECK(op["dres2.conv2"] == winograd);
  CHECK(op["dres4.conv4.0"] == winograd);
  io::FloatArray want = io::read_npy(kData + "/sh_small_disp.npy");
  std::vector<float> got(disp.begin<float>(), disp.end<float>());
  test::Diff d = test::compare(got, want.data);
  CHECK(d.mean_abs <= 1e-3);
  CHECK(d.max_abs <= 2e-2);

  ModelOptions none;
  none.tile_cache = "none";
  Model plain(kSh, none);
  CHECK(plain.tuned_layer_classes() == 0);
  CHECK(plain.tile_cache_path().empty());
}

TEST_CASE("tile cache: a tile the op refuses names the cache and the layer", "[tiles]") {
  TempDir t;
  ocl::Runtime rt("");
  check_refused_at_load(rt, t / "tiles.json", "deconv3d 64->32", nlohmann::json{{"co", 3}, {"vectors", 1}, {"x", 8}},
                        "'co' is 3");
}

TEST_CASE("tile cache: a regression tile the op refuses names the cache and the field", "[tiles]") {
  TempDir t;
  const std::string path = t / "tiles.json";
  ocl::Runtime rt("");
  const std::pair<nlohmann::json, const char*> bad[] = {
      {{{"vec", 3}}, "'vec' is 3"},
      {{{"vec", 16}, {"wg_x", 12}}, "'wg_x' is 12"},
      {{{"wg_y", 0}}, "'wg_y' is 0"},
      {{{"pixels", 8}}, "unknown tile field 'pixels'"},
      {{{"vec", 16}, {"wg_x", 64}, {"wg_y", 2}}, "covers 2048 pixels"},  // beyond what PoCL's stacks hold
  };
  for (const auto& [tile, phrase] : bad) check_refused_at_load(rt, path, "regression", tile, phrase);
}

TEST_CASE("tile cache: a 3D Winograd entry the op refuses names the cache, the class and the field", "[tiles]") {
  TempDir t;
  const std::string path = t / "tiles.json";
  ocl::Runtime rt("");
  const std::pair<nlohmann::json, const char*> bad[] = {
      {{{"winograd", 1}}, "'winograd' is 1 (allowed: true, false)"},
      {{{"winograd", "direct"}}, "'winograd' is \"direct\""},
      {{{"winograd", true}, {"co", 3}}, "'co' is 3"},
      {{{"winograd", true}, {"nt", 5}}, "'nt' is 5"},
      {{{"winograd", false}, {"depth", 2}}, "unknown tile field 'depth'"},
      {{{"co", 12}}, "'co' is 12, which does not divide cout 32"},  // it would need more workspace than planned
  };
  for (const auto& [tile, phrase] : bad) check_refused_at_load(rt, path, "conv3d 32->32 s1 winograd", tile, phrase);
}

TEST_CASE("tiles: a 3D Winograd layer is a tile class of both algorithms, Winograd first", "[tile_cache][conv3d_winograd]") {
  // As the network lists it: a conv3d layer with the per-size form Conv3dWinograd, each form a class.
  const auto layers = model::architecture_layers(Architecture::StackHourglass);
  const graph::LayerSpec& s = layers.at("dres1.0");
  REQUIRE(s.type == graph::OpType::Conv3d);
  REQUIRE(s.forms == std::vector<graph::OpType>{graph::OpType::Conv3d, graph::OpType::Conv3dWinograd});
  CHECK(model::layer_tile_keys(s) == std::vector<std::string>{"conv3d 32->32 s1", "conv3d 32->32 s1 winograd"});
  const auto candidates = model::form_candidates(test::runtime().info(), s, graph::OpType::Conv3dWinograd);
  REQUIRE(candidates.size() > 2);
  // in_lanes 0: the input transform's width is the device's (8 lanes where registers hold 8 floats).
  CHECK(candidates.front() ==
        nlohmann::json({{"co", 8}, {"nt", 2}, {"wg_x", 8}, {"wg_y", 4}, {"in_lanes", 0}, {"winograd", true}}));
  CHECK(candidates.back() == nlohmann::json({{"winograd", false}}));  // the direct conv, with its class's tiles
  for (std::size_t i = 0; i + 1 < candidates.size(); ++i) {
    CHECK(candidates[i]["winograd"] == true);
    CHECK(32 % candidates[i]["co"].get<int>() == 0);
  }
}

TEST_CASE("tune: a 3D Winograd class times both algorithms and keeps the faster", "[tiles][conv3d_winograd]") {
  ocl::Runtime rt("", /*profiling=*/true);
  model::GraphOptions go;
  go.height = 256, go.width = 256, go.max_disparity = 64;
  const auto r = model::tune_tiles(rt, psmnet::Architecture::StackHourglass, go, {}, {"conv3d 64->64 s1"});
  // The direct form's class first (the Winograd class's direct candidate runs with its best tiles).
  REQUIRE(r.size() == 2);
  CHECK(r[0].key == "conv3d 64->64 s1");
  CHECK(r[1].key == "conv3d 64->64 s1 winograd");
  CHECK(r[0].example == "dres2.conv2");  // the larger of conv2 (1/8) and conv4 (1/16)
  CHECK(r[1].example == "dres2.conv2");
  CHECK(r[0].default_tiles.count("winograd") == 0);
  // At this size the built-in rule picks Winograd: that default first; the direct conv once; work-group shapes.
  CHECK(r[1].default_tiles ==
        nlohmann::json({{"co", 8}, {"nt", 2}, {"wg_x", 8}, {"wg_y", 4}, {"in_lanes", 0}, {"winograd", true}}));
  int direct = 0;
  std::set<std::pair<int, int>> shapes;
  auto fastest = r[1].timed.at(0);
  for (const auto& [tiles, ms] : r[1].timed) {
    if (ms < fastest.second) fastest = {tiles, ms};
    if (!tiles["winograd"].get<bool>()) {
      ++direct;
      CHECK(tiles == nlohmann::json({{"winograd", false}}));
    } else {
      shapes.insert({tiles["wg_x"].get<int>(), tiles["wg_y"].get<int>()});
    }
  }
  CHECK(direct == 1);
  CHECK(shapes.size() >= 4);
  CHECK(r[1].best_ms == fastest.second);
  // The algorithm is stored only where it overrules the built-in rule (Winograd at this size).
  nlohmann::json kept = fastest.first;
  if (kept["winograd"].get<bool>()) kept.erase("winograd");
  CHECK(describe_json_equal(r[1].best, kept));
}

TEST_CASE("tune: the regression is a tile class, its default the fixed launch it had", "[tiles]") {
  ocl::Runtime rt("", /*profiling=*/true);
  model::GraphOptions go;
  go.height = 256, go.width = 256, go.max_disparity = 64;
  const auto r = model::tune_tiles(rt, psmnet::Architecture::StackHourglass, go, {}, {"regression"});
  REQUIRE(r.size() == 1);
  CHECK(r[0].key == "regression");
  CHECK(r[0].example == "regression");
  CHECK(r[0].default_tiles == nlohmann::json({{"vec", 16}, {"wg_x", 8}, {"wg_y", 1}}));  // PoCL CPU
  std::set<int> vecs;
  std::set<std::pair<int, int>> shapes;
  auto fastest = r[0].timed.at(0);
  for (const auto& [tiles, ms] : r[0].timed) {
    if (ms < fastest.second) fastest = {tiles, ms};
    vecs.insert(tiles["vec"].get<int>());
    shapes.insert({tiles["wg_x"].get<int>(), tiles["wg_y"].get<int>()});
  }
  CHECK(vecs == std::set<int>{1, 4, 8, 16});
  CHECK(shapes.size() >= 6);
  CHECK(r[0].best_ms == fastest.second);
  CHECK(describe_json_equal(r[0].best, fastest.first));
}

TEST_CASE("tune: times the candidates and keeps the fastest", "[tiles]") {
  ocl::Runtime rt("", /*profiling=*/true);
  model::GraphOptions go;
  go.height = 256, go.width = 256, go.max_disparity = 64;
  const auto r = model::tune_tiles(rt, psmnet::Architecture::StackHourglass, go, {}, {"deconv3d 64->32"});
  REQUIRE(r.size() == 1);
  CHECK(r[0].key == "deconv3d 64->32");
  CHECK(r[0].example.find("conv6") != std::string::npos);  // the larger of the class's layers
  CHECK(r[0].candidates >= 3);
  REQUIRE(r[0].timed.size() == std::size_t(r[0].candidates));
  // The default is tried first; the kept tile is the fastest of all tried; the work-group shapes were tried.
  CHECK(r[0].timed[0].first == r[0].default_tiles);
  // PoCL CPU: 4 x 4 groups; 16 channels x 8 positions, or 8 x 4 where a register holds 8 floats (AVX2)
  const bool avx2 = rt.info().native_float_width == 8;
  CHECK(r[0].default_tiles == model::to_json(avx2 ? ops::Deconv3dTiles{8, 1, 4, 4, 4} : ops::Deconv3dTiles{16, 1, 8, 4, 4}));
  auto fastest = r[0].timed[0];
  std::set<std::pair<int, int>> shapes;
  for (const auto& [tiles, ms] : r[0].timed) {
    if (ms < fastest.second) fastest = {tiles, ms};
    shapes.insert({tiles["wg_x"].get<int>(), tiles["wg_y"].get<int>()});
  }
  CHECK(r[0].best_ms == fastest.second);
  CHECK(describe_json_equal(r[0].best, fastest.first));
  CHECK(shapes.size() >= 4);
  CHECK(r[0].best["ms"].get<double>() == r[0].best_ms);
  CHECK_THROWS_AS(model::tune_tiles(rt, psmnet::Architecture::StackHourglass, go, {}, {"no such class"}), Error);
}

TEST_CASE("cli: tune writes the cache that infer then reads", "[cli][tiles]") {
  TempDir t;
  const std::string cache = t / "tiles.json";
  test::CliResult r = test::run_cli("tune --height 256 --width 256 --max-disparity 64 --only 'conv3d 32->1' --cache '" + cache + "'");
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("conv3d 32->1 s1") != std::string::npos);
  auto j = nlohmann::json::parse(test::slurp(cache));
  REQUIRE(j["devices"].size() == 1);
  const auto& entries = j["devices"].begin().value();
  REQUIRE(entries.contains("conv3d 32->1 s1"));
  CHECK(entries["conv3d 32->1 s1"]["along_w"] == true);

  // infer with that cache equals the reference.
  test::CliResult inf = test::run_cli("infer --weights '" + kSh + "' --left '" + kData + "/crop_left.png' --right '" + kData +
                                      "/crop_right.png' --max-disparity 64 --out '" + (t / "d.npy") + "'",
                                      "PSMNET_TILE_CACHE='" + cache + "'");
  INFO(inf.err);
  REQUIRE(inf.code == 0);
  test::Diff d = test::compare(io::read_npy(t / "d.npy").data, io::read_npy(kData + "/sh_small_disp.npy").data);
  CHECK(d.mean_abs <= 1e-3);
  CHECK(d.max_abs <= 2e-2);

  // Bad sizes and classes are refused before any timing, and the cache is left as it was.
  const std::string before = test::slurp(cache);
  test::expect_cli_error("tune --height 100 --width 256 --cache '" + cache + "'", 3, "256x256");
  test::expect_cli_error("tune --max-disparity 30 --cache '" + cache + "'", 3, "multiple");
  test::expect_cli_error("tune --only nothing --cache '" + cache + "'", 3, "no layer class contains 'nothing'");
  test::expect_cli_error("tune --device nosuchdevice --cache '" + cache + "'", 5, "nosuchdevice");
  CHECK(test::slurp(cache) == before);

  write_text(cache, "garbage");
  test::expect_cli_error("tune --only 'conv3d 32->1' --cache '" + cache + "'", 3, "is not JSON");
  CHECK(test::slurp(cache) == "garbage");
  test::expect_cli_error("infer --weights '" + kSh + "' --left '" + kData + "/crop_left.png' --right '" + kData +
                             "/crop_right.png' --max-disparity 64 --out '" + (t / "e.npy") + "'",
                         3, "is not JSON", t / "e.npy", "PSMNET_TILE_CACHE='" + cache + "'");
}

namespace {
// A copy of the kernel sources in t / "kernels" (PSMNET_KERNEL_DIR), without `drop`, with `replace`'s text.
std::string kernel_dir(const TempDir& t, const std::string& drop, const std::string& replace = "") {
  namespace fs = std::filesystem;
  const std::string dir = t / "kernels";
  fs::create_directories(dir);
  for (const auto& e : fs::directory_iterator(kData + "/../../kernels")) {
    const std::string name = e.path().filename().string();
    if (name == drop) {
      if (!replace.empty()) write_text(dir + "/" + name, replace);
      continue;
    }
    fs::copy_file(e.path(), dir + "/" + name);
  }
  return dir;
}

std::string infer_cmd(const std::string& out) {
  return "infer --weights '" + kSh + "' --left '" + kData + "/crop_left.png' --right '" + kData +
         "/crop_right.png' --out '" + out + "' --max-disparity 64";
}
}  // namespace

TEST_CASE("cli: a conv2d kernel that does not build is an OpenCL error naming the kernel, not the tile cache",
          "[cli][tiles]") {
  TempDir t;
  const std::string out = t / "d.npy";
  const std::string missing = kernel_dir(t, "conv2d.cl");
  test::CliResult r = test::expect_cli_error(infer_cmd(out), 5, "conv2d.cl", out, "PSMNET_KERNEL_DIR='" + missing + "'");
  CHECK(r.err.find("tile cache") == std::string::npos);

  TempDir u;
  const std::string broken = kernel_dir(u, "conv2d.cl", "__kernel void conv2d(__global float* x) { this is not C }\n");
  // A build failure carries the build log (several lines), so it is checked by content here.
  r = test::run_cli(infer_cmd(out), "PSMNET_KERNEL_DIR='" + broken + "'");
  INFO(r.err);
  CHECK(r.code == 5);
  CHECK(r.err.find("clBuildProgram(conv2d.cl") != std::string::npos);
  CHECK(r.err.find("-DCO_TILE=") != std::string::npos);  // the options it was built with
  test::check_no_output(out);
  CHECK(r.err.find("tile cache") == std::string::npos);
}

TEST_CASE("cli: a tile cache with a wrong version type is one line naming the file", "[cli][tiles]") {
  TempDir t;
  const std::string out = t / "d.npy", cache = t / "tiles.json";
  write_text(cache, R"({"version":"1"})");
  test::CliResult r = test::expect_cli_error(infer_cmd(out), 3, cache, out, "PSMNET_TILE_CACHE='" + cache + "'");
  CHECK_THAT(r.err, Catch::Contains("'version' is \"1\"") && Catch::Contains("tune"));
  CHECK(r.err.find("json.exception") == std::string::npos);
}

TEST_CASE("tiles: the Winograd GEMM is a tile class, its work-group a tile field with today's default", "[tile_cache]") {
  graph::LayerSpec s;
  s.type = graph::OpType::Conv2d, s.cin = 128, s.cout = 128, s.kernel = 3, s.dilation = 2, s.pad = 2;
  s.forms = {graph::OpType::Conv2dWinograd};
  CHECK(model::layer_tile_keys(s) == std::vector<std::string>{"winograd 128->128 d2"});
  const auto candidates = model::form_candidates(test::runtime().info(), s, graph::OpType::Conv2dWinograd);
  REQUIRE(candidates.size() > 1);
  // The default first: co 8 x nt 3, work-group 8 tile blocks x 4 work-items looping over the co blocks,
  // the input transform as wide as the device's registers (in_lanes 0).
  CHECK(candidates[0] == nlohmann::json({{"co", 8}, {"nt", 3}, {"wg_x", 8}, {"wg_y", 4}, {"in_lanes", 0}}));
  for (const auto& c : candidates) CHECK(128 % c["co"].get<int>() == 0);
}

TEST_CASE("tile database: the entry is chosen from the device's properties, or by name, or none", "[tiles]") {
  ocl::DeviceInfo avx2, avx512, gpu, intel;
  avx2.platform = avx512.platform = gpu.platform = "Portable Computing Language";
  avx2.is_cpu = avx512.is_cpu = intel.is_cpu = true;
  avx2.native_float_width = 8, avx512.native_float_width = 16, gpu.native_float_width = 8;
  intel.platform = "Intel(R) OpenCL", intel.native_float_width = 8;
  const std::string shipped = model::tile_database_text();
  const auto e = model::match_tile_database(shipped, avx2);
  REQUIRE(e);
  CHECK(e->name == "pocl-avx2");
  CHECK(e->tiles.size() == 22);
  // Classes that share a tile share a program and its work-group function: each share is one compile
  // (0.3-1 s of CPU under PoCL) fewer on a first run, at no measured cost (tiles/README.md). The split
  // cost volume's 2D convs take the feature net's 3x3 tile; the two stride-2 3x3 convs one tile, the 1x1
  // convs one, the 2D Winograd GEMMs one work-group, the stride-2 3D convs one tile.
  CHECK(e->tiles.at("costvolume_split 64->32") == e->tiles.at("conv2d 32->32 k3 s1 d1"));
  CHECK(e->tiles.at("conv2d 32->64 k3 s2 d1") == e->tiles.at("conv2d 3->32 k3 s2 d1"));
  CHECK(e->tiles.at("conv2d 32->64 k1 s2 d1") == e->tiles.at("conv2d 64->128 k1 s1 d1"));
  CHECK(e->tiles.at("conv2d 128->32 k1 s1 d1") == e->tiles.at("conv2d 64->128 k1 s1 d1"));
  for (const char* w : {"winograd 64->64 d1", "winograd 64->128 d1", "winograd 128->128 d2", "winograd 320->128 d1"})
    CHECK(e->tiles.at(w) == e->tiles.at("winograd 128->128 d1"));
  CHECK(e->tiles.at("conv3d 64->64 s2") == e->tiles.at("conv3d 32->64 s2"));
  // 2 float8 x 4 voxels = 8 ymm accumulators, the input channels 4 at a time (tiles/README.md).
  CHECK((e->tiles.at("conv3d 32->64 s2").at("w") == 4 && e->tiles.at("conv3d 32->64 s2").at("co") == 8));
  CHECK(e->tiles.at("conv3d 32->64 s2").at("chunk") == 4);
  CHECK(e->tiles.at("conv3d 32->32 s1").at("co") == 8);  // one ymm a vector, 4 x 3 voxels: 12 registers
  CHECK_FALSE(model::match_tile_database(shipped, avx512));  // the built-in defaults were tuned there
  // An AMD AVX-512 CPU under PoCL (Zen 4, Zen 5): tune's picks for the direct 3D convs and one deconv.
  ocl::DeviceInfo zen5 = avx512;
  zen5.name = "pthread-skylake-avx512-AMD EPYC";
  const auto z = model::match_tile_database(shipped, zen5);
  REQUIRE(z);
  CHECK(z->name == "pocl-avx512-amd");
  CHECK(z->tiles.size() == 4);
  CHECK(z->tiles.at("conv3d 64->64 s2") == z->tiles.at("conv3d 32->64 s2"));  // one program, one compile
  zen5.native_float_width = 8;  // an AMD CPU without AVX-512 keeps pocl-avx2
  CHECK(model::match_tile_database(shipped, zen5)->name == "pocl-avx2");
  CHECK_FALSE(model::match_tile_database(shipped, gpu));
  // Intel's CPU runtime on AVX2 (native float width 8) has its own; on AVX-512 it has none.
  const auto i = model::match_tile_database(shipped, intel);
  REQUIRE(i);
  CHECK(i->name == "intel-cpu-avx2");
  CHECK(i->tiles.size() == 22);
  intel.native_float_width = 16;
  CHECK_FALSE(model::match_tile_database(shipped, intel));
  CHECK(model::match_tile_database(shipped, avx512, "pocl-avx2")->name == "pocl-avx2");
  CHECK_THROWS_WITH(model::match_tile_database(shipped, avx2, "nope"), Catch::Contains("no entry named 'nope'"));
  // A malformed database names its problem.
  CHECK_THROWS_WITH(model::match_tile_database("[]", avx2), Catch::Contains("tile database: not a JSON object"));
  CHECK_THROWS_WITH(model::match_tile_database(R"({"version": 1, "entries": [{"name": "x", "tiles": {}, "match": {"cpu": 1}}]})", avx2),
                    Catch::Contains("unknown match field 'cpu'"));
  // Every layer key of the entry is a class of the network's layers: a renamed class would go unused.
  std::set<std::string> keys;
  for (const auto& [k, spec] : model::architecture_layers(Architecture::StackHourglass, false))
    for (const std::string& key : model::layer_tile_keys(spec)) keys.insert(key);
  keys.insert("regression");
  for (const auto* entry : {&*e, &*i, &*z})
    for (const auto& [k, tiles] : entry->tiles) {
      INFO(entry->name << ": " << k);
      CHECK(keys.count(k) == 1);
    }
}


TEST_CASE("cli: an unknown PSMNET_TILE_DATABASE entry or PSMNET_DEVICE_CLASS is one line, exit 3 or 5, nothing written",
          "[tiles][cli]") {
  test::TempDir t;
  const std::string out = t / "d.pfm";
  test::expect_cli_error(infer_cmd(out), 3, "tile database: no entry named 'nope' (PSMNET_TILE_DATABASE)", out,
                         "PSMNET_TILE_DATABASE=nope");
  test::expect_cli_error(infer_cmd(out), 5, "PSMNET_DEVICE_CLASS must be \"gpu\" or \"cpu\", got \"gpux\"", out,
                         "PSMNET_DEVICE_CLASS=gpux");
}
