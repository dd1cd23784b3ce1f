// Banded execution of the 3D part (model/bands): the receptive radius from the graph, the band layout, the
// choice of execution under a budget, --max-memory sizes, and banded disparity against the whole-image run
// of the same Model on sizes that fit whole (both architectures, both align_corners, fp16 storage).
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "cli_util.hpp"
#include "io/array_io.hpp"
#include "model/bands.hpp"
#include "psmnet/psmnet.hpp"
#include "psmnet/stereo_matcher.hpp"

using namespace psmnet;

namespace {

const std::string kData = PSMNET_TEST_DATA;

model::GraphOptions sized(int h, int w, int d) {
  model::GraphOptions o;
  o.height = h, o.width = w, o.max_disparity = d;
  return o;
}

int radius_of(Architecture a) { return model::receptive_radius(model::build_graph(a, sized(256, 256, 64))); }

struct Diff {
  double mean = 0, max = 0;
};

Diff diff(const cv::Mat& a, const cv::Mat& b) {
  REQUIRE(a.size() == b.size());
  REQUIRE(a.type() == CV_32F);
  REQUIRE(b.type() == CV_32F);
  Diff d;
  for (int y = 0; y < a.rows; ++y)
    for (int x = 0; x < a.cols; ++x) {
      const double e = std::abs(double(a.at<float>(y, x)) - double(b.at<float>(y, x)));
      d.mean += e;
      d.max = std::max(d.max, e);
    }
  d.mean /= double(a.total());
  return d;
}

// The crop pair stretched to h x w: real structure at every row.
cv::Mat image(const std::string& name, int h, int w) {
  cv::Mat m = cv::imread(kData + "/" + name, cv::IMREAD_COLOR);
  REQUIRE_FALSE(m.empty());
  cv::Mat out;
  cv::resize(m, out, cv::Size(w, h), 0, 0, cv::INTER_LINEAR);
  return out;
}

}  // namespace

TEST_CASE("bands: the receptive radius comes from the graph", "[bands]") {
  const int sh = radius_of(Architecture::StackHourglass), basic = radius_of(Architecture::Basic);
  INFO("stackhourglass " << sh << ", basic " << basic);
  // basic: dres0..dres4 are ten 3x3x3 convs and the classifier two, + 1 row for the upsample.
  CHECK(basic == 13);
  // Three hourglasses (each two stride-2 convs, two transposed convs) on top: much wider.
  CHECK(sh > 3 * basic);
  // Not a size property: the same at another size and disparity, and with fp16 storage.
  model::GraphOptions o = sized(400, 640, 128);
  o.half_storage = true;
  CHECK(model::receptive_radius(model::build_graph(Architecture::StackHourglass, o)) == sh);
  // The feature net alone has no 3D part.
  model::GraphOptions f = sized(256, 256, 64);
  f.part = model::NetworkPart::Features;
  CHECK_THROWS_AS(model::receptive_radius(model::build_graph(Architecture::Basic, f)), Error);
}

TEST_CASE("bands: layout covers every row once, windows aligned and wide enough", "[bands]") {
  for (int height : {250, 630, 1200}) {
    const ops::PaddedSize p = ops::Preprocess::padded_size(height, 300);
    const int rows4 = p.hp / 4;
    for (int stride : {4, 7, 8, 9, 16, 17, 40}) {
      const int radius = 13;
      const model::BandLayout l = model::band_layout(rows4, height, p.top_pad, stride, radius);
      INFO("height " << height << " stride " << stride << " window " << l.window);
      CHECK(l.window % 4 == 0);
      int next_own = 0, next_out = 0;
      for (const model::Band& b : l.bands) {
        CHECK(b.window0 % 16 == 0);  // the 1/16 grid and its Winograd tiles where the whole image has them
        CHECK(b.window0 >= 0);
        CHECK(b.window0 + l.window <= rows4);
        CHECK(b.own0 >= next_own);  // bands of only padding rows may be skipped
        next_own = b.own1;
        CHECK((b.window0 == 0 || b.own0 - b.window0 >= radius));
        CHECK((b.window0 + l.window == rows4 || b.window0 + l.window - b.own1 >= radius));
        CHECK(b.out0 == next_out);
        next_out = b.out0 + b.out_rows;
        CHECK(b.out_rows <= l.out_rows);
      }
      CHECK(next_own == rows4);
      CHECK(next_out == height);
    }
  }
  // A window as large as the map: one band of every row.
  const model::BandLayout one = model::band_layout(64, 250, 6, 40, 13);
  REQUIRE(one.bands.size() == 1);
  CHECK(one.bands[0].out_rows == 250);
}

