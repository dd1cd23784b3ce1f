// Hardening, in process: the device-fit check and its largest-fitting-size search against the planner,
// hostile checkpoint values, OpenCL failures mid-inference (injected), and determinism of repeated runs.
#include <unistd.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <opencv2/imgcodecs.hpp>

#include "io/array_io.hpp"
#include "model/fit.hpp"
#include "model/weights.hpp"
#include "psmnet/psmnet.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace psmnet;

namespace {

const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";

model::DeviceLimits device_limits() {
  const ocl::DeviceInfo& i = test::runtime().info();
  model::DeviceLimits l;
  l.name = i.name, l.global_mem_bytes = i.global_mem_bytes, l.max_alloc_bytes = i.max_alloc_bytes;
  l.alignment = std::max<std::size_t>(i.base_addr_align_bytes, 128);
  return l;
}

model::GraphOptions size(int h, int w, int d) {
  model::GraphOptions o;
  o.height = h, o.width = w, o.max_disparity = d;
  return o;
}

bool fits_at(psmnet::Architecture a, model::GraphOptions o, std::size_t weights, const model::DeviceLimits& l) {
  return model::fits(model::memory_need(a, o, weights, l.alignment), l);
}

// The search result fits; the next candidate of the same aspect ratio (16 px more on the longer side)
// and 16 px more on both sides do not.
void check_largest(psmnet::Architecture a, const model::GraphOptions& o, std::size_t weights, const model::DeviceLimits& l) {
  REQUIRE_FALSE(fits_at(a, o, weights, l));
  model::InputSize s = model::largest_fitting_size(a, o, weights, l);
  INFO(o.width << "x" << o.height << " -> " << s.width << "x" << s.height);
  REQUIRE(s.width > 0);
  CHECK(s.width % 16 == 0);
  CHECK(s.height % 16 == 0);
  CHECK(std::max(s.width, s.height) <= std::max(o.width, o.height));
  CHECK(fits_at(a, size(s.height, s.width, o.max_disparity), weights, l));
  const int n = std::max(s.width, s.height) / 16;
  CHECK(model::aspect_candidate(o.height, o.width, n).width == s.width);
  model::InputSize next = model::aspect_candidate(o.height, o.width, n + 1);
  CHECK_FALSE(fits_at(a, size(next.height, next.width, o.max_disparity), weights, l));
  CHECK_FALSE(fits_at(a, size(s.height + 16, s.width + 16, o.max_disparity), weights, l));
  // Same aspect ratio, within one step of 16 on the shorter side.
  CHECK(std::abs(double(s.width) / s.height - double(o.width) / o.height) < 16.0 / std::min(s.width, s.height));
}

std::string check_message(const Checkpoint& c) {
  try {
    model::check_checkpoint(c, "x.tar", nullptr);
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::BadCheckpoint);
    return e.what();
  }
  return "";
}

cv::Mat image(const std::string& name) {
  cv::Mat m = cv::imread(kData + "/" + name, cv::IMREAD_COLOR);
  REQUIRE(m.type() == CV_8UC3);
  return m;
}

bool identical(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && a.isContinuous() && b.isContinuous() &&
         std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

using test::ScopedEnv;

}  // namespace

TEST_CASE("fit: the largest fitting size search agrees with the planner", "[hardening][fit]") {
  const std::size_t weights = 20876812;  // stackhourglass, as psmnet-cl plan reports
  const psmnet::Architecture sh = psmnet::Architecture::StackHourglass;

  // This device: 4000x3000 at D=192 needs a 15.3 GiB arena, above the 8 GiB one buffer may have.
  model::DeviceLimits dev = device_limits();
  CHECK_FALSE(fits_at(sh, size(3000, 4000, 192), weights, dev));
  check_largest(sh, size(3000, 4000, 192), weights, dev);
  check_largest(sh, size(4000, 3000, 192), weights, dev);  // portrait

  // Bound by global memory, not by the buffer size: 1 GiB in all, any buffer size.
  model::DeviceLimits small{"small", std::size_t(1) << 30, std::size_t(64) << 30, 128};
  check_largest(sh, size(1080, 1920, 192), weights, small);
  check_largest(psmnet::Architecture::Basic, size(1080, 1920, 192), 13000000, small);
  // Bound by the buffer size: 256 MiB per buffer.
  model::DeviceLimits narrow{"narrow", std::size_t(64) << 30, std::size_t(256) << 20, 128};
  check_largest(sh, size(1080, 1920, 192), weights, narrow);

  // Largest max disparity at the full size: fits at d, not at d + 16.
  int d = model::largest_fitting_disparity(sh, size(3000, 4000, 192), weights, dev);
  REQUIRE(d > 0);
  CHECK(d % 16 == 0);
  CHECK(fits_at(sh, size(3000, 4000, d), weights, dev));
  CHECK_FALSE(fits_at(sh, size(3000, 4000, d + 16), weights, dev));

  // Nothing of this aspect ratio fits a tiny device.
  model::DeviceLimits tiny{"tiny", std::size_t(64) << 20, std::size_t(64) << 20, 128};
  CHECK(model::largest_fitting_size(sh, size(3000, 4000, 192), weights, tiny).width == 0);
  std::string m = model::fit_problem(sh, size(3000, 4000, 192),
                                     model::memory_need(sh, size(3000, 4000, 192), weights, 128), tiny);
  CHECK_THAT(m, Catch::Contains("no input of this aspect ratio fits at max disparity 192"));
}

