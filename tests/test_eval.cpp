// psmnet-cl eval on tiny datasets in each published layout (KITTI 2015, KITTI 2012, Scene Flow,
// Middlebury) built here from the crop pair, with ground truth the test writes itself. The metrics the
// CLI writes are checked against the test's own computation from the network's disparity (obtained by
// calling psmnet::Model::infer directly) and that ground truth.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <regex>
#include <sstream>

#include "cli_util.hpp"
#include "eval/datasets.hpp"
#include "eval/metrics.hpp"
#include "io/array_io.hpp"
#include "psmnet/psmnet.hpp"

namespace fs = std::filesystem;
using namespace psmnet;

namespace {

using psmnet::test::slurp;
using psmnet::test::TempDir;
using Result = psmnet::test::CliResult;
Result run(const std::string& args) { return psmnet::test::run_cli(args); }
int lines(const std::string& s) { return psmnet::test::count_lines(s); }

const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";
const std::string kLeft = kData + "/crop_left.png";
const std::string kRight = kData + "/crop_right.png";
const std::string kMotorcycleGt = kData + "/middlebury/motorcycle_crop_disp0GT.pfm";
constexpr int kH = 250, kW = 300;
constexpr float kInf = std::numeric_limits<float>::infinity();

std::string eval_args(const std::string& dataset, const std::string& root, const std::string& out_dir,
                      const std::string& json) {
  return "eval --dataset " + dataset + " --root '" + root + "' --weights '" + kSh + "' --max-disparity 64" +
         (out_dir.empty() ? "" : " --out-dir '" + out_dir + "'") + (json.empty() ? "" : " --json '" + json + "'");
}

// The network's disparity for the crop pair, once per test binary.
const cv::Mat& net_disparity() {
  static cv::Mat d = [] {
    Model m(kSh);
    InferOptions o;
    o.max_disparity = 64;
    return m.infer(cv::imread(kLeft, cv::IMREAD_COLOR), cv::imread(kRight, cv::IMREAD_COLOR), o);
  }();
  return d;
}

// The test's own metrics: written out here, not taken from src/eval.
struct Ref {
  double abs_sum = 0;
  long n = 0, d1 = 0, b1 = 0, b2 = 0, b3 = 0;
  void add(const cv::Mat& disp, const std::vector<float>& gt) {
    REQUIRE(gt.size() == disp.total());
    for (int y = 0; y < disp.rows; ++y)
      for (int x = 0; x < disp.cols; ++x) {
        float g = gt[std::size_t(y) * disp.cols + x];
        if (!std::isfinite(g) || g <= 0) continue;
        double e = std::abs(double(disp.at<float>(y, x)) - g);
        abs_sum += e;
        ++n;
        if (e > 1) ++b1;
        if (e > 2) ++b2;
        if (e > 3) ++b3;
        if (e > 3 && e / g > 0.05) ++d1;
      }
  }
  double epe() const { return abs_sum / n; }
  double frac(long k) const { return double(k) / double(n); }
};

bool close(double got, double want) { return got == want || std::abs(got - want) <= 1e-6 * std::abs(want); }

void check_ref(const std::vector<std::string>& f, std::size_t at, const Ref& r) {
  INFO("csv fields from " << at);
  REQUIRE(f.size() >= at + 6);
  CHECK(close(std::stod(f[at]), r.epe()));
  CHECK(close(std::stod(f[at + 1]), r.frac(r.d1)));
  CHECK(close(std::stod(f[at + 2]), r.frac(r.b1)));
  CHECK(close(std::stod(f[at + 3]), r.frac(r.b2)));
  CHECK(close(std::stod(f[at + 4]), r.frac(r.b3)));
  CHECK(std::stol(f[at + 5]) == r.n);
}

void check_ref(const nlohmann::json& j, const Ref& r) {
  INFO(j.dump());
  CHECK(close(j.at("epe").get<double>(), r.epe()));
  CHECK(close(j.at("d1").get<double>(), r.frac(r.d1)));
  CHECK(close(j.at("bad1").get<double>(), r.frac(r.b1)));
  CHECK(close(j.at("bad2").get<double>(), r.frac(r.b2)));
  CHECK(close(j.at("bad3").get<double>(), r.frac(r.b3)));
  CHECK(j.at("count").get<long>() == r.n);
}

// name -> fields of out-dir/eval.csv (names here have no commas)
std::map<std::string, std::vector<std::string>> read_csv(const fs::path& p) {
  std::map<std::string, std::vector<std::string>> rows;
  std::istringstream in(slurp(p));
  std::string line;
  std::getline(in, line);
  CHECK(line.rfind("name,width,height,seconds,epe,d1,bad1,bad2,bad3,count,noc_epe", 0) == 0);
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::string cell;
    std::istringstream ls(line);
    while (std::getline(ls, cell, ',')) f.push_back(cell);
    if (!line.empty() && line.back() == ',') f.push_back("");
    rows[f.at(0)] = f;
  }
  return rows;
}

// Synthetic ground truth: a ramp 4 + x/16 + y/32 (exact in uint16/256), optionally with a block of
// invalid pixels (rows 0..49, cols 0..99) set to `invalid`.
std::vector<float> ramp(bool with_invalid, float invalid) {
  std::vector<float> g(std::size_t(kH) * kW);
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) g[std::size_t(y) * kW + x] = 4.f + x / 16.f + y / 32.f;
  if (with_invalid)
    for (int y = 0; y < 50; ++y)
      for (int x = 0; x < 100; ++x) g[std::size_t(y) * kW + x] = invalid;
  return g;
}
std::vector<float> constant(float v, bool with_invalid, float invalid) {
  std::vector<float> g(std::size_t(kH) * kW, v);
  if (with_invalid)
    for (int y = 0; y < 50; ++y)
      for (int x = 0; x < 100; ++x) g[std::size_t(y) * kW + x] = invalid;
  return g;
}
// Non-occluded GT: gt with cols 250.. also invalid (0).
std::vector<float> noc_of(std::vector<float> g) {
  for (int y = 0; y < kH; ++y)
    for (int x = 250; x < kW; ++x) g[std::size_t(y) * kW + x] = 0.f;
  return g;
}

