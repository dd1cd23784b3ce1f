// psmnet-cl selftest: passes on this device, and names the kernel when one is broken through
// PSMNET_KERNEL_DIR (a compile error, wrong maths). Its library references are also checked here against
// the tests' own, separately written ones.
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "cli_util.hpp"
#include "naive_conv2d.hpp"
#include "selftest/references.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace psmnet;

namespace {

const fs::path kKernels = fs::path(PSMNET_TEST_DATA) / ".." / ".." / "kernels";

// A copy of kernels/ whose `file` has `from` replaced by `to` (which must occur).
void broken_copy(const fs::path& dir, const std::string& file, const std::string& from, const std::string& to) {
  fs::create_directories(dir);
  for (auto& e : fs::directory_iterator(kKernels)) fs::copy_file(e.path(), dir / e.path().filename());
  std::string src = test::slurp(dir / file);
  const auto at = src.find(from);
  REQUIRE(at != std::string::npos);
  src.replace(at, from.size(), to);
  std::ofstream(dir / file, std::ios::trunc) << src;
}

// The lines psmnet-cl wrote to stderr (PoCL's compiler adds its own "1 error generated." there).
std::vector<std::string> our_lines(const std::string& err) {
  std::vector<std::string> l;
  std::istringstream in(err);
  for (std::string line; std::getline(in, line);)
    if (line.rfind("psmnet-cl: ", 0) == 0) l.push_back(line);
  return l;
}

// "  FAIL  <name>..." lines of a selftest run.
std::vector<std::string> failures(const std::string& out) {
  std::vector<std::string> f;
  std::istringstream in(out);
  for (std::string line; std::getline(in, line);)
    if (line.rfind("  FAIL  ", 0) == 0) f.push_back(line.substr(8));
  return f;
}

}  // namespace

TEST_CASE("selftest passes on the default device and covers every kernel program", "[selftest]") {
  test::CliResult r = test::run_cli("selftest");
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  REQUIRE(r.code == 0);
  CHECK(r.err.empty());
  CHECK(failures(r.out).empty());
  CHECK(r.out.find(": PASS (") != std::string::npos);
  // Every file under kernels/ that is a program (has a __kernel) has at least one PASS line.
  int programs = 0;
  for (auto& e : fs::directory_iterator(kKernels)) {
    if (test::slurp(e.path()).find("__kernel") == std::string::npos) continue;
    ++programs;
    INFO(e.path().filename());
    CHECK(r.out.find("  PASS  " + e.path().filename().string() + " ") != std::string::npos);
  }
  CHECK(programs >= 10);
  CHECK(r.out.find("  PASS  end-to-end (preprocess -> conv2d -> cost volume conv3d -> conv3d -> deconv3d -> head -> "
                   "regression) (") != std::string::npos);
  test::CliResult all = test::run_cli("selftest --device all");
  CHECK(all.code == 0);
  test::CliResult bad = test::run_cli("selftest --device no-such-device");
  CHECK(bad.code == 5);
  CHECK(test::count_lines(bad.err) == 1);
}

TEST_CASE("selftest names a kernel that does not compile", "[selftest]") {
  test::TempDir t;
  broken_copy(t.path / "k", "cost_volume.cl", "__kernel void cost_volume(", "this is not OpenCL C;\n__kernel void cost_volume(");
  test::CliResult r = test::run_cli("selftest", "PSMNET_KERNEL_DIR='" + (t / "k") + "'");
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  CHECK(r.code == 5);
  auto err = our_lines(r.err);
  REQUIRE(err.size() == 1);
  CHECK(err[0].find("cost_volume.cl") != std::string::npos);
  // cost_volume.cl is its only program: exactly that check fails, with the build failure named.
  auto f = failures(r.out);
  REQUIRE(f.size() == 1);
  CHECK(f[0].rfind("cost_volume.cl cost_volume: clBuildProgram(cost_volume.cl", 0) == 0);
  CHECK(r.out.find("  PASS  conv3d.cl") != std::string::npos);
}

TEST_CASE("selftest names a kernel with wrong maths and its error", "[selftest]") {
  test::TempDir t;
  broken_copy(t.path / "k", "pool.cl", "= sum / (float)(POOL_K * POOL_K)", "= -sum / (float)(POOL_K * POOL_K)");
  test::CliResult r = test::run_cli("selftest", "PSMNET_KERNEL_DIR='" + (t / "k") + "'");
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  CHECK(r.code == 5);
  CHECK(test::count_lines(r.err) == 1);
  CHECK(r.err.find("pool.cl avg_pool2d") != std::string::npos);
  auto f = failures(r.out);
  REQUIRE(f.size() == 1);
  CHECK(f[0].rfind("pool.cl avg_pool2d k 8: max error ", 0) == 0);
}

TEST_CASE("selftest's end-to-end chain fails at the stage of a kernel with wrong maths", "[selftest]") {
  test::TempDir t;
  // Odd output depths take the kz = 0 tap where kz = 2 belongs: a wrong transposed conv.
  broken_copy(t.path / "k", "deconv3d.cl", "const int kz = pz ? 2 * a : 1;", "const int kz = pz ? 2 - 2 * a : 1;");
  test::CliResult r = test::run_cli("selftest", "PSMNET_KERNEL_DIR='" + (t / "k") + "'");
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  CHECK(r.code == 5);
  auto f = failures(r.out);
  REQUIRE(f.size() == 3);  // the two deconv3d checks and the chain, which names deconv3d as its first stage off
  CHECK(f[0].rfind("deconv3d.cl deconv3d + residual, ReLU: max error ", 0) == 0);
  CHECK(f[1].rfind("deconv3d.cl deconv3d: max error ", 0) == 0);
  CHECK(f[2].rfind("end-to-end (preprocess -> ", 0) == 0);
  CHECK(f[2].find("): stage deconv3d + residual: max error ") != std::string::npos);
}

