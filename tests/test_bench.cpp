// The measuring tools: the FMA peak kernel (its arithmetic against the same chains on the host), the
// Model's per-op profile (one entry per graph node, FLOPs and bytes from the graph), and `psmnet-cl
// bench` (its JSON totals consistent with its layers and with `plan`, its bad input refused).
#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <set>
#include <string>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cl/peak.hpp"
#include "cli_util.hpp"
#include "model/architecture.hpp"
#include "psmnet/psmnet.hpp"
#include "test_util.hpp"

using namespace psmnet;
using test::TempDir;

namespace {
const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";
}  // namespace

TEST_CASE("peak: the FMA kernel computes the chains it claims", "[bench][oclgrind]") {
  ocl::Runtime rt(test::device_selector());
  const int items = 4, iters = 1000, chains = 8;
  const float a = 0.999999f, b = 1e-6f;
  cl::Kernel k = rt.kernel("peak", "fma_peak", "-DNACC=8");
  cl::Buffer out = rt.alloc(items * sizeof(float));
  ocl::check(k.setArg(0, out), "setArg");
  ocl::check(k.setArg(1, iters), "setArg");
  ocl::check(k.setArg(2, a), "setArg");
  ocl::check(k.setArg(3, b), "setArg");
  rt.enqueue(k, cl::NDRange(items), cl::NDRange(1), "fma_peak");
  std::vector<float> got(items);
  rt.read(out, 0, items * sizeof(float), got.data());
  for (int g = 0; g < items; ++g) {
    // Every lane of chain c starts at g * 1e-3 + c and runs acc = fma(acc, a, b).
    double sum = 0;
    for (int c = 0; c < chains; ++c) {
      float acc = float(g) * 1e-3f + float(c);
      for (int i = 0; i < iters; ++i) acc = std::fma(acc, a, b);
      sum += 16.0 * acc;
    }
    CHECK(got[g] == Approx(sum).epsilon(1e-5));
  }
}

TEST_CASE("peak: the chain counts fit the SIMD register file of the device's native vector width", "[bench]") {
  ocl::DeviceInfo avx2, avx512, neon, unknown;
  avx2.native_float_width = 8, avx512.native_float_width = 16, neon.native_float_width = 4;
  // float16 chains x (16 / width) registers: 12 of AVX2's 16 ymm, 12 of AVX-512's 32 zmm, 12 of 32 NEON q
  // registers; 8 chains (16 ymm: they spilled on a Zen 3) are always tried beside.
  CHECK(ocl::peak_chains(avx2) == std::vector<int>{6, 8});
  CHECK(ocl::peak_chains(avx512) == std::vector<int>{12, 8});
  CHECK(ocl::peak_chains(neon) == std::vector<int>{3, 8});
  CHECK(ocl::peak_chains(unknown) == std::vector<int>{12, 8});
}

TEST_CASE("peak: measure_fma_peak reports FLOPs / seconds of its best launch", "[bench]") {
  ocl::Runtime rt(test::device_selector(), /*profiling=*/true);
  ocl::PeakMeasurement m = ocl::measure_fma_peak(rt, 2);
  REQUIRE(m.seconds > 0.0);
  CHECK(m.seconds >= 0.01);  // sized to ~50 ms, so the event resolution does not matter
  CHECK(m.gflops == Approx(m.flops / m.seconds * 1e-9));
  CHECK(m.gflops > 1.0);
  ocl::Runtime plain("");
  CHECK_THROWS_AS(ocl::measure_fma_peak(plain), Error);
}

