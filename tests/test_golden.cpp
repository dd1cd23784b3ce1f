// End to end against the PyTorch reference (../shared/fixtures, copied to tests/data for the small
// cases): disparity, the 1/4-resolution features of both images, and the final cost before upsampling.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>

#include <nlohmann/json.hpp>

#include "io/array_io.hpp"
#include "model/tile_database.hpp"
#include "psmnet/psmnet.hpp"
#include "cli_util.hpp"
#include "test_util.hpp"

using namespace psmnet;
namespace fs = std::filesystem;

namespace {

struct Case {
  const char* name;
  const char* checkpoint;
  const char* left;
  const char* right;
  int max_disparity;
  bool align_corners;
};

// Disparity tolerance from the fixtures' README: float32 equality means mean |d| <= 1e-3 px and
// max |d| <= 2e-2 px. Features and cost are O(1..10) values after ~60 layers; the reference's own
// float32-vs-float64 disparity error is up to 2.7e-3 px. We ask the intermediates for
// max |d| <= 1e-3 * (1 + max |ref|) and mean |d| <= 1e-5 * (1 + max |ref|): a wrong layer gives O(1).
void check_intermediate(const std::string& what, const std::vector<float>& got, const io::FloatArray& want) {
  REQUIRE(got.size() == want.data.size());
  test::Diff d = test::compare(got, want.data);
  INFO(what << ": max |d| " << d.max_abs << ", mean |d| " << d.mean_abs << ", max |ref| " << d.max_ref);
  CHECK(d.max_abs <= 1e-3 * (1 + d.max_ref));
  CHECK(d.mean_abs <= 1e-5 * (1 + d.max_ref));
  std::printf("  %s: max |d| %.3g, mean |d| %.3g (max |ref| %.3g)\n", what.c_str(), d.max_abs, d.mean_abs, d.max_ref);
}

// The case's pair through a Model of the given storage precision; its intermediates in `inter`.
cv::Mat infer_case(const std::string& dir, const std::string& ckpt_dir, const Case& c, Precision precision,
                   std::map<std::string, std::vector<float>>& inter) {
  ModelOptions mo;
  mo.device = test::device_selector();
  mo.precision = precision;
  Model model(ckpt_dir + "/" + c.checkpoint, mo);
  cv::Mat left = cv::imread(dir + "/" + c.left, cv::IMREAD_COLOR);
  cv::Mat right = cv::imread(dir + "/" + c.right, cv::IMREAD_COLOR);
  REQUIRE(!left.empty());
  InferOptions io;
  io.max_disparity = c.max_disparity;
  io.align_corners = c.align_corners;
  return model.infer_with_intermediates(left, right, io, inter);
}

void run_case(const std::string& dir, const std::string& ckpt_dir, const Case& c) {
  std::map<std::string, std::vector<float>> inter;
  cv::Mat disp = infer_case(dir, ckpt_dir, c, Precision::Fp32, inter);

  const std::string base = dir + "/" + c.name;
  io::FloatArray want = io::read_npy(base + "_disp.npy");
  REQUIRE(want.shape == std::vector<int>{disp.rows, disp.cols});
  std::vector<float> got(disp.ptr<float>(), disp.ptr<float>() + disp.total());
  test::Diff d = test::compare(got, want.data);
  INFO(c.name << " (" << c.checkpoint << "): disparity max |d| " << d.max_abs << " px, mean |d| " << d.mean_abs << " px");
  CHECK(d.mean_abs <= 1e-3);
  CHECK(d.max_abs <= 2e-2);
  check_intermediate("feat_left", inter.at("feat_left"), io::read_npy(base + "_feat_left.npy"));
  check_intermediate("feat_right", inter.at("feat_right"), io::read_npy(base + "_feat_right.npy"));
  check_intermediate("cost_final", inter.at("cost_final"), io::read_npy(base + "_cost_final.npy"));
  std::printf("%s (%s): disparity max |d| %.3g px, mean |d| %.3g px\n", c.name, c.checkpoint, d.max_abs, d.mean_abs);
}

// fp16 storage (the 3D part's tensors rounded to half, arithmetic in float) against the same float32
// reference: the bounds, mean |d| <= 2e-2 px and max |d| <= 0.5 px (half keeps 11 significant
// bits, so each stored value moves by up to 2^-12 of itself).
void run_case_fp16(const std::string& dir, const std::string& ckpt_dir, const Case& c) {
  std::map<std::string, std::vector<float>> inter;
  cv::Mat disp = infer_case(dir, ckpt_dir, c, Precision::Fp16Storage, inter);
  for (const char* what : {"feat_left", "feat_right", "cost_final"}) {
    test::Diff d = test::compare(inter.at(what), io::read_npy(dir + "/" + c.name + "_" + what + ".npy").data);
    std::printf("  %s fp16-storage: max |d| %.3g, mean |d| %.3g (max |ref| %.3g)\n", what, d.max_abs, d.mean_abs, d.max_ref);
  }
  io::FloatArray want = io::read_npy(dir + "/" + c.name + "_disp.npy");
  REQUIRE(want.shape == std::vector<int>{disp.rows, disp.cols});
  std::vector<float> got(disp.ptr<float>(), disp.ptr<float>() + disp.total());
  test::Diff d = test::compare(got, want.data);
  INFO(c.name << " (" << c.checkpoint << ") fp16-storage: disparity max |d| " << d.max_abs << " px, mean |d| "
              << d.mean_abs << " px");
  CHECK(d.mean_abs <= 2e-2);
  CHECK(d.max_abs <= 0.5);
  std::printf("%s (%s) fp16-storage: disparity max |d| %.3g px, mean |d| %.3g px\n", c.name, c.checkpoint,
              d.max_abs, d.mean_abs);
}

}  // namespace