void write_kitti_png(const fs::path& p, const std::vector<float>& g) {
  fs::create_directories(p.parent_path());
  cv::Mat u16(kH, kW, CV_16U);
  for (int i = 0; i < kH * kW; ++i) u16.at<uint16_t>(i / kW, i % kW) = uint16_t(std::lround(g[std::size_t(i)] * 256.f));
  REQUIRE(cv::imwrite(p.string(), u16));
}
void write_pfm(const fs::path& p, const std::vector<float>& g) {
  fs::create_directories(p.parent_path());
  io::write_pfm(p.string(), kH, kW, g.data());
}
void write_pair(const fs::path& l, const fs::path& r) {
  fs::create_directories(l.parent_path());
  fs::create_directories(r.parent_path());
  REQUIRE(cv::imwrite(l.string(), cv::imread(kLeft, cv::IMREAD_COLOR)));
  REQUIRE(cv::imwrite(r.string(), cv::imread(kRight, cv::IMREAD_COLOR)));
}
void write_calib(const fs::path& p, const std::string& baseline = "baseline=193.001", bool with_ndisp = true) {
  std::ofstream f(p);
  f << "cam0=[3979.911 0 1244.772; 0 3979.911 1019.507; 0 0 1]\ncam1=[3979.911 0 1369.115; 0 3979.911 1019.507; 0 0 1]\n"
    << "doffs=124.343\n" << baseline << "\nwidth=300\nheight=250\n" << (with_ndisp ? "ndisp=70\n" : "")
    << "isint=0\nvmin=23\nvmax=61\ndyavg=0\ndymax=0\n";
}

struct Expected {
  std::map<std::string, Ref> all, noc;
  Ref pooled_all, pooled_noc;
  void add(const std::string& name, const std::vector<float>& gt, const std::vector<float>* noc = nullptr) {
    all[name].add(net_disparity(), gt);
    pooled_all.add(net_disparity(), gt);
    if (noc) {
      this->noc[name].add(net_disparity(), *noc);
      pooled_noc.add(net_disparity(), *noc);
    }
  }
};

// KITTI: two frames, the first with invalid pixels, and an _11 frame that must be ignored.
Expected make_kitti(const fs::path& base, const char* l, const char* r, const char* occ, const char* noc) {
  Expected e;
  std::vector<float> g0 = constant(20.f, true, 0.f), g1 = ramp(false, 0.f);
  std::vector<float> n0 = noc_of(g0), n1 = noc_of(g1);
  for (auto [name, g, n] : {std::tuple{"000000_10", &g0, &n0}, std::tuple{"000001_10", &g1, &n1}}) {
    write_pair(base / l / (std::string(name) + ".png"), base / r / (std::string(name) + ".png"));
    write_kitti_png(base / occ / (std::string(name) + ".png"), *g);
    write_kitti_png(base / noc / (std::string(name) + ".png"), *n);
    e.add(name, *g, n);
  }
  fs::copy_file(kLeft, base / l / "000000_11.png");
  return e;
}

void check_run(const Result& r, const TempDir& t, const Expected& e, bool has_noc) {
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  REQUIRE(r.code == 0);
  CHECK(r.err.empty());
  auto rows = read_csv(t.path / "out" / "eval.csv");
  CHECK(rows.size() == e.all.size());
  for (auto& [name, ref] : e.all) {
    INFO("sample " << name);
    REQUIRE(rows.count(name) == 1);
    check_ref(rows[name], 4, ref);
    if (has_noc && e.noc.count(name))
      check_ref(rows[name], 10, e.noc.at(name));
    else
      CHECK(rows[name].at(10).empty());
    CHECK(fs::is_regular_file(t.path / "out" / "error_maps" / (name + ".png")));
  }
  auto j = nlohmann::json::parse(slurp(t / "summary.json"));
  check_ref(j.at("all"), e.pooled_all);
  if (has_noc)
    check_ref(j.at("noc"), e.pooled_noc);
  else
    CHECK(j.at("noc").is_null());
  CHECK(j.at("evaluated").get<int>() == int(e.all.size()));
  CHECK(j.at("skipped").empty());
  CHECK(r.out.find("Summary: ") != std::string::npos);
}

}  // namespace

TEST_CASE("eval metrics on hand-made arrays", "[eval]") {
  // valid: the first six; errors 0.5, 2.5, 3.5, 4.0, 3.0 (exactly 3 is not bad-3), 3.75
  cv::Mat gt = (cv::Mat_<float>(1, 9) << 1, 2, 10, 100, 10, 70, kInf, 0, -1);
  cv::Mat d = (cv::Mat_<float>(1, 9) << 1.5f, 4.5f, 13.5f, 104, 13, 73.75f, 5, 5, 5);
  eval::Metrics m = eval::compute_metrics(d, gt);
  CHECK(m.count == 6);
  CHECK(m.epe == Approx(17.25 / 6));
  CHECK(m.bad1 == Approx(5.0 / 6));
  CHECK(m.bad2 == Approx(5.0 / 6));
  CHECK(m.bad3 == Approx(3.0 / 6));
  CHECK(m.d1 == Approx(2.0 / 6));  // 3.5 px at gt 10 and 3.75 px at gt 70 (> 3.5); not 4 px at gt 100 (< 5)

  cv::Mat nan_gt = (cv::Mat_<float>(1, 2) << std::nanf(""), 0);
  eval::Metrics empty = eval::compute_metrics(cv::Mat::zeros(1, 2, CV_32F), nan_gt);
  CHECK(empty.count == 0);
  CHECK(std::isnan(empty.epe));
  CHECK(std::isnan(empty.d1));

  // pooling adds pixels, not per-image means
  eval::MetricsAccumulator a, b;
  a.add(d, gt);
  cv::Mat g2 = (cv::Mat_<float>(1, 1) << 50.f), d2 = (cv::Mat_<float>(1, 1) << 50.f);
  b.add(d2, g2);
  a.add(b);
  eval::Metrics p = a.finish();
  CHECK(p.count == 7);
  CHECK(p.epe == Approx(17.25 / 7));
  CHECK(p.d1 == Approx(2.0 / 7));

  try {
    eval::compute_metrics(cv::Mat::zeros(2, 2, CV_32F), cv::Mat::zeros(2, 3, CV_32F));
    FAIL("size mismatch accepted");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::InvalidArgument);
  }
}