TEST_CASE("fit: the message says what is needed, what the device has and what fits", "[hardening][fit]") {
  const psmnet::Architecture sh = psmnet::Architecture::StackHourglass;
  model::DeviceLimits l{"Test GPU", std::size_t(4) << 30, std::size_t(1) << 30, 128};
  model::GraphOptions o = size(1080, 1920, 192);
  model::MemoryNeed need = model::memory_need(sh, o, 20876812, 128);
  std::string m = model::fit_problem(sh, o, need, l);
  INFO(m);
  CHECK(m.find('\n') == std::string::npos);
  CHECK_THAT(m, Catch::StartsWith("a 1920x1080 input at max disparity 192 needs "));
  CHECK_THAT(m, Catch::Contains("of device memory (arena "));
  CHECK_THAT(m, Catch::Contains("Test GPU has 4.0 GiB and allows 1.0 GiB in one buffer"));
  model::InputSize s = model::largest_fitting_size(sh, o, 20876812, l);
  CHECK_THAT(m, Catch::Contains("the largest input of this aspect ratio that fits is " + std::to_string(s.width) +
                                "x" + std::to_string(s.height)));
  CHECK_THAT(m, Catch::Contains("(or lower the max disparity: 1920x1080 fits at "));
  CHECK_THROWS_MATCHES(model::require_fit(sh, o, need, l), Error,
                       Catch::Predicate<Error>([](const Error& e) { return e.code() == ErrorCode::Device; }));
  // A size that fits: no message.
  CHECK(model::fit_problem(sh, size(256, 512, 64), model::memory_need(sh, size(256, 512, 64), 20876812, 128), l).empty());
  // The public plan report: 4000x3000 does not fit whole (above the kernels' 8 GiB of fp32 offsets) and
  // runs in bands; under 1 GiB not even the feature net fits, and the reason says what fits whole.
  MemoryReport r = plan_memory(Architecture::StackHourglass, 3000, 4000, 192);
  INFO(r.execution << " " << r.fit_problem);
  CHECK(r.fits_device);
  CHECK_FALSE(r.fits_whole);
  CHECK(r.bands >= 2);
  CHECK(r.fit_problem.empty());
  MemoryReport tight = plan_memory(Architecture::StackHourglass, 3000, 4000, 192, "", Precision::Fp32, std::size_t(1) << 30);
  CHECK_FALSE(tight.fits_device);
  CHECK_THAT(tight.fit_problem, Catch::Contains("the largest input of this aspect ratio that fits whole is"));
  CHECK(plan_memory(Architecture::StackHourglass, 250, 300, 64).fits_device);
  CHECK(plan_memory(Architecture::StackHourglass, 250, 300, 64).fits_whole);
}