TEST_CASE("sh_small: stackhourglass equals the reference (zip checkpoint)", "[golden]") {
  run_case(PSMNET_TEST_DATA, PSMNET_TEST_DATA,
           {"sh_small", "psmnet_stackhourglass_seed1.tar", "crop_left.png", "crop_right.png", 64, false});
}

TEST_CASE("sh_small_ac: stackhourglass with align_corners equals the reference", "[golden]") {
  run_case(PSMNET_TEST_DATA, PSMNET_TEST_DATA,
           {"sh_small_ac", "psmnet_stackhourglass_seed1.tar", "crop_left.png", "crop_right.png", 64, true});
}

TEST_CASE("basic_small: basic model equals the reference (zip and legacy checkpoints)", "[golden]") {
  for (const char* ckpt : {"psmnet_basic_seed1.tar", "psmnet_basic_seed1_legacy.tar"})
    run_case(PSMNET_TEST_DATA, PSMNET_TEST_DATA,
             {"basic_small", ckpt, "crop_left.png", "crop_right.png", 64, false});
}

// Banded (model/bands): the basic case in bands of 8 rows at 1/4 resolution (8 bands, windows of 48 of the
// map's 64 rows) against the same reference and tolerances. The stackhourglass cases' 64-row map is less
// than a band's window (4 + 2 x 43 rows): there a band is the whole image, so they cannot be banded.
TEST_CASE("basic_small banded: the golden case in 8 bands equals the reference", "[golden][bands]") {
  ModelOptions mo;
  mo.device = test::device_selector();
  Model model(std::string(PSMNET_TEST_DATA) + "/psmnet_basic_seed1.tar", mo);
  const cv::Mat left = cv::imread(std::string(PSMNET_TEST_DATA) + "/crop_left.png", cv::IMREAD_COLOR);
  const cv::Mat right = cv::imread(std::string(PSMNET_TEST_DATA) + "/crop_right.png", cv::IMREAD_COLOR);
  InferOptions io;
  io.max_disparity = 64;
  io.band_rows = 8;
  const MemoryReport plan = model.memory(left.rows, left.cols, io);
  INFO(plan.execution);
  CHECK(plan.bands == 8);
  const cv::Mat disp = model.infer(left, right, io);
  const io::FloatArray want = io::read_npy(std::string(PSMNET_TEST_DATA) + "/basic_small_disp.npy");
  REQUIRE(want.shape == std::vector<int>{disp.rows, disp.cols});
  std::vector<float> got(disp.ptr<float>(), disp.ptr<float>() + disp.total());
  const test::Diff d = test::compare(got, want.data);
  INFO("basic_small in bands: disparity max |d| " << d.max_abs << " px, mean |d| " << d.mean_abs << " px");
  CHECK(d.mean_abs <= 1e-3);
  CHECK(d.max_abs <= 2e-2);
  std::printf("basic_small in %d bands: disparity max |d| %.3g px, mean |d| %.3g px\n", plan.bands, d.max_abs,
              d.mean_abs);
}

// The whole 500x741 Middlebury pair at D = 192 reads ../shared/fixtures; CTest skips it when absent.
TEST_CASE("sh_full: the whole Middlebury pair equals the reference", "[long]") {
  const std::string dir = PSMNET_SHARED_FIXTURES;
  REQUIRE(fs::exists(dir + "/sh_full_disp.npy"));
  run_case(dir, dir, {"sh_full", "psmnet_stackhourglass_seed1.tar", "motorcycle_left.png", "motorcycle_right.png", 192, false});
}