TEST_CASE("bands: parse_memory_size takes bytes and K, M, G, T and nothing else", "[bands]") {
  CHECK(parse_memory_size("123456789") == 123456789u);
  CHECK(parse_memory_size("2G") == std::size_t(2) << 30);
  CHECK(parse_memory_size("2g") == std::size_t(2) << 30);
  CHECK(parse_memory_size("2GB") == std::size_t(2) << 30);
  CHECK(parse_memory_size("300M") == std::size_t(300) << 20);
  CHECK(parse_memory_size("4096K") == std::size_t(4096) << 10);
  CHECK(parse_memory_size("1T") == std::size_t(1) << 40);
  CHECK(parse_memory_size("1.5G") == std::size_t(3) << 29);
  CHECK(parse_memory_size("1.6G") == std::size_t(std::llround(1.6 * double(1u << 30))));
  for (const char* bad : {"", "0", "0G", "G", "B", "1.2.3", "-1", "+1", "2X", "2 G", " 2G", "2G ", "1.5", "2GG", "1e9",
                          ".5G", "5.G", "2KiB", "10B", "99999999999T"}) {
    INFO("\"" << bad << "\"");
    try {
      parse_memory_size(bad);
      FAIL("accepted");
    } catch (const Error& e) {
      CHECK(e.code() == ErrorCode::InvalidArgument);
      CHECK(std::string(e.what()).find('\n') == std::string::npos);
      CHECK_THAT(e.what(), Catch::Contains("memory size"));
    }
  }
}

TEST_CASE("bands: choose_execution runs whole when it fits, else the largest band within the budget", "[bands]") {
  const Architecture sh = Architecture::StackHourglass;
  const model::DeviceLimits device{"Test device", std::size_t(64) << 30, std::size_t(16) << 30, 128};
  const std::size_t weights = 20u << 20;
  const model::GraphOptions o = sized(1200, 1600, 192);
  const model::ExecutionPlan whole = model::choose_execution(sh, o, weights, device, {});
  CHECK_FALSE(whole.banded);
  CHECK(whole.problem.empty());
  CHECK(whole.summary == "runs whole");
  CHECK(whole.total_bytes() == whole.whole.arena_bytes + weights + model::images_bytes(1200, 1600));

  const std::size_t budget = std::size_t(1.6 * double(1u << 30));
  const model::ExecutionPlan b = model::choose_execution(sh, o, weights, device, {budget, 0});
  INFO(b.summary << " / " << b.problem);
  REQUIRE(b.problem.empty());
  CHECK(b.banded);
  CHECK(b.layout.bands.size() >= 3);
  CHECK(b.total_bytes() <= budget);
  CHECK(b.compute_ratio > 1);
  CHECK_THAT(b.summary, Catch::StartsWith("runs in " + std::to_string(b.layout.bands.size()) + " bands of "));
  CHECK_THAT(b.summary, Catch::Contains("x the compute of a whole-image run"));
  // The largest: one band fewer (taller bands) does not fit.
  const int rows4 = b.layout.rows4, fewer = int(b.layout.bands.size()) - 1;
  const model::ExecutionPlan taller =
      model::choose_execution(sh, o, weights, device, {std::size_t(64) << 30, (rows4 + fewer - 1) / fewer});
  CHECK(taller.total_bytes() > budget);

  // Below a minimal band: refused, naming what a band needs.
  const model::ExecutionPlan none = model::choose_execution(sh, o, weights, device, {200u << 20, 0});
  CHECK_FALSE(none.problem.empty());
  CHECK_THAT(none.problem, Catch::Contains("even in bands") && Catch::Contains("within the budget of"));
  CHECK(none.problem.find('\n') == std::string::npos);
  // A forced band whose window is the whole map: the whole image.
  const model::ExecutionPlan tall = model::choose_execution(sh, sized(250, 300, 64), weights, device, {0, 8});
  CHECK_FALSE(tall.banded);
  CHECK(tall.problem.empty());
  CHECK_THAT(tall.summary, Catch::StartsWith("runs whole"));
  // A forced band below 4 rows is refused.
  CHECK_THROWS_AS(model::choose_execution(sh, o, weights, device, {0, 3}), Error);
}