TEST_CASE("eval datasets: calib.txt, KITTI PNG decoding, names", "[eval]") {
  TempDir t;
  write_calib(t.path / "calib.txt");
  auto c = eval::read_middlebury_calib(t / "calib.txt");
  CHECK(c.focal == 3979.911);
  CHECK(c.cx == 1244.772);
  CHECK(c.doffs == 124.343);
  CHECK(c.baseline == 193.001);
  CHECK(c.width == 300);
  CHECK(c.height == 250);
  CHECK(c.ndisp == 70);

  write_kitti_png(t.path / "d.png", ramp(true, 0.f));
  cv::Mat d = eval::read_kitti_disparity(t / "d.png");
  CHECK(d.at<float>(0, 0) == 0.f);
  CHECK(d.at<float>(100, 200) == 4.f + 200 / 16.f + 100 / 32.f);
  REQUIRE(cv::imwrite(t / "u8.png", cv::Mat(4, 4, CV_8U, cv::Scalar(3))));
  try {
    eval::read_kitti_disparity(t / "u8.png");
    FAIL("8-bit PNG accepted as KITTI disparity");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::BadImage);
  }
  // Middlebury 2014 full-size scenes name the GT disp0.pfm; a scene without im1.png is listed as missing it.
  fs::path mb = t.path / "mb";
  fs::create_directories(mb / "Full");
  fs::create_directories(mb / "Half");
  fs::create_directories(mb / "not_a_scene");
  for (auto f : {"im0.png", "im1.png", "disp0.pfm"}) std::ofstream(mb / "Full" / f) << "x";
  std::ofstream(mb / "Half" / "im0.png") << "x";
  auto ms = eval::list_samples(eval::Dataset::Middlebury, mb.string());
  REQUIRE(ms.size() == 2);
  CHECK(ms[0].name == "Full");
  CHECK(ms[0].gt == (mb / "Full" / "disp0.pfm").string());
  CHECK(ms[0].missing.empty());
  CHECK(ms[0].gt_noc.empty());
  CHECK(ms[1].name == "Half");
  REQUIRE(ms[1].missing.size() == 2);
  CHECK_THAT(ms[1].missing[0], Catch::StartsWith("right image"));
  CHECK_THAT(ms[1].missing[1], Catch::StartsWith("ground truth"));

  // KITTI's testing split has no ground truth folder: one clear error, not a skip per image.
  fs::create_directories(t.path / "k" / "testing" / "image_2");
  fs::create_directories(t.path / "k" / "testing" / "image_3");
  try {
    eval::list_samples(eval::Dataset::Kitti2015, (t.path / "k" / "testing").string());
    FAIL("a KITTI folder without disp_occ_0 accepted");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::Io);
    CHECK_THAT(e.what(), Catch::Contains("disp_occ_0") && Catch::Contains("no ground truth"));
  }
  CHECK_THROWS_AS(eval::list_samples(eval::Dataset::SceneFlow, (t.path / "nowhere").string()), Error);

  CHECK_THROWS_AS(eval::parse_dataset("kitti"), Error);
  CHECK(std::string(eval::dataset_name(eval::parse_dataset("sceneflow"))) == "sceneflow");
}

TEST_CASE("eval kitti2015 layout: per-image and pooled metrics match the test's own", "[eval]") {
  TempDir t;
  fs::path base = t.path / "kitti" / "training";
  Expected e = make_kitti(base, "image_2", "image_3", "disp_occ_0", "disp_noc_0");
  Result r = run(eval_args("kitti2015", (t.path / "kitti").string(), t / "out", t / "summary.json"));
  check_run(r, t, e, true);
  CHECK(r.out.find("000000_11") == std::string::npos);
}

TEST_CASE("eval --limit evaluates the first N samples in name order", "[eval]") {
  TempDir t;
  Expected e = make_kitti(t.path / "training", "image_2", "image_3", "disp_occ_0", "disp_noc_0");
  Result r = run(eval_args("kitti2015", t.path.string(), t / "out", "") + " --limit 1");
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("1 of 2 samples") != std::string::npos);
  auto rows = read_csv(t.path / "out" / "eval.csv");
  REQUIRE(rows.size() == 1);
  check_ref(rows["000000_10"], 4, e.all["000000_10"]);
}