TEST_CASE("fp16-storage: the small cases stay within 2e-2 px mean and 0.5 px max of the reference", "[golden][fp16]") {
  run_case_fp16(PSMNET_TEST_DATA, PSMNET_TEST_DATA,
                {"sh_small", "psmnet_stackhourglass_seed1.tar", "crop_left.png", "crop_right.png", 64, false});
  run_case_fp16(PSMNET_TEST_DATA, PSMNET_TEST_DATA,
                {"sh_small_ac", "psmnet_stackhourglass_seed1.tar", "crop_left.png", "crop_right.png", 64, true});
  run_case_fp16(PSMNET_TEST_DATA, PSMNET_TEST_DATA,
                {"basic_small", "psmnet_basic_seed1.tar", "crop_left.png", "crop_right.png", 64, false});
}

// With the long test of the whole pair (label "long"): D = 192, where the 3D part is deepest.
TEST_CASE("sh_full fp16-storage: the whole Middlebury pair within 2e-2 px mean and 0.5 px max", "[long][fp16]") {
  const std::string dir = PSMNET_SHARED_FIXTURES;
  REQUIRE(fs::exists(dir + "/sh_full_disp.npy"));
  run_case_fp16(dir, dir, {"sh_full", "psmnet_stackhourglass_seed1.tar", "motorcycle_left.png", "motorcycle_right.png", 192, false});
}

// Every tile set on every machine: each CPU entry of the shipped database (`pocl-avx2`, which an AVX2 CPU
// under PoCL gets by default, `intel-cpu-avx2`, Intel's runtime's on AVX2, and `pocl-avx512-amd`, an AMD
// AVX-512 CPU's under PoCL for the classes it holds) and the built-in defaults (which other AVX-512 CPUs
// get), whatever this host matches.
TEST_CASE("sh_small: the shipped CPU tiles and the built-in tiles all equal the reference", "[golden][tiles]") {
  const Case c{"sh_small", "psmnet_stackhourglass_seed1.tar", "crop_left.png", "crop_right.png", 64, false};
  test::TempDir t;
  test::ScopedEnv no_cache("PSMNET_TILE_CACHE", t / "no-such-cache.json");
  if (!ocl::find_device(test::device_selector()).is_cpu) {
    // The GPU class (gpu_class.golden): a CPU entry forced on it is refused, naming the tile that breaks
    // the GPU's private-memory budget, rather than run slowly.
    test::ScopedEnv db("PSMNET_TILE_DATABASE", "pocl-avx2");
    ModelOptions mo;
    mo.device = test::device_selector();
    CHECK_THROWS_WITH(Model(std::string(PSMNET_TEST_DATA) + "/" + c.checkpoint, mo),
                      Catch::Contains("pocl-avx2") && Catch::Contains("private-memory budget"));
  } else {
    std::vector<std::string> cpu_entries;
    std::map<std::string, std::size_t> classes;  // by entry: its layer classes
    const nlohmann::json database = nlohmann::json::parse(model::tile_database_text());
    for (const auto& e : database.at("entries"))
      if (e.at("match").value("device_class", "") == "cpu") {
        cpu_entries.push_back(e.at("name"));
        classes[e.at("name")] = e.at("tiles").size();
      }
    CHECK(cpu_entries == std::vector<std::string>{"pocl-avx2", "intel-cpu-avx2", "pocl-avx512-amd"});
    CHECK(classes["pocl-avx2"] == 22);  // every layer class of the stacked hourglass
    CHECK(classes["intel-cpu-avx2"] == 22);
    for (const std::string& name : cpu_entries) {
      INFO("entry " << name);
      test::ScopedEnv db("PSMNET_TILE_DATABASE", name);
      ModelOptions mo;
      mo.device = test::device_selector();
      Model model(std::string(PSMNET_TEST_DATA) + "/" + c.checkpoint, mo);
      CHECK(model.tile_database_entry() == name);
      CHECK(model.database_layer_classes() == classes[name]);  // each class of the entry, applied
      CHECK(model.tuned_layer_classes() == 0);
      run_case(PSMNET_TEST_DATA, PSMNET_TEST_DATA, c);
    }
  }
  {
    test::ScopedEnv db("PSMNET_TILE_DATABASE", "off");
    ModelOptions mo;
    mo.device = test::device_selector();
    Model model(std::string(PSMNET_TEST_DATA) + "/" + c.checkpoint, mo);
    CHECK(model.tile_database_entry().empty());
    CHECK(model.database_layer_classes() == 0);
    run_case(PSMNET_TEST_DATA, PSMNET_TEST_DATA, c);
  }
}