TEST_CASE("profile: one entry per graph node with the graph's FLOPs and bytes", "[bench]") {
  cv::Mat left = cv::imread(kData + "/crop_left.png"), right = cv::imread(kData + "/crop_right.png");
  InferOptions io;
  io.max_disparity = 64;
  ModelOptions mo;
  mo.profiling = true;
  Model model(kSh, mo);
  CHECK(model.last_profile().empty());
  (void)model.infer(left, right, io);
  const auto prof = model.last_profile();
  model::GraphOptions go;
  go.height = left.rows, go.width = left.cols, go.max_disparity = 64;
  go.compute_units = test::runtime().info().compute_units;  // the model's device: its workspaces' bytes
  const graph::Graph g = model::build_graph(psmnet::Architecture::StackHourglass, go);
  REQUIRE(prof.size() == g.nodes.size());
  double flops = 0;
  std::map<graph::OpType, int> kinds;
  for (std::size_t i = 0; i < prof.size(); ++i) {
    INFO(prof[i].label);
    CHECK(prof[i].label == g.nodes[i].label);
    CHECK(prof[i].op == graph::op_name(g.nodes[i].type));
    CHECK(prof[i].flops == g.nodes[i].flops);
    CHECK(prof[i].performed_flops == g.nodes[i].performed_flops);
    CHECK(prof[i].bytes == g.nodes[i].bytes);
    CHECK(prof[i].seconds > 0.0);  // every node of an 8-bit inference runs a kernel
    flops += prof[i].flops;
    // By kernel: each kernel once, the node's time split among them; the performer is one of them.
    std::set<std::string> names;
    double ks = 0;
    for (const auto& k : prof[i].kernels) names.insert(k.name), ks += k.seconds;
    CHECK(names.size() == prof[i].kernels.size());
    CHECK(ks == Approx(prof[i].seconds));
    CHECK(prof[i].performed_kernel == g.nodes[i].performed_kernel);
    const graph::OpType t = g.nodes[i].type;
    if (t == graph::OpType::Conv2dWinograd) {
      CHECK(names == std::set<std::string>{"wino_input", "wino_gemm", "wino_output"});
      CHECK(prof[i].performed_kernel == "wino_gemm");
    } else if (t == graph::OpType::Conv3dWinograd) {
      CHECK(names == std::set<std::string>{"wino3d_fused"});
      CHECK(prof[i].performed_kernel == "wino3d_fused");
    } else if (t == graph::OpType::CostVolumeSplit) {
      CHECK(names == std::set<std::string>{"conv2d", "cvs_edges", "cvs_combine"});
      CHECK(prof[i].performed_kernel == "conv2d");
    } else {
      CHECK(names.size() == 1);
      CHECK(prof[i].performed_kernel.empty());
    }
    ++kinds[t];
  }
  CHECK(kinds[graph::OpType::Conv2dWinograd] > 0);
  CHECK(kinds[graph::OpType::Conv3dWinograd] > 0);
  CHECK(flops == Approx(g.total_flops()));

  Model quiet(kSh);
  (void)quiet.infer(left, right, io);
  CHECK(quiet.last_profile().empty());
}