TEST_CASE("eval sceneflow layout", "[eval]") {
  TempDir t;
  fs::path root = t.path / "sf";
  Expected e;
  // g0 = the network's own disparity plus -6..6 px across the width: errors spread over the bad-1/2/3
  // thresholds (where the offset makes it <= 0 the pixel is invalid); g1 constant with an inf block.
  std::vector<float> g0(std::size_t(kH) * kW), g1 = constant(12.5f, true, kInf);
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) g0[std::size_t(y) * kW + x] = net_disparity().at<float>(y, x) - 6.f + 12.f * (x + 0.5f) / kW;
  write_pair(root / "frames_cleanpass/TRAIN/A/0000/left/0006.png", root / "frames_cleanpass/TRAIN/A/0000/right/0006.png");
  write_pfm(root / "disparity/TRAIN/A/0000/left/0006.pfm", g0);
  write_pair(root / "frames_cleanpass/TRAIN/B/0001/left/0007.png", root / "frames_cleanpass/TRAIN/B/0001/right/0007.png");
  write_pfm(root / "disparity/TRAIN/B/0001/left/0007.pfm", g1);
  e.add("TRAIN/A/0000/0006", g0);
  e.add("TRAIN/B/0001/0007", g1);
  Result r = run(eval_args("sceneflow", root.string(), t / "out", t / "summary.json"));
  INFO(r.out << r.err);
  REQUIRE(r.code == 0);
  auto rows = read_csv(t.path / "out" / "eval.csv");
  for (auto& [name, ref] : e.all) {
    INFO(name);
    REQUIRE(rows.count(name) == 1);
    check_ref(rows[name], 4, ref);
    CHECK(rows[name].at(10).empty());
    std::string flat = name;
    std::replace(flat.begin(), flat.end(), '/', '_');
    CHECK(fs::is_regular_file(t.path / "out" / "error_maps" / (flat + ".png")));
  }
  auto j = nlohmann::json::parse(slurp(t / "summary.json"));
  check_ref(j.at("all"), e.pooled_all);
  CHECK(j.at("noc").is_null());
  CHECK(r.out.find("noc  n/a") != std::string::npos);
}

// KITTI 2012, rooted at its training folder, with a third frame whose right image is missing: it is
// named, the other two are still evaluated and written, and the exit code is 3.
TEST_CASE("eval kitti2012 layout: a missing right image is named, the others evaluated, exit 3", "[eval]") {
  TempDir t;
  fs::path base = t.path / "training";
  Expected e = make_kitti(base, "colored_0", "colored_1", "disp_occ", "disp_noc");
  fs::copy_file(kLeft, base / "colored_0" / "000002_10.png");
  write_kitti_png(base / "disp_occ" / "000002_10.png", ramp(false, 0.f));
  write_kitti_png(base / "disp_noc" / "000002_10.png", ramp(false, 0.f));
  Result r = run(eval_args("kitti2012", base.string(), t / "out", t / "summary.json"));
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  CHECK(r.code == 3);
  CHECK(lines(r.err) == 1);
  CHECK(r.err.find("1 of 3 samples skipped") != std::string::npos);
  CHECK(r.err.find("000002_10") != std::string::npos);
  CHECK(r.out.find("[3/3] 000002_10: skipped: missing right image '" + (base / "colored_1" / "000002_10.png").string() + "'") !=
        std::string::npos);
  // listed again at the end, after the summary
  std::size_t summary = r.out.find("Summary: "), listed = r.out.find("Skipped (1):");
  REQUIRE(summary != std::string::npos);
  REQUIRE(listed != std::string::npos);
  CHECK(listed > summary);
  CHECK(r.out.find("000002_10", listed) != std::string::npos);
  auto rows = read_csv(t.path / "out" / "eval.csv");
  REQUIRE(rows.size() == 2);
  for (auto& [name, ref] : e.all) {
    INFO(name);
    REQUIRE(rows.count(name) == 1);
    check_ref(rows[name], 4, ref);
    check_ref(rows[name], 10, e.noc.at(name));
  }
  auto j = nlohmann::json::parse(slurp(t / "summary.json"));
  check_ref(j.at("all"), e.pooled_all);
  check_ref(j.at("noc"), e.pooled_noc);
  CHECK(j.at("evaluated").get<int>() == 2);
  REQUIRE(j.at("skipped").size() == 1);
  CHECK(j.at("skipped")[0].at("name") == "000002_10");
}

TEST_CASE("eval: a malformed calib.txt or a bad option is a one-line error naming the file and the key", "[eval]") {
  TempDir t;
  fs::path root = t.path / "mb";
  write_pair(root / "S/im0.png", root / "S/im1.png");
  write_pfm(root / "S/disp0GT.pfm", ramp(false, 0.f));
  for (auto [calib, key] : {std::pair{"baseline=abc", "'baseline' is not a number"}, std::pair{"", "'ndisp' is missing"}}) {
    if (*calib)
      write_calib(root / "S/calib.txt", calib);
    else
      write_calib(root / "S/calib.txt", "baseline=193.001", false);
    Result r = run(eval_args("middlebury", root.string(), t / "out", ""));
    INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
    CHECK(r.code == 3);
    CHECK(lines(r.err) == 1);
    CHECK(r.err.find((root / "S" / "calib.txt").string()) != std::string::npos);
    CHECK(r.err.find(key) != std::string::npos);
    CHECK(r.out.empty());  // failed before the model was loaded
    CHECK(!fs::exists(t.path / "out" / "eval.csv"));
  }
  write_calib(root / "S/calib.txt");
  std::string args = eval_args("middlebury", root.string(), "", "");
  args.replace(args.find("--max-disparity 64"), 18, "--max-disparity 40");
  Result d40 = run(args);
  INFO("stderr: " << d40.err);
  CHECK(d40.code == 3);
  CHECK(lines(d40.err) == 1);
  CHECK(d40.err.find("multiple of 16") != std::string::npos);
  CHECK(d40.out.find("skipped") == std::string::npos);
  Result help = run("eval --help");
  CHECK(help.code == 0);
  CHECK(help.out.find("Example: psmnet-cl eval") != std::string::npos);
  Result bad = run("eval --dataset kitti --root . --weights x");
  CHECK(bad.code == 2);
  CHECK(lines(bad.err) == 1);
}