namespace {

// Whole-image disparity and confidence against forced bands of `band_rows` rows, on the same Model.
// max_tolerance: 1e-3 px in fp32. With fp16 storage a 3D tensor's value that differs in its last float bits
// (the 3D Winograd tiles fall differently at 1/8 and 1/16 in a band) can round to a neighbouring half: one
// half ulp (2^-11 relative) of a disparity near D = 32 is 1.6e-2 px, so max 1e-2 there; the mean stays 1e-4.
void check_banded(Model& m, int h, int w, int d, bool align, const std::vector<int>& band_rows,
                  double max_tolerance = 1e-3) {
  const cv::Mat left = image("crop_left.png", h, w), right = image("crop_right.png", h, w);
  InferOptions o;
  o.max_disparity = d;
  o.align_corners = align;
  const InferResult whole = m.infer_full(left, right, o);
  for (int rows : band_rows) {
    o.band_rows = rows;
    const MemoryReport plan = m.memory(h, w, o);
    INFO(architecture_name(m.architecture()) << " " << w << "x" << h << " D=" << d << " align_corners " << align
                                             << " band_rows " << rows << ": " << plan.execution);
    REQUIRE(plan.fits_device);
    CHECK(plan.bands >= 2);
    CHECK(plan.bands <= 4);
    CHECK(plan.band_rows == rows);
    const InferResult banded = m.infer_full(left, right, o);
    const Diff dd = diff(banded.disparity, whole.disparity);
    const Diff dc = diff(banded.confidence, whole.confidence);
    INFO("disparity mean " << dd.mean << " max " << dd.max << "; confidence max " << dc.max);
    CHECK(dd.mean <= 1e-4);
    CHECK(dd.max <= max_tolerance);
    CHECK(dc.max <= max_tolerance / 10);
    o.band_rows = 0;
  }
}

}  // namespace

// 630 rows: a 160-row map with top padding 10 (the bands' image rows are not multiples of 4). Bands of 40
// rows: edges on the 1/16 grid (where a stride-2 conv of both grids starts); 41: one row off it.
TEST_CASE("bands: stackhourglass banded equals whole, both align_corners", "[bands][model]") {
  Model m(kData + "/psmnet_stackhourglass_seed1.tar");
  for (bool align : {false, true}) check_banded(m, 630, 256, 16, align, {40, 41});
}

// 378 rows: a 96-row map with top padding 6. Bands of 24 (on the grid) and 25 (one row off), 4 each.
TEST_CASE("bands: basic banded equals whole, both align_corners", "[bands][model]") {
  Model m(kData + "/psmnet_basic_seed1.tar");
  for (bool align : {false, true}) check_banded(m, 378, 256, 32, align, {24, 25});
}

TEST_CASE("bands: fp16 storage composes with bands", "[bands][model]") {
  ModelOptions mo;
  mo.precision = Precision::Fp16Storage;
  Model m(kData + "/psmnet_basic_seed1.tar", mo);
  check_banded(m, 378, 256, 32, false, {24}, 1e-2);
}

TEST_CASE("bands: a budget picks bands whose memory stays within it", "[bands][model]") {
  Model m(kData + "/psmnet_basic_seed1.tar");
  const int h = 378, w = 256;
  InferOptions o;
  o.max_disparity = 96;  // the 3D part's arena above the feature net's
  const MemoryReport whole = m.memory(h, w, o);
  // Between a minimal band and the whole image.
  o.max_memory_bytes = whole.total_bytes - (whole.arena_bytes / 8);
  const MemoryReport plan = m.memory(h, w, o);
  INFO(plan.execution << " " << plan.fit_problem);
  REQUIRE(plan.fits_device);
  CHECK(plan.bands >= 2);
  CHECK(plan.total_bytes <= o.max_memory_bytes);
  CHECK(plan.band_arena_bytes + plan.weights_bytes <= o.max_memory_bytes);
  CHECK(plan.features_arena_bytes + plan.weights_bytes <= o.max_memory_bytes);
  const cv::Mat left = image("crop_left.png", h, w), right = image("crop_right.png", h, w);
  const cv::Mat banded = m.infer(left, right, o);
  o.max_memory_bytes = 0;
  const Diff d = diff(banded, m.infer(left, right, o));
  CHECK(d.mean <= 1e-4);
  CHECK(d.max <= 1e-3);
  // Far below a band: refused before anything runs, one line naming what a band needs; the Model stays usable.
  o.max_memory_bytes = whole.weights_bytes;
  try {
    m.infer(left, right, o);
    FAIL("ran below its budget");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::Device);
    CHECK_THAT(e.what(), Catch::Contains("does not fit") && Catch::Contains("within the budget of"));
  }
  o.max_memory_bytes = 0;
  CHECK(m.memory(h, w, o).fits_device);

  // StereoPSMNet with the same budget: the same banded run behind cv::StereoMatcher.
  cv::Ptr<StereoPSMNet> matcher = StereoPSMNet::create(kData + "/psmnet_basic_seed1.tar", 96);
  matcher->setDisparityType(CV_32F);
  matcher->setMaxMemory(whole.total_bytes - (whole.arena_bytes / 8));
  CHECK(matcher->getMaxMemory() == whole.total_bytes - (whole.arena_bytes / 8));
  cv::Mat from_matcher;
  matcher->compute(left, right, from_matcher);
  CHECK(diff(from_matcher, banded).max == 0);
}