TEST_CASE("cli: bench --json totals agree with its layers and with plan", "[cli][bench]") {
  // One device here (PoCL); with more, devices[0] is the one the checks below read.
  TempDir t;
  test::CliResult r = test::run_cli("bench --weights '" + kSh + "' --height 250 --width 300 --max-disparity 64 "
                                    "--repeat 2 --no-layers --device all --json '" + (t / "b.json") + "'");
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("median") != std::string::npos);
  auto j = nlohmann::json::parse(test::slurp(t / "b.json"));
  for (const char* k : {"median_s", "min_s", "gflop", "gflops", "peak_gflops", "arena_bytes"}) CHECK(j.contains(k));
  CHECK(j["network"] == "stackhourglass");
  REQUIRE(j["devices"].size() == psmnet::list_devices().size());  // --device all
  const auto& d = j["devices"][0];
  CHECK(d["median_s"] == j["median_s"]);
  REQUIRE(d["times_s"].size() == 2);
  const double t0 = d["times_s"][0], t1 = d["times_s"][1];
  CHECK(double(d["min_s"]) == std::min(t0, t1));
  CHECK(double(d["median_s"]) == Approx(0.5 * (t0 + t1)));
  double gflop = 0, performed = 0, ms = 0, bytes = 0;
  for (const auto& l : d["layers"]) {
    gflop += double(l["gflop"]), performed += double(l["performed_gflop"]), ms += double(l["ms"]), bytes += double(l["bytes"]);
    if (double(l["ms"]) > 0) CHECK(double(l["gflops"]) == Approx(double(l["gflop"]) / double(l["ms"]) * 1e3));
    CHECK(double(l["percent_of_peak"]) == Approx(100.0 * double(l["gflops"]) / double(d["peak_gflops"])));
    if (double(l["ms"]) > 0)
      CHECK(double(l["performed_percent_of_peak"]) ==
            Approx(100.0 * double(l["performed_gflop"]) / double(l["ms"]) * 1e3 / double(d["peak_gflops"])));
    CHECK(double(l["performed_gflop"]) <= double(l["gflop"]));
    double kernel_ms = 0;
    for (const auto& k : l["kernels"]) kernel_ms += double(k["ms"]);
    CHECK(kernel_ms == Approx(double(l["ms"])));  // medians of 2 runs are means: the kernels' add up
    CHECK(l["performed_kernel"].is_string());
  }
  CHECK(double(d["performed_gflop"]) == Approx(performed));
  model::GraphOptions go;
  go.height = 250, go.width = 300, go.max_disparity = 64;
  CHECK(gflop == Approx(model::build_graph(psmnet::Architecture::StackHourglass, go).total_flops() * 1e-9));
  CHECK(double(d["gflop"]) == Approx(gflop));
  CHECK(double(d["kernel_seconds"]) == Approx(ms * 1e-3));
  CHECK(double(d["bytes"]) == Approx(bytes));
  CHECK(double(d["gflops"]) == Approx(double(d["gflop"]) / double(d["median_s"])));
  CHECK(double(d["percent_of_peak"]) == Approx(100.0 * double(d["gflops"]) / double(d["peak_gflops"])));
  CHECK(double(d["peak_gflops"]) > 1.0);

  test::CliResult plan = test::run_cli("plan --height 250 --width 300 --max-disparity 64 --json");
  REQUIRE(plan.code == 0);
  auto p = nlohmann::json::parse(plan.out);
  CHECK(d["arena_bytes"] == p["arena_bytes"]);
  CHECK(d["lower_bound_bytes"] == p["lower_bound_bytes"]);
}

TEST_CASE("cli: bench refuses bad input in one line", "[cli][bench]") {
  TempDir t;
  const std::string base = "bench --weights '" + kSh + "' ";
  test::expect_cli_error(base + "--height 250 --width 300 --max-disparity 64 --json '" + (t / "no/b.json") + "'", 3,
                         "does not exist");
  test::expect_cli_error(base + "--height 100 --width 300 --max-disparity 64 --json '" + (t / "b.json") + "'", 3,
                         "256", t / "b.json");
  test::expect_cli_error(base + "--height 250 --width 300 --max-disparity 30", 3, "multiple");
  test::expect_cli_error(base + "--repeat 0", 2, "repeat");
  test::expect_cli_error(base + "--warmup 0", 2, "warmup");
  test::expect_cli_error("bench --weights '" + (t / "missing.tar") + "'", 3, "missing.tar");
  test::expect_cli_error(base + "--device nosuchdevice", 5, "nosuchdevice");
  test::expect_cli_error(base + "--compare-whole", 3, "--compare-whole needs --max-memory or --band-rows");
  // A size whose bands are the whole map (a 64-row map, a 4-row band plus halos is all of it): nothing to compare.
  test::expect_cli_error(base + "--height 250 --width 300 --max-disparity 64 --band-rows 4 --compare-whole", 3,
                         "this run is not banded");
}