// Middlebury: SceneA has synthetic GT with an invalid (inf) block and a mask0nocc.png marking cols 250..
// occluded; Motorcycle is the crop with its real ground truth (inf = unknown) and no mask. The CLI's
// printed EPE / bad-2 for Motorcycle must match the test's own computation.
TEST_CASE("eval middlebury layout: mask0nocc.png noc, and the Motorcycle crop with its real ground truth", "[eval]") {
  std::vector<float> gm = io::read_pfm(kMotorcycleGt).data;
  REQUIRE(gm.size() == std::size_t(kH) * kW);
  std::error_code ec;
  const std::string npy = std::string(PSMNET_SHARED_FIXTURES) + "/motorcycle_gt_disp.npy";
  if (fs::is_regular_file(npy, ec)) {  // the committed crop is rows 100..349, cols 200..499 of the fixture
    io::FloatArray full = io::read_npy(npy);
    REQUIRE(full.shape == std::vector<int>{500, 741});
    long same = 0;
    for (int y = 0; y < kH; ++y)
      for (int x = 0; x < kW; ++x) {
        float a = gm[std::size_t(y) * kW + x], b = full.data[std::size_t(y + 100) * 741 + x + 200];
        same += a == b || (std::isinf(a) && std::isinf(b));
      }
    CHECK(same == long(kH) * kW);
  }
  TempDir t;
  fs::path root = t.path / "mb";
  Expected e;
  std::vector<float> ga = constant(30.f, true, kInf);
  write_pair(root / "SceneA/im0.png", root / "SceneA/im1.png");
  write_pfm(root / "SceneA/disp0GT.pfm", ga);
  cv::Mat mask(kH, kW, CV_8U, cv::Scalar(255));
  mask.colRange(250, kW).setTo(128);
  REQUIRE(cv::imwrite((root / "SceneA/mask0nocc.png").string(), mask));
  write_calib(root / "SceneA/calib.txt");
  write_pair(root / "Motorcycle/im0.png", root / "Motorcycle/im1.png");
  fs::copy_file(kMotorcycleGt, root / "Motorcycle/disp0GT.pfm");
  write_calib(root / "Motorcycle/calib.txt");
  std::vector<float> na = noc_of(ga);
  e.add("SceneA", ga, &na);
  e.add("Motorcycle", gm);
  Result r = run(eval_args("middlebury", root.string(), t / "out", t / "summary.json"));
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  REQUIRE(r.code == 0);
  CHECK(r.err.empty());
  auto rows = read_csv(t.path / "out" / "eval.csv");
  REQUIRE(rows.size() == 2);
  check_ref(rows["SceneA"], 4, e.all["SceneA"]);
  check_ref(rows["SceneA"], 10, e.noc["SceneA"]);
  check_ref(rows["Motorcycle"], 4, e.all["Motorcycle"]);
  CHECK(rows["Motorcycle"].at(10).empty());
  CHECK(fs::is_regular_file(t.path / "out" / "error_maps" / "Motorcycle.png"));
  auto j = nlohmann::json::parse(slurp(t / "summary.json"));
  check_ref(j.at("all"), e.pooled_all);
  check_ref(j.at("noc"), e.pooled_noc);  // over the scenes that have a mask

  // the printed per-image line (names sorted: Motorcycle first) and summary rows
  const Ref& ref = e.all["Motorcycle"];
  CHECK(ref.n > 60000);  // most of the crop has ground truth
  CHECK(r.out.find("note: 2 scene(s) have calib.txt ndisp above --max-disparity 64 (up to 70)") != std::string::npos);
  std::smatch m;
  REQUIRE(std::regex_search(r.out, m, std::regex(R"(\[1/2\] Motorcycle 300x250 all: EPE ([0-9.]+) D1 ([0-9.]+)% bad-1 ([0-9.]+)% bad-2 ([0-9.]+)%)")));
  double epe = std::stod(m[1]), bad2 = std::stod(m[4]);
  CHECK(std::isfinite(epe));
  CHECK(std::isfinite(bad2));
  CHECK(std::abs(epe - ref.epe()) <= 0.5e-4 + 1e-9);              // printed with 4 decimals
  CHECK(std::abs(bad2 - 100 * ref.frac(ref.b2)) <= 0.5e-3 + 1e-9);  // a percentage with 3 decimals
  const Ref& all = e.pooled_all;
  REQUIRE(std::regex_search(r.out, m, std::regex(R"(\n  all +([0-9.]+) +([0-9.]+)% +([0-9.]+)% +([0-9.]+)% +([0-9.]+)% +([0-9]+)\n)")));
  CHECK(std::abs(std::stod(m[1]) - all.epe()) <= 0.5e-4 + 1e-9);
  CHECK(std::abs(std::stod(m[2]) - 100 * all.frac(all.d1)) <= 0.5e-3 + 1e-9);
  CHECK(std::abs(std::stod(m[4]) - 100 * all.frac(all.b2)) <= 0.5e-3 + 1e-9);
  CHECK(std::stol(m[6]) == all.n);
  REQUIRE(std::regex_search(r.out, m, std::regex(R"(\n  noc +([0-9.]+) )")));
  CHECK(std::abs(std::stod(m[1]) - e.pooled_noc.epe()) <= 0.5e-4 + 1e-9);
  WARN("Motorcycle crop, test checkpoint, D=64: EPE " << ref.epe() << " bad-2 " << 100 * ref.frac(ref.b2) << "%");
}

