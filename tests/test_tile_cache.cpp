// The tile cache (`psmnet-cl tune` writes it, Model reads it): round trips, refusal of broken files,
// tuned tiles giving the reference disparity, and a real (narrowed) tuning run.
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cli_util.hpp"
#include "io/array_io.hpp"
#include "model/tile_cache.hpp"
#include "model/tune.hpp"
#include "psmnet/psmnet.hpp"
#include "test_util.hpp"

using namespace psmnet;
using test::TempDir;

namespace {
const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";

void write_text(const std::string& path, const std::string& text) { std::ofstream(path) << text; }

ocl::DeviceInfo fake_device(const std::string& name) {
  ocl::DeviceInfo d;
  d.platform = "P", d.name = name, d.version = "1";
  return d;
}
}  // namespace

TEST_CASE("tile cache: round trip per device, other devices kept", "[tiles][tile_cache_file]") {
  TempDir t;
  const std::string path = t / "sub/tiles.json";
  const auto a = fake_device("a"), b = fake_device("b");
  CHECK(model::TileCache::load(path, a).empty());  // no file yet
  model::TileCache::store(path, a, {{"conv3d 32->32 s1", model::to_json(ops::Conv3dTiles{false, 8, 2, 6})}});
  model::TileCache::store(path, b, {{"deconv3d 64->32", model::to_json(ops::Deconv3dTiles{16, 2, 4})}});
  const auto ca = model::TileCache::load(path, a), cb = model::TileCache::load(path, b);
  REQUIRE(ca.size() == 1);
  REQUIRE(cb.size() == 1);
  const ops::Conv3dTiles t3 = ca.conv3d("conv3d 32->32 s1", {});
  CHECK((!t3.along_w && t3.co == 8 && t3.vectors == 2 && t3.w == 6));
  const ops::Deconv3dTiles td = cb.deconv3d("deconv3d 64->32", {});
  CHECK((td.co == 16 && td.vectors == 2 && td.x == 4));
  CHECK(ca.find("deconv3d 64->32") == nullptr);  // b's entry is not a's
  const ops::Conv2dTiles fallback{16, 4};
  CHECK(ca.conv2d("conv2d 64->64 k3 s1 d1", fallback).px == 4);
}

TEST_CASE("tile cache: a file that is not one is refused naming it", "[tiles][tile_cache_file]") {
  TempDir t;
  const auto d = fake_device("a");
  const std::pair<const char*, const char*> bad[] = {
      {"not json {", "is not JSON"},
      {"[1, 2]", "version 1"},
      {R"({"version": 2, "devices": {}})", "version 1"},
      {R"({"version": 1, "devices": {"P / a / 1": {"conv3d 32->32 s1": 5}}})", "is not an object"},
      {R"({"version": 1, "devices": {"P / a / 1": {"conv3d 32->32 s1": {"co": "x"}}}})", "not an integer"},
  };
  for (const auto& [text, phrase] : bad) {
    INFO(text);
    write_text(t / "tiles.json", text);
    try {
      auto c = model::TileCache::load(t / "tiles.json", d);
      (void)c.conv3d("conv3d 32->32 s1", {});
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
                          {{"conv2d 32->32 k3 s1 d1", model::to_json(ops::Conv2dTiles{16, 5})},  // 64->64 is Winograd
                           {"conv3d 32->32 s1", model::to_json(ops::Conv3dTiles{false, 8, 1, 3})},
                           {"conv3d 32->1 s1", model::to_json(ops::Conv3dTiles{true, 1, 1, 8, 2, 3})},
                           {"costvolume 64->32", model::to_json(ops::Conv3dTiles{false, 16, 1, 5})},
                           {"deconv3d 64->32", model::to_json(ops::Deconv3dTiles{16, 2, 4})}});
  cv::Mat left = cv::imread(kData + "/crop_left.png"), right = cv::imread(kData + "/crop_right.png");
  InferOptions io;
  io.max_disparity = 64;
  ModelOptions mo;
  mo.tile_cache = path;
  Model model(kSh, mo);
  CHECK(model.tile_cache_path() == path);
  CHECK(model.tuned_layer_classes() == 5);
  cv::Mat disp = model.infer(left, right, io);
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
  const std::string path = t / "tiles.json";
  ocl::Runtime rt("");
  model::TileCache::store(path, rt.info(), {{"deconv3d 64->32", nlohmann::json{{"co", 3}, {"vectors", 1}, {"x", 8}}}});
  ModelOptions mo;
  mo.tile_cache = path;
  try {
    Model m(kSh, mo);
    FAIL("accepted");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::InvalidArgument);
    CHECK_THAT(e.what(), Catch::Contains(path) && Catch::Contains("deconv3d 64->32") && Catch::Contains("co 3"));
  }
}

TEST_CASE("tune: times the candidates and keeps the fastest", "[tiles]") {
  ocl::Runtime rt("", /*profiling=*/true);
  model::GraphOptions go;
  go.height = 256, go.width = 256, go.max_disparity = 64;
  const auto r = model::tune_tiles(rt, model::Arch::StackHourglass, go, {}, "deconv3d 64->32");
  REQUIRE(r.size() == 1);
  CHECK(r[0].key == "deconv3d 64->32");
  CHECK(r[0].example.find("conv6") != std::string::npos);  // the larger of the class's layers
  CHECK(r[0].candidates >= 3);
  CHECK(r[0].best_ms > 0.0);
  CHECK(r[0].best_ms <= r[0].default_ms);
  CHECK(r[0].best["ms"].get<double>() == r[0].best_ms);
  CHECK_THROWS_AS(model::tune_tiles(rt, model::Arch::StackHourglass, go, {}, "no such class"), Error);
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