TEST_CASE("cli: bench --compare-whole times the bands and the whole image in the same rounds", "[cli][bench][bands]") {
  TempDir t;
  test::CliResult r = test::run_cli("bench --weights '" + kData + "/psmnet_basic_seed1.tar' --height 378 --width 256 "
                                    "--max-disparity 32 --band-rows 24 --compare-whole --repeat 2 --warmup 1 --no-layers "
                                    "--json '" + (t / "b.json") + "'");
  INFO(r.out << r.err);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("bands against the whole image: median ") != std::string::npos);
  const auto d = nlohmann::json::parse(test::slurp(t / "b.json"))["devices"][0];
  const auto& c = d.at("compare_whole");
  CHECK(c.at("whole_times_s").size() == 2);
  CHECK(d.at("times_s").size() == 2);
  CHECK(c.at("time_ratio").get<double>() > 0);
  CHECK(c.at("compute_ratio").get<double>() > 1);
  CHECK(c.at("compute_ratio") == d.at("execution").at("compute_ratio"));
  CHECK(d.at("execution").at("bands").get<int>() == 4);
}

TEST_CASE("cli: devices --peak prints a peak per device", "[cli][bench]") {
  test::CliResult r = test::run_cli("devices --peak");
  REQUIRE(r.code == 0);
  CHECK(r.out.find("FMA peak") != std::string::npos);
  CHECK(r.out.find("GFLOP/s") != std::string::npos);
}

TEST_CASE("cli: devices --peak --device measures that one device", "[cli][bench]") {
  test::CliResult r = test::run_cli("devices --peak --device 0");
  REQUIRE(r.code == 0);
  CHECK(r.out.rfind("0: ", 0) == 0);
  CHECK(std::count(r.out.begin(), r.out.end(), '\n') == 1);
  CHECK(r.out.find("FMA peak") != std::string::npos);
  test::expect_cli_error("devices --device 0", 2, "--peak");
  test::expect_cli_error("devices --peak --device nosuchdevice", 5, "nosuchdevice");
}

TEST_CASE("bench: a Winograd node performs its GEMM's FLOPs, the split cost volume its 2D convs', a direct one its FLOPs",
          "[bench][misc]") {
  model::GraphOptions go;
  go.height = 256, go.width = 512, go.max_disparity = 192;
  const graph::Graph g = model::build_graph(psmnet::Architecture::StackHourglass, go);
  auto ceil4 = [](int n, int d) { return d * ((n + 4 * d - 1) / (4 * d)); };  // 4x4 tiles of a dilated lattice
  int wino2d = 0, wino3d = 0, split = 0;
  for (const graph::Node& n : g.nodes) {
    INFO(n.label);
    const graph::TensorInfo& o = g.tensors[n.output];
    if (n.type == graph::OpType::Conv2dWinograd) {
      const graph::LayerSpec& l = g.layers.at(n.layer);
      // 36 transformed positions x cin x cout per 4x4 output tile, multiply-add = 2.
      CHECK(n.performed_flops == 2.0 * 36 * ceil4(o.h, l.dilation) * ceil4(o.w, l.dilation) * l.cin * l.cout);
      CHECK(n.flops == 2.0 * 9 * l.cin * l.cout * o.h * o.w);
      ++wino2d;
    } else if (n.type == graph::OpType::Conv3dWinograd) {
      const graph::LayerSpec& l = g.layers.at(n.layer);
      // The same per plane, the three depth taps in the GEMM's K.
      CHECK(n.performed_flops == 2.0 * 36 * o.d * ceil4(o.h, 1) * ceil4(o.w, 1) * 3 * l.cin * l.cout);
      CHECK(n.flops == 2.0 * 27 * l.cin * l.cout * o.d * o.h * o.w);
      ++wino3d;
    } else if (n.type == graph::OpType::CostVolumeSplit) {
      const graph::LayerSpec& l = g.layers.at(n.layer);
      // Two 2D convs, cin / 2 -> 3 cout (the three x taps) 3x3, over the feature maps.
      CHECK(n.performed_flops == 2 * 2.0 * 9 * (l.cin / 2) * (3 * l.cout) * o.h * o.w);
      ++split;
    } else {
      CHECK(n.performed_flops == n.flops);
    }
  }
  CHECK(wino2d > 0);
  CHECK(wino3d > 0);
  CHECK(split == 1);
}