// Inside the documented 32768-pixel limit, an input an op cannot index with int (20000x20000 and
// 32768x32768: the 1/2-resolution feature maps, so not in bands either) is a "does not fit" with the reason
// and what fits, from plan_memory, Model::memory and Model::infer alike: never the op's own message.
TEST_CASE("fit: an input beyond the kernels' int indexing does not fit, with the reason and a suggestion", "[hardening][fit]") {
  const std::string reason = "is more than the kernels can address with 32-bit offsets";
  auto user_level = [&](const std::string& m) {
    CHECK_THAT(m, Catch::Contains(reason) && Catch::Contains("the largest input of this aspect ratio that fits"));
    CHECK_THAT(m, !Catch::Contains("workspace") && !Catch::Contains("int indexing") && !Catch::Contains("conv2d"));
  };
  for (int side : {20000, 32768}) {
    INFO(side);
    MemoryReport r = plan_memory(Architecture::StackHourglass, side, side, 192);
    CHECK_FALSE(r.fits_device);
    CHECK(r.arena_bytes == 0);  // not planned
    CHECK(r.weights_bytes > 0);
    user_level(r.fit_problem);
    CHECK_THAT(r.fit_problem, Catch::StartsWith("a " + std::to_string(side) + "x" + std::to_string(side) + " input at max disparity 192 "));
  }
  // What it suggests does fit.
  const model::DeviceLimits l = device_limits();
  const model::InputSize s = model::largest_fitting_size(Architecture::StackHourglass, size(8000, 8000, 192), 72747532, l);
  REQUIRE(s.width > 0);
  CHECK(plan_memory(Architecture::StackHourglass, s.height, s.width, 192).fits_device);
  // A size the network refuses is still an InvalidArgument, not a fit verdict.
  CHECK_THROWS_AS(plan_memory(Architecture::StackHourglass, 40000, 300, 192), Error);

  Model m(kSh);
  InferOptions o;
  o.max_disparity = 64;
  const MemoryReport mr = m.memory(20000, 20000, o);
  CHECK_FALSE(mr.fits_device);
  user_level(mr.fit_problem);
  const MemoryReport m4 = m.memory(4000, 4000, o);  // planned: its verdict and reason agree
  CHECK(m4.arena_bytes > 0);
  CHECK(m4.fits_device == m4.fit_problem.empty());
  const cv::Mat big(20000, 20000, CV_8UC3, cv::Scalar::all(7));
  try {
    m.infer(big, big, o);
    FAIL("a 20000x20000 input was run");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::Device);
    user_level(e.what());
  }
  CHECK(m.memory(256, 320, o).fits_device);  // the Model is still usable
}

TEST_CASE("architecture names: one table both ways, auto refused where a graph is built", "[hardening][arch]") {
  CHECK(architecture_names() == std::vector<std::string>{"auto", "stackhourglass", "basic"});
  CHECK(architecture_names(false) == std::vector<std::string>{"stackhourglass", "basic"});
  CHECK(parse_architecture("auto") == Architecture::Auto);
  CHECK(parse_architecture("stackhourglass") == Architecture::StackHourglass);
  CHECK(parse_architecture("basic") == Architecture::Basic);
  CHECK(std::string(architecture_name(Architecture::Basic)) == "basic");
  try {
    parse_architecture("Basic");
    FAIL("parse_architecture accepted 'Basic'");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::InvalidArgument);
    CHECK(std::string(e.what()) == "architecture must be \"auto\", \"stackhourglass\" or \"basic\", got \"Basic\"");
  }
  model::GraphOptions go;
  go.height = go.width = 256;
  go.max_disparity = 64;
  CHECK_THROWS_AS(model::build_graph(Architecture::Auto, go), Error);
}

TEST_CASE("weights: NaN, Inf and negative running_var are refused naming the tensor", "[hardening][weights]") {
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  Checkpoint c = test::complete_checkpoint(psmnet::Architecture::StackHourglass);
  c.tensors["dres0.0.1.running_var"].data[5] = nan;
  CHECK(check_message(c) == "checkpoint 'x.tar': tensor 'dres0.0.1.running_var' holds NaN (at element 5)");

  c = test::complete_checkpoint(psmnet::Architecture::StackHourglass);
  c.tensors["feature_extraction.layer3.1.conv2.0.weight"].data.back() = inf;
  CHECK_THAT(check_message(c), Catch::Contains("tensor 'feature_extraction.layer3.1.conv2.0.weight' holds +Inf"));

  c = test::complete_checkpoint(psmnet::Architecture::Basic);
  c.tensors["classify.2.weight"].data[0] = -inf;
  CHECK_THAT(check_message(c), Catch::Contains("tensor 'classify.2.weight' holds -Inf (at element 0)"));

  c = test::complete_checkpoint(psmnet::Architecture::StackHourglass);
  c.tensors["dres0.0.1.running_var"].data[3] = -0.5f;
  CHECK(check_message(c) ==
        "checkpoint 'x.tar': tensor 'dres0.0.1.running_var' holds a negative running_var (-0.500000 at element 3)");

  // Negative values are fine elsewhere; a zero variance is legal (eps keeps the sqrt positive).
  c = test::complete_checkpoint(psmnet::Architecture::StackHourglass);
  c.tensors["dres0.0.1.running_mean"].data[0] = -3.f;
  c.tensors["dres0.0.1.running_var"].data[0] = 0.f;
  CHECK(check_message(c).empty());
}