// A full disk while writing error maps (PSMNET_INJECT_ENOSPC makes every error_maps/ write fail with
// ENOSPC; a test cannot fill a real disk without privileges): the evaluation goes on, the summary,
// eval.csv and JSON hold every sample, the failure is named, exit 3.
TEST_CASE("eval with a full output folder keeps its summary, CSV and JSON", "[eval]") {
  TempDir t;
  Expected e = make_kitti(t.path / "training", "image_2", "image_3", "disp_occ_0", "disp_noc_0");
  Result r = psmnet::test::run_cli(eval_args("kitti2015", t.path.string(), t / "out", t / "summary.json"),
                                   "PSMNET_INJECT_ENOSPC=error_maps/");
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  CHECK(r.code == 3);
  CHECK(lines(r.err) == 1);
  CHECK(r.err.find("2 error map(s) not written") != std::string::npos);
  CHECK(r.err.find("No space left on device") != std::string::npos);
  CHECK(r.out.find("[2/2] 000001_10 300x250 all: EPE") != std::string::npos);  // evaluated after the failure
  CHECK(r.out.find("Summary: kitti2015, 2 evaluated, 0 skipped") != std::string::npos);
  auto rows = read_csv(t.path / "out" / "eval.csv");
  REQUIRE(rows.size() == 2);
  for (auto& [name, ref] : e.all) {
    INFO(name);
    check_ref(rows[name], 4, ref);
    check_ref(rows[name], 10, e.noc.at(name));
  }
  auto j = nlohmann::json::parse(slurp(t / "summary.json"));
  check_ref(j.at("all"), e.pooled_all);
  check_ref(j.at("noc"), e.pooled_noc);
  CHECK(fs::is_empty(t.path / "out" / "error_maps"));  // no map, no temporary
}

// One Middlebury scene with a bad calib.txt is skipped (named, listed at the end, exit 3); the others are
// evaluated.
TEST_CASE("eval middlebury: one scene with a bad calib.txt is skipped, not the run", "[eval]") {
  TempDir t;
  fs::path root = t.path / "mb";
  write_pair(root / "Bad/im0.png", root / "Bad/im1.png");
  write_pfm(root / "Bad/disp0GT.pfm", ramp(false, 0.f));
  write_calib(root / "Bad/calib.txt", "baseline=abc");
  write_pair(root / "Good/im0.png", root / "Good/im1.png");
  std::vector<float> g = ramp(true, kInf);
  write_pfm(root / "Good/disp0GT.pfm", g);
  write_calib(root / "Good/calib.txt");
  Expected e;
  e.add("Good", g);
  Result r = run(eval_args("middlebury", root.string(), t / "out", t / "summary.json"));
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  CHECK(r.code == 3);
  CHECK(lines(r.err) == 1);
  CHECK(r.err.find("1 of 2 samples skipped") != std::string::npos);
  CHECK(r.err.find("Bad") != std::string::npos);
  const std::string why = "[1/2] Bad: skipped: calibration '" + (root / "Bad" / "calib.txt").string() + "'";
  CHECK(r.out.find(why) != std::string::npos);
  CHECK(r.out.find("'baseline' is not a number") != std::string::npos);
  std::size_t listed = r.out.find("Skipped (1):");
  REQUIRE(listed != std::string::npos);
  CHECK(r.out.find("  Bad: calibration", listed) != std::string::npos);
  auto rows = read_csv(t.path / "out" / "eval.csv");
  REQUIRE(rows.size() == 1);
  check_ref(rows["Good"], 4, e.all["Good"]);
  auto j = nlohmann::json::parse(slurp(t / "summary.json"));
  check_ref(j.at("all"), e.pooled_all);
  CHECK(j.at("skipped")[0].at("name") == "Bad");
}

namespace {
bool w_complete(const std::string& path) { return nlohmann::json::parse(slurp(path)).at("complete") == true; }
}  // namespace