TEST_CASE("an OpenCL failure's message points at selftest", "[selftest]") {
  test::TempDir t;
  broken_copy(t.path / "k", "preprocess.cl", "__kernel void preprocess(", "#error broken on purpose\n__kernel void preprocess(");
  test::CliResult r = test::run_cli("infer --weights '" + std::string(PSMNET_TEST_DATA) +
                                        "/psmnet_stackhourglass_seed1.tar' --max-disparity 64 --left '" + PSMNET_TEST_DATA +
                                        "/crop_left.png' --right '" + PSMNET_TEST_DATA + "/crop_right.png' --out '" +
                                        (t / "d.pfm") + "'",
                                    "PSMNET_KERNEL_DIR='" + (t / "k") + "'");
  INFO("stderr:\n" << r.err);
  CHECK(r.code == 5);
  auto err = our_lines(r.err);
  REQUIRE(err.size() == 1);
  CHECK(err[0].rfind("psmnet-cl: clBuildProgram(preprocess.cl", 0) == 0);
  CHECK(err[0].find("psmnet-cl selftest") != std::string::npos);
  CHECK_FALSE(fs::exists(t / "d.pfm"));
}

// The library's references against the tests' own (naive_conv2d.hpp) and hand-worked values.
TEST_CASE("selftest references agree with independent ones", "[selftest]") {
  const ops::Conv2dSpec s{3, 4, 3, 2, 2, 2, true};
  auto in = test::random_vector(3 * 9 * 11, 1), w = test::random_vector(4 * 3 * 9, 2), b = test::random_vector(4, 3);
  int oh = 0, ow = 0;
  auto got = selftest::conv2d(in, 3, 9, 11, w, b, 4, 3, 2, 2, 2, nullptr, true, oh, ow);
  CHECK(oh == 5);  // (9 + 4 - 4 - 1) / 2 + 1
  CHECK(ow == 6);
  CHECK(test::compare(got, test::naive_conv2d(s, in, 9, 11, w, b, nullptr, oh, ow)).max_abs <= 1e-6);

  // AvgPool2d(2) of 1..16 (4x4): 3.5, 5.5, 11.5, 13.5
  std::vector<float> v(16);
  for (int i = 0; i < 16; ++i) v[std::size_t(i)] = float(i + 1);
  CHECK(selftest::avg_pool(v, 1, 4, 4, 2) == std::vector<float>{3.5f, 5.5f, 11.5f, 13.5f});

  // PyTorch: interpolate([[1, 2], [3, 4]], size 4, bilinear), align_corners False then True (first row).
  auto up = selftest::upsample_bilinear({1, 2, 3, 4}, 1, 2, 2, 4, 4, false);
  CHECK(std::vector<float>(up.begin(), up.begin() + 4) == std::vector<float>{1.f, 1.25f, 1.75f, 2.f});
  auto upa = selftest::upsample_bilinear({1, 2, 3, 4}, 1, 2, 2, 4, 4, true);
  CHECK(upa[1] == Approx(1 + 1.0 / 3));

  // Transposed conv as a scatter (the definition) against the reference's gather, cin 2, cout 3, 2x2x3.
  const int ci = 2, co = 3, d = 2, h = 2, x3 = 3;
  auto din = test::random_vector(std::size_t(ci) * d * h * x3, 4), wt = test::random_vector(std::size_t(ci) * co * 27, 5);
  std::vector<float> zero(co, 0.f);
  std::vector<double> scatter(std::size_t(co) * 8 * d * h * x3, 0.0);
  for (int c = 0; c < ci; ++c)
    for (int z = 0; z < d; ++z)
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < x3; ++x)
          for (int o = 0; o < co; ++o)
            for (int k = 0; k < 27; ++k) {
              const int oz = 2 * z - 1 + k / 9, oy = 2 * y - 1 + k / 3 % 3, ox = 2 * x - 1 + k % 3;
              if (oz < 0 || oy < 0 || ox < 0 || oz >= 2 * d || oy >= 2 * h || ox >= 2 * x3) continue;
              scatter[((std::size_t(o) * 2 * d + oz) * 2 * h + oy) * 2 * x3 + ox] +=
                  double(din[((std::size_t(c) * d + z) * h + y) * x3 + x]) * wt[(std::size_t(c) * co + o) * 27 + k];
            }
  auto gather = selftest::deconv3d(din, ci, d, h, x3, wt, zero, co, nullptr, false);
  CHECK(test::compare(gather, std::vector<float>(scatter.begin(), scatter.end())).max_abs <= 1e-6);

  // One disparity level per coarse level, d4 = 1 (D = 4): a constant cost is a flat softmax, mean 1.5.
  std::vector<float> disp, conf;
  selftest::disparity_regression(std::vector<float>(1 * 2 * 2, 0.7f), 1, 2, 2, false, 0, 8, 8, disp, conf);
  CHECK(disp[0] == Approx(1.5));
  CHECK(conf[0] == Approx(0.25));

  // fma chain: acc = acc * 0.5 + 1 from k converges to 2; 16 lanes x (2 - 1/2^n-ish) per chain.
  CHECK(selftest::fma_peak(0, 1, 0.5f, 1.f, 1) == 16.f * 1.f);  // chain 0: 0 * 0.5 + 1
}