TEST_CASE("bands: plan and infer take --max-memory", "[bands][cli]") {
  using psmnet::test::run_cli;
  psmnet::test::CliResult text = run_cli("plan --height 1200 --width 1600 --max-memory 1.6G");
  INFO(text.out << text.err);
  REQUIRE(text.code == 0);
  CHECK_THAT(text.out, Catch::Contains("execution:    runs in ") && Catch::Contains("x the compute of a whole-image run"));
  CHECK_THAT(text.out, Catch::Contains("halo ") && Catch::Contains("per band:     arena "));
  psmnet::test::CliResult json = run_cli("plan --height 1200 --width 1600 --max-memory 1.6G --json");
  REQUIRE(json.code == 0);
  const nlohmann::json j = nlohmann::json::parse(json.out);
  const auto& e = j.at("execution");
  CHECK(e.at("bands").get<int>() >= 3);
  CHECK(e.at("total_bytes").get<std::size_t>() <= parse_memory_size("1.6G"));
  CHECK(e.at("compute_ratio").get<double>() > 1);
  CHECK(e.at("halo_rows").get<int>() == radius_of(Architecture::StackHourglass));
  CHECK(j.at("fits_device") == true);
  // Whole when it fits the budget.
  psmnet::test::CliResult fits = run_cli("plan --height 256 --width 320 --max-disparity 64 --max-memory 4G");
  CHECK_THAT(fits.out, Catch::Contains("execution:    runs whole"));
  // Bad sizes: one line, exit 3, no output.
  for (const char* bad : {"2X", "0", "1.5", "-1G"}) {
    psmnet::test::CliResult p = run_cli(std::string("plan --height 256 --width 320 --max-memory ") + bad);
    INFO(bad << ": " << p.err);
    CHECK(p.code == 3);
    CHECK(p.out.empty());
    CHECK(psmnet::test::count_lines(p.err) == 1);
  }
  // Bad band heights: the library's one check (choose_execution), one line, exit 3, nothing written.
  for (const char* bad : {"2", "-8"}) {
    psmnet::test::CliResult p = run_cli(std::string("plan --height 256 --width 320 --band-rows ") + bad);
    INFO(bad << ": " << p.err);
    CHECK(p.code == 3);
    CHECK(p.out.empty());
    CHECK(psmnet::test::count_lines(p.err) == 1);
    CHECK_THAT(p.err, Catch::Contains("a band needs at least 4 rows at 1/4 resolution, got " + std::string(bad)));
  }
  psmnet::test::TempDir t;
  const std::string out = t / "d.pfm";
  psmnet::test::CliResult rows = run_cli("infer --weights '" + kData + "/psmnet_basic_seed1.tar' --left '" + kData +
                                         "/crop_left.png' --right '" + kData + "/crop_right.png' --out '" + out +
                                         "' --band-rows -8");
  CHECK(rows.code == 3);
  CHECK(psmnet::test::count_lines(rows.err) == 1);
  CHECK_THAT(rows.err, Catch::Contains("a band needs at least 4 rows"));
  psmnet::test::check_no_output(out);
  psmnet::test::CliResult inf = run_cli("infer --weights '" + kData + "/psmnet_basic_seed1.tar' --left '" + kData +
                                        "/crop_left.png' --right '" + kData + "/crop_right.png' --out '" + out +
                                        "' --max-memory 12Q");
  CHECK(inf.code == 3);
  CHECK(psmnet::test::count_lines(inf.err) == 1);
  CHECK_THAT(inf.err, Catch::Contains("memory size"));
  psmnet::test::check_no_output(out);
}