// Shards of a 3-frame KITTI set (0/2 = frames 0 and 2, 1/2 = frame 1) merged by eval-merge give one
// unsharded run's counts exactly and its EPE and rates within 1e-9 relative.
TEST_CASE("eval --shard and eval-merge equal the unsharded eval", "[eval][shard]") {
  TempDir t;
  fs::path base = t.path / "training";
  Expected e = make_kitti(base, "image_2", "image_3", "disp_occ_0", "disp_noc_0");
  write_pair(base / "image_2/000002_10.png", base / "image_3/000002_10.png");
  write_kitti_png(base / "disp_occ_0/000002_10.png", constant(9.f, false, 0.f));
  write_kitti_png(base / "disp_noc_0/000002_10.png", constant(9.f, false, 0.f));
  const std::string root = t.path.string();
  Result whole = run(eval_args("kitti2015", root, "", t / "whole.json"));
  // Both shards into one --out-dir; shard 1 names the root another way (the same folder by identity).
  Result s0 = run(eval_args("kitti2015", root, t / "out", t / "s0.json") + " --shard 0/2");
  Result s1 = psmnet::test::run_cli(eval_args("kitti2015", root + "/./training/..", t / "out", t / "s1.json") +
                                        " --shard auto --shard-count 2",
                                    "JOB_COMPLETION_INDEX=1");
  INFO("whole:\n" << whole.out << whole.err << "\ns0:\n" << s0.out << s0.err << "\ns1:\n" << s1.out << s1.err);
  REQUIRE(whole.code == 0);
  REQUIRE(s0.code == 0);
  REQUIRE(s1.code == 0);
  CHECK(s0.out.find("shard 0/2: 2 of 3") != std::string::npos);
  auto j0 = nlohmann::json::parse(slurp(t / "s0.json")), j1 = nlohmann::json::parse(slurp(t / "s1.json"));
  CHECK(j0.at("images").size() == 2);
  CHECK(j0.at("images")[1].at("name") == "000002_10");
  CHECK(j1.at("images").size() == 1);
  CHECK(j1.at("images")[0].at("name") == "000001_10");
  // What makes shards comparable is recorded: the root by identity, the checkpoint by content.
  CHECK(j0.at("root_canonical") == fs::canonical(t.path).string());
  CHECK(j1.at("root_canonical") == j0.at("root_canonical"));
  CHECK(j0.at("weights_sha256") == "b36a53f1dcc4d61023a323b67cf8a672671a593e4f0d87e08df344bbf7af25b8");  // sha256sum
  CHECK(j0.at("architecture") == "stackhourglass");
  CHECK(j0.at("precision") == "fp32");
  CHECK(j0.at("limit").is_null());
  CHECK(j0.at("dataset_samples") == 3);
  CHECK(j0.at("complete") == false);
  CHECK(w_complete(t / "whole.json"));
  CHECK(j0.at("psmnet_cl_version").get<std::string>().size() > 0);
  // Shards sharing an --out-dir keep their own CSV (a shared eval.csv kept only the last shard's rows).
  CHECK_FALSE(fs::exists(t.path / "out" / "eval.csv"));
  CHECK(read_csv(t.path / "out" / "eval.shard-0-of-2.csv").size() == 2);
  CHECK(read_csv(t.path / "out" / "eval.shard-1-of-2.csv").size() == 1);
  CHECK(read_csv(t.path / "out" / "eval.shard-1-of-2.csv").count("000001_10") == 1);
  for (const char* n : {"000000_10", "000001_10", "000002_10"})
    CHECK(fs::is_regular_file(t.path / "out" / "error_maps" / (std::string(n) + ".png")));

  Result m = run("eval-merge '" + (t / "s1.json") + "' '" + (t / "s0.json") + "' --json '" + (t / "merged.json") + "'");
  INFO("merge:\n" << m.out << m.err);
  REQUIRE(m.code == 0);
  auto w = nlohmann::json::parse(slurp(t / "whole.json")), g = nlohmann::json::parse(slurp(t / "merged.json"));
  for (const char* part : {"all", "noc"}) {
    INFO(part);
    CHECK(g.at(part).at("count") == w.at(part).at("count"));
    for (const char* k : {"epe", "d1", "bad1", "bad2", "bad3"}) {
      INFO(k);
      const double a = g.at(part).at(k).get<double>(), b = w.at(part).at(k).get<double>();
      CHECK(std::abs(a - b) <= 1e-9 * std::abs(b));
    }
    for (const char* k : {"count", "d1", "bad1", "bad2", "bad3"}) CHECK(g.at("sums").at(part).at(k) == w.at("sums").at(part).at(k));
  }
  CHECK(g.at("evaluated") == 3);
  CHECK(g.at("images").size() == 3);
  // and both equal the test's own pooled metrics over the three frames
  Expected all3 = e;
  all3.add("000002_10", constant(9.f, false, 0.f), nullptr);
  std::vector<float> c9 = constant(9.f, false, 0.f);
  all3.pooled_noc.add(net_disparity(), c9);
  check_ref(g.at("all"), all3.pooled_all);
  check_ref(g.at("noc"), all3.pooled_noc);
  CHECK(m.out.find("Summary: kitti2015, 3 evaluated, 0 skipped") != std::string::npos);

  // A shard given twice, or shards of different runs, are refused naming the file.
  Result twice = run("eval-merge '" + (t / "s0.json") + "' '" + (t / "s0.json") + "'");
  CHECK(twice.code == 3);
  CHECK(lines(twice.err) == 1);
  CHECK(twice.err.find("shard 0/2 is given twice") != std::string::npos);
  Result mixed = run("eval-merge '" + (t / "s0.json") + "' '" + (t / "whole.json") + "'");
  CHECK(mixed.code == 3);
  CHECK(mixed.err.find("whole.json") != std::string::npos);
  CHECK(g.at("complete") == true);
  CHECK(g.at("missing_shards").empty());

  // A missing shard is an error unless --allow-partial, which marks the result incomplete.
  psmnet::test::expect_cli_error("eval-merge '" + (t / "s0.json") + "' --json '" + (t / "part.json") + "'", 3,
                                 "shard(s) 1 of 2 not given: the 1 given cover 2 of 3 samples", t / "part.json");
  Result partial = run("eval-merge '" + (t / "s0.json") + "' --allow-partial --json '" + (t / "part.json") + "'");
  INFO(partial.out << partial.err);
  REQUIRE(partial.code == 0);
  auto p = nlohmann::json::parse(slurp(t / "part.json"));
  CHECK(p.at("complete") == false);
  CHECK(p.at("missing_shards") == nlohmann::json::array({1}));
  CHECK(p.at("samples") == 2);
  CHECK(partial.out.find("note: shard(s) 1 of 2 not given (--allow-partial)") != std::string::npos);
  // ... and a partial result cannot pass for a whole run later.
  psmnet::test::expect_cli_error("eval-merge '" + (t / "part.json") + "'", 3, "'samples' is 2, but shard 0/1 of 3 samples holds 3");

  // Hand-edited, corrupt or foreign shards: one line naming the file and the field, exit 3, nothing written.
  const std::string text0 = slurp(t / "s0.json"), text1 = slurp(t / "s1.json");
  auto refused = [&](const std::string& text, const std::string& phrase, bool edit_shard_1 = false) {
    const std::string bad = t / "bad.json", out = t / "bad_out.json";
    { std::ofstream(bad, std::ios::binary) << text; }
    const std::string other = edit_shard_1 ? t / "s0.json" : t / "s1.json";
    Result r = psmnet::test::expect_cli_error("eval-merge '" + other + "' '" + bad + "' --json '" + out + "'", 3, phrase, out);
    CHECK(r.err.find("bad.json") != std::string::npos);
    CHECK(r.err.find("json.exception") == std::string::npos);
  };
  auto edited = [&](auto edit, bool shard_1 = false) {
    nlohmann::json j = nlohmann::json::parse(shard_1 ? text1 : text0);
    edit(j);
    return j.dump(2);
  };
  using J = nlohmann::json;
  refused(edited([](J& j) { j["sums"]["all"]["bad1"] = 1000000000; }), "'sums.all.bad1' is 1000000000, more than its 'count'");
  refused(edited([](J& j) { j["sums"]["all"]["count"] = -5; }), "'sums.all.count' is -5, not a whole number from 0 to");
  refused(edited([](J& j) { j["sums"]["all"]["abs_sum"] = 1e308; }), "'sums.all.abs_sum' is 1e+308, more than");
  refused(edited([](J& j) { j["sums"]["all"]["abs_sum"] = -1.0; }), "'sums.all.abs_sum' is -1.0, not a finite number >= 0");
  refused(edited([](J& j) { j["evaluated"] = -3; }), "'evaluated' is -3, not a whole number");
  {
    std::string big = edited([](J& j) { j["sums"]["all"]["count"] = 123456789123; });
    big.replace(big.find("123456789123"), 12, "18446744073709551621");  // 2^64 + 5
    refused(big, "'sums.all.count' is 1.8446744073709552e+19, not a whole number");
  }
  refused(edited([](J& j) { j["sums"]["all"]["count"] = 2.5; }), "'sums.all.count' is 2.5, not a whole number");
  refused(edited([](J& j) { j["sums"]["noc"]["count"] = j["sums"]["all"]["count"].get<long>() + 1; }),
          "'sums.noc.count' is");
  refused(edited([](J& j) { j["sums"]["with_noc"] = 99; }), "'sums.with_noc' is 99, more than 'evaluated' 2");
  refused(edited([](J& j) { j["images"] = J::array(); }), "'images' has 0 entries, but 'evaluated' is 2");
  refused(edited([](J& j) { j["images"][0]["all"]["count"] = 7; }), "but its images' counts add up to");
  refused(edited([](J& j) { j["images"][0]["name"] = "000002_10"; }), "sample '000002_10' is also in");
  refused(edited([](J& j) { j["images"][0]["name"] = "000000_10"; }, true), "sample '000000_10' is also in", true);
  refused(edited([](J& j) { j["samples"] = 3; }), "'samples' is 3, but shard 0/2 of 3 samples holds 2");
  refused(edited([](J& j) { j["dataset_samples"] = 4; }), "its 'dataset_samples' 4 differs from 3");
  refused(edited([](J& j) { j["precision"] = "fp16-storage"; }), "its 'precision' \"fp16-storage\" differs from \"fp32\"");
  refused(edited([](J& j) { j["architecture"] = "basic"; }), "its 'architecture' \"basic\" differs from \"stackhourglass\"");
  refused(edited([](J& j) { j["weights_sha256"] = std::string(64, '0'); }), "its 'weights_sha256' \"0000");
  refused(edited([](J& j) { j["limit"] = 1; }), "its 'limit' 1 differs from null");
  refused(edited([](J& j) { j["root_canonical"] = "/elsewhere/kitti"; }), "its 'root_canonical' \"/elsewhere/kitti\" differs");
  refused(edited([](J& j) { j["align_corners"] = true; }), "its 'align_corners' true differs from false");
  refused(edited([](J& j) { j.erase("weights_sha256"); }), "'weights_sha256' is missing");
  refused(edited([](J& j) { j["sums"] = J::array(); }), "'sums' is an array, not an object");
  refused(edited([](J& j) { j["shard"]["index"] = "0"; }), "'shard.index' is a string, not a whole number");
  refused(text0.substr(0, text0.size() / 2), "is not valid JSON (it ends too early, after ");
  {
    std::string nan = text0;
    nan.replace(nan.find("\"abs_sum\": ") + 11, 1, "NaN, \"x\": ");
    refused(nan, "is not valid JSON (it breaks at byte");
  }
  refused("[]", "is an array, not an eval --json object");
  // The weights and root as spelt are not compared (their digest and canonical path are): the same
  // checkpoint named from another folder, and the root by another path, merge.
  {
    const std::string respelt = t / "respelt.json";
    { std::ofstream(respelt) << edited([](J& j) { j["weights"] = "../elsewhere/copy-of-it.tar"; j["root"] = "kitti"; }, true); }
    Result r = run("eval-merge '" + (t / "s0.json") + "' '" + respelt + "' --json '" + (t / "respelt_out.json") + "'");
    INFO(r.out << r.err);
    CHECK(r.code == 0);
    CHECK(nlohmann::json::parse(slurp(t / "respelt_out.json")).at("sums") == g.at("sums"));
  }
  // A file above the cap is refused from its size alone (sparse: no 64 MiB written).
  {
    const std::string huge = t / "huge.json";
    { std::ofstream(huge) << "{"; }
    fs::resize_file(huge, (std::uintmax_t(64) << 20) + 1);
    psmnet::test::expect_cli_error("eval-merge '" + (t / "s1.json") + "' '" + huge + "'", 3,
                                   "is 67108865 bytes, more than the 64 MiB a shard JSON may be");
  }
}

TEST_CASE("eval --json - prints the JSON alone on stdout, the per-image lines on stderr", "[eval]") {
  TempDir t;
  Expected e = make_kitti(t.path / "training", "image_2", "image_3", "disp_occ_0", "disp_noc_0");
  Result r = run(eval_args("kitti2015", t.path.string(), "", "-") + " --limit 1");
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  REQUIRE(r.code == 0);
  const auto j = nlohmann::json::parse(r.out);  // throws unless stdout is exactly one JSON document
  CHECK(j.at("evaluated").get<int>() == 1);
  check_ref(j.at("all"), e.all["000000_10"]);
  CHECK(r.err.find("Summary: ") != std::string::npos);
  CHECK_FALSE(fs::exists("-"));
}