TEST_CASE("weights: a BatchNorm fold that overflows float is refused", "[hardening][weights]") {
  Checkpoint c;
  c.tensors["l.0.weight"] = HostTensor{{1, 1, 1, 1}, {2.f}};
  c.tensors["l.1.weight"] = HostTensor{{1}, {3e38f}};  // finite, but / sqrt(0 + 1e-5) is not
  c.tensors["l.1.bias"] = HostTensor{{1}, {0.f}};
  c.tensors["l.1.running_mean"] = HostTensor{{1}, {0.f}};
  c.tensors["l.1.running_var"] = HostTensor{{1}, {0.f}};
  graph::LayerSpec s;
  s.type = graph::OpType::Conv2d, s.weight_key = "l.0.weight", s.bn_prefix = "l.1", s.cin = 1, s.cout = 1, s.kernel = 1;
  model::FoldedLayer f = model::fold_batchnorm(c, s);
  CHECK_THROWS_WITH(model::check_folded(f, s, "x.tar"),
                    Catch::Contains("checkpoint 'x.tar': layer 'l.0.weight' is not finite after folding BatchNorm 'l.1'"));
  c.tensors["l.1.weight"].data[0] = 1.f;
  CHECK_NOTHROW(model::check_folded(model::fold_batchnorm(c, s), s, "x.tar"));
}

TEST_CASE("determinism: repeated inferences are bit-identical, and a refused size leaves the Model usable",
          "[hardening][determinism]") {
  Model m(kSh);
  InferOptions o;
  o.max_disparity = 64;
  const cv::Mat left = image("crop_left.png"), right = image("crop_right.png");
  cv::Mat first = m.infer(left, right, o);
  // A size that does not fit even in bands (under 1 GiB): refused before any allocation, the Model stays
  // as it was.
  cv::Mat big(3000, 4000, CV_8UC3, cv::Scalar(40, 80, 120));
  InferOptions tight;
  tight.max_memory_bytes = std::size_t(1) << 30;
  try {
    m.infer(big, big, tight);
    FAIL("4000x3000 at D=192 should not fit 1 GiB");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::Device);
    CHECK_THAT(e.what(), Catch::Contains("the largest input of this aspect ratio that fits whole is"));
  }
  for (int i = 0; i < 2; ++i) {
    cv::Mat again = m.infer(left, right, o);
    CHECK(identical(again, first));
  }
}

TEST_CASE("runtime errors: an OpenCL failure mid-inference is an Error naming the op, then the Model refuses",
          "[hardening][opencl]") {
  InferOptions o;
  o.max_disparity = 64;
  const cv::Mat left = image("crop_left.png"), right = image("crop_right.png");
  std::unique_ptr<Model> m;
  {
    ScopedEnv inject("PSMNET_INJECT_CL_ERROR", "dres2.conv3.0");
    m = std::make_unique<Model>(kSh);
  }
  try {
    m->infer(left, right, o);
    FAIL("the injected failure did not surface");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::OpenCL);
    CHECK_THAT(e.what(), Catch::Contains("clEnqueueNDRangeKernel(dres2.conv3.0)"));
    CHECK_THAT(e.what(), Catch::Contains("CL_OUT_OF_RESOURCES"));
  }
  // Unusable from now on, clearly: every call says so (and repeats the first failure).
  for (int i = 0; i < 2; ++i) {
    try {
      m->infer(left, right, o);
      FAIL("a Model after an OpenCL failure must refuse");
    } catch (const Error& e) {
      CHECK(e.code() == ErrorCode::OpenCL);
      CHECK_THAT(e.what(), Catch::Contains("unusable after an earlier OpenCL failure"));
      CHECK_THAT(e.what(), Catch::Contains("dres2.conv3.0"));
    }
  }
  CHECK_THROWS_WITH(m->memory(250, 300, o), Catch::Contains("unusable after an earlier OpenCL failure"));
}

TEST_CASE("output: a failed atomic write leaves no temporary file", "[hardening][io]") {
  fs::path dir = fs::temp_directory_path() / ("psmnet_hard_io_" + std::to_string(::getpid()));
  fs::create_directories(dir / "d.pfm");  // the target is a directory: the final rename fails
  try {
    io::write_file_atomic((dir / "d.pfm").string(), "data");
    FAIL("writing onto a directory should fail");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::Io);
    CHECK_THAT(e.what(), Catch::Contains("d.pfm"));
  }
  int entries = 0;
  for (auto& e : fs::directory_iterator(dir)) entries += (e.path().filename() != "d.pfm");
  CHECK(entries == 0);
  CHECK(fs::is_directory(dir / "d.pfm"));
  fs::remove_all(dir);
}