// A device too small for the whole image (PSMNET_DEVICE_MEMORY caps what PoCL reports): with no flag, plan
// says what will run, infer and eval run in bands, and their disparity and metrics equal the whole-image
// run's on the real device.
TEST_CASE("bands: a device too small for the whole image runs it in bands without a flag (plan, infer, eval)",
          "[bands][cli]") {
  using psmnet::test::run_cli;
  const std::string basic = kData + "/psmnet_basic_seed1.tar";
  InferOptions o;
  o.max_disparity = 96;  // the 3D part's arena above the feature net's
  const MemoryReport whole = Model(basic).memory(250, 300, o);
  REQUIRE(whole.bands == 0);
  const std::string small = "PSMNET_DEVICE_MEMORY=" + std::to_string(whole.total_bytes - whole.arena_bytes / 8);

  psmnet::test::CliResult plan = run_cli("plan --model basic --height 250 --width 300 --max-disparity 96", small);
  INFO(plan.out << plan.err);
  REQUIRE(plan.code == 0);
  CHECK_THAT(plan.out, Catch::Contains("  execution:    runs in ") && Catch::Contains("  bands:        "));
  psmnet::test::CliResult json = run_cli("plan --model basic --height 250 --width 300 --max-disparity 96 --json", small);
  REQUIRE(json.code == 0);
  const nlohmann::json j = nlohmann::json::parse(json.out);
  CHECK(j.at("fits_device") == true);
  CHECK(j.at("execution").at("fits_whole") == false);
  CHECK(j.at("execution").at("bands").get<int>() >= 2);

  psmnet::test::TempDir t;
  const std::string infer = "infer --weights '" + basic + "' --left '" + kData + "/crop_left.png' --right '" + kData +
                            "/crop_right.png' --max-disparity 96 --out ";
  psmnet::test::CliResult banded = run_cli(infer + "'" + (t / "banded.npy") + "'", small);
  INFO(banded.err);
  REQUIRE(banded.code == 0);
  CHECK_THAT(banded.err, Catch::Contains("250 D=96: runs in ") && Catch::Contains(" bands of "));
  psmnet::test::CliResult whole_run = run_cli(infer + "'" + (t / "whole.npy") + "'");
  REQUIRE(whole_run.code == 0);
  CHECK_THAT(whole_run.err, !Catch::Contains("bands"));
  const cv::Mat a = cv::Mat(250, 300, CV_32F, io::read_npy(t / "banded.npy").data.data()).clone();
  const cv::Mat b = cv::Mat(250, 300, CV_32F, io::read_npy(t / "whole.npy").data.data()).clone();
  const Diff d = diff(a, b);
  INFO("infer: banded against whole mean " << d.mean << " max " << d.max);
  CHECK(d.mean <= 1e-4);
  CHECK(d.max <= 1e-3);

  // eval of a Middlebury layout (the crop with its ground truth): the same metrics either way.
  const std::filesystem::path scene = std::filesystem::path(t / "mb") / "Motorcycle";
  std::filesystem::create_directories(scene);
  std::filesystem::copy_file(kData + "/crop_left.png", scene / "im0.png");
  std::filesystem::copy_file(kData + "/crop_right.png", scene / "im1.png");
  std::filesystem::copy_file(kData + "/middlebury/motorcycle_crop_disp0GT.pfm", scene / "disp0GT.pfm");
  std::ofstream(scene / "calib.txt") << "cam0=[3979.911 0 1244.772; 0 3979.911 1019.507; 0 0 1]\n"
                                        "cam1=[3979.911 0 1369.115; 0 3979.911 1019.507; 0 0 1]\n"
                                        "doffs=124.343\nbaseline=193.001\nwidth=300\nheight=250\nndisp=70\n";
  const std::string eval = "eval --dataset middlebury --root '" + (t / "mb") + "' --weights '" + basic +
                           "' --max-disparity 96 --json ";
  psmnet::test::CliResult eb = run_cli(eval + "'" + (t / "banded.json") + "'", small);
  INFO(eb.out << eb.err);
  REQUIRE(eb.code == 0);
  psmnet::test::CliResult ew = run_cli(eval + "'" + (t / "whole.json") + "'");
  REQUIRE(ew.code == 0);
  const double epe_banded = nlohmann::json::parse(std::ifstream(t / "banded.json")).at("all").at("epe");
  const double epe_whole = nlohmann::json::parse(std::ifstream(t / "whole.json")).at("all").at("epe");
  INFO("eval EPE banded " << epe_banded << ", whole " << epe_whole);
  CHECK(epe_whole > 0);
  CHECK(std::abs(epe_banded - epe_whole) <= 1e-4);
}
